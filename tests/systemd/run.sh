#!/bin/bash
# Runs inside a container booted by systemd (tests/systemd_boot.rs). Installs the stack exactly
# as docs/deployment.md says, starts asv.target, hangs the controller with SIGSTOP, stops the
# target, and writes what it saw to /asv-test/out/facts ("key value" lines) for the test to
# judge. Binaries are bound at /asv-test/bin, the repository's configs/ at /asv-test/configs.
set -u
out=/asv-test/out/facts
: > "$out"
fact() { echo "$*" >> "$out"; }
units=/asv-test/configs/systemd
fact root "$([ "$(id -u)" = 0 ] && echo yes || echo no)"
# Polls `cond` (a shell command) every 100 ms for at most $2 seconds; true if it held.
wait_for() {
    local i
    for ((i = 0; i < $2 * 10; i++)); do
        eval "$1" && return 0
        sleep 0.1
    done
    return 1
}
main_pid() { systemctl show -p MainPID --value "$1"; }

# docs/deployment.md, "Install".
install -m 0755 /asv-test/bin/asv /asv-test/bin/asv-{plant,controller,recorder,gateway} /usr/local/bin/
install -D -m 0644 "$units/asv.conf" /usr/lib/sysusers.d/asv.conf
systemd-sysusers
install -D -m 0644 /asv-test/vessel.toml /etc/asv/vessel.toml
install -m 0644 "$units"/*.service "$units/asv.target" /etc/systemd/system/
install -D -m 0644 "$units/asv-.service.d/10-hardening.conf" \
    /etc/systemd/system/asv-.service.d/10-hardening.conf
systemctl daemon-reload
fact asv_uid "$(id -u asv)"

# Type=notify: `start` returns once every unit has sent READY=1 (or failed).
start_ns=$(date +%s%N)
systemctl start asv.target
fact start_ms $((($(date +%s%N) - start_ns) / 1000000))
for d in recorder controller plant gateway; do
    u=asv-$d.service
    pid=$(main_pid "$u")
    fact "$d.active" "$(systemctl is-active "$u")"
    fact "$d.uid" "$(awk '/^Uid:/ {print $2}' "/proc/$pid/status" 2>/dev/null || echo none)"
    fact "$d.cap_eff" "$(awk '/^CapEff:/ {print $2}' "/proc/$pid/status" 2>/dev/null || echo none)"
    fact "$d.policy" "$(awk '{print $41}' "/proc/$pid/stat" 2>/dev/null || echo none)"
done

# Networks: the loop's daemons have none of their own; the gateway shares the machine's and
# answers on it (a request from outside its unit, not its own probe).
host_net=$(readlink /proc/1/ns/net)
for d in recorder controller plant gateway; do
    pid=$(main_pid "asv-$d.service")
    fact "$d.host_net" "$([ "$(readlink "/proc/$pid/ns/net" 2>/dev/null)" = "$host_net" ] && echo yes || echo no)"
done
fact gateway.healthz "$(timeout 5 bash -c 'exec 3<>/dev/tcp/127.0.0.1/7070 &&
    printf "GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n" >&3 &&
    head -n 1 <&3' 2>/dev/null | tr -d '\r' | cut -d' ' -f2)"

# A hung controller: systemd's watchdog (WatchdogSec=3) kills it and Restart= starts it again.
old=$(main_pid asv-controller.service)
restarts=$(systemctl show -p NRestarts --value asv-controller.service)
[ "${old:-0}" != 0 ] && kill -STOP "$old" # (MainPID 0: no controller; kill 0 would stop us)
stop_ns=$(date +%s%N)
if wait_for '[ "$(systemctl show -p NRestarts --value asv-controller.service)" -gt "$restarts" ] && [ "$(systemctl is-active asv-controller.service)" = active ]' 30; then
    fact controller.restarted_after_ms $((($(date +%s%N) - stop_ns) / 1000000))
else
    fact controller.restarted_after_ms none
fi
new=$(main_pid asv-controller.service)
fact controller.new_pid_differs "$([ "$new" != "$old" ] && [ "$new" != 0 ] && echo yes || echo no)"
fact controller.active_after "$(systemctl is-active asv-controller.service)"
# The plant zeroed thrust meanwhile and said so, as a warning.
wait_for 'journalctl -q -t asv-plant -p warning --no-pager | grep -q "thrust zeroed"' 10
fact journal.err.controller_watchdog "$(journalctl -q -p err -u asv-controller.service --no-pager | grep -c -i watchdog)"
fact journal.warning.plant_thrust_zeroed "$(journalctl -q -t asv-plant -p warning --no-pager | grep -c 'thrust zeroed')"
fact journal.info.plant_started_priority "$(journalctl -q -t asv-plant -o json --no-pager | grep -m1 '"MESSAGE":"[^"]*plant started' | grep -o '"PRIORITY":"[0-9]"' | grep -o '[0-9]')"
fact journal.not_permitted "$(journalctl -q -t asv-plant -t asv-controller --no-pager | grep -c 'not permitted')"

# A clean stop: every unit inactive, the recorder's log finished. (`systemctl stop asv.target`
# returns once the target's own job is done; the units' stop jobs run on.)
stop_ns=$(date +%s%N)
systemctl stop asv.target
all_inactive() {
    local d
    for d in recorder controller plant gateway; do
        [ "$(systemctl is-active asv-$d.service)" = inactive ] || return 1
    done
}
wait_for all_inactive 60 && fact stop_ms $((($(date +%s%N) - stop_ns) / 1000000))
for d in recorder controller plant gateway; do
    fact "$d.after_stop" "$(systemctl is-active asv-$d.service)"
    fact "$d.result" "$(systemctl show -p Result --value asv-$d.service)"
done
fact logs "$(find /var/log/asv -name '*.mcap' | wc -l)"
fact logs_owner "$(stat -c %U /var/log/asv)"
cp /var/log/asv/*.mcap /asv-test/out/ 2>/dev/null
journalctl -q -u 'asv-*' --no-pager > /asv-test/out/journal.txt
fact done yes
