//! The plant host: everything a plant process does for any [`Driver`], except touching
//! the world. Both clocks, the newest actuation, the telemetry fields of the state, the
//! last-tick flag and the end-of-run handshake, and the safe stop on every exit path.
//!
//! The host talks to the stack through a [`Link`] (iceoryx2 in [`crate::link`], an
//! in-memory one in the tests), so its duties are tested without processes.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use protocol::config::SafetyParams;
use protocol::messages::{
    fault_process_code, FaultKind, GateActuation, PlantFault, PlantState, FLAG_AWAITING_RESTART, FLAG_LAST_TICK,
    FLAG_RESUME,
};
use protocol::services::Clock;
use protocol::services::{NODE_CONTROLLER, NODE_GATE};
use protocol::Scenario;
use runtime::peers::Lost;
use runtime::{LoopEnd, StackError};

use crate::driver::{Driver, DriverError, FailureKind, StopReason};
use crate::health::{LoopHealth, Observation, Verdict};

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
    fn end(self) -> Option<LoopEnd> {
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
}

/// The host's bounds and tolerances (the plant's command-line options).
#[derive(Debug, Clone, Copy)]
pub struct HostOptions {
    pub clock: Clock,
    /// How long to wait for the peers before tick 0.
    pub wait_peers: Duration,
    /// Stepped: how long the gate may take for a tick; both: for the last tick's notice.
    pub step_timeout: Duration,
    /// Realtime: a tick later than this fraction of the period is a missed deadline.
    pub deadline_tolerance: f64,
    /// Realtime, when the gate is beyond a bridge (a split run): what the stall bound
    /// adds to `safety.stall_s` for the link (its jitter, its progress period).
    pub link_allowance: Duration,
    /// Realtime: the ticks' phase on CLOCK_MONOTONIC, ns (deadlines t with t mod h =
    /// phase); None: the first deadline one period after the start.
    pub tick_phase_ns: Option<u64>,
}

/// The first tick's deadline after a start at `now_ns`: one period on, or with a phase
/// the first instant at least a period on whose remainder modulo the period is `phase_ns`
/// (so stacks started apart keep the phases they were given).
pub fn first_deadline(now_ns: u64, period_ns: u64, phase_ns: Option<u64>) -> u64 {
    let earliest = now_ns + period_ns;
    let Some(phase) = phase_ns else { return earliest };
    let period = period_ns.max(1);
    let base = earliest - earliest % period + phase % period;
    if base >= earliest {
        base
    } else {
        base + period
    }
}

/// What the plant knows about the actuations it has taken.
#[derive(Debug, Default, Clone, Copy)]
struct Actuator {
    torque_nm: f64,
    received: u64,
    seq_applied: Option<u64>,
    /// (received at, answers state published at) of the newest actuation since the last state.
    fresh: Option<(u64, u64)>,
    /// Non-finite torques refused.
    rejected: u64,
    /// Torques clamped to `safety.torque_limit_nm`.
    clamped: u64,
    /// Actuations that arrived after a fault, or while waiting for a restarted controller
    /// before the gate's resume: never applied.
    ignored: u64,
}

/// The driver and what the host knows about the run, shared with the realtime intake.
struct Core<D: Driver> {
    driver: D,
    act: Actuator,
    failure: Option<DriverError>,
    torque_limit_nm: Option<f64>,
    /// Set on a fault: from then on no actuation reaches the driver.
    faulted: bool,
    /// Set while the plant waits at the safe action for a restarted controller: only the
    /// gate's resume ([`FLAG_RESUME`]) reaches the driver, and clears it.
    paused: bool,
    /// The driver was activated (tick 0 came): before it, no torque is ever written.
    activated: bool,
}

/// Makes a driver call, and once more if it failed with [`FailureKind::Retry`].
fn retry_once<D: Driver, T>(
    driver: &mut D,
    mut call: impl FnMut(&mut D) -> Result<T, DriverError>,
) -> Result<T, DriverError> {
    match call(driver) {
        Err(e) if e.kind == FailureKind::Retry => call(driver),
        other => other,
    }
}

impl<D: Driver> Core<D> {
    fn actuate(&mut self, a: &GateActuation, received_ns: u64) {
        if self.faulted || (self.paused && a.flags & FLAG_RESUME == 0) {
            self.act.ignored += 1;
            return;
        }
        // No NaN or infinite torque reaches the actuator, whoever sent it.
        if !a.u_nm.is_finite() {
            self.act.rejected += 1;
            return;
        }
        let u = match self.torque_limit_nm {
            Some(limit) if a.u_nm.abs() > limit => {
                self.act.clamped += 1;
                limit.copysign(a.u_nm)
            }
            _ => a.u_nm,
        };
        if let Err(e) = retry_once(&mut self.driver, |d| d.write(u)) {
            self.failure.get_or_insert(e);
            return;
        }
        self.paused = false;
        self.act.torque_nm = u;
        self.act.received += 1;
        self.act.seq_applied = Some(a.seq);
        self.act.fresh = Some((received_ns, a.state_publish_ns));
    }

    fn sample(
        &mut self,
        scenario: &Scenario,
        tick: u64,
        lateness_ns: u64,
        missed: u64,
        flags: u32,
    ) -> Result<PlantState, DriverError> {
        if let Some(e) = self.failure.take() {
            return Err(e);
        }
        let t_s = scenario.time_of_tick(tick);
        let x = retry_once(&mut self.driver, |d| d.read(t_s))?;
        let (received_ns, answers_ns) = self.act.fresh.take().unwrap_or((0, 0));
        let mut state = PlantState {
            tick,
            t_s,
            q_rad: x.q_rad,
            q_dot_rad_s: x.q_dot_rad_s,
            torque_applied_nm: self.act.torque_nm,
            actuations_received: self.act.received,
            actuation_seq_applied: self.act.seq_applied.unwrap_or(u64::MAX),
            actuation_received_ns: received_ns,
            actuation_answers_ns: answers_ns,
            lateness_ns,
            missed_deadlines: missed,
            flags,
            ..Default::default()
        };
        if let Some(interval) = self.driver.interval() {
            interval.record_into(&mut state);
        }
        Ok(state)
    }
}

/// A fault the host detected: the run stops at the safe action.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub kind: FaultKind,
    /// The process at fault; None for the plant's own joint or driver.
    pub process: Option<&'static str>,
    /// The tick at which it was detected.
    pub tick: u64,
    /// How long it had lasted when detected, ns.
    pub detected_after_ns: u64,
    /// In words, for stderr and the monitor.
    pub message: String,
}

impl Fault {
    /// The record of this fault on arm/plant/fault: detected at run time `t_s`, the
    /// torque `held` until the safe torque `safe_nm`.
    fn record(&self, t_s: f64, held: f64, safe_nm: f64, flags: u32) -> PlantFault {
        PlantFault {
            tick: self.tick,
            t_s,
            detected_after_ns: self.detected_after_ns,
            torque_held_nm: held,
            safe_torque_nm: safe_nm,
            kind: self.kind as u32,
            process: fault_process_code(self.process),
            flags,
            ..Default::default()
        }
    }
}

/// What a finished host run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct HostReport {
    pub end: LoopEnd,
    pub ticks_published: u64,
    pub actuations_received: u64,
    pub actuations_rejected: u64,
    pub actuations_clamped: u64,
    pub missed_deadlines: u64,
    pub fault: Option<Fault>,
    /// Controller restarts the loop resumed from.
    pub restarts: u64,
}

/// Runs `driver` through `scenario` on `link`, and stops it safely on every way out.
/// The driver is handed back with the report (tests look at it), unless the link kept
/// a reference to it (a link's bug, reported as an error).
pub fn run<D: Driver + 'static, L: Link>(
    scenario: &Scenario,
    driver: D,
    link: &mut L,
    options: HostOptions,
) -> (Result<HostReport, HostError>, Option<D>) {
    let name = driver.name();
    let core = Arc::new(Mutex::new(Core {
        driver,
        act: Actuator::default(),
        failure: None,
        torque_limit_nm: scenario.safety().torque_limit_nm,
        faulted: false,
        paused: false,
        activated: false,
    }));
    let result = run_loop(scenario, &core, link, options, &name);
    // The intake may still hold the core: stop it before taking the driver back.
    let stopped = link.stop_intake();
    // A device that stopped itself takes no more commands: straight to its safe stop.
    let may_write = lock(&core).activated
        && !matches!(&result, Err(HostError::Driver { source, .. }) if source.kind == FailureKind::Deactivate);
    let result = match result {
        Err(HostError::Driver { driver, source }) if link.last_published().is_some() => {
            let (act, bus) = {
                let c = lock(&core);
                (c.act, c.driver.bus_stats())
            };
            if let Some(b) = bus {
                let _ = link.publish_bus(b);
            }
            Ok(driver_fault(scenario, link, &act, &driver, &source))
        }
        other => other,
    };
    let reason = match &result {
        Ok(r) => match (&r.end, &r.fault) {
            (_, Some(f)) => StopReason::Fault(f.message.clone()),
            (LoopEnd::Finished, None) => StopReason::Finished,
            (LoopEnd::PeerLost(lost), None) => StopReason::PeerLost(lost.to_string()),
            (_, None) => StopReason::Interrupted,
        },
        Err(e) => StopReason::Failed(e.to_string()),
    };
    let safe_torque_nm = scenario.safety().safe_torque_nm;
    let core = match Arc::try_unwrap(core) {
        Ok(m) => m.into_inner().unwrap_or_else(|p| p.into_inner()),
        // A link that kept its intake after stop_intake: stop the actuator through the
        // shared core, and say so.
        Err(shared) => {
            let mut c = lock(&shared);
            if may_write {
                let _ = c.driver.write(safe_torque_nm);
            }
            c.driver.safe_stop(&reason);
            let e = HostError::Intake("the link kept the actuation intake after stopping it".into());
            return (Err(e), None);
        }
    };
    let mut driver = core.driver;
    // Every way out: the safe torque first (a failing driver may refuse it; its safe
    // stop still runs), then the driver's own safe stop.
    if may_write {
        let _ = driver.write(safe_torque_nm);
    }
    driver.safe_stop(&reason);
    let result = match (result, stopped) {
        (Ok(r), Ok(())) => Ok(r),
        (Err(e), _) | (Ok(_), Err(e)) => Err(e),
    };
    (result, Some(driver))
}

/// A driver that failed mid-run (a bus past its retry budget, a hardware error) is a
/// fault of the plant's own: the fault record and the end marker (with the last state)
/// go out so every peer ends and the monitor records why; the safe stop follows.
fn driver_fault<L: Link>(
    scenario: &Scenario,
    link: &mut L,
    act: &Actuator,
    driver: &str,
    e: &DriverError,
) -> HostReport {
    let last = link.last_published().unwrap_or_default();
    let safety = scenario.safety();
    let (kind, message) = if e.with_chain {
        (FaultKind::JointStopped, format!("stopped with its chain: {driver}: {e}"))
    } else {
        (FaultKind::DriverFailed, format!("the driver failed: {driver}: {e}"))
    };
    eprintln!(
        "plant: FAULT at tick {} (t = {:.3} s): {message}; the safe torque {} N·m and the driver's safe stop follow",
        last.tick, last.t_s, safety.safe_torque_nm
    );
    let fault = Fault { kind, process: None, tick: last.tick, detected_after_ns: 0, message };
    let record = fault.record(last.t_s, act.torque_nm, safety.safe_torque_nm, 0);
    if let Err(e) = link.publish_fault(record).and_then(|()| link.publish_end(last)) {
        eprintln!("plant: publishing the fault failed: {e}");
    }
    HostReport {
        end: LoopEnd::Fault(kind),
        ticks_published: last.tick + 1,
        actuations_received: act.received,
        actuations_rejected: act.rejected,
        actuations_clamped: act.clamped,
        missed_deadlines: last.missed_deadlines,
        fault: Some(fault),
        restarts: 0,
    }
}

fn lock<D: Driver>(core: &Mutex<Core<D>>) -> MutexGuard<'_, Core<D>> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

/// Which bound a stall passed: the realtime loop's progress bound, or a wait that saw a
/// peer's process stopped for [`STOPPED_FOR`] (the stepped clock, the last tick's wait).
#[derive(Debug, Clone, Copy)]
enum StallBound {
    /// No tick-done for `safety.stall_s` (s) after a state.
    Progress(f64),
    /// The process seen stopped for [`STOPPED_FOR`] while the plant waited for the gate.
    SeenStopped,
}

impl std::fmt::Display for StallBound {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StallBound::Progress(stall_s) => write!(f, "safety.stall_s = {stall_s} s"),
            StallBound::SeenStopped => {
                write!(f, "seen stopped for {} s while the plant waited for the gate", STOPPED_FOR.as_secs_f64())
            }
        }
    }
}

/// The fault a stalled loop makes: `process` is the one seen stopped, if any.
fn stall_fault(process: Option<&'static str>, tick: u64, for_ns: u64, bound: StallBound) -> Fault {
    let who = process.map_or("the controller or the gate".to_owned(), |p| format!("the {p} (its process is stopped)"));
    Fault {
        kind: FaultKind::PeerStalled,
        process: Some(process.unwrap_or("controller or gate")),
        tick,
        detected_after_ns: for_ns,
        message: format!("no progress from {who} for {:.1} ms ({bound})", for_ns as f64 / 1e6),
    }
}

/// The fault a lost peer makes.
fn lost_fault(lost: Lost, tick: u64) -> Fault {
    let kind = if lost.state == runtime::peers::PeerState::Dead { FaultKind::PeerDied } else { FaultKind::PeerLeft };
    Fault { kind, process: Some(lost.peer), tick, detected_after_ns: 0, message: lost.to_string() }
}

/// What a run has counted so far.
struct Tally {
    published: u64,
    missed: u64,
    restarts: u64,
}

/// The plant waits at the safe action for a restarted controller.
struct Recovery {
    lost: Lost,
    tick: u64,
    since_ns: u64,
    /// The tick from which the safe torque replaces the held one (`hold_s` after the loss).
    safe_from_tick: u64,
    safe_applied: bool,
}

/// What one tick of the loop tells the loop.
enum Next {
    Go,
    /// Leave the loop for the end of the run (the safe action, if faulted).
    Leave,
    /// The run is over now (interrupted, or the peers ended it).
    Return(HostReport),
}

/// One run of the loop: the scenario's constants, the driver's core, the stack's link, and
/// what the run has found so far.
struct Run<'a, D: Driver, L: Link> {
    scenario: &'a Scenario,
    core: &'a Arc<Mutex<Core<D>>>,
    link: &'a mut L,
    options: HostOptions,
    name: &'a str,
    safety: SafetyParams,
    h: f64,
    period_ns: u64,
    tolerance_ns: u64,
    hold_ticks: u64,
    /// Realtime: how long a dead controller may take to be replaced, ns (0: never).
    restart_ns: u64,
    start_ns: u64,
    tally: Tally,
    recovery: Option<Recovery>,
    health: LoopHealth,
    fault: Option<Fault>,
    stop_at_tick: u64,
}

fn run_loop<D: Driver + 'static, L: Link>(
    scenario: &Scenario,
    core: &Arc<Mutex<Core<D>>>,
    link: &mut L,
    options: HostOptions,
    name: &str,
) -> Result<HostReport, HostError> {
    let safety = *scenario.safety();
    let h = scenario.h_s();
    // Realtime: a dead controller may be replaced (`safety.restart_wait_s`).
    let restart_ns = if options.clock == Clock::Realtime { (safety.restart_wait_s * 1e9) as u64 } else { 0 };
    let mut run = Run {
        scenario,
        core,
        link,
        options,
        name,
        safety,
        h,
        period_ns: protocol::period_ns(h),
        tolerance_ns: (options.deadline_tolerance * h * 1e9) as u64,
        hold_ticks: (safety.hold_s / h).ceil() as u64,
        restart_ns,
        start_ns: 0,
        tally: Tally { published: 0, missed: 0, restarts: 0 },
        recovery: None,
        health: LoopHealth::new((safety.stall_s * 1e9) as u64, restart_ns > 0),
        fault: None,
        stop_at_tick: scenario.ticks(),
    };
    if let Some(end) = run.start()? {
        return Ok(end);
    }
    let n = scenario.ticks();
    // A bus driver's statistics go out about once a second (and before the end marker).
    let bus_every = ((1.0 / h).round() as u64).max(1);
    for k in 0..n {
        if k >= run.stop_at_tick {
            break;
        }
        if k > 0 && k % bus_every == 0 {
            run.publish_bus()?;
        }
        let last = if k + 1 == n { FLAG_LAST_TICK } else { 0 };
        let next = match options.clock {
            Clock::Realtime => run.realtime_tick(k, last)?,
            Clock::Stepped => run.stepped_tick(k, last)?,
        };
        match next {
            Next::Go => {}
            Next::Leave => break,
            Next::Return(report) => return Ok(report),
        }
    }
    run.finish()
}

impl<D: Driver + 'static, L: Link> Run<'_, D, L> {
    fn drive(&self) -> impl Fn(DriverError) -> HostError + '_ {
        |e| HostError::Driver { driver: self.name.to_owned(), source: e }
    }

    fn report(&mut self, end: LoopEnd) -> HostReport {
        report(end, &self.tally, self.core, self.fault.take())
    }

    /// The intake, the peer wait and the driver's activation: `Some` when the run ends
    /// before tick 0.
    fn start(&mut self) -> Result<Option<HostReport>, HostError> {
        // Realtime: each actuation reaches the driver the moment it arrives. Started before
        // the peer wait so its reader is connected when tick 0 goes out.
        if self.options.clock == Clock::Realtime {
            let shared = self.core.clone();
            self.link.start_intake(Arc::new(move |a: &GateActuation, at_ns: u64| lock(&shared).actuate(a, at_ns)))?;
        }
        // No sample may be lost to start-up order: every peer must be connected first.
        let (wake, missing) = self.link.wait_for_peers(self.options.wait_peers)?;
        if let Some(end) = wake.end() {
            return Ok(Some(self.report(end)));
        }
        if wake == Wake::TimedOut {
            return Err(HostError::PeersMissing {
                waited_s: self.options.wait_peers.as_secs_f64(),
                missing: missing.join("; "),
            });
        }
        // Across a link the gate's progress comes through the bridges: the bound covers it.
        if self.options.clock == Clock::Realtime && self.link.gate_beyond_bridge() {
            let bound = self.safety.stall_s + self.options.link_allowance.as_secs_f64();
            eprintln!(
                "plant: the gate is beyond a bridge: stall bound {:.0} ms (safety.stall_s {:.0} ms + {:.0} ms for the link, --link-stall-ms)",
                bound * 1e3,
                self.safety.stall_s * 1e3,
                self.options.link_allowance.as_secs_f64() * 1e3
            );
            self.health = LoopHealth::new((bound * 1e9) as u64, self.restart_ns > 0);
        }
        // Activate: only now, right before tick 0, may the actuator hold torque.
        let mut c = lock(self.core);
        c.driver.activate().map_err(self.drive())?;
        c.activated = true;
        drop(c);
        self.start_ns = first_deadline(self.link.now_ns(), self.period_ns, self.options.tick_phase_ns);
        Ok(None)
    }

    fn publish_bus(&mut self) -> Result<(), HostError> {
        let bus = lock(self.core).driver.bus_stats();
        if let Some(b) = bus {
            self.link.publish_bus(b)?;
        }
        Ok(())
    }

    /// A realtime tick: sleep to the deadline, judge the loop (or the wait for a restart),
    /// then sample, publish and advance.
    fn realtime_tick(&mut self, k: u64, last: u32) -> Result<Next, HostError> {
        let deadline = self.start_ns + k * self.period_ns;
        if let Some(end) = self.link.sleep_until(deadline).end() {
            return Ok(Next::Return(self.report(end)));
        }
        let now = self.link.now_ns();
        let lateness_ns = now.saturating_sub(deadline);
        if lateness_ns > self.tolerance_ns {
            self.tally.missed += 1;
        }
        if self.fault.is_none() {
            if self.recovery.is_some() {
                self.recovering(k, now)?;
            } else {
                self.judge(k, now, lateness_ns)?;
            }
        }
        // The driver is held from the read to the advance: an actuation that arrives
        // meanwhile is applied from the next interval on.
        let t = self.scenario.time_of_tick(k);
        let mut c = lock(self.core);
        let state = c.sample(self.scenario, k, lateness_ns, self.tally.missed, last).map_err(self.drive())?;
        self.link.publish(state)?;
        self.tally.published += 1;
        if self.recovery.is_none() {
            self.health.published(self.link.now_ns());
        }
        if self.fault.is_none() {
            if let Some(f) = out_of_limits(&state, &self.safety) {
                c.faulted = true;
                self.fault = Some(f);
                self.stop_at_tick = k + 1 + self.hold_ticks;
            }
        }
        retry_once(&mut c.driver, |d| d.advance(t, self.h)).map_err(self.drive())?;
        Ok(Next::Go)
    }

    /// Waiting at the safe action for a restarted controller: resumed, given up, or the
    /// safe torque once `hold_s` has passed (and the gate's loss ends it).
    fn recovering(&mut self, k: u64, now: u64) -> Result<(), HostError> {
        let Some(rec) = self.recovery.as_mut() else { return Ok(()) };
        let mut c = lock(self.core);
        if !c.paused {
            drop(c);
            self.tally.restarts += 1;
            eprintln!(
                "plant: the loop resumed at tick {k} with a restarted controller, {} ticks ({:.3} s) after the loss",
                k - rec.tick,
                (now - rec.since_ns) as f64 / 1e9
            );
            self.recovery = None;
            self.health.reset();
            let _ = self.link.progress()?;
            return Ok(());
        }
        if now.saturating_sub(rec.since_ns) > self.restart_ns {
            drop(c);
            self.fault = Some(Fault {
                message: format!(
                    "{}, and no restarted controller resumed the loop within {} s (safety.restart_wait_s)",
                    rec.lost, self.safety.restart_wait_s
                ),
                ..lost_fault(rec.lost, rec.tick)
            });
            // The safe torque is on already, or goes on now.
            self.stop_at_tick = k.max(rec.safe_from_tick);
        } else {
            if k >= rec.safe_from_tick && !rec.safe_applied {
                let name = self.name;
                c.driver
                    .write(self.safety.safe_torque_nm)
                    .map_err(|e| HostError::Driver { driver: name.to_owned(), source: e })?;
                c.act.torque_nm = self.safety.safe_torque_nm;
                rec.safe_applied = true;
            }
            drop(c);
            // The controller's own loss is known (and may come late from the watch, after
            // the stall check saw it): only the gate's matters now.
            if let Some(lost) = self.link.lost_peer()?.filter(|l| l.peer != NODE_CONTROLLER) {
                self.fault = Some(lost_fault(lost, k));
                self.stop_at_tick = k + self.hold_ticks;
            }
        }
        if self.fault.is_some() {
            lock(self.core).faulted = true;
        }
        Ok(())
    }

    /// The loop's health at this tick, carried out: go on, a fault, or the wait for a
    /// restarted controller.
    fn judge(&mut self, k: u64, now: u64, lateness_ns: u64) -> Result<(), HostError> {
        // Liveness without control traffic: the gate's tick-done, which costs no wake-up
        // here, is the loop's progress; silence on the actuation service is normal under
        // an event trigger and proves nothing.
        let seen =
            Observation { now_ns: now, lateness_ns, progress: self.link.progress()?, lost: self.link.lost_peer()? };
        let link = &*self.link;
        let gone = || [NODE_CONTROLLER, NODE_GATE].into_iter().find(|p| link.peer_gone(p));
        let verdict = self.health.observe(seen, gone, || link.stopped_peer());
        match verdict {
            Verdict::Go => {}
            Verdict::Stalled { process, for_ns } => {
                self.fault = Some(stall_fault(process, k, for_ns, StallBound::Progress(self.safety.stall_s)));
            }
            Verdict::Lost(lost) => self.fault = Some(lost_fault(lost, k)),
            Verdict::AwaitRestart(lost) => self.await_restart(lost, k, now)?,
        }
        if self.fault.is_some() {
            lock(self.core).faulted = true;
            self.stop_at_tick = k + self.hold_ticks;
        }
        Ok(())
    }

    /// Hold, then the safe torque, and wait for a restarted controller: the run goes on if
    /// the gate resumes it in time.
    fn await_restart(&mut self, lost: Lost, k: u64, now: u64) -> Result<(), HostError> {
        let mut c = lock(self.core);
        c.paused = true;
        let held = c.act.torque_nm;
        drop(c);
        let f = lost_fault(lost, k);
        let (t, safety) = (self.scenario.time_of_tick(k), &self.safety);
        eprintln!(
            "plant: FAULT at tick {k} (t = {t:.3} s): {}; holding {held:.3} N·m for {} s, then the \
             safe torque {} N·m, and waiting up to {} s (safety.restart_wait_s) for a restarted controller",
            f.message, safety.hold_s, safety.safe_torque_nm, safety.restart_wait_s
        );
        self.link.publish_fault(f.record(t, held, safety.safe_torque_nm, FLAG_AWAITING_RESTART))?;
        self.recovery =
            Some(Recovery { lost, tick: k, since_ns: now, safe_from_tick: k + self.hold_ticks, safe_applied: false });
        Ok(())
    }

    /// A stepped tick: sample and publish, wait for the gate's decision, apply what it
    /// sent, advance.
    fn stepped_tick(&mut self, k: u64, last: u32) -> Result<Next, HostError> {
        let state = lock(self.core).sample(self.scenario, k, 0, 0, last).map_err(self.drive())?;
        self.link.publish(state)?;
        self.tally.published += 1;
        if let Some(f) = out_of_limits(&state, &self.safety) {
            self.fault = Some(f);
            return Ok(Next::Leave);
        }
        // Tick k+1 starts only when the gate has decided tick k.
        match self.link.wait_tick_done(false, self.options.step_timeout)? {
            Wake::Ready => {}
            Wake::Lost(lost) => {
                self.fault = Some(lost_fault(lost, k));
                return Ok(Next::Leave);
            }
            Wake::Stalled { process, for_ns } => {
                self.fault = Some(stall_fault(Some(process), k, for_ns, StallBound::SeenStopped));
                return Ok(Next::Leave);
            }
            Wake::Interrupted => return Ok(Next::Return(report(LoopEnd::Interrupted, &self.tally, self.core, None))),
            Wake::TimedOut => {
                return Err(HostError::TickTimeout { tick: k, timeout_s: self.options.step_timeout.as_secs_f64() })
            }
        }
        let t = self.scenario.time_of_tick(k);
        let mut c = lock(self.core);
        self.link.take_actuations(&mut |a, at_ns| c.actuate(a, at_ns))?;
        if let Some(e) = c.failure.take() {
            return Err((self.drive())(e));
        }
        retry_once(&mut c.driver, |d| d.advance(t, self.h)).map_err(self.drive())?;
        Ok(Next::Go)
    }

    /// After the last tick: the safe action on a fault (or the last tick's confirmation),
    /// the bus report, and the end marker.
    fn finish(mut self) -> Result<HostReport, HostError> {
        if let (None, Some(rec)) = (&self.fault, &self.recovery) {
            self.fault = Some(Fault {
                message: format!("{}, and the run ended before a restarted controller resumed it", rec.lost),
                ..lost_fault(rec.lost, rec.tick)
            });
        }
        let n = self.scenario.ticks();
        if self.fault.is_some() {
            self.safe_action()?;
        } else if self.options.clock == Clock::Realtime && n > 0 {
            // Count the last tick's actuation too: wait (bounded) until the gate has decided it.
            match self.link.wait_tick_done(true, self.options.step_timeout)? {
                Wake::Lost(lost) => self.fault = Some(lost_fault(lost, n)),
                Wake::Stalled { process, for_ns } => {
                    self.fault = Some(stall_fault(Some(process), n, for_ns, StallBound::SeenStopped))
                }
                Wake::Interrupted => return Ok(report(LoopEnd::Interrupted, &self.tally, self.core, None)),
                Wake::TimedOut => eprintln!(
                    "plant: warning: the gate did not confirm the last tick within {} s",
                    self.options.step_timeout.as_secs_f64()
                ),
                Wake::Ready => {}
            }
            self.link.stop_intake()?;
        }
        self.publish_bus()?;
        // The end marker carries the final state and, as its seq, the number of data
        // samples sent.
        let end = lock(self.core).sample(self.scenario, self.tally.published, 0, self.tally.missed, 0);
        let end = end.map_err(self.drive())?;
        self.link.publish_end(end)?;
        let end = self.fault.as_ref().map_or(LoopEnd::Finished, |f| LoopEnd::Fault(f.kind));
        Ok(self.report(end))
    }

    /// The safe action: the last torque was held for `hold_s`; now the safe torque, the
    /// fault on its service, and the end marker, so every peer still alive ends.
    fn safe_action(&mut self) -> Result<(), HostError> {
        let Some(f) = &self.fault else { return Ok(()) };
        let safe = self.safety.safe_torque_nm;
        let mut c = lock(self.core);
        c.faulted = true;
        let held = c.act.torque_nm;
        c.driver.write(safe).map_err(|e| HostError::Driver { driver: self.name.to_owned(), source: e })?;
        c.act.torque_nm = safe;
        drop(c);
        let t = self.scenario.time_of_tick(f.tick);
        eprintln!(
            "plant: FAULT at tick {} (t = {t:.3} s): {}; held {held:.3} N·m for {} s, then the safe torque {safe} N·m",
            f.tick, f.message, self.safety.hold_s
        );
        self.link.publish_fault(f.record(t, held, safe, 0))?;
        Ok(())
    }
}

/// A state outside the scenario's joint limits (or not finite) is a fault of the plant's own.
fn out_of_limits(s: &PlantState, safety: &protocol::config::SafetyParams) -> Option<Fault> {
    let q_ok = s.q_rad.is_finite() && s.q_rad.abs() <= safety.q_limit_rad;
    let w_ok = s.q_dot_rad_s.is_finite() && s.q_dot_rad_s.abs() <= safety.q_dot_limit_rad_s;
    (!(q_ok && w_ok)).then(|| Fault {
        kind: FaultKind::StateOutOfLimits,
        process: None,
        tick: s.tick,
        detected_after_ns: 0,
        message: format!(
            "the joint is out of limits: q = {} rad (limit {}), q' = {} rad/s (limit {})",
            s.q_rad, safety.q_limit_rad, s.q_dot_rad_s, safety.q_dot_limit_rad_s
        ),
    })
}

fn report<D: Driver>(end: LoopEnd, tally: &Tally, core: &Mutex<Core<D>>, fault: Option<Fault>) -> HostReport {
    let act = lock(core).act;
    HostReport {
        end,
        ticks_published: tally.published,
        actuations_received: act.received,
        actuations_rejected: act.rejected,
        actuations_clamped: act.clamped,
        missed_deadlines: tally.missed,
        fault,
        restarts: tally.restarts,
    }
}

#[cfg(test)]
mod tests {
    //! The host's duties, with a fake joint and an in-memory stack: no processes.
    use super::*;
    use protocol::messages::FLAG_END;
    use runtime::peers::PeerState;

    /// What the fake joint was asked to do, in order.
    #[derive(Debug, Clone, PartialEq)]
    enum Call {
        Activate,
        Read,
        Write(f64),
        Advance(f64),
        SafeStop(StopReason),
    }

    /// A joint whose angle counts the intervals it advanced and whose velocity is the
    /// torque it holds, so every sample shows what the host did before it.
    struct FakeJoint {
        calls: Arc<Mutex<Vec<Call>>>,
        advances: u64,
        torque_nm: f64,
        fail_read_at: Option<u64>,
        /// The kind of the failure at `fail_read_at`, and how many reads in a row fail.
        fail_kind: FailureKind,
        fail_times: u32,
        /// rad per interval: small enough to stay inside the joint limits unless a test
        /// wants out.
        q_per_advance: f64,
    }

    impl Default for FakeJoint {
        fn default() -> Self {
            Self {
                calls: Arc::default(),
                advances: 0,
                torque_nm: 0.0,
                fail_read_at: None,
                fail_kind: FailureKind::Stop,
                fail_times: u32::MAX,
                q_per_advance: 0.125,
            }
        }
    }

    impl Driver for FakeJoint {
        fn name(&self) -> String {
            "fake joint".into()
        }
        fn activate(&mut self) -> Result<(), DriverError> {
            self.calls.lock().unwrap().push(Call::Activate);
            Ok(())
        }
        fn read(&mut self, _t_s: f64) -> Result<crate::driver::JointState, DriverError> {
            self.calls.lock().unwrap().push(Call::Read);
            if self.fail_read_at == Some(self.advances) && self.fail_times > 0 {
                self.fail_times -= 1;
                return Err(DriverError {
                    kind: self.fail_kind,
                    message: "encoder unplugged".into(),
                    with_chain: false,
                });
            }
            Ok(crate::driver::JointState {
                q_rad: self.q_per_advance * self.advances as f64,
                q_dot_rad_s: self.torque_nm,
            })
        }
        fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
            self.calls.lock().unwrap().push(Call::Write(torque_nm));
            self.torque_nm = torque_nm;
            Ok(())
        }
        fn advance(&mut self, t_s: f64, _h_s: f64) -> Result<(), DriverError> {
            self.calls.lock().unwrap().push(Call::Advance(t_s));
            self.advances += 1;
            Ok(())
        }
        fn safe_stop(&mut self, reason: &StopReason) {
            self.calls.lock().unwrap().push(Call::SafeStop(reason.clone()));
            self.torque_nm = 0.0;
        }
    }

    /// The stack in memory: a gate that fires on every third tick with u = 10 + tick,
    /// a virtual clock that wakes each tick `lateness_ns` late (one tick much later), and
    /// scripted faults.
    #[derive(Default)]
    struct FakeLink {
        states: Vec<PlantState>,
        end: Option<PlantState>,
        queued: Vec<GateActuation>,
        intake: Option<Intake>,
        now_ns: u64,
        lateness_ns: u64,
        very_late_tick: Option<u64>,
        peers_missing: bool,
        lose_gate_at: Option<u64>,
        interrupt_at: Option<u64>,
        ticks_slept: u64,
        events_sent: u64,
        /// From this tick on the gate answers nothing (a stalled loop).
        stall_from: Option<u64>,
        stopped: Option<&'static str>,
        faults: Vec<PlantFault>,
        /// The controller dies after this tick's state (and a new one answers from
        /// `controller_back_at` on, the gate's first event flagged as the resume).
        lose_controller_at: Option<u64>,
        controller_back_at: Option<u64>,
        /// An actuation without the resume flag at this tick (a stray sample in the gap).
        stray_at: Option<u64>,
    }

    impl FakeLink {
        fn controller_gone(&self, tick: u64) -> bool {
            self.lose_controller_at.is_some_and(|t| tick > t) && self.controller_back_at.is_none_or(|b| tick < b)
        }

        fn gate(&mut self, s: &PlantState) {
            if self.stall_from.is_some_and(|t| s.tick >= t) {
                return;
            }
            if self.stray_at == Some(s.tick) {
                self.queued.push(GateActuation { tick: s.tick, u_nm: -99.0, ..Default::default() });
            }
            if self.controller_gone(s.tick) {
                return;
            }
            let resume = if self.controller_back_at == Some(s.tick) { FLAG_RESUME } else { 0 };
            if s.tick.is_multiple_of(3) {
                let n = self.events_sent;
                self.events_sent += 1;
                self.queued.push(GateActuation {
                    seq: n,
                    tick: s.tick,
                    u_nm: 10.0 + s.tick as f64,
                    state_publish_ns: 1000 + s.tick,
                    flags: resume,
                    ..Default::default()
                });
            }
        }
    }

    impl Link for FakeLink {
        fn wait_for_peers(&mut self, _bound: Duration) -> Result<(Wake, Vec<String>), HostError> {
            if self.peers_missing {
                return Ok((Wake::TimedOut, vec!["gate: not running (no node named \"gate\")".into()]));
            }
            Ok((Wake::Ready, Vec::new()))
        }
        fn publish(&mut self, state: PlantState) -> Result<(), HostError> {
            self.states.push(state);
            self.gate(&state);
            Ok(())
        }
        fn publish_end(&mut self, state: PlantState) -> Result<(), HostError> {
            self.end = Some(PlantState { flags: state.flags | FLAG_END, ..state });
            Ok(())
        }
        fn wait_tick_done(&mut self, _last_only: bool, _timeout: Duration) -> Result<Wake, HostError> {
            let tick = self.states.last().map_or(0, |s| s.tick);
            if self.lose_gate_at == Some(tick) {
                return Ok(Wake::Lost(Lost::here("gate", PeerState::Dead)));
            }
            if let (Some(from), Some(process)) = (self.stall_from, self.stopped) {
                if tick >= from {
                    return Ok(Wake::Stalled { process, for_ns: STOPPED_FOR.as_nanos() as u64 });
                }
            }
            Ok(Wake::Ready)
        }
        fn take_actuations(&mut self, take: &mut dyn FnMut(&GateActuation, u64)) -> Result<(), HostError> {
            for a in self.queued.drain(..) {
                take(&a, 0);
            }
            Ok(())
        }
        fn start_intake(&mut self, intake: Intake) -> Result<(), HostError> {
            self.intake = Some(intake);
            Ok(())
        }
        fn stop_intake(&mut self) -> Result<(), HostError> {
            self.intake = None;
            Ok(())
        }
        fn sleep_until(&mut self, deadline_ns: u64) -> Wake {
            // What the gate sent since the last tick arrives while the plant sleeps.
            self.now_ns = deadline_ns.saturating_sub(500_000);
            if let Some(intake) = &self.intake {
                for a in self.queued.drain(..) {
                    intake(&a, self.now_ns);
                }
            }
            let k = self.ticks_slept;
            self.ticks_slept += 1;
            if self.interrupt_at == Some(k) {
                return Wake::Interrupted;
            }
            let late = if self.very_late_tick == Some(k) { 900_000 } else { self.lateness_ns };
            self.now_ns = deadline_ns + late;
            Wake::Ready
        }
        fn now_ns(&self) -> u64 {
            self.now_ns
        }
        fn lost_peer(&mut self) -> Result<Option<Lost>, HostError> {
            let tick = self.states.last().map_or(0, |s| s.tick);
            if self.lose_controller_at == Some(tick) {
                return Ok(Some(Lost::here(NODE_CONTROLLER, PeerState::Dead)));
            }
            Ok((self.lose_gate_at == Some(tick)).then_some(Lost::here("gate", PeerState::Absent)))
        }
        fn progress(&mut self) -> Result<bool, HostError> {
            // Called at the start of tick k: did the gate answer tick k - 1?
            let k = self.states.len() as u64;
            Ok(k > 0 && self.stall_from.is_none_or(|t| k - 1 < t) && !self.controller_gone(k - 1))
        }
        fn stopped_peer(&self) -> Option<&'static str> {
            self.stopped
        }
        fn peer_gone(&self, peer: &str) -> bool {
            peer == NODE_CONTROLLER && self.controller_gone(self.states.len() as u64)
        }
        fn publish_fault(&mut self, fault: PlantFault) -> Result<(), HostError> {
            self.faults.push(fault);
            Ok(())
        }
        fn last_published(&self) -> Option<PlantState> {
            self.states.last().copied()
        }
    }

    fn scenario(ticks: u32) -> Scenario {
        scenario_with(ticks, "")
    }

    /// The paper's scenario with `ticks` ticks and extra TOML (a `[safety]` section).
    fn scenario_with(ticks: u32, extra: &str) -> Scenario {
        let mut raw = protocol::RawScenario::from_toml(&format!("name = \"host test\"\n{extra}")).unwrap();
        raw.simulation.duration_s = ticks as f64 * 1e-3;
        raw.validate().unwrap()
    }

    fn options(clock: Clock) -> HostOptions {
        HostOptions {
            clock,
            wait_peers: Duration::from_secs(1),
            step_timeout: Duration::from_secs(1),
            link_allowance: Duration::ZERO,
            deadline_tolerance: 0.5,
            tick_phase_ns: None,
        }
    }

    fn run_fake(clock: Clock, link: &mut FakeLink, joint: FakeJoint) -> (Result<HostReport, HostError>, Vec<Call>) {
        run_scenario(&scenario(10), clock, link, joint)
    }

    fn run_scenario(
        s: &Scenario,
        clock: Clock,
        link: &mut FakeLink,
        joint: FakeJoint,
    ) -> (Result<HostReport, HostError>, Vec<Call>) {
        let calls = joint.calls.clone();
        let (result, driver) = run(s, joint, link, options(clock));
        assert!(driver.is_some(), "the host hands the driver back");
        let log = calls.lock().unwrap().clone();
        (result, log)
    }

    fn stops(log: &[Call]) -> Vec<StopReason> {
        log.iter()
            .filter_map(|c| match c {
                Call::SafeStop(r) => Some(r.clone()),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn stepped_applies_each_decision_within_its_tick() {
        let mut link = FakeLink::default();
        let (result, log) = run_fake(Clock::Stepped, &mut link, FakeJoint::default());
        let r = result.unwrap();
        assert_eq!(r.end, LoopEnd::Finished);
        assert_eq!((r.ticks_published, r.actuations_received), (10, 4));
        // Ticks rise, only the last carries the flag, and the torque that an event at
        // tick k sets is integrated over [k, k+1]: sample k+1 shows it (q' = torque).
        for (k, s) in link.states.iter().enumerate() {
            assert_eq!(s.tick, k as u64);
            assert_eq!(s.q_rad, 0.125 * k as f64, "sample k follows k advances");
            assert_eq!(s.flags & FLAG_LAST_TICK != 0, k == 9);
        }
        assert_eq!(link.states[1].q_dot_rad_s, 10.0);
        assert_eq!(link.states[4].torque_applied_nm, 13.0);
        assert_eq!(link.states[4].actuation_seq_applied, 1);
        assert_eq!(link.states[0].actuation_seq_applied, u64::MAX, "nothing applied before the first event");
        // Read, then the decision's write, then the advance, every tick.
        // Activated once, right before tick 0's read.
        assert_eq!(&log[..5], &[Call::Activate, Call::Read, Call::Write(10.0), Call::Advance(0.0), Call::Read]);
        assert_eq!(log.iter().filter(|c| **c == Call::Activate).count(), 1);
        // The end marker: the final state after the 10th interval, the count of actuations.
        let end = link.end.expect("end marker");
        assert_eq!((end.tick, end.q_rad, end.actuations_received), (10, 1.25, 4));
        assert_eq!(stops(&log), vec![StopReason::Finished], "one safe stop, at the end");
    }

    #[test]
    fn realtime_writes_an_actuation_the_moment_it_arrives() {
        let mut link = FakeLink { lateness_ns: 20_000, very_late_tick: Some(5), ..Default::default() };
        let (result, log) = run_fake(Clock::Realtime, &mut link, FakeJoint::default());
        let r = result.unwrap();
        assert_eq!(r.end, LoopEnd::Finished);
        // The gate answers tick 0; the actuation arrives before tick 1 and is written
        // then, between the advance of tick 0 and the read of tick 1.
        let i = log.iter().position(|c| *c == Call::Write(10.0)).expect("written");
        assert_eq!((&log[i - 1], &log[i + 1]), (&Call::Advance(0.0), &Call::Read));
        assert_eq!(link.states[1].torque_applied_nm, 10.0);
        // Its receipt time and the state it answers ride on the next sample only.
        assert_eq!(link.states[1].actuation_answers_ns, 1000);
        assert!(link.states[1].actuation_received_ns > 0);
        assert_eq!(link.states[2].actuation_received_ns, 0);
        // Lateness is measured against each tick's absolute deadline; the one tick that
        // woke 0.9 ms late is the one missed deadline (> h/2).
        assert!(link.states.iter().enumerate().all(|(k, s)| s.lateness_ns == if k == 5 { 900_000 } else { 20_000 }));
        assert_eq!(r.missed_deadlines, 1);
        assert_eq!(link.states[9].missed_deadlines, 1);
        assert_eq!(link.end.map(|e| e.missed_deadlines), Some(1));
        assert_eq!(stops(&log), vec![StopReason::Finished]);
    }

    #[test]
    fn a_lost_gate_is_a_fault_that_ends_at_the_safe_torque() {
        for (clock, published) in [(Clock::Stepped, 5), (Clock::Realtime, 6)] {
            let mut link = FakeLink { lose_gate_at: Some(4), ..Default::default() };
            let (result, log) = run_fake(clock, &mut link, FakeJoint::default());
            let r = result.unwrap();
            let f = r.fault.clone().expect("a fault");
            assert!(matches!(r.end, LoopEnd::Fault(FaultKind::PeerDied | FaultKind::PeerLeft)), "{clock}: {r:?}");
            assert_eq!(f.process, Some("gate"), "{clock}");
            assert_eq!(link.states.len(), published, "{clock}: no tick after the loss");
            assert_eq!(link.faults.len(), 1, "{clock}: one fault on arm/plant/fault");
            assert_eq!(link.faults[0].process, fault_process_code(Some("gate")));
            // The end marker still goes out, so every peer still alive ends its run.
            assert!(link.end.is_some(), "{clock}");
            // The safe torque (0 by default), then the driver's safe stop, then nothing.
            let n = log.len();
            assert_eq!(log[n - 2], Call::Write(0.0), "{clock}: {log:?}");
            assert!(matches!(&log[n - 1], Call::SafeStop(StopReason::Fault(why)) if why.contains("gate")), "{clock}");
        }
    }

    #[test]
    fn a_stalled_loop_is_detected_within_the_bound_and_named() {
        // The gate answers ticks 0..9, then nothing; the controller's process is stopped.
        let mut link = FakeLink { stall_from: Some(10), stopped: Some("controller"), ..Default::default() };
        let s = scenario(200);
        let (result, log) = run_scenario(&s, Clock::Realtime, &mut link, FakeJoint::default());
        let r = result.unwrap();
        assert_eq!(r.end, LoopEnd::Fault(FaultKind::PeerStalled));
        let f = r.fault.unwrap();
        assert_eq!(f.process, Some("controller"));
        assert!(f.message.contains("the controller (its process is stopped)"), "{}", f.message);
        // The first unanswered state is tick 10; stall_s = 20 ms at h = 1 ms: detected at
        // the first tick more than 20 ms later, tick 31, having lasted 21 ms.
        assert_eq!(f.tick, 31);
        assert_eq!(f.detected_after_ns, 21_000_000);
        assert_eq!(link.states.len(), 32, "hold_s = 0: the run stops at the detecting tick");
        assert_eq!(link.faults[0].kind, FaultKind::PeerStalled as u32);
        assert_eq!(log.iter().rev().nth(1), Some(&Call::Write(0.0)));
    }

    #[test]
    fn a_stepped_stall_names_the_bound_it_passed_not_stall_s() {
        let mut link = FakeLink { stall_from: Some(10), stopped: Some("gate"), ..Default::default() };
        let s = scenario(200);
        let (result, _) = run_scenario(&s, Clock::Stepped, &mut link, FakeJoint::default());
        let f = result.unwrap().fault.unwrap();
        assert_eq!((f.kind, f.process, f.tick), (FaultKind::PeerStalled, Some("gate"), 10));
        assert!(f.message.contains("seen stopped for 0.5 s while the plant waited for the gate"), "{}", f.message);
        assert!(!f.message.contains("stall_s"), "the stepped clock has no progress bound: {}", f.message);
    }

    #[test]
    fn after_a_fault_the_torque_is_held_for_hold_s_and_nothing_new_is_applied() {
        let s = scenario_with(200, "[safety]\nhold_s = 0.005\nsafe_torque_nm = 1.5");
        let mut link = FakeLink { stall_from: Some(10), ..Default::default() };
        let (result, log) = run_scenario(&s, Clock::Realtime, &mut link, FakeJoint::default());
        let r = result.unwrap();
        let f = r.fault.unwrap();
        assert_eq!((f.tick, f.process), (31, Some("controller or gate")));
        // Ticks 31..35 go out with the last torque held, then the safe torque.
        assert_eq!(link.states.len(), 36);
        let held = link.states[31].torque_applied_nm;
        assert!(link.states[31..].iter().all(|s| s.torque_applied_nm == held));
        assert_eq!(link.faults[0].torque_held_nm, held);
        assert_eq!(link.faults[0].safe_torque_nm, 1.5);
        assert_eq!(log.iter().rev().nth(1), Some(&Call::Write(1.5)));
    }

    const RESTART: &str =
        "[safety]\nhold_s = 0.005\nsafe_torque_nm = 1.5\nrestart_wait_s = 0.1\nq_dot_limit_rad_s = 1000.0";

    /// A joint that stays far inside the limits for the whole test.
    fn slow_joint() -> FakeJoint {
        FakeJoint { q_per_advance: 0.001, ..Default::default() }
    }

    #[test]
    fn a_dead_controller_is_held_safe_until_the_gate_resumes_with_a_new_one() {
        let s = scenario_with(200, RESTART);
        let mut link = FakeLink {
            lose_controller_at: Some(20),
            controller_back_at: Some(60),
            stray_at: Some(30),
            ..Default::default()
        };
        let (result, _) = run_scenario(&s, Clock::Realtime, &mut link, slow_joint());
        let r = result.unwrap();
        assert_eq!((r.end, r.fault.as_ref(), r.restarts), (LoopEnd::Finished, None, 1), "{r:?}");
        assert_eq!(link.states.len(), 200, "the run went on to its end");
        // The loss is seen at tick 21 and published at once, flagged: the run goes on.
        let f = link.faults[0];
        assert_eq!((f.tick, f.kind, f.process), (21, FaultKind::PeerDied as u32, 2));
        assert!(f.flags & FLAG_AWAITING_RESTART != 0 && link.faults.len() == 1);
        let held = link.states[21].torque_applied_nm;
        assert_eq!(held, 10.0 + 18.0, "the last event before the loss was at tick 18");
        assert!(link.states[21..26].iter().all(|s| s.torque_applied_nm == held), "held for hold_s = 5 ticks");
        // Then the safe torque, which the stray actuation at tick 30 does not replace.
        assert!(link.states[26..=60].iter().all(|s| s.torque_applied_nm == 1.5));
        // The gate's resume (tick 60) reaches the driver; the loop goes on as before.
        assert_eq!(link.states[61].torque_applied_nm, 70.0);
        assert_eq!(link.states[199].torque_applied_nm, 10.0 + 198.0);
    }

    #[test]
    fn a_controller_that_does_not_come_back_in_time_ends_the_run_on_the_fault() {
        let s = scenario_with(300, RESTART);
        let mut link = FakeLink { lose_controller_at: Some(20), ..Default::default() };
        let (result, log) = run_scenario(&s, Clock::Realtime, &mut link, slow_joint());
        let r = result.unwrap();
        let f = r.fault.unwrap();
        assert_eq!((r.end, f.kind, f.tick), (LoopEnd::Fault(FaultKind::PeerDied), FaultKind::PeerDied, 21));
        assert!(f.message.contains("safety.restart_wait_s"), "{}", f.message);
        // 100 ms after the loss (at tick 21), not at the end of the run.
        let n = link.states.len();
        assert!((121..=123).contains(&n), "{n} states");
        assert!(link.states[26..].iter().all(|s| s.torque_applied_nm == 1.5));
        assert_eq!(link.faults.len(), 2, "the waiting notice, then the fault that ends the run");
        assert_eq!(link.faults[1].flags & FLAG_AWAITING_RESTART, 0);
        assert!(matches!(log.last(), Some(Call::SafeStop(StopReason::Fault(_)))));
    }

    #[test]
    fn without_restart_wait_a_dead_controller_ends_the_run() {
        let s = scenario_with(200, "[safety]\nhold_s = 0.005");
        let mut link = FakeLink { lose_controller_at: Some(20), controller_back_at: Some(60), ..Default::default() };
        let (result, _) = run_scenario(&s, Clock::Realtime, &mut link, slow_joint());
        let r = result.unwrap();
        assert_eq!((r.end, r.restarts), (LoopEnd::Fault(FaultKind::PeerDied), 0));
        assert_eq!(link.states.len(), 26);
    }

    #[test]
    fn the_joint_out_of_limits_stops_the_run() {
        // 0.125 rad per tick passes q_limit = 2π at tick 51.
        let joint = FakeJoint::default();
        let mut link = FakeLink::default();
        let (result, _) = run_scenario(&scenario(100), Clock::Stepped, &mut link, joint);
        let r = result.unwrap();
        let f = r.fault.unwrap();
        assert_eq!((f.kind, f.process, f.tick), (FaultKind::StateOutOfLimits, None, 51));
        assert_eq!(link.states.len(), 52);
    }

    #[test]
    fn no_non_finite_torque_reaches_the_driver_and_the_limit_clamps() {
        let s = scenario_with(10, "[safety]\ntorque_limit_nm = 11.0");
        let core = Mutex::new(Core {
            driver: FakeJoint::default(),
            act: Actuator::default(),
            failure: None,
            torque_limit_nm: s.safety().torque_limit_nm,
            faulted: false,
            paused: false,
            activated: true,
        });
        let mut c = lock(&core);
        for u in [f64::NAN, f64::INFINITY, -f64::INFINITY, 20.0, -30.0, 3.0] {
            c.actuate(&GateActuation { u_nm: u, ..Default::default() }, 1);
        }
        assert_eq!((c.act.rejected, c.act.clamped, c.act.received), (3, 2, 3));
        let writes: Vec<Call> = c.driver.calls.lock().unwrap().clone();
        assert_eq!(writes, vec![Call::Write(11.0), Call::Write(-11.0), Call::Write(3.0)]);
    }

    #[test]
    fn missing_peers_fail_before_tick_0_naming_the_process() {
        let mut link = FakeLink { peers_missing: true, ..Default::default() };
        let (result, log) = run_fake(Clock::Realtime, &mut link, FakeJoint::default());
        let e = result.unwrap_err().to_string();
        assert!(e.contains("gate: not running") && e.contains("--wait-readers-s"), "{e}");
        assert!(link.states.is_empty());
        assert!(matches!(&stops(&log)[..], [StopReason::Failed(_)]));
    }

    #[test]
    fn a_driver_failure_ends_the_run_at_the_safe_stop() {
        let mut link = FakeLink::default();
        let joint = FakeJoint { fail_read_at: Some(3), ..Default::default() };
        let (result, log) = run_fake(Clock::Stepped, &mut link, joint);
        let r = result.unwrap();
        let f = r.fault.unwrap();
        assert_eq!((r.end, f.kind, f.tick), (LoopEnd::Fault(FaultKind::DriverFailed), FaultKind::DriverFailed, 2));
        assert!(f.message.contains("fake joint") && f.message.contains("encoder unplugged"), "{}", f.message);
        assert_eq!(link.states.len(), 3);
        // The record and the end marker (with the last state) go out, so the peers end.
        assert_eq!((link.faults.len(), link.faults[0].kind), (1, FaultKind::DriverFailed as u32));
        assert_eq!(link.end.map(|e| e.tick), Some(2));
        assert!(matches!(&stops(&log)[..], [StopReason::Fault(why)] if why.contains("encoder")));
    }

    #[test]
    fn a_driver_that_fails_before_tick_0_is_an_error() {
        let mut link = FakeLink::default();
        let joint = FakeJoint { fail_read_at: Some(0), ..Default::default() };
        let (result, log) = run_fake(Clock::Stepped, &mut link, joint);
        let e = result.unwrap_err().to_string();
        assert!(e.contains("encoder unplugged"), "{e}");
        assert!(link.faults.is_empty() && link.end.is_none());
        assert!(matches!(&stops(&log)[..], [StopReason::Failed(_)]));
    }

    #[test]
    fn a_wait_that_times_out_never_activates_the_driver() {
        let mut link = FakeLink { peers_missing: true, ..Default::default() };
        let (result, log) = run_fake(Clock::Stepped, &mut link, FakeJoint::default());
        assert!(result.is_err());
        assert!(!log.contains(&Call::Activate), "{log:?}");
        assert!(!log.iter().any(|c| matches!(c, Call::Write(_))), "no torque before activation: {log:?}");
    }

    #[test]
    fn a_retryable_failure_is_retried_once_within_the_tick() {
        let mut link = FakeLink::default();
        let joint =
            FakeJoint { fail_read_at: Some(3), fail_kind: FailureKind::Retry, fail_times: 1, ..Default::default() };
        let (result, log) = run_fake(Clock::Stepped, &mut link, joint);
        let r = result.unwrap();
        assert_eq!((r.end, r.fault), (LoopEnd::Finished, None));
        assert_eq!(link.states.len(), 10);
        assert_eq!(
            log.iter().filter(|c| **c == Call::Read).count(),
            10 + 1 + 1,
            "ten ticks, the end marker, one retry"
        );
        // Twice in a row is a failure: the run stops at the safe action.
        let mut link = FakeLink::default();
        let joint =
            FakeJoint { fail_read_at: Some(3), fail_kind: FailureKind::Retry, fail_times: 2, ..Default::default() };
        let (result, _) = run_fake(Clock::Stepped, &mut link, joint);
        assert_eq!(result.unwrap().fault.map(|f| f.kind), Some(FaultKind::DriverFailed));
    }

    #[test]
    fn a_device_that_deactivated_itself_gets_no_more_writes() {
        let mut link = FakeLink::default();
        let joint = FakeJoint { fail_read_at: Some(3), fail_kind: FailureKind::Deactivate, ..Default::default() };
        let (result, log) = run_fake(Clock::Stepped, &mut link, joint);
        assert_eq!(result.unwrap().fault.map(|f| f.kind), Some(FaultKind::DriverFailed));
        let failed_at = log.iter().rposition(|c| *c == Call::Read).unwrap();
        assert!(
            !log[failed_at..].iter().any(|c| matches!(c, Call::Write(_))),
            "a write after the device stopped: {log:?}"
        );
        assert!(matches!(log.last(), Some(Call::SafeStop(StopReason::Fault(_)))), "{log:?}");
        // A failure that only stops the run still gets the safe torque first.
        let mut link = FakeLink::default();
        let joint = FakeJoint { fail_read_at: Some(3), ..Default::default() };
        let (_, log) = run_fake(Clock::Stepped, &mut link, joint);
        let n = log.len();
        assert!(matches!(&log[n - 2..], [Call::Write(t), Call::SafeStop(_)] if *t == 0.0), "{log:?}");
    }

    #[test]
    fn an_interrupt_stops_the_actuator() {
        let mut link = FakeLink { interrupt_at: Some(6), ..Default::default() };
        let (result, log) = run_fake(Clock::Realtime, &mut link, FakeJoint::default());
        assert_eq!(result.unwrap().end, LoopEnd::Interrupted);
        assert_eq!(link.states.len(), 6);
        assert_eq!(stops(&log), vec![StopReason::Interrupted]);
    }

    #[test]
    fn a_phase_puts_the_first_deadline_on_its_grid_at_least_a_period_on() {
        let h = 1_000_000;
        assert_eq!(first_deadline(5_300_000, h, None), 6_300_000);
        // Phase 250 µs: the first instant ≥ now + h with t mod h = 250 µs.
        assert_eq!(first_deadline(5_300_000, h, Some(250_000)), 7_250_000);
        assert_eq!(first_deadline(5_200_000, h, Some(250_000)), 6_250_000);
        assert_eq!(first_deadline(5_250_000, h, Some(250_000)), 6_250_000, "exactly on the grid");
        for now in [0u64, 1, 999_999, 123_456_789] {
            for phase in [0u64, 1, 500_000, 999_999] {
                let d = first_deadline(now, h, Some(phase));
                assert_eq!(d % h, phase);
                assert!(d >= now + h && d < now + 2 * h, "now {now}, phase {phase}: {d}");
            }
        }
    }
}
