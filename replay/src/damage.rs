//! Damaged records on purpose: one byte of `run.mcap` changed, or the file cut short, and
//! what [`Recorded::read`] makes of it. The test of the reader and `examples/byte_flips.rs`
//! (the same trials on any run's records) share it.

use std::path::Path;

use crate::records::Recorded;

/// One way of damaging a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Damage {
    /// The byte at `at` xor `mask` (mask ≠ 0).
    Flip { at: usize, mask: u8 },
    /// The first `len` bytes only.
    Truncate { len: usize },
}

impl Damage {
    pub fn apply(self, bytes: &[u8]) -> Vec<u8> {
        match self {
            Damage::Flip { at, mask } => {
                let mut b = bytes.to_vec();
                b[at] ^= mask;
                b
            }
            Damage::Truncate { len } => bytes[..len].to_vec(),
        }
    }
}

/// What reading the damaged copy gave.
#[derive(Debug)]
pub enum Read {
    /// Refused, with the reader's words.
    Refused(String),
    /// Read as if whole: what the original read as (`same`: the same samples), which for a
    /// changed file is a damage the reader missed.
    Whole { same: bool },
}

/// Writes `bytes` damaged by `damage` as `run.mcap` into `dir` and reads it back.
pub fn trial(original: &Recorded, bytes: &[u8], damage: Damage, dir: &Path) -> Result<Read, std::io::Error> {
    std::fs::write(dir.join(monitor::records::RUN_MCAP), damage.apply(bytes))?;
    Ok(match Recorded::read(dir) {
        Err(e) => Read::Refused(e.to_string()),
        Ok(r) => Read::Whole {
            same: r.states == original.states && r.commands == original.commands && r.actuations == original.actuations,
        },
    })
}
