//! The host's duties, with a fake joint and an in-memory stack: no processes.
use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::messages::{
    fault_process_code, FaultKind, GateActuation, PlantFault, PlantState, FLAG_AWAITING_RESTART, FLAG_LAST_TICK,
    FLAG_RESUME, FLAG_SAFE_ACTION,
};
use protocol::services::Clock;
use protocol::services::NODE_CONTROLLER;
use protocol::Scenario;
use runtime::peers::Lost;
use runtime::LoopEnd;

use crate::driver::{Driver, DriverError, FailureKind, StopReason};

use super::actuator::*;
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
    Faulted(StopReason),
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
            return Err(DriverError { kind: self.fail_kind, message: "encoder unplugged".into(), with_chain: false });
        }
        Ok(crate::driver::JointState { q_rad: self.q_per_advance * self.advances as f64, q_dot_rad_s: self.torque_nm })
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
    fn faulted(&mut self, reason: &StopReason) {
        self.calls.lock().unwrap().push(Call::Faulted(reason.clone()));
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
    /// The gate's event at this tick is its safe action (after `safety.max_rejects`).
    safe_action_at: Option<u64>,
    /// States published without a wake-up, and wake-ups of the readers.
    quiet: u64,
    wakes: u64,
    /// The gate's process as the link's watch saw it, and the looks at its progress.
    gate_process: Option<runtime::peers::Process>,
    progress_reads: u64,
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
        let resume = resume | if self.safe_action_at == Some(s.tick) { FLAG_SAFE_ACTION } else { 0 };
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
    fn publish_quiet(&mut self, state: PlantState) -> Result<(), HostError> {
        self.quiet += 1;
        self.publish(state)
    }
    fn wake_readers(&mut self) -> Result<(), HostError> {
        self.wakes += 1;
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
        self.progress_reads += 1;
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
    fn gate_process(&self) -> Option<runtime::peers::Process> {
        self.gate_process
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
        safe_action_faults: false,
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
    // The gate answers ticks 0..299, then nothing; the controller's process is stopped.
    let mut link = FakeLink { stall_from: Some(300), stopped: Some("controller"), ..Default::default() };
    let s = scenario_with(500, &fast_safety(""));
    let (result, log) = run_scenario(&s, Clock::Realtime, &mut link, slow_joint());
    let r = result.unwrap();
    assert_eq!(r.end, LoopEnd::Fault(FaultKind::PeerStalled));
    let f = r.fault.unwrap();
    assert_eq!(f.process, Some("controller"));
    assert!(f.message.contains("the controller (its process is stopped)"), "{}", f.message);
    // The first unanswered state is tick 300 (past the start window); stall_s = 20 ms at
    // h = 1 ms: detected at the first tick more than 20 ms later, tick 321, having lasted
    // 21 ms.
    assert_eq!(f.tick, 321);
    assert_eq!(f.detected_after_ns, 21_000_000);
    assert_eq!(link.states.len(), 322, "hold_s = 0: the run stops at the detecting tick");
    assert_eq!(link.faults[0].kind, FaultKind::PeerStalled as u32);
    assert_eq!(log.iter().rev().nth(1), Some(&Call::Write(0.0)));
}

#[test]
fn a_stall_in_the_run_s_first_ticks_is_judged_against_the_start_bound() {
    // The gate answers ticks 0..9, then nothing: in the start window the bound is
    // START_BOUND (100 ms), so the stall is tick 111's, having lasted 101 ms.
    let mut link = FakeLink { stall_from: Some(10), stopped: Some("controller"), ..Default::default() };
    let (result, _) = run_scenario(&scenario(400), Clock::Realtime, &mut link, slow_joint());
    let f = result.unwrap().fault.unwrap();
    assert_eq!((f.kind, f.tick, f.detected_after_ns), (FaultKind::PeerStalled, 111, 101_000_000));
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
    let s = scenario_with(500, &fast_safety("hold_s = 0.005\nsafe_torque_nm = 1.5"));
    let mut link = FakeLink { stall_from: Some(300), ..Default::default() };
    let (result, log) = run_scenario(&s, Clock::Realtime, &mut link, slow_joint());
    let r = result.unwrap();
    let f = r.fault.unwrap();
    assert_eq!((f.tick, f.process), (321, Some("controller or gate")));
    // Ticks 321..325 go out with the last torque held, then the safe torque.
    assert_eq!(link.states.len(), 326);
    let held = link.states[321].torque_applied_nm;
    assert!(link.states[321..].iter().all(|s| s.torque_applied_nm == held));
    assert_eq!(link.faults[0].torque_held_nm, held);
    assert_eq!(link.faults[0].safe_torque_nm, 1.5);
    assert_eq!(log.iter().rev().nth(1), Some(&Call::Write(1.5)));
}

/// A `[safety]` section with `settings` and a speed limit the fake joint stays within:
/// it reports the torque it holds as its speed, and the fake gate's torques (10 + tick
/// N·m) pass the default limit within a few hundred ticks.
fn fast_safety(settings: &str) -> String {
    format!("[safety]\n{settings}\nq_dot_limit_rad_s = 1000.0")
}

const RESTART: &str = "hold_s = 0.005\nsafe_torque_nm = 1.5\nrestart_wait_s = 0.1";

/// A joint that stays far inside the limits for the whole test.
fn slow_joint() -> FakeJoint {
    FakeJoint { q_per_advance: 0.001, ..Default::default() }
}

#[test]
fn a_dead_controller_is_held_safe_until_the_gate_resumes_with_a_new_one() {
    let s = scenario_with(200, &fast_safety(RESTART));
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
    let s = scenario_with(300, &fast_safety(RESTART));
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
    let (result, log) = run_scenario(&scenario(100), Clock::Stepped, &mut link, joint);
    let r = result.unwrap();
    let f = r.fault.unwrap();
    assert_eq!((f.kind, f.process, f.tick), (FaultKind::StateOutOfLimits, None, 51));
    assert_eq!(link.states.len(), 52);
    told_once_before_the_safe_stop(&log, &f.message);
}

/// The driver heard of the fault once, before its safe stop, in the words of the fault (a chain's start line stops the others on it).
fn told_once_before_the_safe_stop(log: &[Call], message: &str) {
    let at = |want: fn(&Call) -> bool| log.iter().position(want);
    let told = at(|c| matches!(c, Call::Faulted(_))).expect("the driver was told of the fault");
    let stop = at(|c| matches!(c, Call::SafeStop(_))).expect("the safe stop");
    assert_eq!(log.iter().filter(|c| matches!(c, Call::Faulted(_))).count(), 1, "{log:?}");
    assert!(told < stop, "told at {told}, safe stop at {stop}: {log:?}");
    assert!(matches!(&log[told], Call::Faulted(StopReason::Fault(m)) if m == message), "{:?}", log[told]);
}

/// A chain's joint: the gate's safe action is the joint's fault (commands-rejected), named
/// at the tick of that action; one stack's run goes on at the safe torque.
#[test]
fn in_a_chain_the_gates_safe_action_is_the_joints_fault() {
    for clock in [Clock::Stepped, Clock::Realtime] {
        let mut link = FakeLink { safe_action_at: Some(6), ..Default::default() };
        let joint = FakeJoint::default();
        let calls = joint.calls.clone();
        let (result, _) = run(&scenario(10), joint, &mut link, HostOptions { safe_action_faults: true, ..options(clock) });
        let r = result.unwrap();
        let f = r.fault.unwrap_or_else(|| panic!("{clock}: a fault"));
        assert_eq!((f.kind, f.process, f.tick), (FaultKind::CommandsRejected, Some(NODE_CONTROLLER), 6), "{clock}");
        assert_eq!(r.end, LoopEnd::Fault(FaultKind::CommandsRejected), "{clock}");
        assert!(r.ticks_published < 10, "{clock}: the run stopped at the fault, {} ticks", r.ticks_published);
        assert!(matches!(stops(&calls.lock().unwrap())[..], [StopReason::Fault(_)]), "{clock}");
        // One stack (no chain): the same safe action, and the run goes on to its end.
        let mut link = FakeLink { safe_action_at: Some(6), ..Default::default() };
        let (result, _) = run_scenario(&scenario(10), clock, &mut link, FakeJoint::default());
        let r = result.unwrap();
        assert_eq!((r.end, r.fault.is_none(), r.ticks_published), (LoopEnd::Finished, true, 10), "{clock}");
    }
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
        safe_action_faults: false,
        safe_action_tick: None,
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
    told_once_before_the_safe_stop(&log, &f.message);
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
    let joint = FakeJoint { fail_read_at: Some(3), fail_kind: FailureKind::Retry, fail_times: 1, ..Default::default() };
    let (result, log) = run_fake(Clock::Stepped, &mut link, joint);
    let r = result.unwrap();
    assert_eq!((r.end, r.fault), (LoopEnd::Finished, None));
    assert_eq!(link.states.len(), 10);
    assert_eq!(log.iter().filter(|c| **c == Call::Read).count(), 10 + 1 + 1, "ten ticks, the end marker, one retry");
    // Twice in a row is a failure: the run stops at the safe action.
    let mut link = FakeLink::default();
    let joint = FakeJoint { fail_read_at: Some(3), fail_kind: FailureKind::Retry, fail_times: 2, ..Default::default() };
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
    assert!(!log[failed_at..].iter().any(|c| matches!(c, Call::Write(_))), "a write after the device stopped: {log:?}");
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


/// Three joints in one thread, stepped: each is the run it would be alone (the same
/// states, bit for bit, and its own end); a joint whose driver fails ends at its safe
/// stop while the others go on; every state goes out quietly, and the controller is
/// woken once a tick for all of them.
#[test]
fn joints_served_by_one_thread_each_run_as_alone_with_one_wake_a_tick() {
    let s = scenario(10);
    let mut alone = FakeLink::default();
    let (result, _) = run_fake(Clock::Stepped, &mut alone, FakeJoint::default());
    assert_eq!(result.unwrap().ticks_published, 10);
    let mut failing_alone = FakeLink::default();
    let fails = || FakeJoint { fail_read_at: Some(3), ..Default::default() };
    let (result, _) = run_fake(Clock::Stepped, &mut failing_alone, fails());
    assert_eq!(result.unwrap().fault.map(|f| f.tick), Some(2));

    let mut links = [FakeLink::default(), FakeLink::default(), FakeLink::default()];
    let drivers = [FakeJoint::default(), fails(), FakeJoint::default()];
    let logs: Vec<_> = drivers.iter().map(|d| d.calls.clone()).collect();
    let joints = drivers.into_iter().zip(links.iter_mut()).map(|(driver, link)| joints::Joint { scenario: &s, driver, link });
    let mut connected = Vec::new();
    let ends = joints::run_joints(joints.collect(), options(Clock::Stepped), |i| connected.push(i));
    assert_eq!(connected, [0, 1, 2], "each joint's stack up before any activation");
    let ends: Vec<_> = ends.into_iter().map(|(r, d)| (r.unwrap(), d.is_some())).collect();
    assert!(ends.iter().all(|(_, back)| *back), "every driver handed back");
    assert_eq!((ends[0].0.end, ends[2].0.end), (LoopEnd::Finished, LoopEnd::Finished));
    assert_eq!(ends[1].0.end, LoopEnd::Fault(FaultKind::DriverFailed));
    for (link, like) in [(&links[0], &alone), (&links[1], &failing_alone), (&links[2], &alone)] {
        assert_eq!(link.states, like.states, "each joint's states are its run alone");
        assert_eq!(link.end, like.end);
    }
    assert_eq!(links.iter().map(|l| l.quiet).collect::<Vec<_>>(), [10, 3, 10], "every state quietly");
    assert_eq!(links.iter().map(|l| l.wakes).sum::<u64>(), 10, "one wake-up of the controller a tick");
    for log in &logs {
        let log = log.lock().unwrap().clone();
        assert_eq!(log.iter().filter(|c| **c == Call::Activate).count(), 1);
        assert_eq!(stops(&log).len(), 1, "one safe stop each: {log:?}");
    }
}

/// Realtime joints whose watches saw one gate process: its progress is read once a tick,
/// on the first joint still running (the joint after it once it has ended), and counts for
/// every joint; joints with gates of their own each read their own.
#[test]
fn joints_with_one_gate_process_read_its_progress_once_a_tick() {
    let s = scenario(10);
    let run = |gates: [i32; 3], first_fails_at: Option<u64>| {
        let mut links = gates.map(|pid| FakeLink {
            gate_process: Some(runtime::peers::Process::of(pid)),
            ..Default::default()
        });
        let first = FakeJoint { fail_read_at: first_fails_at, ..Default::default() };
        let drivers = [first, FakeJoint::default(), FakeJoint::default()];
        let joints = drivers.into_iter().zip(links.iter_mut()).map(|(driver, link)| joints::Joint { scenario: &s, driver, link });
        let ends = joints::run_joints(joints.collect(), options(Clock::Realtime), |_| {});
        let ends: Vec<_> = ends.into_iter().map(|(r, _)| r.unwrap().end).collect();
        (ends, links.map(|l| l.progress_reads))
    };
    let me = std::process::id() as i32;
    let (ends, reads) = run([me; 3], None);
    assert_eq!(ends, [LoopEnd::Finished; 3]);
    assert_eq!(reads, [10, 0, 0], "one look a tick, on the first joint, for all three");
    let (ends, reads) = run([me; 3], Some(3));
    assert_eq!(ends[1..], [LoopEnd::Finished; 2]);
    assert_eq!(ends[0], LoopEnd::Fault(FaultKind::DriverFailed));
    // The first joint's ticks 0 to 3 (its driver fails at tick 3's read), then the
    // second joint's 4 to 9.
    assert_eq!(reads, [4, 6, 0], "the second joint reads from the first one's end on");
    let (ends, reads) = run([me, 1, me], None);
    assert_eq!(ends, [LoopEnd::Finished; 3]);
    assert_eq!(reads, [10, 10, 10], "gates of their own: each joint reads its own");
}
