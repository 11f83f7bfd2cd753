//! One deterministic `asv sim` run, kept per control step, for the tests that check what a
//! run did against what the docs say (tests/operator_sim.rs, tests/doc_figures.rs).

use asv::sim;
use asv_shared::config::Config;
use asv_shared::messages::ReferenceKind;

/// What a run produced, per control step.
#[derive(Default)]
pub struct Run {
    pub t: Vec<f64>,
    pub eta: Vec<[f64; 3]>,
    pub tau: Vec<[f64; 3]>,
    pub tau_applied: Vec<[f64; 3]>,
    pub error: Vec<[f64; 3]>,
    pub mode: Vec<u32>,
    pub law: Vec<u32>,
    pub settings_seq: Vec<u64>,
    pub kind: Vec<ReferenceKind>,
}

/// Runs `cfg` to its end, asserting that it did not diverge.
pub fn run(cfg: &Config) -> Run {
    let mut r = Run::default();
    let diverged = sim::run_observed(cfg, |s| {
        r.t.push(s.state.t);
        r.eta.push(s.state.eta);
        r.tau_applied.push(s.state.tau_applied);
        r.mode.push(s.state.mode);
        r.tau.push(s.command.tau);
        r.error.push(s.command.error);
        r.law.push(s.command.controller_id);
        r.settings_seq.push(s.command.settings_seq);
        r.kind.push(s.output.kind);
    });
    assert!(!diverged, "{} diverged", cfg.name);
    r
}

/// The Euclidean norm of a 3-vector.
pub fn norm(v: [f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// |τ_i − τ_(i−1)| (N, the three axes together): the size of one step of the thrust.
pub fn step(tau: &[[f64; 3]], i: usize) -> f64 {
    norm([0, 1, 2].map(|a| tau[i][a] - tau[i - 1][a]))
}
