//! The host's fault vocabulary: a [`Fault`] and the faults a driver's error, a stalled
//! loop, a lost peer and a state out of limits make.

use protocol::messages::{fault_process_code, FaultKind, PlantFault, PlantState};
use protocol::Scenario;
use runtime::peers::Lost;
use runtime::LoopEnd;

use crate::driver::DriverError;

use super::actuator::Actuator;
use super::peers::{Link, STOPPED_FOR};
use super::HostReport;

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
    pub(super) fn record(&self, t_s: f64, held: f64, safe_nm: f64, flags: u32) -> PlantFault {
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

/// A driver that failed mid-run (a bus past its retry budget, a hardware error) is a
/// fault of the plant's own: the fault record and the end marker (with the last state)
/// go out so every peer ends and the monitor records why; the safe stop follows.
pub(super) fn driver_fault<L: Link>(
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
    runtime::say!(
        "plant: FAULT at tick {} (t = {:.3} s): {message}; the safe torque {} N·m and the driver's safe stop follow",
        last.tick, last.t_s, safety.safe_torque_nm
    );
    let fault = Fault { kind, process: None, tick: last.tick, detected_after_ns: 0, message };
    let record = fault.record(last.t_s, act.torque_nm, safety.safe_torque_nm, 0);
    if let Err(e) = link.publish_fault(record).and_then(|()| link.publish_end(last)) {
        runtime::say!("plant: publishing the fault failed: {e}");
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
        longest_wait_ns: 0,
    }
}

/// Which bound a stall passed: the realtime loop's progress bound, or a wait that saw a
/// peer's process stopped for [`STOPPED_FOR`] (the stepped clock, the last tick's wait).
#[derive(Debug, Clone, Copy)]
pub(super) enum StallBound {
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
pub(super) fn stall_fault(process: Option<&'static str>, tick: u64, for_ns: u64, bound: StallBound) -> Fault {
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
pub(super) fn lost_fault(lost: Lost, tick: u64) -> Fault {
    let kind = if lost.state == runtime::peers::PeerState::Dead { FaultKind::PeerDied } else { FaultKind::PeerLeft };
    Fault { kind, process: Some(lost.peer), tick, detected_after_ns: 0, message: lost.to_string() }
}

/// A state outside the scenario's joint limits (or not finite) is a fault of the plant's own.
/// A chain joint's gate sent the safe action at `tick`: the joint's own loop gave up on
/// its commands, which is that joint's fault.
pub(super) fn commands_rejected(tick: u64, max_rejects: u32) -> Fault {
    Fault {
        kind: FaultKind::CommandsRejected,
        process: Some(protocol::services::NODE_CONTROLLER),
        tick,
        detected_after_ns: 0,
        message: format!(
            "the gate sent the safe torque after {max_rejects} rejected commands in a row (safety.max_rejects): \
             the controller's law went non-finite, or its states could not reach it"
        ),
    }
}

pub(super) fn out_of_limits(s: &PlantState, safety: &protocol::config::SafetyParams) -> Option<Fault> {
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
