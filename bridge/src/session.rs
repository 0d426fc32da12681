//! The Zenoh session of a bridge: explicit endpoints, no scouting, a short link lease.

use std::path::PathBuf;

/// How the bridge reaches the far one.
#[derive(Debug, Clone, clap::Args)]
pub struct LinkArgs {
    /// Zenoh endpoint to connect to, e.g. tcp/192.0.2.10:7447 (repeatable; the far
    /// bridge listens there)
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Zenoh mode: peer (bridges talk directly) or client (through a Zenoh router at
    /// --connect, e.g. one router for a lab of arms)
    #[arg(long, value_enum, default_value_t = Mode::Peer)]
    pub mode: Mode,
    /// Link lease, ms: a link that carries nothing (not even a keep-alive, sent every
    /// quarter lease) for this long is closed, and the far bridge is taken for lost.
    /// Zenoh's own default is 10 000 ms, far too slow for a control loop
    #[arg(long, value_name = "MS", default_value_t = 500, value_parser = clap::value_parser!(u64).range(100..=60_000))]
    pub lease_ms: u64,
    /// A Zenoh configuration file (JSON5) for everything else (TLS, routers, queues);
    /// the options above override its endpoints, mode and lease, and scouting stays off
    /// unless the file turns it on
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Mode {
    Peer,
    Client,
}

/// A parameter the session cannot be opened with: which one, and the rule.
#[derive(Debug, thiserror::Error)]
#[error("{parameter}: {rule}")]
pub struct ConfigError {
    pub parameter: String,
    pub rule: String,
}

fn bad(parameter: impl Into<String>, rule: impl std::fmt::Display) -> ConfigError {
    ConfigError { parameter: parameter.into(), rule: rule.to_string() }
}

/// Checks an endpoint: this build carries Zenoh's TCP transport only.
pub fn check_endpoint(option: &str, endpoint: &str) -> Result<(), ConfigError> {
    let rest = endpoint.strip_prefix("tcp/").ok_or_else(|| {
        bad(
            format!("{option} {endpoint}"),
            "must be a TCP endpoint, tcp/HOST:PORT (the bridge is built with Zenoh's TCP transport only)",
        )
    })?;
    let (host, port) =
        rest.rsplit_once(':').ok_or_else(|| bad(format!("{option} {endpoint}"), "needs a port: tcp/HOST:PORT"))?;
    if host.is_empty() || port.parse::<u16>().map_or(true, |p| p == 0) {
        return Err(bad(format!("{option} {endpoint}"), "needs a host and a port 1-65535: tcp/HOST:PORT"));
    }
    Ok(())
}

impl LinkArgs {
    /// The Zenoh configuration these options make.
    pub fn config(&self) -> Result<zenoh::Config, ConfigError> {
        if self.connect.is_empty() && self.listen.is_empty() {
            return Err(bad(
                "--connect / --listen",
                "give at least one endpoint (scouting is off: the far bridge is never guessed)",
            ));
        }
        if self.mode == Mode::Client && self.connect.is_empty() {
            return Err(bad("--mode client", "needs --connect (the router to go through)"));
        }
        for e in &self.connect {
            check_endpoint("--connect", e)?;
        }
        for e in &self.listen {
            check_endpoint("--listen", e)?;
        }
        let mut config = match &self.zenoh_config {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| bad(format!("--zenoh-config {}", p.display()), e))?,
            None => {
                let mut c = zenoh::Config::default();
                for key in ["scouting/multicast/enabled", "scouting/gossip/enabled"] {
                    c.insert_json5(key, "false").map_err(|e| bad(key, e))?;
                }
                c
            }
        };
        let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
        let mode = match self.mode {
            Mode::Peer => "\"peer\"",
            Mode::Client => "\"client\"",
        };
        let settings = [
            ("mode", mode.to_owned()),
            ("connect/endpoints", json(&self.connect)),
            ("listen/endpoints", json(&self.listen)),
            // Try for 100 ms, then keep trying in the background: the far host may start later.
            ("connect/timeout_ms", "100".to_owned()),
            ("connect/exit_on_failure", "false".to_owned()),
            (
                "connect/retry",
                r#"{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}"#.to_owned(),
            ),
            ("transport/link/tx/lease", self.lease_ms.to_string()),
            ("transport/link/tx/keep_alive", "4".to_owned()),
        ];
        for (key, value) in settings {
            config.insert_json5(key, &value).map_err(|e| bad(key, format!("{value}: {e}")))?;
        }
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(connect: &[&str], listen: &[&str]) -> LinkArgs {
        LinkArgs {
            connect: connect.iter().map(|s| s.to_string()).collect(),
            listen: listen.iter().map(|s| s.to_string()).collect(),
            mode: Mode::Peer,
            lease_ms: 500,
            zenoh_config: None,
        }
    }

    #[test]
    fn endpoints_are_checked_and_named() {
        assert!(check_endpoint("--connect", "tcp/10.0.0.1:7447").is_ok());
        assert!(check_endpoint("--listen", "tcp/[::1]:7447").is_ok());
        let e = check_endpoint("--connect", "udp/10.0.0.1:7447").unwrap_err();
        assert!(e.to_string().starts_with("--connect udp/10.0.0.1:7447: must be a TCP endpoint"), "{e}");
        assert!(check_endpoint("--connect", "tcp/host").is_err());
        assert!(check_endpoint("--connect", "tcp/host:0").is_err());
        assert!(args(&[], &[]).config().is_err(), "no endpoint at all");
    }

    #[test]
    fn the_config_has_no_scouting_and_the_lease_given() {
        let c = args(&["tcp/127.0.0.1:7447"], &[]).config().unwrap();
        let text = format!("{c}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["scouting"]["multicast"]["enabled"], false);
        assert_eq!(v["scouting"]["gossip"]["enabled"], false);
        assert_eq!(v["transport"]["link"]["tx"]["lease"], 500);
        assert_eq!(v["connect"]["endpoints"], serde_json::json!(["tcp/127.0.0.1:7447"]));
    }
}
