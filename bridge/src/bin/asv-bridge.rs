use std::process::ExitCode;

use asv_bridge::args::BridgeArgs;
use clap::Parser;

fn main() -> ExitCode {
    let args = BridgeArgs::parse();
    args.log_format.init();
    asv_shared::daemon::set_process_name("asv-bridge");
    match asv_bridge::vessel::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
