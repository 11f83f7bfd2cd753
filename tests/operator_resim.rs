//! `asv log resim` reproduces a run with scripted operator requests: the config in the log
//! carries the script, and resim plays it as the stepper did.

#[path = "../recorder/tests/common/mod.rs"]
mod synthetic;

use asv::log::resim::{ResimPurpose, resim};
use asv::sim;
use asv_recorder::{LogWriter, read_log};
use asv_shared::config::{Config, OperatorEntry};
use synthetic::*;

#[test]
fn a_run_with_operator_requests_is_reproduced_bit_for_bit() {
    let mut cfg = Config::paper();
    cfg.duration_s = 6.0;
    cfg.operator = [
        (1.0, "law stsmc"),
        (2.0, "gains k1=0.8 lambda.yaw=1.5"),
        (3.0, "mode hold"),
        (4.0, "reference station 0.4 0.1 0.5"),
        (4.5, "mode auto"),
        (5.0, "law lmpc"),
    ]
    .map(|(at_s, request)| OperatorEntry {
        at_s,
        request: request.into(),
    })
    .to_vec();
    cfg.validate().expect("valid");
    let run = sim::messages(&cfg);
    assert_eq!(run.commands.last().map(|c| c.settings_seq), Some(4));
    let dir = Scratch::new("operator-resim");
    let path = dir.path("run.mcap");
    let mut w = LogWriter::create(&path, &info(), 1.0).expect("create");
    for (k, (s, c)) in run.states.iter().zip(&run.commands).enumerate() {
        let now = T0_MONO + k as u64 * PERIOD_NS;
        w.write_state(s, now, now).expect("state");
        w.write_command(c, now, now).expect("command");
    }
    w.finish().expect("finish");
    let log = read_log(&path).expect("read");
    // The log's config, as stored, round-trips the script.
    let stored = Config::from_toml(&cfg.to_toml(), "log").expect("stored config");
    let r = resim(&log, &stored, ResimPurpose::Reproduce).expect("resim");
    assert_eq!(r.steps, 600);
    assert_eq!(r.differing, 0, "{:?}", r.first_difference);
    // Without the script the commands after the first request differ.
    let mut bare = stored.clone();
    bare.operator.clear();
    let r = resim(&log, &bare, ResimPurpose::Reproduce).expect("resim");
    let first = r.first_difference.expect("differs");
    assert_eq!(first.state_seq, 100, "{first:?}");
}
