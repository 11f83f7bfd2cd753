//! Command-line options every process shares: which config, and the overrides on top of it.

use std::path::PathBuf;

use crate::config::{Config, ConfigError, LawKind};

/// How a process writes its log lines on stderr (`--log-format`): human-readable lines, or one
/// JSON object a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    #[default]
    Human,
    Json,
}

impl LogFormat {
    /// Installs the process's tracing subscriber: this format on stderr, the level from
    /// `RUST_LOG` (default `info`); human lines to the journal carry their priority instead of a
    /// time.
    pub fn init(self) {
        self.init_with("info");
    }

    /// [`LogFormat::init`] with `default` as the filter when `RUST_LOG` is unset.
    pub fn init_with(self, default: &str) {
        let filter = tracing_subscriber::EnvFilter::try_from_default_env()
            .unwrap_or_else(|_| default.into());
        let builder = tracing_subscriber::fmt()
            .with_env_filter(filter)
            .with_writer(std::io::stderr);
        match self {
            Self::Human if stderr_is_journal() => builder
                .event_format(JournalLine(
                    tracing_subscriber::fmt::format()
                        .without_time()
                        .with_ansi(false),
                ))
                .init(),
            Self::Human => builder.init(),
            Self::Json => builder.json().init(),
        }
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

/// `--config FILE` and the overrides `--controller`, `--duration`, `--rate`, `--instance`,
/// `--lockstep`.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ConfigArgs {
    /// Scenario TOML (default: the embedded paper scenario, configs/paper.toml)
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Control law: mp-stsmc, sm-mpc, stsmc, lmpc, cmpc or mp-stsmc-qp (overrides controller.law)
    #[arg(long, value_name = "NAME")]
    pub controller: Option<LawKind>,
    /// Run length in seconds (overrides duration_s)
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Control rate in Hz (overrides rates.control_hz; the physics step stays as configured)
    #[arg(long, value_name = "HZ")]
    pub rate: Option<f64>,
    /// IPC instance prefix (overrides runtime.instance)
    #[arg(long, value_name = "NAME")]
    pub instance: Option<String>,
    /// Lockstep: the plant waits for the command answering each state, topics are lossless
    /// (sets runtime.lockstep; every daemon of a run must agree)
    #[arg(long)]
    pub lockstep: bool,
}

impl ConfigArgs {
    /// Loads the config, applies the overrides and validates the result.
    pub fn load(&self) -> Result<Config, ConfigError> {
        let mut cfg = Config::load(self.config.as_deref())?;
        if let Some(law) = self.controller {
            cfg.controller.law = law;
        }
        if let Some(d) = self.duration {
            cfg.duration_s = d;
        }
        if let Some(r) = self.rate {
            cfg.rates.control_hz = r;
        }
        if let Some(i) = &self.instance {
            cfg.runtime.instance = i.clone();
        }
        cfg.runtime.lockstep |= self.lockstep;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The arguments that reproduce these options on another process's command line.
    pub fn to_args(&self) -> Vec<String> {
        let mut a = Vec::new();
        if let Some(c) = &self.config {
            a.extend(["--config".into(), c.display().to_string()]);
        }
        if let Some(l) = self.controller {
            a.extend(["--controller".into(), l.name().into()]);
        }
        if let Some(d) = self.duration {
            a.extend(["--duration".into(), d.to_string()]);
        }
        if let Some(r) = self.rate {
            a.extend(["--rate".into(), r.to_string()]);
        }
        if let Some(i) = &self.instance {
            a.extend(["--instance".into(), i.clone()]);
        }
        if self.lockstep {
            a.push("--lockstep".into());
        }
        a
    }
}
