//! The wait the plant uses between ticks: `Sub::wait_until_ns` over a real iceoryx2 topic.

use asv_shared::ipc::{Ipc, TopicSettings};
use asv_shared::messages::ThrustCommand;
use asv_shared::timing::mono_ns;

const TOPIC: &str = "/test/command_wait";

#[test]
fn waits_until_the_deadline_and_wakes_at_once_for_a_pending_notification() {
    let instance = format!("t{}-cmdwait", std::process::id());
    let ipc = Ipc::open(&instance, "cmdwait", TopicSettings::real_time()).expect("open ipc");
    let publisher = ipc.publisher::<ThrustCommand>(TOPIC).expect("publisher");
    let subscriber = ipc
        .subscriber::<ThrustCommand>(TOPIC, 8)
        .expect("subscriber");

    // Nothing sent: no wake-up, and never back before the deadline.
    let deadline = mono_ns() + 3_000_000;
    assert!(!subscriber.wait_until_ns(deadline).expect("wait"));
    assert!(mono_ns() >= deadline, "returned before the deadline");

    // Two commands sent (two notifications): one wait returns at once and consumes both.
    for seq in 0..2 {
        let cmd = ThrustCommand {
            seq,
            ..ThrustCommand::default()
        };
        publisher.send(cmd).expect("send");
    }
    let far = mono_ns() + 10_000_000_000;
    assert!(subscriber.wait_until_ns(far).expect("wait"));
    assert!(mono_ns() < far);
    let seqs: Vec<u64> = std::iter::from_fn(|| subscriber.try_recv().expect("recv"))
        .map(|c| c.seq)
        .collect();
    assert_eq!(seqs, [0, 1]);

    // A deadline already past: no blocking, and nothing left pending.
    assert!(!subscriber.wait_until_ns(mono_ns()).expect("wait"));
}
