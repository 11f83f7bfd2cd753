//! `asv tune`: fair baselines. Every law's gains searched with the same evaluation budget and
//! the same cost on one scenario (docs/tuning.md), so that a comparison does not rest on
//! gains tuned for one law and left as printed for the others.
//!
//! The search is deterministic: a seeded random search over a box around the published gains,
//! then coordinate refinement from the best point. The published gains are the first
//! candidate, so the tuned cost is never above theirs.

use std::fmt::Write;

use asv_plant::sensors::Rng;
use asv_shared::config::{Config, ControllerConfig, LawKind};
use asv_shared::metrics::Metrics;

use crate::report;
use crate::sim;

/// Weight of the mean absolute thrust, summed over surge (N), sway (N) and yaw (N·m), in
/// metres of tracking error per newton: 1 N of mean thrust costs as much as 1 mm RMS error.
pub const W_EFFORT: f64 = 1e-3;
/// Weight of the steady chattering RMS, summed over surge, sway and yaw, in metres per newton:
/// 1 N of chatter RMS costs as much as 10 cm of RMS error (chatter wears actuators).
pub const W_CHATTER: f64 = 0.1;
/// The search budget when none is given: simulations per law.
pub const DEFAULT_BUDGET: u32 = 60;
/// First step of the coordinate refinement, in the unit box of the search coordinates.
const FIRST_STEP: f64 = 0.125;
/// The refinement stops below this step (even with budget left).
const LAST_STEP: f64 = 1.0 / 1024.0;

/// The cost of a run (lower is better): `Σ rms_error_steady + W_EFFORT Σ effort / duration
/// + W_CHATTER Σ chatter_rms_steady`; `+∞` for a run that diverged or has no steady window.
pub fn cost(m: &Metrics, duration_s: f64) -> f64 {
    let (Some(rms), Some(chatter), true) = (m.rms_error_steady, m.chatter_rms_steady, m.stable)
    else {
        return f64::INFINITY;
    };
    let sum = |v: [f64; 3]| v[0] + v[1] + v[2];
    let j = sum(rms) + W_EFFORT * sum(m.effort) / duration_s + W_CHATTER * sum(chatter);
    if j.is_finite() { j } else { f64::INFINITY }
}

/// How a search coordinate `u ∈ [0, 1]` maps to a gain.
#[derive(Debug, Clone, Copy)]
enum Space {
    /// The published value (every axis of an array) times `lo (hi/lo)^u`; published: u = ½
    /// when `lo hi = 1`.
    Scale { lo: f64, hi: f64 },
    /// The value `lo + u (hi - lo)` itself (a weight whose published value may be 0).
    Linear { lo: f64, hi: f64 },
}

/// One searched gain of a law.
#[derive(Debug, Clone, Copy)]
struct Param {
    /// Its TOML key under `[controller]`.
    key: &'static str,
    space: Space,
}

const SCALE: Space = Space::Scale { lo: 0.1, hi: 10.0 };
const WEIGHT_SCALE: Space = Space::Scale {
    lo: 0.01,
    hi: 100.0,
};

/// The gains searched for `law` (docs/tuning.md says why these).
fn params(law: LawKind) -> &'static [Param] {
    match law {
        LawKind::SmMpc => &[
            Param {
                key: "lambda",
                space: SCALE,
            },
            Param {
                key: "t_d_s",
                space: SCALE,
            },
        ],
        LawKind::Stsmc => &[
            Param {
                key: "lambda",
                space: SCALE,
            },
            Param {
                key: "stsmc.k1",
                space: SCALE,
            },
            Param {
                key: "stsmc.k2",
                space: SCALE,
            },
        ],
        LawKind::MpStsmc | LawKind::MpStsmcQp => &[
            Param {
                key: "lambda",
                space: SCALE,
            },
            Param {
                key: "t_d_s",
                space: SCALE,
            },
            Param {
                key: "mp_stsmc.k1",
                space: SCALE,
            },
            Param {
                key: "mp_stsmc.k2",
                space: SCALE,
            },
        ],
        LawKind::Lmpc => &[
            Param {
                key: "lmpc.qd",
                space: Space::Linear { lo: 0.0, hi: 4.0 },
            },
            Param {
                key: "lmpc.r_w",
                space: WEIGHT_SCALE,
            },
        ],
        LawKind::Cmpc => &[
            Param {
                key: "cmpc.qd",
                space: Space::Linear { lo: 0.0, hi: 4.0 },
            },
            Param {
                key: "cmpc.r_w",
                space: WEIGHT_SCALE,
            },
        ],
    }
}

/// The gain `key` of `c`: per axis for arrays, one value otherwise.
fn get(c: &ControllerConfig, key: &str) -> Vec<f64> {
    match key {
        "lambda" => c.lambda.to_vec(),
        "t_d_s" => vec![c.t_d_s],
        "stsmc.k1" => c.stsmc.k1.to_vec(),
        "stsmc.k2" => c.stsmc.k2.to_vec(),
        "mp_stsmc.k1" => c.mp_stsmc.k1.to_vec(),
        "mp_stsmc.k2" => c.mp_stsmc.k2.to_vec(),
        "lmpc.qd" => vec![c.lmpc.qd],
        "lmpc.r_w" => vec![c.lmpc.r_w],
        "cmpc.qd" => vec![c.cmpc.qd],
        "cmpc.r_w" => vec![c.cmpc.r_w],
        _ => unreachable!("no gain {key}"),
    }
}

fn set(c: &mut ControllerConfig, key: &str, v: &[f64]) {
    let arr = || [v[0], v[1], v[2]];
    match key {
        "lambda" => c.lambda = arr(),
        "t_d_s" => c.t_d_s = v[0],
        "stsmc.k1" => c.stsmc.k1 = arr(),
        "stsmc.k2" => c.stsmc.k2 = arr(),
        "mp_stsmc.k1" => c.mp_stsmc.k1 = arr(),
        "mp_stsmc.k2" => c.mp_stsmc.k2 = arr(),
        "lmpc.qd" => c.lmpc.qd = v[0],
        "lmpc.r_w" => c.lmpc.r_w = v[0],
        "cmpc.qd" => c.cmpc.qd = v[0],
        "cmpc.r_w" => c.cmpc.r_w = v[0],
        _ => unreachable!("no gain {key}"),
    }
}

/// The controller of search point `u` (published gains `base`).
fn at(base: &ControllerConfig, law: LawKind, u: &[f64]) -> ControllerConfig {
    let mut c = *base;
    for (p, &ui) in params(law).iter().zip(u) {
        let v: Vec<f64> = match p.space {
            Space::Scale { lo, hi } => {
                let s = lo * (hi / lo).powf(ui);
                get(base, p.key).iter().map(|x| x * s).collect()
            }
            Space::Linear { lo, hi } => vec![lo + ui * (hi - lo)],
        };
        set(&mut c, p.key, &v);
    }
    c
}

/// The search point nearest the published gains.
fn published_point(base: &ControllerConfig, law: LawKind) -> Vec<f64> {
    params(law)
        .iter()
        .map(|p| match p.space {
            Space::Scale { lo, hi } => ((1.0f64).ln() - lo.ln()) / (hi.ln() - lo.ln()),
            Space::Linear { lo, hi } => ((get(base, p.key)[0] - lo) / (hi - lo)).clamp(0.0, 1.0),
        })
        .collect()
}

/// One law's search result.
#[derive(Debug, Clone)]
pub struct Tuned {
    pub law: LawKind,
    pub published: ControllerConfig,
    pub tuned: ControllerConfig,
    pub metrics_published: Metrics,
    pub metrics_tuned: Metrics,
    pub cost_published: f64,
    pub cost_tuned: f64,
    /// Simulations run (at most the budget; fewer when the refinement converged).
    pub evaluations: u32,
}

impl Tuned {
    /// The tuned gains as TOML `--config` accepts (alone: on the paper scenario; or merged into
    /// the scenario's own file).
    pub fn toml(&self) -> String {
        let c = &self.tuned;
        let arr = |v: [f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
        let mut s = format!("[controller]\nlaw = \"{}\"\n", self.law.name());
        let keys: Vec<&str> = params(self.law).iter().map(|p| p.key).collect();
        if keys.contains(&"lambda") {
            let _ = writeln!(s, "lambda = {}", arr(c.lambda));
        }
        if keys.contains(&"t_d_s") {
            let _ = writeln!(s, "t_d_s = {:?}", c.t_d_s);
        }
        for (table, g) in [("stsmc", &c.stsmc), ("mp_stsmc", &c.mp_stsmc)] {
            if keys.iter().any(|k| k.starts_with(&format!("{table}."))) {
                let _ = write!(
                    s,
                    "\n[controller.{table}]\nk1 = {}\nk2 = {}\n",
                    arr(g.k1),
                    arr(g.k2)
                );
            }
        }
        for (table, qd, r_w) in [
            ("lmpc", c.lmpc.qd, c.lmpc.r_w),
            ("cmpc", c.cmpc.qd, c.cmpc.r_w),
        ] {
            if keys.iter().any(|k| k.starts_with(&format!("{table}."))) {
                let _ = write!(s, "\n[controller.{table}]\nqd = {qd:?}\nr_w = {r_w:?}\n");
            }
        }
        s
    }
}

/// The run of `cfg` with law `law` and controller `c`: its metrics and cost (`None`: the gains
/// fail validation, cost `+∞`).
fn evaluate(cfg: &Config, c: &ControllerConfig) -> (Option<Metrics>, f64) {
    if c.validate(cfg.control_period_s()).is_err() {
        return (None, f64::INFINITY);
    }
    let mut run_cfg = cfg.clone();
    run_cfg.controller = *c;
    let m = sim::simulate(&run_cfg).metrics;
    (Some(m), cost(&m, cfg.duration_s))
}

/// Searches `law`'s gains on `cfg` with `budget` (≥ 1) simulations and `seed`.
pub fn tune_law(cfg: &Config, law: LawKind, budget: u32, seed: u64) -> Tuned {
    let mut base = cfg.controller;
    base.law = law;
    let ps = params(law);
    // One stream per law: a law's result does not depend on which other laws are tuned.
    let mut rng = Rng::new(seed ^ (u64::from(law.id()) << 32));
    let (m_pub, j_pub) = evaluate(cfg, &base);
    let m_pub = m_pub.expect("the scenario's own gains are validated");
    let mut search = Search {
        cfg,
        base,
        law,
        evaluations: 1,
        best_u: published_point(&base, law),
        best: (base, m_pub, j_pub),
    };
    let random = (budget - 1) / 2;
    while search.evaluations < 1 + random {
        let u: Vec<f64> = ps.iter().map(|_| rng.uniform()).collect();
        search.consider(u);
    }
    let mut step = FIRST_STEP;
    'refine: while step >= LAST_STEP {
        let mut improved = false;
        for i in 0..ps.len() {
            for dir in [1.0, -1.0] {
                if search.evaluations >= budget {
                    break 'refine;
                }
                let mut u = search.best_u.clone();
                u[i] = (u[i] + dir * step).clamp(0.0, 1.0);
                if u[i] == search.best_u[i] {
                    continue;
                }
                improved |= search.consider(u);
            }
        }
        if !improved {
            step /= 2.0;
        }
    }
    let (tuned, metrics_tuned, cost_tuned) = search.best;
    Tuned {
        law,
        published: base,
        tuned,
        metrics_published: m_pub,
        metrics_tuned,
        cost_published: j_pub,
        cost_tuned,
        evaluations: search.evaluations,
    }
}

/// The state of one law's search: the best point so far and the simulations spent.
struct Search<'a> {
    cfg: &'a Config,
    base: ControllerConfig,
    law: LawKind,
    evaluations: u32,
    best_u: Vec<f64>,
    best: (ControllerConfig, Metrics, f64),
}

impl Search<'_> {
    /// Simulates point `u`; keeps it if its cost is strictly lower than the best (returns so).
    fn consider(&mut self, u: Vec<f64>) -> bool {
        let c = at(&self.base, self.law, &u);
        let (m, j) = evaluate(self.cfg, &c);
        self.evaluations += 1;
        match m {
            Some(m) if j < self.best.2 => {
                self.best_u = u;
                self.best = (c, m, j);
                true
            }
            _ => false,
        }
    }
}

/// Tunes every law of `laws` on `cfg` (in parallel, one thread per law; the results do not
/// depend on it), in the order given.
pub fn tune(cfg: &Config, laws: &[LawKind], budget: u32, seed: u64) -> Vec<Tuned> {
    std::thread::scope(|s| {
        let handles: Vec<_> = laws
            .iter()
            .map(|&law| s.spawn(move || tune_law(cfg, law, budget, seed)))
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// The tuned gains in a cell: each searched key and its value(s).
fn gains_cell(t: &Tuned) -> String {
    params(t.law)
        .iter()
        .map(|p| {
            let v = get(&t.tuned, p.key);
            let vs: Vec<String> = v.iter().map(|x| format!("{x:.4}")).collect();
            if vs.len() == 1 || vs.iter().all(|x| *x == vs[0]) {
                format!("{} {}", p.key, vs[0])
            } else {
                format!("{} [{}]", p.key, vs.join(", "))
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The text report: the costs, the metrics as published and tuned, and the TOML per law.
pub fn report(scenario: &str, results: &[Tuned], budget: u32, seed: u64) -> String {
    let mut s = format!(
        "asv tune: scenario {scenario}, budget {budget} simulations per law, seed {seed}\n\
         cost J = sum rms_error_steady + {W_EFFORT} * sum effort / duration + {W_CHATTER} * \
         sum chatter_rms_steady (docs/tuning.md)\n\n\
         | law | J as published | J tuned | simulations | tuned gains |\n|---|---:|---:|---:|---|\n"
    );
    for t in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            t.law.name(),
            report::num(t.cost_published),
            report::num(t.cost_tuned),
            t.evaluations,
            gains_cell(t)
        );
    }
    let table = |label: &str, pick: fn(&Tuned) -> Metrics| {
        report::metrics_table(
            &format!("{scenario}, {label}"),
            &results
                .iter()
                .map(|t| (t.law.name(), pick(t)))
                .collect::<Vec<_>>(),
        )
    };
    s.push('\n');
    s.push_str(&table("gains as published", |t| t.metrics_published));
    s.push('\n');
    s.push_str(&table("every law tuned", |t| t.metrics_tuned));
    if let Some(c) = claims_table(results) {
        s.push('\n');
        s.push_str(&c);
    }
    s
}

/// The paper's four claims (SPEC §5) checked on a set of metrics, with `mpc` as the
/// conventional MPC: `[overshoot, steady error, chatter, effort]`, true where the claim holds.
/// The same inequalities as `tests/scenario.rs` (claim 1 with its 1 mm tolerance; claim 2
/// without its factor 10).
pub fn claims(mpst: &Metrics, st: &Metrics, mpc: &Metrics) -> [bool; 4] {
    let all = |f: &dyn Fn(usize) -> bool| (0..3).all(f);
    let lt = |a: Option<[f64; 3]>, b: Option<[f64; 3]>| match (a, b) {
        (Some(a), Some(b)) => all(&|i| a[i] < b[i]),
        _ => false,
    };
    let overshoot = mpc.overshoot_x > 1e-3 && st.overshoot_x < 1e-3 && mpst.overshoot_x < 1e-3;
    let steady = |m: &Metrics, o: &Metrics| {
        lt(o.rms_error_steady, m.rms_error_steady) && lt(o.max_error_steady, m.max_error_steady)
    };
    let steady_error = steady(mpc, st) && steady(mpc, mpst);
    let chatter = lt(mpst.tv_rate_steady, st.tv_rate_steady)
        && lt(mpst.chatter_rms_steady, st.chatter_rms_steady);
    let effort = all(&|i| mpst.effort[i] <= st.effort[i]);
    [overshoot, steady_error, chatter, effort]
}

/// Which of the paper's claims hold as published and with every law tuned, with lmpc and with
/// cmpc as the conventional MPC (`None` unless mp-stsmc, stsmc, lmpc and cmpc were all tuned).
fn claims_table(results: &[Tuned]) -> Option<String> {
    let find = |law| results.iter().find(|t| t.law == law);
    let (mpst, st) = (find(LawKind::MpStsmc)?, find(LawKind::Stsmc)?);
    let (lmpc, cmpc) = (find(LawKind::Lmpc)?, find(LawKind::Cmpc)?);
    let names = [
        "1. the MPC overshoots in surge (> 1 mm), STSMC and MP-STSMC do not",
        "2. the MPC keeps a larger steady error (RMS and max, every axis)",
        "3. MP-STSMC chatters less than STSMC (TV rate and chatter RMS, every component)",
        "4. MP-STSMC uses no more effort than STSMC (every component)",
    ];
    let pub_ = |t: &Tuned| t.metrics_published;
    let tun = |t: &Tuned| t.metrics_tuned;
    let cols: [[bool; 4]; 4] = [
        claims(&pub_(mpst), &pub_(st), &pub_(lmpc)),
        claims(&tun(mpst), &tun(st), &tun(lmpc)),
        claims(&pub_(mpst), &pub_(st), &pub_(cmpc)),
        claims(&tun(mpst), &tun(st), &tun(cmpc)),
    ];
    let mut s = String::from(
        "| the paper's claim | as published, lmpc | tuned, lmpc | as published, cmpc | tuned, cmpc |\n\
         |---|---|---|---|---|\n",
    );
    let word = |b: bool| if b { "holds" } else { "fails" };
    for (i, name) in names.iter().enumerate() {
        let _ = writeln!(
            s,
            "| {name} | {} | {} | {} | {} |",
            word(cols[0][i]),
            word(cols[1][i]),
            word(cols[2][i]),
            word(cols[3][i])
        );
    }
    Some(s)
}

/// The TOML snippets of every result, each headed by a comment.
pub fn toml_snippets(scenario: &str, results: &[Tuned]) -> String {
    let mut s = String::new();
    for t in results {
        let _ = write!(
            s,
            "# asv tune: {} on {scenario}, J {} -> {}\n{}\n",
            t.law.name(),
            report::num(t.cost_published),
            report::num(t.cost_tuned),
            t.toml()
        );
    }
    s
}

/// The `asv tune --json` object.
pub fn json(scenario: &str, results: &[Tuned], budget: u32, seed: u64) -> serde_json::Value {
    let num = |x: f64| {
        if x.is_finite() {
            serde_json::json!(x)
        } else {
            serde_json::Value::Null
        }
    };
    let laws: serde_json::Map<String, serde_json::Value> = results
        .iter()
        .map(|t| {
            let gains: serde_json::Map<String, serde_json::Value> = params(t.law)
                .iter()
                .map(|p| (p.key.to_owned(), serde_json::json!(get(&t.tuned, p.key))))
                .collect();
            (
                t.law.name().to_owned(),
                serde_json::json!({
                    "cost_published": num(t.cost_published),
                    "cost_tuned": num(t.cost_tuned),
                    "simulations": t.evaluations,
                    "gains": gains,
                    "toml": t.toml(),
                    "metrics_published": t.metrics_published,
                    "metrics_tuned": t.metrics_tuned,
                }),
            )
        })
        .collect();
    serde_json::json!({
        "scenario": scenario,
        "budget": budget,
        "seed": seed,
        "weights": { "effort": W_EFFORT, "chatter": W_CHATTER },
        "laws": laws,
    })
}
