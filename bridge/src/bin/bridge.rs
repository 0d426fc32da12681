//! `bridge`: one host's part of a stack joined to the other host's over Zenoh.

use clap::Parser;

#[derive(Debug, Parser)]
#[command(
    version,
    about = "Joins this host's iceoryx2 domain to the far host's over Zenoh: the split loop (--side plant on the \
             arm's host, --side controller on the controller's) or a remote monitor (--side publish beside the loop, \
             --side observe beside the monitor). Samples cross as their repr(C) bytes; a dead link or far bridge is \
             noticed within the lease and ends the run on a fault."
)]
struct Cli {
    #[command(flatten)]
    args: bridge::BridgeArgs,
}

fn main() {
    runtime::hangup::install();
    let cli = Cli::parse();
    // Zenoh's own messages: errors only, or what RUST_LOG asks for.
    zenoh::init_log_from_env_or("error");
    let code = match bridge::run(&cli.args) {
        Ok(code) => code,
        Err(e @ bridge::BridgeError::Config(_)) => {
            runtime::say!("bridge: {e}");
            2
        }
        Err(e) => {
            runtime::say!("bridge: {e}");
            protocol::services::EXIT_FAILED
        }
    };
    std::process::exit(code);
}
