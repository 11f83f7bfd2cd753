//! `asv`: simulate, run the daemons, and work with their logs.

use std::process::ExitCode;

use asv::sim;
use asv_shared::cli::ConfigArgs;
use asv_shared::metrics::Metrics;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "asv", version, about = "MP-STSMC control stack for a 3-DOF autonomous surface vehicle")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario in-process (lockstep, faster than real time) and print its metrics
    Sim(SimArgs),
}

#[derive(clap::Args)]
struct SimArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Run all four laws and print the comparison table
    #[arg(long)]
    compare: bool,
    /// Print one JSON object instead of a table
    #[arg(long)]
    json: bool,
}

/// How a command failed: bad configuration exits 2, anything else 1.
enum Failure {
    Config(asv_shared::ConfigError),
    Runtime(anyhow::Error),
}

impl From<asv_shared::ConfigError> for Failure {
    fn from(e: asv_shared::ConfigError) -> Self {
        Self::Config(e)
    }
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Self::Runtime(e)
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim(a) => cmd_sim(&a),
    };
    match result {
        Ok(code) => code,
        Err(Failure::Config(e)) => {
            eprintln!("asv: {e}");
            ExitCode::from(2)
        }
        Err(Failure::Runtime(e)) => {
            eprintln!("asv: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn cmd_sim(a: &SimArgs) -> Result<ExitCode, Failure> {
    let cfg = a.config.load()?;
    let runs = if a.compare { sim::compare(&cfg) } else { vec![sim::simulate(&cfg)] };
    if a.json {
        let controllers: serde_json::Map<String, serde_json::Value> = runs
            .iter()
            .map(|r| (r.law.name().to_owned(), serde_json::to_value(r.metrics).unwrap_or_default()))
            .collect();
        let out = serde_json::json!({ "scenario": cfg.name, "controllers": controllers });
        println!("{}", serde_json::to_string_pretty(&out).map_err(anyhow::Error::from)?);
    } else {
        print!("{}", asv::report::metrics_table(&cfg.name, &runs.iter().map(|r| (r.law.name(), r.metrics)).collect::<Vec<_>>()));
    }
    Ok(ExitCode::SUCCESS)
}

#[allow(dead_code)]
fn _metrics_type_check(_: Metrics) {}
