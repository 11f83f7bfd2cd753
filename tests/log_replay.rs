//! `replay`: a log's messages come back over iceoryx2 unchanged, in order, on the recorded
//! schedule scaled by the rate.

#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use std::time::{Duration, Instant};

use asv::log::replay::{ReplayOptions, replay, schedule};
use asv_recorder::LogError;
use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::{VesselState, topic};
use synthetic::*;

#[test]
fn states_come_back_in_order_on_the_scaled_schedule() {
    let dir = Scratch::new("replay");
    let path = dir.path("run.mcap");
    write_run(&path, 200, 50, &[]);
    let instance = format!("rp{}", std::process::id());
    let ipc = Ipc::open(&instance, "probe", TopicSettings::real_time()).expect("ipc");
    let states = ipc
        .subscriber::<VesselState>(topic::STATE, 1024)
        .expect("sub");
    let opts = ReplayOptions {
        rate: 10.0,
        topics: vec![topic::STATE.into()],
        instance: Some(instance.clone()),
        ..Default::default()
    };
    let (p, o) = (path.clone(), opts.clone());
    let player = std::thread::spawn(move || replay(&p, &o));
    let mut got = Vec::new();
    let mut first_at = None;
    let mut last_at = Instant::now();
    let deadline = Instant::now() + Duration::from_secs(20);
    while got.len() < 200 && Instant::now() < deadline {
        while let Some(s) = states.try_recv().expect("recv") {
            let now = Instant::now();
            first_at.get_or_insert(now);
            last_at = now;
            got.push(s);
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    let report = player.join().expect("thread").expect("replay");
    assert_eq!(report.published, 200);
    assert_eq!(got.len(), 200);
    for (k, s) in got.iter().enumerate() {
        assert_eq!(format!("{s:?}"), format!("{:?}", state(k as u64)));
    }
    // 199 intervals of 10 ms at rate 10: 0.199 s (scheduling slack on a shared machine).
    let span = last_at
        .duration_since(first_at.unwrap_or(last_at))
        .as_secs_f64();
    assert!((0.18..0.5).contains(&span), "replay took {span:.3} s");
}

#[test]
fn schedule_orders_by_publish_time_and_checks_options() {
    let dir = Scratch::new("schedule");
    let path = dir.path("run.mcap");
    write_run(&path, 100, 50, &[]);
    let sched = schedule(&path, &ReplayOptions::default()).expect("schedule");
    let (msgs, instance) = (sched.messages, sched.recorded_instance);
    assert_eq!(instance.as_deref(), Some("asv"));
    assert_eq!(msgs.len(), 300 + 1 + 2);
    assert!(msgs.windows(2).all(|w| w[0].0 <= w[1].0));
    assert_eq!(msgs[0].0, 0);
    let window = schedule(
        &path,
        &ReplayOptions {
            from_s: Some(0.5),
            to_s: Some(0.7),
            topics: vec![topic::STATE.into()],
            ..Default::default()
        },
    )
    .expect("window")
    .messages;
    assert!((19..=21).contains(&window.len()), "{}", window.len());
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            schedule(
                &path,
                &ReplayOptions {
                    rate: bad,
                    ..Default::default()
                }
            ),
            Err(LogError::Invalid(_))
        ));
    }
    let pose = ReplayOptions {
        topics: vec!["/asv/pose".into()],
        ..Default::default()
    };
    assert!(matches!(schedule(&path, &pose), Err(LogError::Invalid(m)) if m.contains("derived")));
    let empty = dir.path("empty.mcap");
    std::fs::write(&empty, b"").expect("write");
    assert!(matches!(
        schedule(&empty, &ReplayOptions::default()),
        Err(LogError::Empty { .. })
    ));
}

#[test]
fn replay_refuses_an_instance_with_a_live_plant_unless_forced() {
    let dir = Scratch::new("replay-live");
    let path = dir.path("run.mcap");
    write_run(&path, 20, 10, &[]);
    let instance = format!("rplive{}", std::process::id());
    // This process holds the instance's plant node: a live plant.
    let _plant = Ipc::open(&instance, "plant", TopicSettings::real_time()).expect("ipc");
    let opts = ReplayOptions {
        rate: 100.0,
        instance: Some(instance.clone()),
        ..Default::default()
    };
    match replay(&path, &opts) {
        Err(LogError::Invalid(msg)) => {
            let pid = std::process::id().to_string();
            assert!(
                msg.contains("live plant") && msg.contains(&pid) && msg.contains("--force"),
                "{msg}"
            );
        }
        other => panic!("replay into a live plant's instance: {other:?}"),
    }
    // Topics the plant does not publish are no interference; --force overrides.
    let events_only = ReplayOptions {
        topics: vec![topic::EVENTS.into()],
        ..opts.clone()
    };
    assert!(replay(&path, &events_only).is_ok());
    let forced = ReplayOptions {
        force: true,
        ..opts
    };
    assert_eq!(replay(&path, &forced).expect("forced replay").passes, 1);
}
