//! The `asv` command line: simulate, run the daemons, and work with their logs. The daemon
//! binaries `asv-plant`, `asv-controller` and `asv-recorder` are this command with the
//! subcommand fixed.

use std::process::ExitCode;

use std::ffi::OsString;

use crate::sim;
use asv_shared::DaemonError;
use asv_shared::cli::{ConfigArgs, LogFormat};
use asv_shared::daemon::{process_name, set_process_name};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "asv",
    version,
    about = "MP-STSMC control stack for a 3-DOF autonomous surface vehicle"
)]
struct Cli {
    /// Log format on stderr
    #[arg(long, global = true, value_enum, default_value_t = LogFormat::Human)]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

/// The arguments of a subcommand that runs a sibling binary (see its own `--help`).
#[derive(clap::Args)]
#[command(disable_help_flag = true)]
struct ExecArgs {
    /// Options of the binary
    #[arg(
        trailing_var_arg = true,
        allow_hyphen_values = true,
        value_name = "ARGS"
    )]
    args: Vec<OsString>,
}

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario in-process (lockstep, faster than real time) and print its metrics
    Sim(SimArgs),
    /// Search every law's gains with one budget and one cost (fair baselines; docs/tuning.md)
    Tune(TuneArgs),
    /// Start plant, controller and recorder as child processes and run a scenario
    Run(crate::launcher::RunArgs),
    /// The vessel simulator daemon (also installed as asv-plant)
    Plant(asv_plant::daemon::PlantArgs),
    /// The controller daemon (also installed as asv-controller)
    Controller(asv_controller::daemon::ControllerArgs),
    /// The MCAP recorder daemon (also installed as asv-recorder)
    Recorder(asv_recorder::daemon::RecorderArgs),
    /// The network gateway: HTTP API, metrics and Foxglove live view (runs asv-gateway)
    Gateway(ExecArgs),
    /// The shore link on the vessel: telemetry and operator requests over Zenoh (runs asv-bridge)
    Bridge(ExecArgs),
    /// The shore station: fleet table and requests over Zenoh (runs asv-shore)
    Shore(ExecArgs),
    /// Benchmarks
    #[command(subcommand)]
    Bench(crate::bench::BenchCommand),
    /// Work with MCAP logs
    #[command(subcommand)]
    Log(crate::log::LogCommand),
    /// Send one operator request to a running system (mode, law, reference, gains, status)
    Ctl(crate::ctl::CtlArgs),
}

#[derive(clap::Args)]
struct SimArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Run all six laws and print the comparison table
    #[arg(long)]
    compare: bool,
    /// Print one JSON object instead of a table
    #[arg(long)]
    json: bool,
    /// Also write the paper's figures (every law overlaid with --compare) as PNG and SVG into DIR
    #[arg(long, value_name = "DIR")]
    plot: Option<std::path::PathBuf>,
}

#[derive(clap::Args)]
struct TuneArgs {
    #[command(flatten)]
    config: ConfigArgs,
    /// Tune this law (default: the configured one, controller.law)
    #[arg(long, value_name = "NAME", conflicts_with = "all")]
    law: Option<asv_shared::config::LawKind>,
    /// Tune all six laws
    #[arg(long)]
    all: bool,
    /// Simulations per law (the published gains are the first)
    #[arg(long, value_name = "N", default_value_t = crate::tune::DEFAULT_BUDGET,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    budget: u32,
    /// Seed of the search: same seed, same result
    #[arg(long, value_name = "S", default_value_t = 1)]
    seed: u64,
    /// Print one JSON object instead of the tables and TOML
    #[arg(long)]
    json: bool,
}

/// Runs the daemon `subcommand` with the process's own arguments (for the `asv-*` binaries).
pub fn daemon_main(subcommand: &str) -> ExitCode {
    let mut args: Vec<OsString> = std::env::args_os().collect();
    let program = args.first().cloned().unwrap_or_else(|| "asv".into());
    // Global options (--log-format) may come first; the subcommand goes right after the program.
    args[0] = subcommand.into();
    main(std::iter::once(program).chain(args))
}

impl Command {
    /// The process name of a daemon subcommand (also when started as `asv <daemon>`).
    fn process_name(&self) -> Option<&'static str> {
        match self {
            Self::Plant(_) => Some(process_name::PLANT),
            Self::Controller(_) => Some(process_name::CONTROLLER),
            Self::Recorder(_) => Some(process_name::RECORDER),
            _ => None,
        }
    }
}

/// Parses `args` (program name first) and runs the command.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    let cli = Cli::parse_from(args);
    cli.log_format.init();
    if let Some(name) = cli.command.process_name() {
        set_process_name(name);
    }
    if matches!(
        cli.command,
        Command::Sim(_) | Command::Tune(_) | Command::Log(_) | Command::Ctl(_)
    ) {
        // A tool whose reader went away (`asv log stats FILE | head`) ends quietly by SIGPIPE,
        // as Unix tools do, instead of panicking in println!. (Rust ignores SIGPIPE by default;
        // the daemons keep that: their output is their stderr log.)
        // SAFETY: setting a signal disposition to the default before any thread is started.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    let result = match &cli.command {
        Command::Sim(a) => cmd_sim(a),
        Command::Tune(a) => cmd_tune(a),
        Command::Run(a) => crate::launcher::run(a, cli.log_format),
        Command::Plant(a) => asv_plant::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Controller(a) => asv_controller::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Recorder(a) => asv_recorder::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Bench(crate::bench::BenchCommand::Loop(a)) => {
            crate::bench::run_loop(a).map(|()| ExitCode::SUCCESS)
        }
        Command::Bench(crate::bench::BenchCommand::Gateway(a)) => {
            crate::gateway_bench::run(a).map(|()| ExitCode::SUCCESS)
        }
        Command::Bench(crate::bench::BenchCommand::Hostile(a)) => {
            crate::hostile_bench::run(a).map(|()| ExitCode::SUCCESS)
        }
        Command::Bench(crate::bench::BenchCommand::Soak(a)) => {
            crate::soak_bench::run(a).map(|()| ExitCode::SUCCESS)
        }
        Command::Bench(crate::bench::BenchCommand::Pong { config }) => {
            crate::bench::pong(config).map(|()| ExitCode::SUCCESS)
        }
        Command::Log(c) => crate::log::run(c).map(|()| ExitCode::SUCCESS),
        Command::Gateway(ExecArgs { args }) => exec_sibling(
            "asv-gateway",
            "the gateway is its own binary, installed beside asv; `asv run --no-gateway` runs \
             without it",
            cli.log_format,
            args,
        ),
        Command::Bridge(ExecArgs { args }) => exec_sibling(
            "asv-bridge",
            "the shore bridge is its own binary, installed beside asv",
            cli.log_format,
            args,
        ),
        Command::Shore(ExecArgs { args }) => exec_sibling(
            "asv-shore",
            "the shore tool is its own binary, installed beside asv",
            cli.log_format,
            args,
        ),
        Command::Ctl(a) => crate::ctl::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// Replaces this process with the binary `name` installed beside `asv` (the gateway and the
/// shore link's binaries keep tokio, Zenoh and the network stacks out of this one); `hint` ends
/// the error when it cannot start.
fn exec_sibling(
    name: &str,
    hint: &str,
    log_format: LogFormat,
    args: &[OsString],
) -> Result<ExitCode, DaemonError> {
    use std::os::unix::process::CommandExt;
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    let path = exe.with_file_name(name);
    let mut cmd = std::process::Command::new(&path);
    // `--log-format` is a global option of asv: it was taken before the binary's own.
    if log_format == LogFormat::Json {
        cmd.args(["--log-format", "json"]);
    }
    let e = cmd.args(args).exec();
    Err(DaemonError::io(
        format!("starting {} ({hint})", path.display()),
        e,
    ))
}

fn cmd_sim(a: &SimArgs) -> Result<ExitCode, DaemonError> {
    let cfg = a.config.load()?;
    sim::check_bounded(&cfg)?;
    // The trajectories only for a plot.
    let trajectory = match a.plot {
        Some(_) => sim::Trajectory::Keep,
        None => sim::Trajectory::Drop,
    };
    let runs = if a.compare {
        sim::compare_with(&cfg, trajectory)
    } else {
        vec![sim::simulate_with(&cfg, trajectory)]
    };
    if a.json {
        let out = crate::report::sim_json(&cfg.name, &runs);
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!(
            "{}",
            crate::report::metrics_table(
                &cfg.name,
                &runs
                    .iter()
                    .map(|r| (r.law.name(), r.metrics))
                    .collect::<Vec<_>>()
            )
        );
    }
    if let Some(dir) = &a.plot {
        crate::log::plot::sim_plot(&cfg.name, &runs, dir, a.json)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn cmd_tune(a: &TuneArgs) -> Result<ExitCode, DaemonError> {
    let cfg = a.config.load()?;
    sim::check_bounded(&cfg)?;
    let laws = if a.all {
        asv_shared::config::LawKind::ALL.to_vec()
    } else {
        vec![a.law.unwrap_or(cfg.controller.law)]
    };
    let results = crate::tune::tune(&cfg, &laws, a.budget, a.seed);
    if a.json {
        let out = crate::tune::json(&cfg.name, &results, a.budget, a.seed);
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print!(
            "{}\n```toml\n{}```\n",
            crate::tune::report(&cfg.name, &results, a.budget, a.seed),
            crate::tune::toml_snippets(&cfg.name, &results)
        );
    }
    Ok(ExitCode::SUCCESS)
}
