//! `resim`: the recorded law over the recorded states reproduces the commands bit for bit
//! (also when the controller skipped states, and across a plant restart); a changed command
//! or another law is reported.

#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use asv::log::resim::{ResimPurpose, resim};
use asv_controller::{ControlInput, Controller};
use asv_recorder::{LogWriter, read_log};
use asv_shared::config::{Config, LawKind};
use synthetic::*;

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
    let r = resim(&log, &cfg, ResimPurpose::Reproduce).expect("resim");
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
    let r = resim(&log, &other, ResimPurpose::Compare).expect("resim");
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
}
