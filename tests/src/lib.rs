//! The integration harness: builds the release binaries once a run, launches a stack through
//! `launch.sh` in a unique iceoryx2 domain, waits with a bound, and returns exit status,
//! output and the parsed summary.
//!
//! Set `ARM_PLANT_CMD` to a plant driver's command line to run the stack tests against
//! it instead of the built-in plant (it receives the plant's arguments). The checks of
//! the simulated arm itself (bit-identity with `sim`) always use the built-in plant.

pub mod anchors;
pub mod closing;
pub mod domain;
pub mod machine;
pub mod net;
pub mod programs;
pub mod records;
pub mod spawned;
pub mod stack;
pub mod tmux;

use std::path::{Path, PathBuf};

pub use anchors::*;
pub use closing::*;
pub use domain::*;
pub use programs::*;
pub use records::*;
pub use spawned::*;
pub use stack::*;

pub use monitor::Summary;

pub type Result<T> = std::result::Result<T, String>;

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_default()
}

