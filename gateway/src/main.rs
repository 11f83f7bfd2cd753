use std::process::ExitCode;

use asv_gateway::args::GatewayArgs;
use clap::Parser;

fn main() -> ExitCode {
    let args = GatewayArgs::parse();
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
    asv_shared::daemon::set_process_name("asv-gateway");
    match asv_gateway::run::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
