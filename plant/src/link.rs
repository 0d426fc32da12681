//! The plant host's ports on the stack, over iceoryx2.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::prelude::*;
use protocol::messages::{monotonic_ns, GateActuation, PlantFault, PlantState, Sample};
use protocol::services::{
    Clock, EVENT_LAST_TICK_DONE, EVENT_TICK_DONE, GATE_TICK_DONE, LOOP_READER_BUFFER, NODE_CONTROLLER, NODE_GATE,
    NODE_PLANT,
};
use runtime::peers::{Lost, StartupCheck, Watch, WATCH_EVERY};
use runtime::{termination_requested, Reader, Stack, StackError, Writer};

use crate::host::{HostError, Intake, Link, Wake, STOPPED_FOR};
use crate::intake::{JointIntake, LOOP_PEERS};

/// How long one blocking wait lasts before the host looks at signals and peers again.
pub(crate) const WAIT_SLICE: Duration = Duration::from_millis(20);

/// The plant's ports: the state writer, the gate's tick-done listener, and the actuation
/// reader (stepped: read by the tick loop; realtime: by a receiving thread).
pub struct StackLink {
    stack: Stack,
    state: Writer<PlantState>,
    fault: Writer<PlantFault>,
    tick_done: Listener<ipc::Service>,
    actuations: Option<Reader<GateActuation>>,
    /// Realtime: the actuation intake (its thread started by `start_intake`, or given a
    /// share of a thread serving several joints, [`StackLink::with_intake`]).
    intake: Option<JointIntake>,
    watch: Watch,
    restart_controller: bool,
    /// Opened before tick 0 (opening ports mid-run would hold a tick up), used only by
    /// drivers with a bus.
    bus: Writer<protocol::messages::PlantBus>,
    last: Option<PlantState>,
    /// Realtime: how long before each deadline the sleep ends and a busy-wait takes over, ns.
    spin_ns: u64,
}

impl StackLink {
    /// Joins `domain` as the plant. `restart_controller`: a lost controller may be
    /// replaced (realtime), so after its loss it is watched again only once the gate
    /// resumes the loop.
    pub fn open(domain: &str, clock: Clock, restart_controller: bool) -> Result<Self, StackError> {
        let stack = Stack::join(domain, NODE_PLANT, clock)?;
        if clock == Clock::Realtime {
            // A SCHED_OTHER thread's timed sleeps end up to its timer slack late (50 µs by
            // default); SCHED_FIFO ones have none. 1 ns makes the two the same.
            // SAFETY: PR_SET_TIMERSLACK takes one integer argument and touches no memory.
            unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
        }
        let state = stack.writer::<PlantState>()?;
        let fault = stack.writer::<PlantFault>()?;
        let stack_bus = stack.writer::<protocol::messages::PlantBus>()?;
        let tick_done = stack.listener(GATE_TICK_DONE)?;
        // Stepped: the tick loop drains actuations itself, after the gate's tick-done, so
        // the run is deterministic.
        let actuations = match clock {
            Clock::Stepped => Some(stack.reader::<GateActuation>(LOOP_READER_BUFFER)?),
            Clock::Realtime => None,
        };
        Ok(Self {
            stack,
            state,
            fault,
            tick_done,
            actuations,
            intake: None,
            watch: Watch::new(&LOOP_PEERS, WATCH_EVERY),
            restart_controller,
            bus: stack_bus,
            last: None,
            spin_ns: 0,
        })
    }

    /// Ends each realtime sleep `spin_ns` before its deadline and busy-waits the rest, so
    /// the tick starts at the deadline however late the timer's wake-up is, up to `spin_ns`.
    pub fn spinning(mut self, spin_ns: u64) -> Self {
        self.spin_ns = spin_ns;
        self
    }

    /// Realtime: this joint's share of an intake thread that serves several joints
    /// ([`crate::intake::start`]); `start_intake` then starts no thread of its own.
    pub fn with_intake(mut self, intake: JointIntake) -> Self {
        self.intake = Some(intake);
        self
    }

    fn lost(&mut self) -> Result<Option<Lost>, HostError> {
        Ok(self.watch.check(&self.stack)?)
    }
}

impl Link for StackLink {
    fn wait_for_peers(&mut self, bound: Duration) -> Result<(Wake, Vec<String>), HostError> {
        let start = Instant::now();
        let check = StartupCheck::open(&self.stack)?;
        // Each check reads every node's and port's record: polled at a slice that grows
        // from 2 to 25 ms, so a plant already at its realtime priority does not starve the
        // peers it waits for while they start (a bus host waits for several stacks at once).
        let mut slice = Duration::from_millis(2);
        loop {
            let (missing, nodes) = check.missing(&self.stack)?;
            if missing.is_empty() {
                self.watch.learn(&nodes);
                return Ok((Wake::Ready, missing));
            }
            if start.elapsed() >= bound {
                return Ok((Wake::TimedOut, missing));
            }
            // Also installs iceoryx2's SIGINT/SIGTERM handler.
            if self.stack.node.wait(slice).is_err() {
                return Ok((Wake::Interrupted, Vec::new()));
            }
            slice = (slice * 2).min(Duration::from_millis(25));
        }
    }

    fn publish(&mut self, state: PlantState) -> Result<(), HostError> {
        self.state.send(state)?;
        self.last = Some(state);
        Ok(())
    }

    fn publish_quiet(&mut self, state: PlantState) -> Result<(), HostError> {
        self.state.send_unannounced(state)?;
        self.last = Some(state);
        Ok(())
    }

    fn wake_readers(&mut self) -> Result<(), HostError> {
        Ok(self.state.wake_readers()?)
    }

    fn last_published(&self) -> Option<PlantState> {
        self.last
    }

    fn publish_end(&mut self, state: PlantState) -> Result<(), HostError> {
        Ok(self.state.send_end(state)?)
    }

    fn wait_tick_done(&mut self, last_only: bool, timeout: Duration) -> Result<Wake, HostError> {
        let started = Instant::now();
        let deadline = started + timeout;
        // A loop peer seen stopped, and since when: a slow gate is waited for, a stopped
        // one is a stall.
        let mut stopped: Option<(&'static str, Instant)> = None;
        loop {
            let mut done = false;
            self.tick_done
                .timed_wait(
                    |e| done |= e.id == EVENT_LAST_TICK_DONE || (!last_only && e.id == EVENT_TICK_DONE),
                    WAIT_SLICE,
                )
                .or_else(interrupted_is_a_wake)
                .map_err(StackError::on_with(|| format!("waiting on {GATE_TICK_DONE}")))?;
            // A stop request is looked at on every wake, a tick done or not: in the stepped
            // clock the gate finishes every tick, and a stop must not wait for the run's end.
            if termination_requested() {
                return Ok(Wake::Interrupted);
            }
            if done {
                return Ok(Wake::Ready);
            }
            if self.stack.node.wait(Duration::ZERO).is_err() {
                return Ok(Wake::Interrupted);
            }
            if let Some(lost) = self.lost()? {
                return Ok(Wake::Lost(lost));
            }
            if let Some(lost) = self.intake.as_ref().and_then(JointIntake::take_lost) {
                return Ok(Wake::Lost(lost));
            }
            let now = Instant::now();
            stopped = match (self.stopped_peer(), stopped) {
                (Some(p), Some((q, since))) if p == q => Some((p, since)),
                (Some(p), _) => Some((p, now)),
                (None, _) => None,
            };
            if let Some((process, _)) = stopped.filter(|(_, since)| now - *since >= STOPPED_FOR) {
                return Ok(Wake::Stalled { process, for_ns: (now - started).as_nanos() as u64 });
            }
            if now >= deadline {
                return Ok(Wake::TimedOut);
            }
        }
    }

    fn take_actuations(&mut self, take: &mut dyn FnMut(&GateActuation, u64)) -> Result<(), HostError> {
        if let Some(reader) = &mut self.actuations {
            while let Some(a) = reader.take()? {
                if !a.is_end() {
                    take(&a, monotonic_ns());
                }
            }
        }
        Ok(())
    }

    fn start_intake(&mut self, intake: Intake) -> Result<(), HostError> {
        if self.intake.is_none() {
            let joint = [(self.stack.domain.clone(), self.restart_controller)];
            self.intake = crate::intake::start(&joint, self.stack.clock).map_err(|(_, e)| e)?.pop();
        }
        let Some(joint) = &self.intake else {
            return Err(HostError::Intake("the intake thread served no joint".into()));
        };
        joint.begin(intake);
        Ok(())
    }

    fn stop_intake(&mut self) -> Result<(), HostError> {
        match self.intake.take() {
            Some(t) => t.finish(),
            None => Ok(()),
        }
    }

    fn sleep_until(&mut self, deadline_ns: u64) -> Wake {
        let wake_ns = deadline_ns.saturating_sub(self.spin_ns);
        let ts = libc::timespec { tv_sec: (wake_ns / 1_000_000_000) as _, tv_nsec: (wake_ns % 1_000_000_000) as _ };
        loop {
            if termination_requested() {
                return Wake::Interrupted;
            }
            // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
            let rc =
                unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
            if rc == 0 {
                while self.spin_ns > 0 && monotonic_ns() < deadline_ns {
                    std::hint::spin_loop();
                }
                return Wake::Ready;
            }
            // EINTR: a signal; SIGINT/SIGTERM show up as the flag, anything else sleeps on.
        }
    }

    fn now_ns(&self) -> u64 {
        monotonic_ns()
    }

    fn lost_peer(&mut self) -> Result<Option<Lost>, HostError> {
        Ok(self.intake.as_ref().and_then(JointIntake::take_lost))
    }

    fn progress(&mut self) -> Result<bool, HostError> {
        let mut seen = false;
        self.tick_done
            .try_wait(|e| seen |= e.id == EVENT_TICK_DONE || e.id == EVENT_LAST_TICK_DONE)
            .or_else(interrupted_is_a_wake)
            .map_err(StackError::on_with(|| format!("reading {GATE_TICK_DONE}")))?;
        Ok(seen)
    }

    fn gate_beyond_bridge(&self) -> bool {
        self.watch.beyond_bridge(NODE_GATE)
    }

    fn gate_process(&self) -> Option<runtime::peers::Process> {
        self.watch.process(NODE_GATE)
    }

    fn stopped_peer(&self) -> Option<&'static str> {
        LOOP_PEERS.into_iter().find(|p| self.watch.process(p).is_some_and(|p| p.stopped()))
    }

    fn peer_gone(&self, peer: &str) -> bool {
        // Realtime: the intake's watch follows a restarted controller; this one does not.
        let process = match (&self.intake, peer) {
            (Some(intake), NODE_CONTROLLER) => intake.controller(),
            _ => self.watch.process(peer),
        };
        process.is_some_and(|p| !p.alive())
    }

    fn publish_fault(&mut self, fault: PlantFault) -> Result<(), HostError> {
        self.fault.send(fault)?;
        Ok(())
    }

    fn publish_bus(&mut self, bus: protocol::messages::PlantBus) -> Result<(), HostError> {
        self.bus.send(bus)?;
        Ok(())
    }
}

/// A wait that a signal cut short (EINTR: SIGCONT after SIGSTOP, SIGCHLD, …) is a wake
/// like any other: the caller looks at its flags and goes on. Only SIGINT/SIGTERM stop.
fn interrupted_is_a_wake(e: ListenerWaitError) -> Result<u64, ListenerWaitError> {
    match e {
        ListenerWaitError::InterruptSignal => Ok(0),
        other => Err(other),
    }
}
