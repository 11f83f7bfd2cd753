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

#[derive(Subcommand)]
enum Command {
    /// Simulate a scenario in-process (lockstep, faster than real time) and print its metrics
    Sim(SimArgs),
    /// Start plant, controller and recorder as child processes and run a scenario
    Run(crate::launcher::RunArgs),
    /// The vessel simulator daemon (also installed as asv-plant)
    Plant(asv_plant::daemon::PlantArgs),
    /// The controller daemon (also installed as asv-controller)
    Controller(asv_controller::daemon::ControllerArgs),
    /// The MCAP recorder daemon (also installed as asv-recorder)
    Recorder(asv_recorder::daemon::RecorderArgs),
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
    /// Run all four laws and print the comparison table
    #[arg(long)]
    compare: bool,
    /// Print one JSON object instead of a table
    #[arg(long)]
    json: bool,
    /// Also write the paper's figures (every law overlaid with --compare) as PNG and SVG into DIR
    #[arg(long, value_name = "DIR")]
    plot: Option<std::path::PathBuf>,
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

fn init_logging(format: LogFormat) {
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Human if stderr_is_journal() => builder
            .event_format(JournalLine(
                tracing_subscriber::fmt::format()
                    .without_time()
                    .with_ansi(false),
            ))
            .init(),
        LogFormat::Human => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

/// Whether stderr is a journal stream: systemd sets `JOURNAL_STREAM` to its `device:inode`.
fn stderr_is_journal() -> bool {
    let Some((dev, ino)) = std::env::var("JOURNAL_STREAM").ok().and_then(|v| {
        v.split_once(':')
            .map(|(d, i)| (d.parse::<u64>(), i.parse::<u64>()))
    }) else {
        return false;
    };
    // SAFETY: fstat writes into a zeroed, properly sized stat buffer.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::fstat(libc::STDERR_FILENO, &mut st) } == 0;
    ok && dev == Ok(st.st_dev) && ino == Ok(st.st_ino)
}

/// A human-readable line prefixed with its syslog priority (`<3>` error, `<4>` warning, `<6>`
/// info, `<7>` debug), which the journal strips and keeps as the priority (the units'
/// `SyslogLevelPrefix=yes`): `journalctl -p err` then finds the errors. The journal stamps
/// lines itself, so no time.
struct JournalLine<F>(F);

impl<S, N, F> tracing_subscriber::fmt::FormatEvent<S, N> for JournalLine<F>
where
    S: tracing::Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>,
    N: for<'a> tracing_subscriber::fmt::FormatFields<'a> + 'static,
    F: tracing_subscriber::fmt::FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &tracing_subscriber::fmt::FmtContext<'_, S, N>,
        mut writer: tracing_subscriber::fmt::format::Writer<'_>,
        event: &tracing::Event<'_>,
    ) -> std::fmt::Result {
        let priority = match *event.metadata().level() {
            tracing::Level::ERROR => "<3>",
            tracing::Level::WARN => "<4>",
            tracing::Level::INFO => "<6>",
            _ => "<7>",
        };
        writer.write_str(priority)?;
        self.0.format_event(ctx, writer, event)
    }
}

/// Parses `args` (program name first) and runs the command.
pub fn main(args: impl IntoIterator<Item = OsString>) -> ExitCode {
    let cli = Cli::parse_from(args);
    init_logging(cli.log_format);
    if let Some(name) = cli.command.process_name() {
        set_process_name(name);
    }
    let result = match &cli.command {
        Command::Sim(a) => cmd_sim(a),
        Command::Run(a) => crate::launcher::run(a, cli.log_format),
        Command::Plant(a) => asv_plant::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Controller(a) => asv_controller::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Recorder(a) => asv_recorder::daemon::run(a).map(|()| ExitCode::SUCCESS),
        Command::Bench(crate::bench::BenchCommand::Loop(a)) => {
            crate::bench::run_loop(a).map(|()| ExitCode::SUCCESS)
        }
        Command::Bench(crate::bench::BenchCommand::Pong { config }) => {
            crate::bench::pong(config).map(|()| ExitCode::SUCCESS)
        }
        Command::Log(c) => crate::log::run(c).map(|()| ExitCode::SUCCESS),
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

fn cmd_sim(a: &SimArgs) -> Result<ExitCode, DaemonError> {
    let cfg = a.config.load()?;
    let runs = if a.compare {
        sim::compare(&cfg)
    } else {
        vec![sim::simulate(&cfg)]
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
