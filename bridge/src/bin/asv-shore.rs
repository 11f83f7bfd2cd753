use std::process::ExitCode;

use asv_bridge::args::ShoreArgs;
use clap::Parser;

fn main() -> ExitCode {
    let args = ShoreArgs::parse();
    args.log_format.init();
    match asv_bridge::shore::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
