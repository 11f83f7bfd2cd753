//! Loop timing measured from the messages themselves: wake jitter, period, drift, skipped ticks,
//! state-to-command latency and deadline misses. Used by `asv bench loop` and the jitter tests.

use asv_shared::messages::{ThrustCommand, VesselState};
use serde::Serialize;

use super::pairing::answers;
use super::percentiles::Percentiles;

/// What the messages of one real-time run say about its loop.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LoopAnalysis {
    /// States received.
    pub ticks: usize,
    /// Ticks missing from the sequence (skipped or lost).
    pub missing_ticks: u64,
    /// Consecutive states whose deadlines are not exactly one period apart.
    pub irregular_deadlines: usize,
    /// Wake time after the deadline (µs), every tick: after a stall the plant runs the missed
    /// ticks back to back, and each counts with its full lateness.
    pub wake_jitter_us: Percentiles,
    /// The same over the ticks the plant actually slept for (deadline after the previous
    /// publication) — how cyclictest counts, which skips the periods a stall swallowed.
    pub wake_jitter_slept_us: Percentiles,
    /// Time between consecutive wakes (µs).
    pub period_us: Percentiles,
    /// Least-squares slope of wake time against tick number over the slept ticks (µs): the
    /// mean period, which a relative sleep inflates by its wake latency.
    pub period_slope_us: f64,
    /// Command publication minus the publication of the state it answers (µs).
    pub state_to_command_us: Percentiles,
    /// States with no answering command.
    pub unanswered: usize,
    /// The plant's count at the last state.
    pub deadline_misses: u64,
}

/// Least-squares line through `points`: (slope, intercept); (0, 0) when undefined.
fn fit(points: &[(f64, f64)]) -> (f64, f64) {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(sxy, sxx), p| {
        (sxy + (p.0 - mx) * (p.1 - my), sxx + (p.0 - mx).powi(2))
    });
    if sxx > 0.0 {
        (sxy / sxx, my - sxy / sxx * mx)
    } else {
        (0.0, 0.0)
    }
}

/// Analyses the states and commands of one run with nominal period `period_ns`.
pub fn analyse(states: &[VesselState], commands: &[ThrustCommand], period_ns: u64) -> LoopAnalysis {
    let us = |ns: u64| ns as f64 / 1e3;
    let mut a = LoopAnalysis {
        ticks: states.len(),
        ..LoopAnalysis::default()
    };
    let Some(last) = states.last() else { return a };
    a.deadline_misses = u64::from(last.deadline_misses);
    a.missing_ticks = states
        .windows(2)
        .map(|w| w[1].seq.saturating_sub(w[0].seq.saturating_add(1)))
        .sum();
    a.irregular_deadlines = states
        .windows(2)
        .filter(|w| {
            w[1].tick_target_ns.wrapping_sub(w[0].tick_target_ns)
                != w[1].seq.wrapping_sub(w[0].seq).wrapping_mul(period_ns)
        })
        .count();
    a.wake_jitter_us = Percentiles::of(
        &mut states
            .iter()
            .map(|s| us(s.tick_wake_ns.saturating_sub(s.tick_target_ns)))
            .collect::<Vec<_>>(),
    );
    // The ticks the plant slept for: its deadline was after the previous publication.
    let slept: Vec<&VesselState> = std::iter::once(&states[0])
        .chain(
            states
                .windows(2)
                .filter(|w| w[1].tick_target_ns > w[0].publish_ns)
                .map(|w| &w[1]),
        )
        .collect();
    a.wake_jitter_slept_us = Percentiles::of(
        &mut slept
            .iter()
            .map(|s| us(s.tick_wake_ns.saturating_sub(s.tick_target_ns)))
            .collect::<Vec<_>>(),
    );
    a.period_us = Percentiles::of(
        &mut states
            .windows(2)
            .filter(|w| w[0].seq.checked_add(1) == Some(w[1].seq))
            .map(|w| us(w[1].tick_wake_ns - w[0].tick_wake_ns))
            .collect::<Vec<_>>(),
    );
    // Slope of wake time over seq over the slept ticks (the back-to-back catch-up after a
    // stall would tilt it), fitted twice: the second fit leaves out ticks more than 1 ms off the
    // first, so that a few stalls cannot tilt it either while a drift, which moves every tick,
    // stays in.
    let (s0, w0) = (states[0].seq, states[0].tick_wake_ns);
    let points: Vec<(f64, f64)> = slept
        .iter()
        .map(|s| {
            (
                s.seq.wrapping_sub(s0) as f64,
                s.tick_wake_ns.saturating_sub(w0) as f64,
            )
        })
        .collect();
    let (slope, intercept) = fit(&points);
    let inliers: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|&(x, y)| (y - intercept - slope * x).abs() < 1e6)
        .collect();
    a.period_slope_us = fit(&inliers).0 / 1e3;
    // Each answered state once, with its first command.
    let answered = answers(states, commands);
    let mut has_answer = vec![false; states.len()];
    let mut latencies = Vec::with_capacity(answered.pairs.len());
    for &(i, j) in &answered.pairs {
        if !std::mem::replace(&mut has_answer[i], true) {
            latencies.push(us(commands[j]
                .publish_ns
                .saturating_sub(states[i].publish_ns)));
        }
    }
    a.unanswered = has_answer.iter().filter(|&&h| !h).count();
    a.state_to_command_us = Percentiles::of(&mut latencies);
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_sleep_drift_shows_in_the_slope() {
        // Deadlines 10 ms apart, each wake 60 µs late and the next deadline taken from the wake.
        let mut states = Vec::new();
        let (mut target, period) = (1_000_000u64, 10_000_000u64);
        for seq in 0..100 {
            let wake = target + 60_000;
            states.push(VesselState {
                seq,
                tick_target_ns: target,
                tick_wake_ns: wake,
                publish_ns: wake,
                ..Default::default()
            });
            target = wake + period;
        }
        let a = analyse(&states, &[], period);
        assert!(
            (a.period_slope_us - 10_060.0).abs() < 1e-6,
            "{}",
            a.period_slope_us
        );
        assert_eq!(a.irregular_deadlines, 99);
        assert_eq!(a.unanswered, 100);
        assert!((a.wake_jitter_us.p50 - 60.0).abs() < 1e-9);
    }

    #[test]
    fn ticks_caught_up_after_a_stall_are_told_apart() {
        // 10 ticks of 1 ms; a 5 ms stall before tick 3 makes ticks 3-7 run back to back.
        let period = 1_000_000u64;
        let mut states = Vec::new();
        let mut now = 0u64;
        for seq in 0..10u64 {
            let target = seq * period;
            let wake = if seq == 3 {
                target + 5 * period
            } else {
                now.max(target) + 10_000
            };
            now = wake + 1_000;
            states.push(VesselState {
                seq,
                tick_target_ns: target,
                tick_wake_ns: wake,
                publish_ns: now,
                ..Default::default()
            });
        }
        let a = analyse(&states, &[], period);
        assert_eq!(a.wake_jitter_us.max, 5_000.0);
        // Ticks 4..=7 had deadlines already past: not counted in the slept figure.
        assert_eq!(a.wake_jitter_slept_us.max, 5_000.0);
        assert!(a.wake_jitter_us.p50 > a.wake_jitter_slept_us.p50);
        // The stall does not tilt the fitted period.
        assert!(
            (a.period_slope_us - 1_000.0).abs() < 1.0,
            "{}",
            a.period_slope_us
        );
    }

    #[test]
    fn commands_are_paired_with_the_states_they_answer() {
        // States 0..10; the controller skipped state 4 and answered each other one 300 µs later.
        let states: Vec<VesselState> = (0..10u64)
            .map(|seq| VesselState {
                seq,
                publish_ns: 1_000_000 * (seq + 1),
                ..Default::default()
            })
            .collect();
        let commands: Vec<ThrustCommand> = states
            .iter()
            .filter(|s| s.seq != 4)
            .map(|s| ThrustCommand {
                seq: s.seq,
                state_seq: s.seq,
                publish_ns: s.publish_ns + 300_000,
                ..Default::default()
            })
            .collect();
        let a = analyse(&states, &commands, 1_000_000);
        assert_eq!(a.unanswered, 1);
        assert_eq!(a.state_to_command_us.count, 9);
        assert_eq!(
            (a.state_to_command_us.p50, a.state_to_command_us.max),
            (300.0, 300.0)
        );
    }
}
