//! Who else is in the stack: the start-up wait by process name, and the liveness watch.
//!
//! iceoryx2 keeps a node per process: `Node::list` reports it `Alive`, `Dead` (its
//! process died: its file lock is gone) or not at all (it left cleanly). Every port
//! records the node that created it, so the start-up wait can ask for "the controller's
//! reader of arm/plant/state", which an outside reader cannot satisfy.

//!
//! - [`nodes`]: the node table;
//! - [`startup`]: the start-up wait;
//! - [`watch`]: the liveness watch and a lost peer;
//! - [`process`]: a process read from /proc.

pub mod nodes;
pub mod process;
pub mod startup;
pub mod watch;

pub use nodes::NodeTable;
pub use process::{proc_stat, process_exists, ProcStat, Process};
pub use startup::StartupCheck;
pub use watch::{Lost, Watch, LIST_EVERY, WATCH_EVERY};

/// How a peer's node stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerState {
    Alive,
    /// Its process died without cleaning up (kill -9, a crash).
    Dead,
    /// No node of that name: not started yet, or left.
    Absent,
}

#[cfg(test)]
mod tests;
