//! The driver trait: the part of a plant that touches the world, in the spirit of
//! ros2_control's hardware interface (`read` / `write`) and copper-rs's source and sink
//! tasks. The host ([`crate::host`]) calls it; it never sees the stack.

use protocol::Scenario;

use crate::arm::{Arm, ArmState};

/// The joint as a driver reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointState {
    /// Joint angle x1 = q, rad.
    pub q_rad: f64,
    /// Joint velocity x2 = q', rad/s.
    pub q_dot_rad_s: f64,
}

impl From<ArmState> for JointState {
    fn from(s: ArmState) -> Self {
        Self { q_rad: s.q_rad, q_dot_rad_s: s.q_dot_rad_s }
    }
}

/// A driver's failure, in its own words (which device, what it said).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct DriverError(pub String);

/// Why the host stops the actuator.
#[derive(Debug, Clone, PartialEq)]
pub enum StopReason {
    /// The run reached its last tick.
    Finished,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// A peer (controller, gate, monitor) left without its end-of-run marker.
    PeerLost(String),
    /// The host or the driver failed.
    Failed(String),
    /// The host stopped the run on a fault (a stalled or lost peer, the joint out of limits).
    Fault(String),
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StopReason::Finished => f.write_str("end of run"),
            StopReason::Interrupted => f.write_str("interrupted"),
            StopReason::PeerLost(why) => f.write_str(why),
            StopReason::Failed(why) => write!(f, "failure: {why}"),
            StopReason::Fault(why) => write!(f, "fault: {why}"),
        }
    }
}

/// One joint's hardware (or its model). The host calls, per tick k at t = k·h:
/// [`Driver::read`], then (when the gate sent a new torque) [`Driver::write`], then
/// [`Driver::advance`]; and [`Driver::safe_stop`] once on every way out.
///
/// In the realtime clock `write` is called the moment an actuation arrives (from the
/// host's receiving thread, so a driver must be `Send`); in the stepped clock, within the
/// tick, after the gate has decided it.
pub trait Driver: Send {
    /// What to call it in messages ("simulated arm", "servo 1 on /dev/ttyUSB0").
    fn name(&self) -> String;
    /// The joint state now, at the start of the tick at `t_s`.
    fn read(&mut self, t_s: f64) -> Result<JointState, DriverError>;
    /// Applies `torque_nm`, N·m. Hardware commands it at once; the simulated arm holds it
    /// from its next [`Driver::advance`] on (a zero-order hold).
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError>;
    /// The interval [t, t + h] is starting. The simulated arm integrates it; hardware
    /// does nothing, the world moves by itself.
    fn advance(&mut self, _t_s: f64, _h_s: f64) -> Result<(), DriverError> {
        Ok(())
    }
    /// Brings the actuator to its safe state (torque off). Called once on every exit path
    /// with the reason, right after the host wrote the scenario's safe torque; it must not
    /// fail, so it reports trouble itself.
    fn safe_stop(&mut self, reason: &StopReason);
    /// The traffic on the device's bus so far, for a driver that has one (the host
    /// publishes it on arm/plant/bus about once a second and at the end).
    fn bus_stats(&self) -> Option<protocol::messages::PlantBus> {
        None
    }
}

/// The simulated arm of SPEC §1 as a driver: [`Arm`] with the torque it holds.
#[derive(Debug, Clone)]
pub struct SimulatedArm {
    arm: Arm,
    torque_nm: f64,
}

impl SimulatedArm {
    pub fn new(scenario: &Scenario) -> Self {
        Self { arm: Arm::new(scenario), torque_nm: 0.0 }
    }

    pub fn torque_nm(&self) -> f64 {
        self.torque_nm
    }
}

impl Driver for SimulatedArm {
    fn name(&self) -> String {
        "simulated arm".into()
    }
    fn read(&mut self, _t_s: f64) -> Result<JointState, DriverError> {
        Ok(self.arm.state().into())
    }
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        self.torque_nm = torque_nm;
        Ok(())
    }
    fn advance(&mut self, t_s: f64, h_s: f64) -> Result<(), DriverError> {
        self.arm.step(t_s, h_s, self.torque_nm);
        Ok(())
    }
    /// The simulated arm has no torque-off: it keeps the safe torque the host wrote.
    fn safe_stop(&mut self, _reason: &StopReason) {}
}
