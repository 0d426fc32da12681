//! The plant host: everything a plant process does for any [`Driver`], except touching
//! the world. Both clocks, the newest actuation, the telemetry fields of the state, the
//! last-tick flag and the end-of-run handshake, and the safe stop on every exit path.
//!
//! The host talks to the stack through a [`Link`] (iceoryx2 in [`crate::link`], an
//! in-memory one in the tests), so its duties are tested without processes.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use protocol::messages::{GateActuation, PlantState, FLAG_LAST_TICK};
use protocol::services::Clock;
use protocol::Scenario;
use runtime::peers::Lost;
use runtime::{LoopEnd, StackError};

use crate::driver::{Driver, DriverError, StopReason};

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
}

impl Wake {
    /// How the run ends if a wait returned this: None to go on (ready) or on a timeout,
    /// which each wait treats in its own way.
    fn end(self) -> Option<LoopEnd> {
        match self {
            Wake::Ready | Wake::TimedOut => None,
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
}

/// What the plant knows about the actuations it has taken.
#[derive(Debug, Default, Clone, Copy)]
struct Actuator {
    torque_nm: f64,
    received: u64,
    seq_applied: Option<u64>,
    /// (received at, answers state published at) of the newest actuation since the last state.
    fresh: Option<(u64, u64)>,
}

/// The driver and what the host knows about the run, shared with the realtime intake.
struct Core<D: Driver> {
    driver: D,
    act: Actuator,
    failure: Option<DriverError>,
}

impl<D: Driver> Core<D> {
    fn actuate(&mut self, a: &GateActuation, received_ns: u64) {
        if let Err(e) = self.driver.write(a.u_nm) {
            self.failure.get_or_insert(e);
            return;
        }
        self.act.torque_nm = a.u_nm;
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
        let x = self.driver.read(t_s)?;
        let (received_ns, answers_ns) = self.act.fresh.take().unwrap_or((0, 0));
        Ok(PlantState {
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
        })
    }
}

/// What a finished host run reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HostReport {
    pub end: LoopEnd,
    pub ticks_published: u64,
    pub actuations_received: u64,
    pub missed_deadlines: u64,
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
    let core = Arc::new(Mutex::new(Core { driver, act: Actuator::default(), failure: None }));
    let result = run_loop(scenario, &core, link, options, &name);
    // The intake may still hold the core: stop it before taking the driver back.
    let stopped = link.stop_intake();
    let reason = match &result {
        Ok(r) => match r.end {
            LoopEnd::Finished => StopReason::Finished,
            LoopEnd::Interrupted => StopReason::Interrupted,
            LoopEnd::PeerLost(lost) => StopReason::PeerLost(lost.to_string()),
        },
        Err(e) => StopReason::Failed(e.to_string()),
    };
    let core = match Arc::try_unwrap(core) {
        Ok(m) => m.into_inner().unwrap_or_else(|p| p.into_inner()),
        // A link that kept its intake after stop_intake: stop the actuator through the
        // shared core, and say so.
        Err(shared) => {
            lock(&shared).driver.safe_stop(&reason);
            let e = HostError::Intake("the link kept the actuation intake after stopping it".into());
            return (Err(e), None);
        }
    };
    let mut driver = core.driver;
    driver.safe_stop(&reason);
    let result = match (result, stopped) {
        (Ok(r), Ok(())) => Ok(r),
        (Err(e), _) | (Ok(_), Err(e)) => Err(e),
    };
    (result, Some(driver))
}

fn lock<D: Driver>(core: &Mutex<Core<D>>) -> MutexGuard<'_, Core<D>> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}

fn run_loop<D: Driver + 'static, L: Link>(
    scenario: &Scenario,
    core: &Arc<Mutex<Core<D>>>,
    link: &mut L,
    options: HostOptions,
    name: &str,
) -> Result<HostReport, HostError> {
    let drive = |e: DriverError| HostError::Driver { driver: name.to_owned(), source: e };
    let clock = options.clock;
    // Realtime: each actuation reaches the driver the moment it arrives. Started before
    // the peer wait so its reader is connected when tick 0 goes out.
    if clock == Clock::Realtime {
        let shared = core.clone();
        link.start_intake(Arc::new(move |a: &GateActuation, at_ns: u64| lock(&shared).actuate(a, at_ns)))?;
    }
    // No sample may be lost to start-up order: every peer must be connected first.
    let (wake, missing) = link.wait_for_peers(options.wait_peers)?;
    if let Some(end) = wake.end() {
        return Ok(report(end, 0, core, 0));
    }
    if wake == Wake::TimedOut {
        return Err(HostError::PeersMissing {
            waited_s: options.wait_peers.as_secs_f64(),
            missing: missing.join("; "),
        });
    }

    let h = scenario.h_s();
    let n = scenario.ticks();
    let period_ns = (h * 1e9).round() as u64;
    let tolerance_ns = (options.deadline_tolerance * h * 1e9) as u64;
    let start_ns = link.now_ns() + period_ns;
    let mut missed = 0u64;
    let mut published = 0u64;
    for k in 0..n {
        let t = scenario.time_of_tick(k);
        let last = if k + 1 == n { FLAG_LAST_TICK } else { 0 };
        match clock {
            Clock::Realtime => {
                let deadline = start_ns + k * period_ns;
                if let Some(end) = link.sleep_until(deadline).end() {
                    return Ok(report(end, published, core, missed));
                }
                let lateness_ns = link.now_ns().saturating_sub(deadline);
                if lateness_ns > tolerance_ns {
                    missed += 1;
                }
                // The driver is held from the read to the advance: an actuation that
                // arrives meanwhile is applied from the next interval on.
                let mut c = lock(core);
                let state = c.sample(scenario, k, lateness_ns, missed, last).map_err(drive)?;
                link.publish(state)?;
                published += 1;
                c.driver.advance(t, h).map_err(drive)?;
                drop(c);
                if let Some(lost) = link.lost_peer()? {
                    return Ok(report(LoopEnd::PeerLost(lost), published, core, missed));
                }
            }
            Clock::Stepped => {
                let state = lock(core).sample(scenario, k, 0, 0, last).map_err(drive)?;
                link.publish(state)?;
                published += 1;
                // Tick k+1 starts only when the gate has decided tick k.
                let wake = link.wait_tick_done(false, options.step_timeout)?;
                if let Some(end) = wake.end() {
                    return Ok(report(end, published, core, missed));
                }
                if wake == Wake::TimedOut {
                    return Err(HostError::TickTimeout { tick: k, timeout_s: options.step_timeout.as_secs_f64() });
                }
                let mut c = lock(core);
                link.take_actuations(&mut |a, at_ns| c.actuate(a, at_ns))?;
                if let Some(e) = c.failure.take() {
                    return Err(drive(e));
                }
                c.driver.advance(t, h).map_err(drive)?;
            }
        }
    }

    if clock == Clock::Realtime && n > 0 {
        // Count the last tick's actuation too: wait (bounded) until the gate has decided it.
        let wake = link.wait_tick_done(true, options.step_timeout)?;
        if let Some(end) = wake.end() {
            return Ok(report(end, published, core, missed));
        }
        if wake == Wake::TimedOut {
            eprintln!(
                "plant: warning: the gate did not confirm the last tick within {} s",
                options.step_timeout.as_secs_f64()
            );
        }
        link.stop_intake()?;
    }
    // The end marker carries the final state x(N·h) and, as its seq, the number of data
    // samples sent.
    let end = lock(core).sample(scenario, published, 0, missed, 0).map_err(drive)?;
    link.publish_end(end)?;
    Ok(report(LoopEnd::Finished, published, core, missed))
}

fn report<D: Driver>(end: LoopEnd, published: u64, core: &Mutex<Core<D>>, missed: u64) -> HostReport {
    HostReport {
        end,
        ticks_published: published,
        actuations_received: lock(core).act.received,
        missed_deadlines: missed,
    }
}

#[cfg(test)]
mod tests {
    //! The host's duties, with a fake joint and an in-memory stack: no processes.
    use super::*;
    use protocol::config::Overrides;
    use protocol::messages::FLAG_END;
    use runtime::peers::PeerState;

    /// What the fake joint was asked to do, in order.
    #[derive(Debug, Clone, PartialEq)]
    enum Call {
        Read,
        Write(f64),
        Advance(f64),
        SafeStop(StopReason),
    }

    /// A joint whose angle counts the intervals it advanced and whose velocity is the
    /// torque it holds, so every sample shows what the host did before it.
    #[derive(Default)]
    struct FakeJoint {
        calls: Arc<Mutex<Vec<Call>>>,
        advances: u64,
        torque_nm: f64,
        fail_read_at: Option<u64>,
    }

    impl Driver for FakeJoint {
        fn name(&self) -> String {
            "fake joint".into()
        }
        fn read(&mut self, _t_s: f64) -> Result<crate::driver::JointState, DriverError> {
            self.calls.lock().unwrap().push(Call::Read);
            if self.fail_read_at == Some(self.advances) {
                return Err(DriverError("encoder unplugged".into()));
            }
            Ok(crate::driver::JointState { q_rad: self.advances as f64, q_dot_rad_s: self.torque_nm })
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
    }

    impl FakeLink {
        fn gate(&mut self, s: &PlantState) {
            if s.tick.is_multiple_of(3) {
                let n = self.events_sent;
                self.events_sent += 1;
                self.queued.push(GateActuation {
                    seq: n,
                    tick: s.tick,
                    u_nm: 10.0 + s.tick as f64,
                    state_publish_ns: 1000 + s.tick,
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
                return Ok(Wake::Lost(Lost { peer: "gate", state: PeerState::Dead }));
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
            Ok((self.lose_gate_at == Some(tick)).then_some(Lost { peer: "gate", state: PeerState::Absent }))
        }
    }

    fn scenario(ticks: u32) -> Scenario {
        let o = Overrides { duration: Some(ticks as f64 * 1e-3), ..Default::default() };
        Scenario::load(std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../config/paper-tc3.toml")), &o)
            .unwrap()
    }

    fn options(clock: Clock) -> HostOptions {
        HostOptions {
            clock,
            wait_peers: Duration::from_secs(1),
            step_timeout: Duration::from_secs(1),
            deadline_tolerance: 0.5,
        }
    }

    fn run_fake(clock: Clock, link: &mut FakeLink, joint: FakeJoint) -> (Result<HostReport, HostError>, Vec<Call>) {
        let calls = joint.calls.clone();
        let (result, driver) = run(&scenario(10), joint, link, options(clock));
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
            assert_eq!(s.q_rad, k as f64, "sample k follows k advances");
            assert_eq!(s.flags & FLAG_LAST_TICK != 0, k == 9);
        }
        assert_eq!(link.states[1].q_dot_rad_s, 10.0);
        assert_eq!(link.states[4].torque_applied_nm, 13.0);
        assert_eq!(link.states[4].actuation_seq_applied, 1);
        assert_eq!(link.states[0].actuation_seq_applied, u64::MAX, "nothing applied before the first event");
        // Read, then the decision's write, then the advance, every tick.
        assert_eq!(&log[..4], &[Call::Read, Call::Write(10.0), Call::Advance(0.0), Call::Read]);
        // The end marker: the final state after the 10th interval, the count of actuations.
        let end = link.end.expect("end marker");
        assert_eq!((end.tick, end.q_rad, end.actuations_received), (10, 10.0, 4));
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
    fn a_lost_gate_stops_the_actuator_without_an_end_marker() {
        for clock in [Clock::Stepped, Clock::Realtime] {
            let mut link = FakeLink { lose_gate_at: Some(4), ..Default::default() };
            let (result, log) = run_fake(clock, &mut link, FakeJoint::default());
            let r = result.unwrap();
            assert!(matches!(r.end, LoopEnd::PeerLost(Lost { peer: "gate", .. })), "{clock}: {r:?}");
            assert_eq!(link.states.len(), 5, "{clock}: no tick after the loss");
            assert!(link.end.is_none(), "{clock}: an end marker would claim a finished run");
            let s = stops(&log);
            assert!(matches!(&s[..], [StopReason::PeerLost(why)] if why.contains("gate")), "{clock}: {s:?}");
            assert_eq!(log.last(), Some(&Call::SafeStop(s[0].clone())), "{clock}: nothing after the safe stop");
        }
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
        let e = result.unwrap_err().to_string();
        assert!(e.contains("fake joint") && e.contains("encoder unplugged"), "{e}");
        assert_eq!(link.states.len(), 3);
        assert!(matches!(&stops(&log)[..], [StopReason::Failed(why)] if why.contains("encoder")));
    }

    #[test]
    fn an_interrupt_stops_the_actuator() {
        let mut link = FakeLink { interrupt_at: Some(6), ..Default::default() };
        let (result, log) = run_fake(Clock::Realtime, &mut link, FakeJoint::default());
        assert_eq!(result.unwrap().end, LoopEnd::Interrupted);
        assert_eq!(link.states.len(), 6);
        assert_eq!(stops(&log), vec![StopReason::Interrupted]);
    }
}
