#!/usr/bin/env bash
# A Debian tree to boot a real systemd in (systemd-nspawn), for tests/systemd_boot.rs: the
# shipped units installed as docs/deployment.md says and run by systemd itself, not only
# checked by systemd-analyze. Installs debootstrap and systemd-container with apt when missing.
# The tree is left untouched by the test (it boots with --volatile=overlay).
# Usage: scripts/systemd-root.sh DIR   (idempotent: an existing tree is kept)
set -euo pipefail
dir=${1:?usage: $0 DIR}
hook=$dir/etc/systemd/system/nspawn-test-hook.service
if [ -x "$dir/lib/systemd/systemd" ] && [ -f "$hook" ]; then
    exit 0
fi
if ! command -v debootstrap >/dev/null || ! command -v systemd-nspawn >/dev/null; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q debootstrap systemd-container
fi
rm -rf "$dir.partial"
debootstrap --variant=minbase --include=systemd,systemd-sysv,dbus \
    bookworm "$dir.partial" http://deb.debian.org/debian
# (Not named asv-*: the units' shared drop-in asv-.service.d/ would apply to it.)
# At boot: run the test's script from the directory the test binds at /asv-test, then power
# off whatever it did.
cat > "$dir.partial/etc/systemd/system/nspawn-test-hook.service" <<'UNIT'
[Unit]
Description=Run /asv-test/run.sh (tests/systemd_boot.rs), then power off
After=multi-user.target
ConditionPathExists=/asv-test/run.sh

[Service]
Type=oneshot
ExecStart=/bin/bash /asv-test/run.sh
ExecStopPost=/bin/systemctl poweroff --no-block
StandardOutput=file:/asv-test/out/run.log
StandardError=inherit
TimeoutStartSec=300

[Install]
WantedBy=multi-user.target
UNIT
ln -sf /etc/systemd/system/nspawn-test-hook.service \
    "$dir.partial/etc/systemd/system/multi-user.target.wants/nspawn-test-hook.service"
rm -rf "$dir"
mv "$dir.partial" "$dir"
