//! The driver and what the host knows of the actuations, shared with the realtime
//! intake thread ([`Core`]), and the one retry a failed call gets within its tick.

use std::sync::{Mutex, MutexGuard};

use protocol::messages::{GateActuation, PlantState, FLAG_RESUME, FLAG_SAFE_ACTION};
use protocol::Scenario;

use crate::driver::{Driver, DriverError, FailureKind};

/// What the plant knows about the actuations it has taken.
#[derive(Debug, Default, Clone, Copy)]
pub(super) struct Actuator {
    pub(super) torque_nm: f64,
    pub(super) received: u64,
    pub(super) seq_applied: Option<u64>,
    /// (received at, answers state published at) of the newest actuation since the last state.
    pub(super) fresh: Option<(u64, u64)>,
    /// Non-finite torques refused.
    pub(super) rejected: u64,
    /// Torques clamped to `safety.torque_limit_nm`.
    pub(super) clamped: u64,
    /// Actuations that arrived after a fault, or while waiting for a restarted controller
    /// before the gate's resume: never applied.
    pub(super) ignored: u64,
}

/// The driver and what the host knows about the run, shared with the realtime intake.
pub(super) struct Core<D: Driver> {
    pub(super) driver: D,
    pub(super) act: Actuator,
    pub(super) failure: Option<DriverError>,
    pub(super) torque_limit_nm: Option<f64>,
    /// Set on a fault: from then on no actuation reaches the driver.
    pub(super) faulted: bool,
    /// Set while the plant waits at the safe action for a restarted controller: only the
    /// gate's resume ([`FLAG_RESUME`]) reaches the driver, and clears it.
    pub(super) paused: bool,
    /// The driver was activated (tick 0 came): before it, no torque is ever written.
    pub(super) activated: bool,
    /// [`super::HostOptions::safe_action_faults`].
    pub(super) safe_action_faults: bool,
    /// With it: the tick of the first safe action the gate sent.
    pub(super) safe_action_tick: Option<u64>,
}

/// Makes a driver call, and once more if it failed with [`FailureKind::Retry`].
pub(super) fn retry_once<D: Driver, T>(
    driver: &mut D,
    mut call: impl FnMut(&mut D) -> Result<T, DriverError>,
) -> Result<T, DriverError> {
    match call(driver) {
        Err(e) if e.kind == FailureKind::Retry => call(driver),
        other => other,
    }
}

impl<D: Driver> Core<D> {
    pub(super) fn actuate(&mut self, a: &GateActuation, received_ns: u64) {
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
        if self.safe_action_faults && a.flags & FLAG_SAFE_ACTION != 0 {
            self.safe_action_tick.get_or_insert(a.tick);
        }
    }

    pub(super) fn sample(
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

pub(super) fn lock<D: Driver>(core: &Mutex<Core<D>>) -> MutexGuard<'_, Core<D>> {
    core.lock().unwrap_or_else(|p| p.into_inner())
}
