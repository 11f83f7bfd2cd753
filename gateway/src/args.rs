//! Options of `asv-gateway` / `asv gateway`.

use std::net::SocketAddr;

use asv_shared::Config;
use asv_shared::cli::{ConfigArgs, LogFormat};

use crate::GatewayError;

/// Options of `asv-gateway` (also `asv gateway`).
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "asv-gateway",
    version,
    about = "The ASV network face: HTTP API, Prometheus metrics and the Foxglove live view"
)]
pub struct GatewayArgs {
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Log format on stderr
    #[arg(long, value_enum, default_value_t = LogFormat::Human)]
    pub log_format: LogFormat,
    /// HTTP API address host:port (overrides gateway.listen; port 0 picks a free port)
    #[arg(long, value_name = "ADDR")]
    pub gateway_listen: Option<String>,
    /// Foxglove WebSocket address host:port (overrides gateway.foxglove_listen)
    #[arg(long, value_name = "ADDR")]
    pub foxglove_listen: Option<String>,
}

/// The two addresses to listen on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Addresses {
    pub http: SocketAddr,
    pub foxglove: SocketAddr,
}

fn parse_addr(option: &'static str, value: &str) -> Result<SocketAddr, GatewayError> {
    value.parse().map_err(|_| GatewayError::Address {
        option,
        value: value.to_owned(),
    })
}

impl GatewayArgs {
    /// The addresses: the options, else the config.
    pub fn addresses(&self, cfg: &Config) -> Result<Addresses, GatewayError> {
        let http = self
            .gateway_listen
            .as_deref()
            .unwrap_or(&cfg.gateway.listen);
        let foxglove = self
            .foxglove_listen
            .as_deref()
            .unwrap_or(&cfg.gateway.foxglove_listen);
        Ok(Addresses {
            http: parse_addr("--gateway-listen", http)?,
            foxglove: parse_addr("--foxglove-listen", foxglove)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[test]
    fn options_override_the_config() {
        let cfg = Config::default();
        let a = GatewayArgs::parse_from(["asv-gateway", "--gateway-listen", "127.0.0.1:0"]);
        let addrs = a.addresses(&cfg).expect("valid");
        assert_eq!(addrs.http, "127.0.0.1:0".parse().expect("addr"));
        assert_eq!(addrs.foxglove, "127.0.0.1:8765".parse().expect("addr"));
        let bad = GatewayArgs::parse_from(["asv-gateway", "--foxglove-listen", "localhost"]);
        assert!(matches!(
            bad.addresses(&cfg),
            Err(GatewayError::Address {
                option: "--foxglove-listen",
                ..
            })
        ));
    }
}
