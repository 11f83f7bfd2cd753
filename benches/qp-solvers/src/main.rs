//! `qp-solvers`: captures the QPs of `cmpc` and `mp-stsmc-qp` on `configs/thrust-limits.toml`
//! and `configs/tight-limits.toml`, re-solves each sequence with Clarabel (our settings) and
//! OSQP (cold and warm started) and prints JSON (or, with `--table`, a Markdown table).
//!
//! Usage: `qp-solvers [--reps N] [--duration S] [--rate HZ] [--eps E] [--no-polish]
//! [--sweep] [--table]`. `./run.sh` builds and runs it.

use std::process::ExitCode;

use std::io::Write;

use qp_solvers::{
    LAWS, OsqpOptions, Outcome, SCENARIOS, Solve, Summary, capture, reference_budget,
    scenario_config, sim_budget, solve_clarabel, solve_osqp, summarise,
};
use serde::Serialize;

struct Args {
    reps: usize,
    duration_s: f64,
    control_hz: f64,
    eps: f64,
    polish: bool,
    sweep: bool,
    table: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        reps: 5,
        duration_s: 40.0,
        control_hz: 100.0,
        eps: 1e-6,
        polish: true,
        sweep: false,
        table: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = |name: &str| -> Result<f64, String> {
            it.next()
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| format!("{name} needs a number"))
        };
        match flag.as_str() {
            "--reps" => a.reps = value("--reps")?.max(1.0) as usize,
            "--duration" => a.duration_s = value("--duration")?,
            "--rate" => a.control_hz = value("--rate")?,
            "--eps" => a.eps = value("--eps")?,
            "--no-polish" => a.polish = false,
            "--sweep" => a.sweep = true,
            "--table" => a.table = true,
            other => return Err(format!("unknown argument {other}")),
        }
    }
    Ok(a)
}

#[derive(Serialize)]
struct Row {
    scenario: &'static str,
    law: &'static str,
    solver: &'static str,
    #[serde(flatten)]
    summary: Summary,
}

#[derive(Serialize)]
struct SweepRow {
    scenario: &'static str,
    law: &'static str,
    eps: f64,
    polish: bool,
    #[serde(flatten)]
    summary: Summary,
}

#[derive(Serialize)]
struct Sequence {
    scenario: &'static str,
    law: &'static str,
    qps: usize,
    /// QPs the reference solve did not solve (their accuracy is not measured).
    reference_not_solved: usize,
}

#[derive(Serialize)]
struct Report {
    duration_s: f64,
    control_hz: f64,
    reps: usize,
    clarabel: ClarabelSettings,
    reference: ClarabelSettings,
    osqp: OsqpOptions,
    sequences: Vec<Sequence>,
    results: Vec<Row>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    eps_sweep: Vec<SweepRow>,
}

#[derive(Serialize)]
struct ClarabelSettings {
    max_iter: u32,
    tolerance: f64,
}

fn repeat(reps: usize, f: impl Fn() -> Vec<Solve>) -> Vec<Vec<Solve>> {
    (0..reps).map(|_| f()).collect()
}

fn run(args: &Args) -> Result<Report, Box<dyn std::error::Error>> {
    let osqp = |warm: bool, eps: f64, polish: bool| OsqpOptions {
        eps_abs: eps,
        eps_rel: eps,
        warm,
        polish,
        max_iter: 4000,
    };
    let mut results = Vec::new();
    let mut sequences = Vec::new();
    let mut eps_sweep = Vec::new();
    let mut clarabel = None;
    for scenario in SCENARIOS {
        for law in LAWS {
            let cfg = scenario_config(scenario, law, args.duration_s, args.control_hz)?;
            let budget = sim_budget(&cfg);
            clarabel.get_or_insert(ClarabelSettings {
                max_iter: budget.max_iter,
                tolerance: budget.tolerance,
            });
            let qps = capture(&cfg)?;
            if qps.is_empty() {
                eprintln!("{scenario} {}: no QP solved", law.name());
                continue;
            }
            let ours = solve_clarabel(&qps, budget);
            let reference = solve_clarabel(&qps, reference_budget());
            sequences.push(Sequence {
                scenario,
                law: law.name(),
                qps: qps.len(),
                reference_not_solved: reference
                    .iter()
                    .filter(|s| s.outcome != Outcome::Solved)
                    .count(),
            });
            let summary = |runs: &[Vec<Solve>]| summarise(&qps, runs, &ours, &reference);
            let mut row = |solver: &'static str, runs: Vec<Vec<Solve>>| {
                results.push(Row {
                    scenario,
                    law: law.name(),
                    solver,
                    summary: summary(&runs),
                });
            };
            row(
                "clarabel",
                repeat(args.reps, || solve_clarabel(&qps, budget)),
            );
            for (name, warm) in [("osqp-cold", false), ("osqp-warm", true)] {
                let o = osqp(warm, args.eps, args.polish);
                row(name, repeat(args.reps, || solve_osqp(&qps, &o)));
            }
            if args.sweep {
                for eps in [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8] {
                    for polish in [false, true] {
                        let o = osqp(true, eps, polish);
                        let runs = repeat(args.reps.min(3), || solve_osqp(&qps, &o));
                        eps_sweep.push(SweepRow {
                            scenario,
                            law: law.name(),
                            eps,
                            polish,
                            summary: summary(&runs),
                        });
                    }
                }
            }
        }
    }
    Ok(Report {
        duration_s: args.duration_s,
        control_hz: args.control_hz,
        reps: args.reps,
        clarabel: clarabel.unwrap_or(ClarabelSettings {
            max_iter: 0,
            tolerance: 0.0,
        }),
        reference: ClarabelSettings {
            max_iter: reference_budget().max_iter,
            tolerance: reference_budget().tolerance,
        },
        osqp: osqp(true, args.eps, args.polish),
        sequences,
        results,
        eps_sweep,
    })
}

/// The results as the Markdown tables of docs/constrained-mpc.md.
fn table(r: &Report) -> String {
    let mut s = String::from(
        "| scenario | law | solver | QPs | CPU p50 / p99 / max µs | wall p50 / p99 / max µs | iterations p50 / max | max \\|x − x_clarabel\\| | max \\|x − x_ref\\| | max violation | inaccurate | not solved |\n\
         |---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    let cells = |m: &Summary| {
        format!(
            "{} | {:.0} / {:.0} / {:.0} | {:.0} / {:.0} / {:.0} | {} / {} | {:.1e} | {:.1e} | {:.1e} | {} | {}",
            m.qps,
            m.cpu_p50_us,
            m.cpu_p99_us,
            m.cpu_max_us,
            m.p50_us,
            m.p99_us,
            m.max_us,
            m.iterations_p50,
            m.iterations_max,
            m.max_dx_clarabel,
            m.max_dx_reference,
            m.max_violation,
            m.inaccurate,
            m.not_solved
        )
    };
    for row in &r.results {
        s += &format!(
            "| {} | {} | {} | {} |\n",
            row.scenario,
            row.law,
            row.solver,
            cells(&row.summary)
        );
    }
    if !r.eps_sweep.is_empty() {
        s += "\n| scenario | law | OSQP warm, eps | polish | QPs | CPU p50 / p99 / max µs | wall p50 / p99 / max µs | iterations p50 / max | max \\|x − x_clarabel\\| | max \\|x − x_ref\\| | max violation | inaccurate | not solved |\n\
              |---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        for row in &r.eps_sweep {
            s += &format!(
                "| {} | {} | {:.0e} | {} | {} |\n",
                row.scenario,
                row.law,
                row.eps,
                if row.polish { "on" } else { "off" },
                cells(&row.summary)
            );
        }
    }
    s
}

/// Our output stream. OSQP 1.0.1 prints "Polishing not needed ..." with `printf` whatever its
/// `verbose` setting, into the middle of the JSON: file descriptor 1 is pointed at /dev/null
/// for the run, and the report goes to the original standard output.
fn claim_stdout() -> std::io::Result<std::fs::File> {
    use std::os::fd::{AsRawFd, FromRawFd};
    let null = std::fs::OpenOptions::new().write(true).open("/dev/null")?;
    // SAFETY: plain descriptor calls; `dup` returns a new descriptor that only the `File`
    // below owns, and `dup2` replaces fd 1, which no Rust object owns.
    unsafe {
        let ours = libc::dup(1);
        if ours < 0 || libc::dup2(null.as_raw_fd(), 1) < 0 {
            return Err(std::io::Error::last_os_error());
        }
        Ok(std::fs::File::from_raw_fd(ours))
    }
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("qp-solvers: {e}");
            return ExitCode::from(2);
        }
    };
    let mut out = match claim_stdout() {
        Ok(f) => f,
        Err(e) => {
            eprintln!("qp-solvers: standard output: {e}");
            return ExitCode::FAILURE;
        }
    };
    let text = match run(&args) {
        Ok(report) if args.table => Ok(table(&report)),
        Ok(report) => serde_json::to_string_pretty(&report)
            .map(|j| j + "\n")
            .map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    };
    match text.and_then(|t| out.write_all(t.as_bytes()).map_err(|e| e.to_string())) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("qp-solvers: {e}");
            ExitCode::FAILURE
        }
    }
}
