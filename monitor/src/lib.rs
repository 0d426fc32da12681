//! Statistics of a run, computed from a stream of samples so the monitor process can use
//! them live and the in-process reference run uses the very same code.
//!
//! [`RunStats`] takes the per-tick controller values ([`RunStats::record_tick`]) and the
//! gate's events ([`RunStats::record_event`]) in any interleaving that keeps each stream
//! in tick order, and [`RunStats::summary`] gives the [`Summary`] both write as JSON.

pub mod cause;
pub mod join;
pub mod manifest;
pub mod moves;
pub mod process;
pub mod records;
pub mod recover;
pub mod report;
pub mod silence;
pub mod state;
pub mod status;
pub mod summary;
pub mod traffic;

pub use summary::{RunStats, Summary};
