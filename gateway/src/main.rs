use std::process::ExitCode;

use asv_gateway::args::GatewayArgs;
use clap::Parser;

fn main() -> ExitCode {
    let args = GatewayArgs::parse();
    // The Foxglove server logs every client it registers at info; the watchdog's handshake
    // probe is one every ping (connected clients are a gauge in /metrics instead).
    args.log_format.init_with("info,foxglove=warn");
    asv_shared::daemon::set_process_name("asv-gateway");
    match asv_gateway::run::run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::from(e.exit_code())
        }
    }
}
