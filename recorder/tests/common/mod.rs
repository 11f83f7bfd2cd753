//! Shared helpers of the recorder's tests, and of the log tools' tests at the root
//! (`tests/log_{stats,resim,replay}.rs` include this file): synthetic runs, scratch directories.
#![allow(dead_code)]

use std::path::PathBuf;
use std::sync::atomic::{AtomicU32, Ordering};

use asv_recorder::{LogWriter, RunInfo};
use asv_shared::config::Config;
use asv_shared::messages::{
    Event, EventCode, LoopStats, ReferenceMsg, Severity, Source, ThrustCommand, VesselState,
};

/// A fresh, empty directory under the system temp dir, removed when dropped.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Self {
        static N: AtomicU32 = AtomicU32::new(0);
        let dir = std::env::temp_dir().join(format!(
            "asv-rec-{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::SeqCst)
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Self(dir)
    }
    pub fn path(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub const T0_WALL: u64 = 1_700_000_000_000_000_000;
pub const T0_MONO: u64 = 5_000_000_000;
pub const PERIOD_NS: u64 = 10_000_000;

/// A synthetic tick `k`: every field distinct and non-trivial.
pub fn state(k: u64) -> VesselState {
    let t = k as f64 * 0.01;
    let target = T0_MONO + k * PERIOD_NS;
    VesselState {
        seq: k,
        t,
        eta: [
            0.5 - 0.5 * (-t).exp(),
            0.1 * (t * 0.3).sin(),
            0.2 * (t * 0.1).cos(),
        ],
        nu: [t.sin(), f64::NAN, f64::MIN_POSITIVE],
        tau_applied: [1.0 + t, -1e-300, 3.25],
        tau_disturbance: [0.1, f64::MAX, -0.0],
        cmd_seq: if k == 0 { u64::MAX } else { k - 1 },
        mode: 0,
        deadline_misses: (k / 100) as u32,
        tick_target_ns: target,
        tick_wake_ns: target + 20_000 + (k % 7) * 1_000,
        publish_ns: target + 40_000,
        publish_wall_ns: T0_WALL + k * PERIOD_NS + 40_000,
        eta_meas: [0.25, -1.5, 3.5],
        nu_meas: [t.cos(), -0.125, 1e-9],
        meas_fresh: (k % 8) as u32,
        sensors_enabled: 1,
    }
}

pub fn command(k: u64) -> ThrustCommand {
    let s = state(k);
    ThrustCommand {
        seq: k,
        state_seq: k,
        t: s.t,
        controller_id: 3,
        saturated: (k % 2) as u32,
        tau: [(k as f64).sqrt(), -(k as f64) * 0.01, 0.5],
        tau_unsaturated: [1.0, 2.0, 3.0],
        error: [1e-3, -2e-3, 3e-3],
        sigma: [4.0, 5.0, 6.0],
        z: [7.0, 8.0, 9.0],
        recv_ns: s.publish_ns + 10_000,
        publish_ns: s.publish_ns + 300_000,
        compute_ns: 50_000,
        publish_wall_ns: s.publish_wall_ns + 260_000,
        settings_seq: k / 100,
        eta_est: [0.5, 0.1, -0.2],
        nu_est: [1e-3, 2e-3, -3e-3],
        ..ThrustCommand::default()
    }
}

pub fn reference(k: u64) -> ReferenceMsg {
    let s = state(k);
    ReferenceMsg {
        seq: k,
        t: s.t,
        eta_d: [0.5, 0.1 * (s.t * 0.3).cos(), 0.0],
        eta_d_dot: [0.0, 1.0, 2.0],
        eta_d_ddot: [3.0, 4.0, 5.0],
        publish_ns: s.publish_ns + 310_000,
        publish_wall_ns: s.publish_wall_ns + 270_000,
        kind: 2,
        route_leg: (k % 4) as u32,
        route_legs: 4,
        route_done: 0,
        route_fraction: 0.25,
        route_cross_track_m: -0.01,
    }
}

pub fn event(k: u64) -> Event {
    let mut e = Event::new(
        Source::Plant,
        Severity::Warning,
        EventCode::SafeStateEntered,
        &format!("event {k} — ünïcode"),
    );
    e.seq = k;
    e.stamp_ns = T0_MONO + k;
    e.stamp_wall_ns = T0_WALL + k;
    e
}

pub fn loop_stats(k: u64) -> LoopStats {
    LoopStats {
        seq: k / 2,
        stamp_ns: T0_MONO + k * 1_000_000_000,
        stamp_wall_ns: T0_WALL + k * 1_000_000_000,
        source: 1 + (k % 2) as u32,
        iterations: 100,
        period_min_ns: 1,
        period_mean_ns: 2,
        period_max_ns: 3,
        period_p99_ns: 4,
        exec_min_ns: 5,
        exec_mean_ns: 6,
        exec_max_ns: 7,
        exec_p99_ns: 8,
        wake_mean_ns: 9,
        wake_max_ns: 10,
        wake_p99_ns: 11,
        deadline_misses: 12,
        overruns: 13,
    }
}

pub fn info() -> RunInfo {
    RunInfo::new(&Config::paper(), T0_WALL)
}

/// Writes `ticks` synthetic ticks (state, command, reference; an event every 100 ticks, loop
/// stats every 50), closing a chunk every `chunk_every` ticks. Skips the state seqs in `drop`.
pub fn write_run(path: &std::path::Path, ticks: u64, chunk_every: u64, drop_states: &[u64]) -> u64 {
    let mut w = LogWriter::create(path, &info(), 1.0).expect("create");
    write_ticks(&mut w, 0..ticks, chunk_every, drop_states);
    w.finish().expect("finish")
}

/// The ticks `ticks` of [`write_run`] written to `w` (a chunk closed after every tick `k` with
/// `(k + 1)` a multiple of `chunk_every`), without finishing it.
pub fn write_ticks<W: std::io::Write + std::io::Seek>(
    w: &mut LogWriter<W>,
    ticks: std::ops::Range<u64>,
    chunk_every: u64,
    drop_states: &[u64],
) {
    for k in ticks {
        let now = T0_MONO + k * PERIOD_NS;
        let wall = T0_WALL + k * PERIOD_NS + 100_000;
        if !drop_states.contains(&k) {
            w.write_state(&state(k), wall, now).expect("state");
        }
        w.write_command(&command(k), wall + 1, now)
            .expect("command");
        w.write_reference(&reference(k), wall + 2, now)
            .expect("reference");
        if k % 100 == 0 {
            w.write_event(&event(k / 100), wall + 3, now)
                .expect("event");
        }
        if k % 50 == 0 {
            w.write_loop_stats(&loop_stats(k / 50), wall + 4, now)
                .expect("stats");
        }
        if (k + 1) % chunk_every == 0 {
            w.close_chunk().expect("chunk");
        }
    }
}
