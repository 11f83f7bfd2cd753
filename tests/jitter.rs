//! Loop jitter and latency of the real three-daemon loop, measured from the messages at 100 Hz
//! and 1 kHz. Thresholds are loose enough for a noisy 2-core VM yet fail for a broken timer:
//! relative sleeps that drift, skipped ticks, a period off by a few percent, or a busy-waiting
//! loop. Tight numbers live in `asv bench loop`, which measures with the same code.

mod common;

use std::path::Path;

use asv::bench::loop_phase;
use asv_shared::cli::ConfigArgs;
use common::instance;

fn run_at(rate_hz: u32, duration_s: f64) {
    let config = ConfigArgs {
        rate: Some(f64::from(rate_hz)),
        ..ConfigArgs::default()
    };
    let (a, usage) = loop_phase(
        Path::new(common::asv()),
        &config,
        &instance(&format!("jitter{rate_hz}")),
        duration_s,
    )
    .expect("loop ran");
    let cpu_s = usage.cpu_s;
    eprintln!("{rate_hz} Hz: {a:#?}\nplant CPU {cpu_s:.3} s over {duration_s} s");

    let period_ns = 1_000_000_000 / u64::from(rate_hz);
    let expected = (duration_s * f64::from(rate_hz)).round() as usize;
    // No skipped ticks, every deadline exactly one period after the last.
    assert_eq!(a.ticks, expected, "ticks");
    assert_eq!(a.missing_ticks, 0);
    assert_eq!(a.irregular_deadlines, 0);
    // The mean period from a fit of wake times: absolute deadlines do not drift. A relative sleep
    // adds its wake latency (≥ 50 µs timer slack) to every period: ≥ 0.5 % at 100 Hz, 5 % at 1 kHz.
    let period_us = period_ns as f64 / 1e3;
    let drift = (a.period_slope_us - period_us).abs() / period_us;
    assert!(
        drift < 0.002,
        "mean period {} µs vs {} µs",
        a.period_slope_us,
        period_us
    );
    // Median period within 5 %: a timer off by a few percent already fails the fit above; this
    // catches a period distribution split between two values. (1 % flaked at 1 kHz on this host:
    // a median of 1013.6 µs with the fitted mean on target, from catch-up after late wakes.)
    assert!(
        (a.period_us.p50 - period_us).abs() < 0.05 * period_us,
        "median period {}",
        a.period_us.p50
    );
    // Loose bounds: on a loaded 2-core VM the daemons are descheduled for tens of ms at times
    // (measured while two compilers ran: wake p99 50 ms, 7 % of states unanswered). A broken
    // controller or timer is far outside them: one that answers every other state leaves 50 %
    // unanswered, one slower than a period misses every deadline.
    assert!(
        a.wake_jitter_us.p50 < 1_000.0,
        "wake jitter {:?}",
        a.wake_jitter_us
    );
    assert!(
        a.state_to_command_us.p50 < 2_000.0,
        "latency {:?}",
        a.state_to_command_us
    );
    assert!(
        (a.unanswered as f64) < 0.2 * expected as f64,
        "{} of {expected} states unanswered",
        a.unanswered
    );
    assert!(
        (a.deadline_misses as f64) < 0.2 * expected as f64,
        "{} deadline misses in {expected} ticks",
        a.deadline_misses
    );
    // Sleeping, not spinning: a busy-waiting plant would use about one CPU second per second.
    assert!(
        cpu_s < 0.3 * duration_s,
        "plant used {cpu_s:.2} s of CPU in {duration_s} s"
    );
}

#[test]
fn loop_timing_at_100_hz_and_1_khz() {
    run_at(100, 3.0);
    run_at(1000, 3.0);
}
