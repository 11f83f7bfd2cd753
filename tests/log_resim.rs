//! `resim`: the recorded law over the recorded states reproduces the commands bit for bit
//! (also when the controller skipped states, and across a plant restart); a changed command
//! or another law is reported.

#[path = "common/long_log.rs"]
mod long_log;
#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use asv::log::resim::{ResimLog, ResimPurpose, ResimReport, resim};
use asv_controller::{ControlInput, Controller};
use asv_recorder::{LogWriter, read_log};
use asv_shared::config::{Config, LawKind};
use synthetic::*;

/// The re-simulation of the log at `path`, read message by message from the file and from the
/// log read whole: the same, to the bit.
fn both(path: &std::path::Path, cfg: &Config, purpose: ResimPurpose) -> ResimReport {
    let streamed = ResimLog::open(&[path.to_owned()])
        .expect("survey the file")
        .resim(cfg, purpose)
        .expect("resim of the file");
    let whole = resim(&read_log(path).expect("read"), cfg, purpose).expect("resim");
    assert_eq!(
        serde_json::to_string(&streamed).expect("json"),
        serde_json::to_string(&whole).expect("json")
    );
    streamed
}

#[test]
fn recorded_commands_are_reproduced_bit_for_bit() {
    let dir = Scratch::new("resim");
    let path = dir.path("run.mcap");
    let cfg = Config::paper();
    let mut w = LogWriter::create(&path, &info(), 1.0).expect("create");
    let mut cmd_seq = 0u64;
    // Two plant runs (a restart), the controller skipping states 30..=32 of the first.
    for run in [0..150u64, 0..80] {
        let mut ctl = Controller::new(&cfg);
        for k in run {
            let mut s = state(k);
            s.nu = [0.01 * k as f64, -0.002, 0.003];
            let now = T0_MONO + k * PERIOD_NS;
            w.write_state(&s, now, now).expect("state");
            if (30..=32).contains(&k) && cmd_seq < 150 {
                continue;
            }
            let out = ctl.step(&ControlInput::from_state(&s));
            let c = ctl.command_message(&out, cmd_seq, s.seq, s.t);
            cmd_seq += 1;
            w.write_command(&c, now, now).expect("command");
        }
    }
    w.finish().expect("finish");
    let log = read_log(&path).expect("read");
    let r = both(&path, &cfg, ResimPurpose::Reproduce);
    assert_eq!(r.steps, 147 + 80);
    assert_eq!(r.differing, 0, "{:?}", r.first_difference);
    assert_eq!(r.max_abs_tau_difference, [0.0; 3]);
    assert_eq!(r.metrics_recorded, r.metrics_resim);
    assert!(r.to_text().contains("bit for bit"));

    // One altered command is found and named.
    let mut altered = log.clone();
    altered.commands[100].z[2] = f64::from_bits(altered.commands[100].z[2].to_bits() ^ 1);
    let r = resim(&altered, &cfg, ResimPurpose::Reproduce).expect("resim");
    assert_eq!(r.differing, 1);
    let d = r.first_difference.expect("difference");
    assert_eq!((d.command_seq, d.field.as_str()), (100, "z[2]"));

    // Another law: what it would have commanded, and the metrics difference.
    let mut other = cfg.clone();
    other.controller.law = LawKind::Lmpc;
    let r = both(&path, &other, ResimPurpose::Compare);
    assert_eq!(r.controller, "lmpc");
    assert_eq!(r.recorded_controller.as_deref(), Some("mp-stsmc"));
    assert!(r.differing > 0 && r.max_abs_tau_difference.iter().any(|d| *d > 0.0));
    assert!(
        r.metrics_difference
            .as_ref()
            .is_some_and(|v| v["effort"].is_array())
    );
}

#[test]
fn a_log_without_states_is_an_error() {
    let dir = Scratch::new("resim-empty");
    let path = dir.path("run.mcap");
    LogWriter::create(&path, &info(), 1.0)
        .expect("create")
        .finish()
        .expect("finish");
    let log = read_log(&path).expect("read");
    assert!(resim(&log, &Config::paper(), ResimPurpose::Reproduce).is_err());
    let streamed = ResimLog::open(&[path]).expect("survey the file");
    let err = streamed
        .resim(&Config::paper(), ResimPurpose::Reproduce)
        .expect_err("nothing to re-simulate");
    assert!(err.to_string().contains("no states"), "{err}");
}

/// Not a test: the writer of the long logs ([`long_log`]).
#[test]
#[ignore = "helper: writes the log ASV_TEST_LONG_LOG names"]
fn write_long_log() {
    long_log::write_if_asked();
}

/// `asv log resim` over a log of 10^6 ticks (3 M messages; the log read whole took 821 MB):
/// every state answered re-simulated, at most 64 MiB resident.
#[test]
fn a_long_log_is_re_simulated_in_bounded_memory() {
    let ticks = 1_000_000;
    let dir = Scratch::new("resim-long");
    let path = long_log::write(&dir, ticks);
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    // Another law than the recorded one (compare: the synthetic commands are no law's).
    let args = ["log", "resim", "--controller", "stsmc", "--json"];
    let mut args: Vec<&std::ffi::OsStr> = args.iter().map(|a| a.as_ref()).collect();
    args.push(path.as_ref());
    let (out, rss_kib, secs) = long_log::asv_child(&args);
    let v: serde_json::Value = serde_json::from_str(&out).expect("resim JSON");
    assert_eq!(v["controller"], "stsmc");
    assert_eq!(v["recorded_controller"], "mp-stsmc");
    // Each command answers its tick's state; three states are not in the log.
    let dropped = long_log::dropped_states(ticks).len() as u64;
    assert_eq!(v["steps"].as_u64(), Some(ticks - dropped));
    assert_eq!(v["differing"].as_u64(), Some(ticks - dropped));
    assert!(
        v["metrics_resim"]["effort"].is_array(),
        "{}",
        v["metrics_resim"]
    );
    assert!(v.get("overflow").is_none(), "nothing let go: {v}");
    println!(
        "10^6 ticks: {} MB, asv log resim {rss_kib} KiB peak, {secs:.2} s",
        bytes / 1_000_000
    );
    assert!(
        rss_kib <= 64 * 1024,
        "asv log resim of {} MB peaked at {rss_kib} KiB",
        bytes / 1_000_000
    );
}
