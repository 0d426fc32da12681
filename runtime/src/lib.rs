//! The stack's runtime: what the four processes (and a Rust plant driver) share between
//! the contract in `protocol` and their own step.
//!
//! - [`Stack`]: a process's node in a domain, and its services opened with the stack's QoS;
//! - [`Writer`] and [`Reader`]: typed ports. A writer stamps `seq` and `publish_ns`, sends
//!   and notifies in one call; a reader drains and checks `seq` ([`SeqCheck`]);
//! - [`peers`]: the start-up wait by process name and the liveness watch of peers;
//! - [`react`]: the one loop idiom of the reacting processes;
//! - [`cli`]: the arguments every process takes and the exit convention;
//! - [`hangup`]: SIGHUP (a closed terminal) taken as SIGTERM;
//! - [`files`]: small files another process writes, read without trusting them;
//! - [`registry`]: the runs a user has started on this machine (what `arm top` lists);
//! - [`say!`]: a line on stderr in one write, never mixed with another process's.

pub mod cli;
pub mod files;
pub mod flags;
pub mod hangup;
pub mod peers;
pub mod registry;
pub mod say;
pub mod sched;
pub mod steal;
mod notify;
mod ports;
mod react;
mod stack;

pub use notify::Notify;
pub use ports::{Reader, ReaderCounts, SeqCheck, SeqVerdict, Writer};
pub use react::{each_joint, react, say_joint_stops, LoopEnd};
pub use stack::{domain_config, domain_config_file, iceoryx2_dir, remove_domain_files, Stack, StackError};

pub use iceoryx2_bb_posix::signal::SignalHandler;

/// True once SIGINT, SIGTERM (or SIGHUP, see [`hangup`]) has arrived (iceoryx2's handler, installed by the first wait).
/// Once it has, a terminal that hung up is no longer this process's stdout or stderr
/// ([`hangup::detach_hung_up_streams`]): the stop's own lines cannot panic on it.
pub fn termination_requested() -> bool {
    let requested = SignalHandler::termination_requested();
    if requested {
        hangup::detach_hung_up_streams();
    }
    requested
}
