//! A driver with a device table of its own, written from docs/drivers.md without touching
//! the contract crate: the simulated arm behind an actuator with a deadband, whose
//! settings are the scenario's `[device.deadband_arm]`:
//!
//! ```toml
//! [device.deadband_arm]
//! deadband_nm = 0.2   # a commanded |torque| below this is not applied (stiction), N·m
//! ```
//!
//! `deadband_arm --check --config FILE` (and `arm check --plant-cmd deadband_arm`) reads
//! and checks the table without opening anything; `launch.sh --plant-cmd deadband_arm`
//! runs it as the plant.

use plant::arm::Interval;
use plant::{Driver, DriverError, JointState, SimulatedArm, StopReason};
use protocol::config::{require, ConfigError, DeviceTable};

/// `[device.deadband_arm]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
struct Deadband {
    /// A commanded |torque| below this is not applied, N·m.
    deadband_nm: f64,
}

impl Default for Deadband {
    fn default() -> Self {
        Self { deadband_nm: 0.0 }
    }
}

impl DeviceTable for Deadband {
    const NAME: &'static str = "deadband_arm";

    fn check(&self) -> Result<(), ConfigError> {
        let d = self.deadband_nm;
        require(d.is_finite() && (0.0..=5.0).contains(&d), "device.deadband_arm.deadband_nm", d, "must be 0–5 N·m")
    }
}

/// The simulated arm, every torque through the deadband.
struct DeadbandArm {
    arm: SimulatedArm,
    deadband: Deadband,
}

impl Driver for DeadbandArm {
    fn name(&self) -> String {
        format!("simulated arm behind a {} N·m deadband", self.deadband.deadband_nm)
    }
    fn read(&mut self, t_s: f64) -> Result<JointState, DriverError> {
        self.arm.read(t_s)
    }
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        let applied = if torque_nm.abs() < self.deadband.deadband_nm { 0.0 } else { torque_nm };
        self.arm.write(applied)
    }
    fn advance(&mut self, t_s: f64, h_s: f64) -> Result<(), DriverError> {
        self.arm.advance(t_s, h_s)
    }
    fn safe_stop(&mut self, reason: &StopReason) {
        self.arm.safe_stop(reason)
    }
    fn interval(&self) -> Option<&Interval> {
        self.arm.interval()
    }
}

fn main() {
    plant::cli::main_with_table(|scenario, deadband: Deadband, _args| {
        Ok(DeadbandArm { arm: SimulatedArm::new(scenario), deadband })
    })
}
