//! The arguments every process of the stack takes, so one flag means the same everywhere.

use std::path::PathBuf;

use crate::config::{ConfigError, Overrides, Scenario};
use crate::services::Clock;

#[derive(Debug, Clone, clap::Args)]
pub struct StackArgs {
    /// Scenario file (TOML; see config/)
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

/// Exit status of a process stopped by SIGINT/SIGTERM (128 + SIGINT, the shell's convention).
pub const EXIT_INTERRUPTED: i32 = 130;

/// Ends a process: 0 when its run finished, [`EXIT_INTERRUPTED`] on SIGINT/SIGTERM, 1 with
/// the error (and its causes, for anyhow's alternate format) on stderr.
pub fn exit(process: &str, outcome: Result<crate::services::LoopEnd, impl std::fmt::Display>) -> ! {
    match outcome {
        Ok(crate::services::LoopEnd::Finished) => std::process::exit(0),
        Ok(crate::services::LoopEnd::Interrupted) => std::process::exit(EXIT_INTERRUPTED),
        Err(e) => {
            eprintln!("{process}: error: {e:#}");
            std::process::exit(1);
        }
    }
}
