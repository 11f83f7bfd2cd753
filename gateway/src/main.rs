use std::process::ExitCode;

use asv_gateway::args::GatewayArgs;
use clap::Parser;

fn main() -> ExitCode {
    let args = GatewayArgs::parse();
    args.log_format.init();
    asv_shared::daemon::set_process_name("asv-gateway");
    match asv_gateway::run::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
