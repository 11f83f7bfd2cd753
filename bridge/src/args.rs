//! Options of `asv-bridge` / `asv bridge` and `asv-shore` / `asv shore`.

use std::path::PathBuf;

use asv_shared::cli::{ConfigArgs, LogFormat};

/// Options of `asv-bridge` (also `asv bridge`).
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "asv-bridge",
    version,
    about = "The ASV shore link: telemetry and operator requests over Zenoh, never in the loop"
)]
pub struct BridgeArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Log format on stderr
    #[arg(long, value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; replaces shore.listen)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh endpoint to dial, e.g. tcp/10.0.0.1:7447 (repeatable; replaces shore.connect)
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// The vessel's name in the key space asv/NAME/... (overrides shore.instance)
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
}

/// Options of `asv-shore` (also `asv shore`).
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "asv-shore",
    version,
    about = "The shore station: watch a fleet of vessels and send them requests over Zenoh"
)]
pub struct ShoreArgs {
    /// Log format on stderr
    #[arg(long, value_enum, default_value_t = LogFormat::Human, global = true)]
    pub log_format: LogFormat,
    #[command(subcommand)]
    pub command: ShoreCommand,
}

/// Where the shore meets its vessels.
#[derive(Debug, Clone, clap::Args)]
pub struct Link {
    /// A vessel's (or router's) Zenoh endpoint, e.g. tcp/10.0.0.2:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A Zenoh endpoint to listen on for vessels that dial the shore (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
}

/// What the shore tool does.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ShoreCommand {
    /// A live fleet table: mode, law, position, heartbeat age, link quality
    Watch(WatchArgs),
    /// Send one operator request to one vessel
    Ctl(CtlArgs),
}

/// Options of `asv shore watch`.
#[derive(Debug, Clone, clap::Args)]
pub struct WatchArgs {
    #[command(flatten)]
    pub link: Link,
    /// Print one table after --window seconds and exit
    #[arg(long)]
    pub once: bool,
    /// Print the table as JSON (one object per redraw)
    #[arg(long)]
    pub json: bool,
    /// Seconds over which link quality is measured (and the wait of --once)
    #[arg(long, value_name = "S", default_value_t = 3.0)]
    pub window: f64,
    /// Stop after this many seconds (default: until SIGINT/SIGTERM)
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Record what arrives, one MCAP per vessel, into this directory
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
}

/// Options of `asv shore ctl`.
#[derive(Debug, Clone, clap::Args)]
pub struct CtlArgs {
    #[command(flatten)]
    pub link: Link,
    /// File holding the token (mode 0600); else ASV_SHORE_TOKEN
    #[arg(long, value_name = "FILE")]
    pub token_file: Option<PathBuf>,
    /// Longest wait for the vessel's answer (s)
    #[arg(long, value_name = "S", default_value_t = 10.0)]
    pub timeout: f64,
    /// The vessel (its shore.instance)
    pub vessel: String,
    /// The request: estop | auto | hold | law NAME | paper | station X Y PSI | gains KEY=V...
    #[arg(required = true, num_args = 1.., allow_hyphen_values = true)]
    pub request: Vec<String>,
}
