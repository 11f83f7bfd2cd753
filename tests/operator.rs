//! Operator control of running daemons: `asv ctl` against a real plant and controller — estop
//! within one control period and latched across a controller restart, refusals that change
//! nothing, no running system, and a flood of requests that costs the loop nothing.

mod common;

use asv_shared::operator::RequestWire;
use std::time::{Duration, Instant};

use asv_shared::ipc::{Ipc, Sub, TopicSettings};
use asv_shared::messages::{
    OperatorAckMsg, OperatorAuditMsg, OperatorRequestMsg, PlantMode, StatusMsg, VesselState, topic,
};
use asv_shared::operator::{Request, RequestKind};
use common::{Daemon, TempDir, instance, run_asv, wait_for};

const PERIOD_NS: u64 = 10_000_000; // 100 Hz
const WATCHDOG_NS: u64 = 100_000_000; // runtime.watchdog_s of the paper config
const WAIT: Duration = Duration::from_secs(15);

/// The test's subscriber to the operator side of an instance.
struct OperatorProbe {
    _ipc: Ipc,
    states: Sub<VesselState>,
    audit: Sub<OperatorAuditMsg>,
    status: Sub<StatusMsg>,
}

impl OperatorProbe {
    fn new(instance: &str) -> Self {
        let ipc = Ipc::open(instance, "probe", TopicSettings::real_time()).expect("probe ipc");
        Self {
            states: ipc.subscriber(topic::STATE, 4096).expect("states"),
            audit: ipc.subscriber(topic::OPERATOR, 1024).expect("audit"),
            status: ipc.subscriber(topic::STATUS, 1024).expect("status"),
            _ipc: ipc,
        }
    }

    fn state_where(&self, pred: impl FnMut(&VesselState) -> bool) -> VesselState {
        let mut pred = pred;
        wait_for(&self.states, WAIT, &mut pred).expect("no matching state in time")
    }

    fn audit_where(&self, pred: impl FnMut(&OperatorAuditMsg) -> bool) -> OperatorAuditMsg {
        let mut pred = pred;
        wait_for(&self.audit, WAIT, &mut pred).expect("no matching audit record in time")
    }

    /// Every state received until one with `tick_target_ns >= until_ns` (included).
    fn states_until(&self, until_ns: u64) -> Vec<VesselState> {
        let mut got = Vec::new();
        self.state_where(|s| {
            got.push(*s);
            s.tick_target_ns >= until_ns
        });
        got
    }
}

fn ctl(inst: &str, words: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let mut args = vec!["ctl", "--instance", inst, "--json"];
    args.extend_from_slice(words);
    let (status, stdout, stderr) = run_asv(&args);
    let json = serde_json::from_str(&stdout).unwrap_or(serde_json::Value::Null);
    (status.code(), json, stderr)
}

fn start_system(inst: &str) -> (Daemon, Daemon) {
    let controller = Daemon::start("controller", &["--instance", inst]);
    // duration 0: until stopped.
    let plant = Daemon::start("plant", &["--instance", inst, "--duration", "0"]);
    (controller, plant)
}

#[test]
fn estop_zeroes_thrust_within_one_period_survives_a_controller_restart_and_auto_resumes() {
    let inst = instance("estop");
    let probe = OperatorProbe::new(&inst);
    let (controller, plant) = start_system(&inst);
    probe.state_where(|s| {
        s.seq >= 100 && s.tau_applied != [0.0; 3] && s.mode == PlantMode::Auto as u32
    });

    let (code, answer, stderr) = ctl(&inst, &["mode", "estop"]);
    assert_eq!(code, Some(0), "{answer} {stderr}");
    assert_eq!(answer["accepted"], true);
    assert_eq!(answer["status"]["mode"], "estop", "{answer}");
    let audit = probe.audit_where(|a| a.kind == RequestKind::Mode as u32);
    assert_eq!((audit.accepted, audit.request()), (1, "mode estop"));
    assert_eq!(audit.mode, PlantMode::Estop as u32);

    // From the messages: every state due one period or more after the plant received the
    // request carries zero thrust in the estop mode.
    let deadline = audit.recv_ns + PERIOD_NS;
    let states = probe.states_until(deadline + 20 * PERIOD_NS);
    let due: Vec<_> = states
        .iter()
        .filter(|s| s.tick_target_ns >= deadline)
        .collect();
    assert!(due.len() >= 20, "{} states after the deadline", due.len());
    for s in &due {
        assert_eq!(
            (s.tau_applied, s.mode),
            ([0.0; 3], PlantMode::Estop as u32),
            "state {} at {} ns after the receipt",
            s.seq,
            s.tick_target_ns as i64 - audit.recv_ns as i64
        );
    }

    // The controller dies and comes back: the watchdog time passes, estop stays.
    controller.kill9();
    let killed_at = probe.state_where(|_| true).tick_target_ns;
    for s in probe.states_until(killed_at + 2 * WATCHDOG_NS) {
        assert_eq!((s.mode, s.tau_applied), (PlantMode::Estop as u32, [0.0; 3]));
    }
    let controller = Daemon::start("controller", &["--instance", &inst]);
    let back = probe.state_where(|s| s.cmd_seq != u64::MAX && s.tick_target_ns > killed_at);
    for s in probe.states_until(back.tick_target_ns + 50 * PERIOD_NS) {
        assert_eq!((s.mode, s.tau_applied), (PlantMode::Estop as u32, [0.0; 3]));
    }

    let (code, answer, _) = ctl(&inst, &["mode", "auto"]);
    assert_eq!(code, Some(0), "{answer}");
    assert_eq!(answer["status"]["mode"], "auto", "{answer}");
    let resumed = probe.state_where(|s| s.tau_applied != [0.0; 3]);
    assert_eq!(resumed.mode, PlantMode::Auto as u32);

    assert!(plant.stop().success(), "a run until stopped ends cleanly");
    assert!(controller.stop().success());
}

#[test]
fn refused_requests_say_why_and_change_nothing() {
    let dir = TempDir::new("refused");
    let inst = instance("refused");
    let probe = OperatorProbe::new(&inst);
    let (controller, plant) = start_system(&inst);
    probe.state_where(|s| s.seq >= 50 && s.cmd_seq != u64::MAX);
    let (_, before, _) = ctl(&inst, &["status"]);
    assert_eq!(before["accepted"], true, "{before}");

    let nan_route = dir.path().join("nan.toml");
    std::fs::write(
        &nan_route,
        "arrival_radius_m = 0.5\n[[waypoint]]\nx = nan\ny = 0.0\npsi = 0.0\nspeed = 0.5\n",
    )
    .expect("write");
    let huge_route = dir.path().join("huge.toml");
    let point = "[[waypoint]]\nx = 1.0\ny = 0.0\npsi = 0.0\nspeed = 0.5\n";
    let mut text = String::from("arrival_radius_m = 0.5\n");
    text.push_str(&point.repeat(1_000_000));
    std::fs::write(&huge_route, text).expect("write");
    let cases: [(&[&str], &str, bool); 5] = [
        (&["gains", "k1=NaN"], "k1", true),
        (&["gains", "lambda.sway=-1"], "lambda", true),
        (&["law", "pid"], "unknown law", false),
        (
            &["reference", "waypoints", nan_route.to_str().expect("utf-8")],
            "waypoint 0: x must be finite",
            false,
        ),
        (
            &[
                "reference",
                "waypoints",
                huge_route.to_str().expect("utf-8"),
            ],
            "bytes",
            false,
        ),
    ];
    for (words, why, reaches_plant) in cases {
        let (code, answer, _) = ctl(&inst, words);
        assert_eq!(code, Some(1), "{words:?}: {answer}");
        assert_eq!(answer["accepted"], false);
        let reason = answer["reason"].as_str().expect("reason");
        assert!(
            reason.starts_with("refused: ") && reason.contains(why),
            "{words:?}: {reason}"
        );
        if reaches_plant {
            let a = probe.audit_where(|a| a.accepted == 0);
            assert_eq!(a.accepted, 0);
            assert!(a.reason().contains(why), "{}", a.reason());
            assert_eq!(answer["status"]["settings_seq"], 0, "nothing changed");
        }
    }
    let (_, after, _) = ctl(&inst, &["status"]);
    for key in ["settings_seq", "gains", "law", "mode", "reference"] {
        assert_eq!(after["status"][key], before["status"][key], "{key}");
    }
    // A grammar error is a usage error.
    let (code, _, _) = ctl(&inst, &["mode"]);
    assert_eq!(code, Some(2));

    assert!(plant.stop().success());
    assert!(controller.stop().success());
}

#[test]
fn any_request_without_a_running_plant_is_refused_as_no_running_system() {
    let inst = instance("nosystem");
    for words in [&["status"][..], &["mode", "estop"][..]] {
        let (code, answer, _) = ctl(&inst, words);
        assert_eq!(code, Some(1));
        assert_eq!(answer["accepted"], false);
        assert!(
            answer["reason"]
                .as_str()
                .is_some_and(|r| r.starts_with("no running system")),
            "{answer}"
        );
        assert_eq!(answer["status"], serde_json::Value::Null);
    }
    let (status, _, stderr) = run_asv(&["ctl", "--instance", &inst, "status"]);
    assert_eq!(status.code(), Some(1));
    assert!(stderr.contains("no running system"), "{stderr}");
}

/// Deadline misses of the ticks due in `[from_ns, until_ns]`, from the states received.
fn misses_between(probe: &OperatorProbe, from_ns: u64, until_ns: u64) -> u32 {
    let states = probe.states_until(until_ns);
    let window: Vec<_> = states
        .iter()
        .filter(|s| s.tick_target_ns >= from_ns)
        .collect();
    let first = window.first().expect("states in the window");
    let last = window.last().expect("states in the window");
    last.deadline_misses - first.deadline_misses
}

#[test]
fn a_hundred_requests_a_second_for_ten_seconds_cost_the_loop_no_deadline_miss() {
    // Two systems side by side over the same ten seconds, one flooded with requests and one
    // left alone: host stalls hit both, so the difference is what the requests cost.
    let (flood_inst, quiet_inst) = (instance("flood"), instance("quiet"));
    let (flood_probe, quiet_probe) = (
        OperatorProbe::new(&flood_inst),
        OperatorProbe::new(&quiet_inst),
    );
    let (flood_controller, flood_plant) = start_system(&flood_inst);
    let (quiet_controller, quiet_plant) = start_system(&quiet_inst);
    for probe in [&flood_probe, &quiet_probe] {
        probe.state_where(|s| s.seq >= 100 && s.cmd_seq != u64::MAX);
    }

    let ipc = Ipc::open(&flood_inst, "flood", TopicSettings::real_time()).expect("ipc");
    let client = ipc
        .client::<OperatorRequestMsg, OperatorAckMsg>(topic::OPERATOR_SERVICE)
        .expect("client");
    let requests = [
        "status",
        "gains lambda.surge=0.5",
        "mode auto",
        "gains k1.yaw=0.3",
    ]
    .map(|t| Request::parse(t).expect(t));
    let start_ns = asv_shared::timing::mono_ns();
    let start = Instant::now();
    let mut answered = 0;
    for i in 0..1000u64 {
        let due = start + Duration::from_millis(10 * i);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait); // pacing the client, not synchronisation
        }
        let r = requests[(i % 4) as usize];
        let ack = client
            .call(r.encode(i), Duration::from_secs(2))
            .expect("call")
            .expect("an answer");
        assert_eq!((ack.id, ack.accepted), (i, 1), "{:?}", ack.reason());
        answered += 1;
    }
    let end_ns = asv_shared::timing::mono_ns();
    let flood = misses_between(&flood_probe, start_ns, end_ns);
    let quiet = misses_between(&quiet_probe, start_ns, end_ns);
    let ticks = ((end_ns - start_ns) / PERIOD_NS) as u32;
    eprintln!(
        "deadline misses over {ticks} ticks: {flood} with {answered} requests, {quiet} in the \
         system beside it without requests"
    );
    // The server is not in the loop: the flood may not add misses beyond the host's own. A
    // server that held the loop while it answers (it waits up to a tick for the loop to take a
    // request) would miss most of the 1000 ticks that carry one; the bound (the quiet system's
    // misses plus 2 % of the ticks) catches that and leaves room for a stall that hits one
    // system and not the other on a loaded 2-core machine. (Measured: 0 and 0.)
    assert!(
        flood <= quiet + ticks / 50,
        "{flood} misses with requests vs {quiet} without ({ticks} ticks)"
    );
    let status = wait_for(&flood_probe.status, WAIT, &mut |_| true).expect("a status");
    assert_eq!(status.mode, PlantMode::Auto as u32);

    for daemon in [flood_plant, flood_controller, quiet_plant, quiet_controller] {
        assert!(daemon.stop().success());
    }
}
