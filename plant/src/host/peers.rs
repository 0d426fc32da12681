//! What the host asks of the stack: the [`Link`] it talks through (iceoryx2 in
//! [`crate::link`], an in-memory one in the tests), what a wait for a peer returns
//! ([`Wake`]), and the host's errors.

use std::sync::Arc;
use std::time::Duration;

use protocol::messages::{FaultKind, GateActuation, PlantFault, PlantState};
use runtime::peers::Lost;
use runtime::{LoopEnd, StackError};

use crate::driver::DriverError;

/// Why the host failed.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// A port of the stack failed.
    #[error(transparent)]
    Stack(#[from] StackError),
    /// The driver failed.
    #[error("{driver}: {source}")]
    Driver { driver: String, source: DriverError },
    /// The peers did not all come before tick 0.
    #[error("after waiting {waited_s:.1} s (--wait-readers-s) for the stack, still missing: {missing}")]
    PeersMissing { waited_s: f64, missing: String },
    /// The gate did not finish a tick in time (stepped clock).
    #[error("the gate did not finish tick {tick} within {timeout_s} s (--step-timeout-s)")]
    TickTimeout { tick: u64, timeout_s: f64 },
    /// The actuation receiver stopped.
    #[error("the actuation receiver failed: {0}")]
    Intake(String),
}

/// What a wait returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// What was waited for happened (the deadline came, the gate finished the tick).
    Ready,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// The bound passed first.
    TimedOut,
    /// A peer left without its end marker.
    Lost(Lost),
    /// A loop peer's process was seen stopped (SIGSTOP, a debugger) for
    /// [`STOPPED_FOR`] while the wait had lasted `for_ns`: the stepped clock's stall.
    Stalled { process: &'static str, for_ns: u64 },
}

/// How long a wait for the gate sees a loop peer's process stopped before it calls the
/// loop stalled. The stepped clock has no deadline, so progress cannot tell a slow gate
/// from a stopped one; the process's state can.
pub const STOPPED_FOR: Duration = Duration::from_millis(500);

impl Wake {
    /// How the run ends if a wait returned this: None to go on (ready) or on a timeout,
    /// which each wait treats in its own way.
    pub(super) fn end(self) -> Option<LoopEnd> {
        match self {
            Wake::Ready | Wake::TimedOut => None,
            Wake::Stalled { .. } => Some(LoopEnd::Fault(FaultKind::PeerStalled)),
            Wake::Interrupted => Some(LoopEnd::Interrupted),
            Wake::Lost(lost) => Some(LoopEnd::PeerLost(lost)),
        }
    }
}

/// Takes an actuation the moment it arrives, with its receipt time (CLOCK_MONOTONIC ns).
pub type Intake = Arc<dyn Fn(&GateActuation, u64) + Send + Sync>;

/// The host's view of the stack.
pub trait Link {
    /// Waits until the controller, the gate and the monitor have opened their ports, at
    /// most `bound`. `Ok(Wake::TimedOut)` comes with what is missing.
    fn wait_for_peers(&mut self, bound: Duration) -> Result<(Wake, Vec<String>), HostError>;
    /// Publishes a data sample of arm/plant/state and wakes its readers.
    fn publish(&mut self, state: PlantState) -> Result<(), HostError>;
    /// [`Link::publish`] without the wake-up: a host serving several joints publishes
    /// every joint's state of a tick, then wakes the controller once
    /// ([`Link::wake_readers`]).
    fn publish_quiet(&mut self, state: PlantState) -> Result<(), HostError> {
        self.publish(state)
    }
    /// Wakes the state's readers for what [`Link::publish_quiet`] sent.
    fn wake_readers(&mut self) -> Result<(), HostError> {
        Ok(())
    }
    /// Publishes the end-of-run marker.
    fn publish_end(&mut self, state: PlantState) -> Result<(), HostError>;
    /// Waits until the gate has decided the tick just published (`last_only`: only the
    /// last tick's notice counts), at most `timeout`.
    fn wait_tick_done(&mut self, last_only: bool, timeout: Duration) -> Result<Wake, HostError>;
    /// Stepped clock: hands over the actuations that arrived, oldest first.
    fn take_actuations(&mut self, take: &mut dyn FnMut(&GateActuation, u64)) -> Result<(), HostError>;
    /// Realtime clock: from now on, hands each actuation to `intake` as it arrives.
    fn start_intake(&mut self, intake: Intake) -> Result<(), HostError>;
    /// Stops the intake after a last drain, and drops it: the host takes its driver back.
    fn stop_intake(&mut self) -> Result<(), HostError>;
    /// Sleeps until CLOCK_MONOTONIC reaches `deadline_ns` (absolute, so ticks never drift).
    fn sleep_until(&mut self, deadline_ns: u64) -> Wake;
    /// CLOCK_MONOTONIC now, ns.
    fn now_ns(&self) -> u64;
    /// A peer that left without its end marker, if one did (cheap; called every tick).
    fn lost_peer(&mut self) -> Result<Option<Lost>, HostError>;
    /// Realtime: whether the gate finished a tick since the last call (the loop's
    /// progress; it must cost no wake-up).
    fn progress(&mut self) -> Result<bool, HostError>;
    /// The loop peer whose process is stopped (SIGSTOP), if one is: names a stall.
    fn stopped_peer(&self) -> Option<&'static str>;
    /// Whether `peer`'s process, once seen, no longer exists (asked directly, not from
    /// the watch's last look).
    fn peer_gone(&self, peer: &str) -> bool;
    /// Publishes the fault that stops the run.
    fn publish_fault(&mut self, fault: PlantFault) -> Result<(), HostError>;
    /// The last data sample published, if any.
    fn last_published(&self) -> Option<PlantState>;
    /// Publishes the driver's bus statistics (drivers with a bus only).
    fn publish_bus(&mut self, _bus: protocol::messages::PlantBus) -> Result<(), HostError> {
        Ok(())
    }
    /// Whether the gate runs on another host, its tick-done carried by a bridge (known
    /// once the peers are there).
    fn gate_beyond_bridge(&self) -> bool {
        false
    }
    /// The gate's process, once seen (None where the link cannot tell).
    fn gate_process(&self) -> Option<runtime::peers::Process> {
        None
    }
}
