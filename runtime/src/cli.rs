//! The arguments every process of the stack takes, so one flag means the same everywhere,
//! and the exit convention the launcher reads.

use std::path::PathBuf;

use protocol::config::{ConfigError, Overrides, Scenario};
use protocol::services::{exit_peer_lost, Clock, EXIT_FAILED, EXIT_FAULT, EXIT_FINISHED, EXIT_INTERRUPTED};

use crate::react::LoopEnd;

#[derive(Debug, Clone, clap::Args)]
pub struct StackArgs {
    /// Scenario file (TOML; see config/). A relative path is looked up in the current
    /// directory, then in the workspace the binary was built from
    #[arg(long, default_value = "config/paper-tc3.toml")]
    pub config: PathBuf,
    #[command(flatten)]
    pub overrides: Overrides,
    /// iceoryx2 domain (shared-memory prefix): stacks in different domains never see each other
    #[arg(long, default_value = "arm")]
    pub domain: String,
    /// stepped: reproducible lockstep, bit-identical to `sim`; realtime: wall-clock ticks
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    pub clock: Clock,
}

impl StackArgs {
    pub fn scenario(&self) -> Result<Scenario, ConfigError> {
        Scenario::load(&self.config, &self.overrides)
    }
}

/// Ends a process by the stack's convention: 0 when its run finished, 130 on
/// SIGINT/SIGTERM, 3–6 when a peer left without its end marker (the peer is named on
/// stderr and by the code), 7 when the plant stopped the run on a fault, 1 with the
/// error and its causes on stderr.
pub fn exit<E: std::fmt::Display>(process: &str, outcome: Result<LoopEnd, E>) -> ! {
    eprintln!("{process}: cpu {:.3} s", cpu_seconds());
    match outcome {
        Ok(LoopEnd::Finished) => std::process::exit(EXIT_FINISHED),
        Ok(LoopEnd::Interrupted) => std::process::exit(EXIT_INTERRUPTED),
        Ok(LoopEnd::Fault(_)) => std::process::exit(EXIT_FAULT),
        Ok(LoopEnd::PeerLost(lost)) => {
            eprintln!("{process}: stopping: {lost}");
            std::process::exit(exit_peer_lost(lost.peer))
        }
        Err(e) => {
            eprintln!("{process}: error: {e:#}");
            std::process::exit(EXIT_FAILED);
        }
    }
}

/// CPU time this process has used so far (all its threads, user and system), s: each
/// process says it at exit, so a benchmark can put the stack's cost beside the run's length.
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let u = unsafe {
        let mut u: libc::rusage = std::mem::zeroed();
        libc::getrusage(libc::RUSAGE_SELF, &mut u);
        u
    };
    let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    secs(u.ru_utime) + secs(u.ru_stime)
}

/// The command line of a process that takes only the stack's arguments.
#[derive(Debug, clap::Parser)]
#[command(version)]
struct ProcessArgs {
    #[command(flatten)]
    stack: StackArgs,
}

/// The whole `main` of a process that takes only the stack's arguments (the controller,
/// the gate): parses them (`--help` says `about`), loads the scenario, runs `body` and
/// exits by the stack's convention.
pub fn main<E>(
    process: &'static str,
    about: &'static str,
    body: impl FnOnce(&Scenario, &StackArgs) -> Result<LoopEnd, E>,
) -> !
where
    E: std::fmt::Display + From<ConfigError>,
{
    use clap::{CommandFactory, FromArgMatches};
    let matches = ProcessArgs::command().name(process).about(about).get_matches();
    let args = match ProcessArgs::from_arg_matches(&matches) {
        Ok(a) => a,
        Err(e) => e.exit(),
    };
    let outcome = args.stack.scenario().map_err(E::from).and_then(|scenario| body(&scenario, &args.stack));
    exit(process, outcome)
}
