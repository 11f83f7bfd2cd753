//! A clean run stops cleanly: `asv run` with every daemon of a default run (the gateway
//! included) finishes its scenario, stops the daemons in order, and neither the daemons nor the
//! run's summary report a warning or an error about the stop.

mod common;

use common::{TempDir, instance, run_asv};

#[test]
fn a_finished_run_stops_without_a_warning() {
    let dir = TempDir::new("clean-stop");
    let inst = instance("clean-stop");
    let out = dir.path().to_str().expect("utf-8 path");
    let (status, summary, stderr) = run_asv(&[
        "run",
        "--duration",
        "3",
        "--instance",
        &inst,
        "--out",
        out,
        "--gateway-listen",
        "127.0.0.1:0",
        "--foxglove-listen",
        "127.0.0.1:0",
    ]);
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("gateway: HTTP API"),
        "the gateway ran: {stderr}"
    );
    // The plant finishing its run is not a plant gone silent (the controller saw it stop).
    assert!(
        stderr.contains("the plant stopped after its last state"),
        "{stderr}"
    );
    for line in stderr.lines() {
        assert!(
            !line.contains("ERROR"),
            "an error on a clean run: {line}\n{stderr}"
        );
        // Warnings the host may cause (no permission for SCHED_FIFO or mlockall) are not
        // about the stop; any other is.
        if line.contains("WARN") {
            assert!(
                line.contains("not applied") || line.contains("not permitted"),
                "a warning on a clean run: {line}\n{stderr}"
            );
        }
    }
    assert!(!summary.contains("plant silent"), "{summary}");
}
