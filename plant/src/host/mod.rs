//! The plant host: everything a plant process does for any [`Driver`], except touching
//! the world. Both clocks, the newest actuation, the telemetry fields of the state, the
//! last-tick flag and the end-of-run handshake, and the safe stop on every exit path.
//!
//! The host talks to the stack through a [`Link`] (iceoryx2 in [`crate::link`], an
//! in-memory one in the tests), so its duties are tested without processes.
//!
//! - [`peers`]: the [`Link`], what a wait returns, the host's errors;
//! - [`actuator`]: the driver and the actuations, shared with the intake thread;
//! - [`fault`]: the faults the host detects;
//! - [`run_loop`]: one run's loop, in either clock;
//! - [`joints`]: several joints' runs in one thread, one sleep a tick for all.

pub mod actuator;
pub mod fault;
pub mod joints;
pub mod peers;
pub mod run_loop;

use std::sync::{Arc, Mutex};
use std::time::Duration;

use protocol::services::Clock;
use protocol::Scenario;
use runtime::LoopEnd;

use crate::driver::{Driver, FailureKind, StopReason};

pub use fault::Fault;
pub use peers::{HostError, Intake, Link, Wake, STOPPED_FOR};

use actuator::{lock, Actuator, Core};
use fault::driver_fault;
use run_loop::run_loop;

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
    /// A joint of a chain: the gate's safe action (`safety.max_rejects` rejected commands
    /// in a row) is the joint's fault, which `chain.on_joint_fault` takes to the others.
    /// One stack's run goes on at the safe torque until its commands come back.
    pub safe_action_faults: bool,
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
    /// Realtime: the longest the loop waited for the gate's answer, ns (its margin to
    /// `safety.stall_s`); 0 on the stepped clock, which has no stall bound.
    pub longest_wait_ns: u64,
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
    let core = core_of(scenario, driver, options);
    let result = run_loop(scenario, &core, link, options, &name);
    let result = conclude(scenario, &core, link, result);
    take_back(core, result)
}

/// The driver and what the host knows of it, to share with the realtime intake.
fn core_of<D: Driver>(scenario: &Scenario, driver: D, options: HostOptions) -> Arc<Mutex<Core<D>>> {
    Arc::new(Mutex::new(Core {
        driver,
        act: Actuator::default(),
        failure: None,
        torque_limit_nm: scenario.safety().torque_limit_nm,
        faulted: false,
        paused: false,
        activated: false,
        safe_action_faults: options.safe_action_faults,
        safe_action_tick: None,
    }))
}

/// The end of a run, whichever way the loop left: a driver's failure told as the fault
/// it is, the intake stopped, then the safe torque and the driver's own safe stop.
fn conclude<D: Driver, L: Link>(
    scenario: &Scenario,
    core: &Arc<Mutex<Core<D>>>,
    link: &mut L,
    result: Result<HostReport, HostError>,
) -> Result<HostReport, HostError> {
    // A device that stopped itself takes no more commands: straight to its safe stop.
    let may_write = lock(core).activated
        && !matches!(&result, Err(HostError::Driver { source, .. }) if source.kind == FailureKind::Deactivate);
    let result = match result {
        Err(HostError::Driver { driver, source }) if link.last_published().is_some() => {
            let (act, bus) = {
                let c = lock(core);
                (c.act, c.driver.bus_stats())
            };
            if let Some(b) = bus {
                let _ = link.publish_bus(b);
            }
            let r = driver_fault(scenario, link, &act, &driver, &source);
            // The loop's own faults are told at their safe action; a driver's failure here,
            // before the intake's stop (up to one of its wait slices) and the teardown.
            if let Some(f) = &r.fault {
                lock(core).driver.faulted(&StopReason::Fault(f.message.clone()));
            }
            Ok(r)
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
    // The intake may still hold the core: stop it before the safe torque, so no
    // actuation follows it.
    let stopped = link.stop_intake();
    // Every way out: the safe torque first (a failing driver may refuse it; its safe
    // stop still runs), then the driver's own safe stop.
    let mut c = lock(core);
    if may_write {
        let _ = c.driver.write(scenario.safety().safe_torque_nm);
    }
    c.driver.safe_stop(&reason);
    drop(c);
    if Arc::strong_count(core) > 1 {
        return Err(HostError::Intake("the link kept the actuation intake after stopping it".into()));
    }
    match (result, stopped) {
        (Ok(r), Ok(())) => Ok(r),
        (Err(e), _) | (Ok(_), Err(e)) => Err(e),
    }
}

/// The driver back from a concluded run (None if the link kept a reference to it).
fn take_back<D: Driver>(
    core: Arc<Mutex<Core<D>>>,
    result: Result<HostReport, HostError>,
) -> (Result<HostReport, HostError>, Option<D>) {
    let driver = Arc::try_unwrap(core).ok().map(|m| m.into_inner().unwrap_or_else(|p| p.into_inner()).driver);
    (result, driver)
}

#[cfg(test)]
mod tests;
