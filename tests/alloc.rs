//! Zero heap allocations per control step, per physics step and per supervisor tick, and none of
//! ours in an IPC round of the daemon loops, proven with a counting global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use asv_controller::{ControlInput, Controller};
use asv_plant::Plant;
use asv_plant::operator::LoopLink;
use asv_plant::supervisor::{Supervisor, SupervisorSettings};
use asv_shared::config::{Config, LawKind};
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{ThrustCommand, VesselState, topic};
use asv_shared::operator::OperatorMode;
use asv_shared::timing::LoopWindow;

struct Counting;

// Both per thread: the tests run in parallel, and one thread's counted allocations must never
// show in another's count.
thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_one() {
    if COUNTING.with(Cell::get) {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
    }
}

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_one();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_one();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations_in(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.with(Cell::get) - before
}

#[test]
fn control_and_physics_steps_do_not_allocate() {
    let cfg = Config::paper();
    for law in LawKind::ALL {
        let mut c = cfg.clone();
        c.controller.law = law;
        // configs/thrust-limits.toml: every QP law solves in some steps.
        c.actuator.thrust_limit = Some([8.0, 6.0, 2.0]);
        let mut controller = Controller::new(&c);
        let mut plant = Plant::new(&c);
        let mut solves = 0;
        let n = allocations_in(|| {
            for k in 0..1000u64 {
                let input = ControlInput {
                    t_s: plant.t_s(),
                    eta: plant.eta(),
                    nu: plant.nu(),
                    tau_applied: Some(plant.thrust()),
                };
                let out = controller.step(&input);
                solves += usize::from(out.qp.iterations > 0);
                let _ = controller.command_message(&out, k, k, input.t_s);
                let _ = plant.set_thrust(out.tau);
                for _ in 0..10 {
                    plant.step();
                }
                let _ = plant.state_message(k, plant.thrust());
            }
        });
        // The QP laws: one allocation per solve, inside Clarabel 0.11's `solve` (it clears its
        // solve timer's table of sub-timers and rebuilds it; no setting turns the timers off),
        // and one more in the first solve (its root timer table grows); none of ours (the QP
        // data is updated in place) and none in a step that solves nothing (mp-stsmc-qp where
        // its closed form is inside the limits). The other laws allocate nothing.
        match law {
            LawKind::Cmpc | LawKind::MpStsmcQp => {
                assert!(solves > 0, "{law}: the limits never bound");
                assert!(
                    solves <= n && n <= solves + 1,
                    "{law}: {n} allocations in {solves} solves"
                );
            }
            _ => assert_eq!(n, 0, "{law}: {n} allocations in 1000 control steps"),
        }
    }
}

#[test]
fn sensor_samples_and_estimator_steps_do_not_allocate() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/sensor-noise.toml");
    let cfg = Config::load(Some(std::path::Path::new(path))).expect("sensor-noise.toml");
    assert!(cfg.sensors.enabled && cfg.estimator.enabled);
    let mut controller = Controller::new(&cfg);
    let mut plant = Plant::new(&cfg);
    let mut filtered = 0;
    let n = allocations_in(|| {
        for k in 0..1000u64 {
            plant.sample_sensors(k);
            let state = plant.state_message(k, plant.thrust());
            let input = controller.observe(&state);
            filtered += usize::from(input.eta != plant.eta());
            let out = controller.step(&input);
            let _ = controller.command_message(&out, k, k, input.t_s);
            let _ = plant.set_thrust(out.tau);
            plant.run_steps(10);
        }
    });
    assert!(
        filtered > 900,
        "the law acted on the truth in {} steps",
        1000 - filtered
    );
    assert_eq!(
        n, 0,
        "{n} allocations in 1000 sensed, filtered control steps"
    );
}

/// The paper plant and its supervisor, started at 1 s: (period ns, start ns, plant, supervisor).
fn paper_supervisor() -> (u64, u64, Plant, Supervisor) {
    let cfg = Config::paper();
    let settings = SupervisorSettings::from_config(&cfg);
    let start = 1_000_000_000;
    let supervisor = Supervisor::new(settings, start);
    (settings.period_ns, start, Plant::new(&cfg), supervisor)
}

#[test]
fn supervisor_ticks_do_not_allocate() {
    let (period, start, mut plant, mut supervisor) = paper_supervisor();
    let mut transitions = 0;
    let mut state = VesselState::default();
    // Answered ticks, a burst, refused commands, silence past the watchdog and recovery.
    let n = allocations_in(|| {
        for k in 0..1000u64 {
            let target = start + k * period;
            supervisor.tick(k, target, &mut plant, |_| transitions += 1);
            supervisor.annotate(&mut state);
            let silent = (300..340).contains(&k);
            let burst = if k % 100 == 7 { 40 } else { 1 };
            for i in 0..if silent { 0 } else { burst } {
                let tau = if k % 50 == 3 { f64::NAN } else { i as f64 };
                let c = ThrustCommand {
                    seq: k * 100 + i,
                    state_seq: k,
                    tau: [tau, 1.0, 0.5],
                    ..ThrustCommand::default()
                };
                let _ = supervisor.receive(&c, target + 40_000 + i);
            }
        }
    });
    assert_eq!(n, 0, "{n} allocations in 1000 supervisor ticks");
    assert_eq!(transitions, 2, "the silence went safe and came back");
}

#[test]
fn operator_requests_in_the_loop_do_not_allocate() {
    // The loop's side of the operator server at 100 requests a second (one per tick, the most
    // the loop takes): poll the slot, hand the mode to the supervisor, tick, report back.
    let (period, start, mut plant, mut supervisor) = paper_supervisor();
    let link = LoopLink::new(true);
    let mut seen = 0;
    let mut transitions = 0;
    let mut posted = 0;
    let n = allocations_in(|| {
        for k in 0..1000u64 {
            let target = start + k * period;
            // The server's post (another thread in the daemon; here in turn with the loop).
            let mode = OperatorMode::ALL[(k % 3) as usize];
            link.post(mode, target.saturating_sub(period / 2));
            posted += 1;
            let request = link.poll(&mut seen);
            if let Some(r) = request {
                supervisor.request_mode(r.mode, r.recv_ns);
            }
            supervisor.tick(k, target, &mut plant, |_| transitions += 1);
            link.publish_tick(supervisor.mode(), supervisor.deadline_misses());
            if let Some(r) = request {
                link.took(r.number);
            }
            let c = ThrustCommand {
                seq: k,
                state_seq: k,
                tau: [1.0, 0.0, 0.0],
                ..ThrustCommand::default()
            };
            let _ = supervisor.receive(&c, target + 40_000);
            link.command_received(c.controller_id, target + 40_000);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 1000 ticks with operator requests");
    assert_eq!(seen, posted, "every request was taken");
    assert!(transitions >= 600, "modes changed: {transitions}");
}

#[test]
fn loop_statistics_and_ipc_round_do_not_allocate() {
    let instance = format!("alloc-{}", std::process::id());
    let ipc = Ipc::open(&instance, "test", TopicSettings::real_time()).expect("ipc");
    let states = ipc
        .publisher::<VesselState>(topic::STATE)
        .expect("publisher");
    let state_sub = ipc
        .subscriber::<VesselState>(topic::STATE, 64)
        .expect("subscriber");
    let commands = ipc
        .publisher::<ThrustCommand>(topic::COMMAND)
        .expect("publisher");
    let command_sub = ipc
        .subscriber::<ThrustCommand>(topic::COMMAND, 64)
        .expect("subscriber");
    let mut window = LoopWindow::with_capacity(2000);
    let round = |k: u64, window: &mut LoopWindow| {
        states
            .send(VesselState {
                seq: k,
                ..VesselState::default()
            })
            .expect("send");
        let s = state_sub.try_recv().expect("recv").expect("a state");
        state_sub.drain_wakeups().expect("drain");
        commands
            .send(ThrustCommand {
                state_seq: s.seq,
                tau: [1.0; 3],
                ..ThrustCommand::default()
            })
            .expect("send");
        let c = command_sub.try_recv().expect("recv").expect("a command");
        command_sub.drain_wakeups().expect("drain");
        assert_eq!(c.state_seq, k);
        window.record(k * 10_000, 5, 100);
    };
    for k in 0..100 {
        round(k, &mut window);
    }
    let n = allocations_in(|| {
        for k in 100..1100 {
            round(k, &mut window);
        }
        let _ = window.take();
    });
    // iceoryx2 0.10 allocates one small Arc per loaned sample (ChunkMutSharedState::new inside
    // Publisher::loan_uninit; send_copy loans too) and frees it on send. Everything of ours —
    // receive, wake-up draining, loop statistics, message construction — allocates nothing, so
    // a round of two publishes costs exactly two.
    assert_eq!(
        n,
        2 * 1000,
        "{n} allocations in 1000 IPC rounds of two publishes"
    );
    let receives = allocations_in(|| {
        for _ in 0..1000 {
            let _ = state_sub.try_recv().expect("recv");
            state_sub.drain_wakeups().expect("drain");
        }
    });
    assert_eq!(receives, 0);
}

#[test]
fn heartbeats_in_the_loop_do_not_allocate() {
    use asv_shared::notify::{Heartbeat, NotifyEnv};
    let path = std::env::temp_dir().join(format!("asv-alloc-notify-{}", std::process::id()));
    let _ = std::fs::remove_file(&path);
    let supervisor = std::os::unix::net::UnixDatagram::bind(&path).expect("bind");
    let env = NotifyEnv {
        socket: Some(path.clone().into_os_string()),
        watchdog_usec: Some("4000".into()), // a ping at most every 1 ms
        ..NotifyEnv::default()
    };
    let heartbeat = Heartbeat::new(&env, "plant running", "asv").expect("heartbeat");
    supervisor.set_nonblocking(true).expect("nonblocking");
    let mut buf = [0u8; 256];
    // A tick every 0.5 ms of fake time: the first announces READY, every second one pings. The
    // supervisor reads as it goes, so every datagram is delivered.
    let (mut readies, mut pings) = (0, 0);
    let n = allocations_in(|| {
        for k in 0..2000u64 {
            heartbeat.beat(1_000_000 + k * 500_000);
            while let Ok(got) = supervisor.recv(&mut buf) {
                readies += usize::from(buf[..got].starts_with(b"READY=1\n"));
                pings += usize::from(&buf[..got] == b"WATCHDOG=1\n");
            }
        }
    });
    assert_eq!(n, 0, "{n} allocations in 2000 heartbeats");
    assert_eq!(heartbeat.unsent(), 0);
    assert_eq!(
        (readies, pings),
        (1, 1000),
        "one READY, a ping every other tick"
    );
    let _ = std::fs::remove_file(&path);
}

/// Allocating a force the thrusters make without a bound binding (stage 1: the least-squares
/// thrusts, a 3 × 3 SVD on the stack) allocates nothing. (A step whose bounds bind solves a QP,
/// with Clarabel's allocations, as the QP laws do.)
#[test]
fn allocating_within_the_limits_does_not_allocate() {
    use asv_controller::allocation::{Allocator, Stage, six_thrusters};
    use asv_controller::qp::QpBudget;
    let budget = QpBudget {
        max_iter: 100,
        time_budget_s: f64::INFINITY,
        tolerance: 1e-9,
    };
    let mut a = Allocator::new(&six_thrusters(), [1.0; 3], 1e-6, budget).expect("allocator");
    let tau = asv_shared::model::Vec3::new(12.0, -4.0, 1.5);
    assert_eq!(a.allocate(&tau, 0.01).expect("finite").stage, Stage::Exact);
    let n = allocations_in(|| {
        for _ in 0..100 {
            let out = a.allocate(&tau, 0.01).expect("finite");
            assert_eq!(out.stage, Stage::Exact);
        }
    });
    assert_eq!(n, 0, "allocations in 100 allocation steps");
}
