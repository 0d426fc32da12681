//! The driver trait: the part of a plant that touches the world, in the spirit of
//! ros2_control's hardware interface (`read` / `write`) and copper-rs's source and sink
//! tasks. The host ([`crate::host`]) calls it; it never sees the stack.

use protocol::Scenario;

use crate::arm::{Arm, ArmState, Interval};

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

/// What the host must do about a driver's failure: decided by the kind, never by the
/// words (as ros2_control's `read`/`write` return OK, ERROR or DEACTIVATE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailureKind {
    /// Transient (a reply lost on the bus after the driver's own retries): the host makes
    /// the same call once more within the tick; a second failure stops the run.
    Retry,
    /// The run must stop: the host takes the safe action (the scenario's safe torque,
    /// then the driver's safe stop) and publishes the fault.
    Stop,
    /// The device has stopped itself or refuses commands (its watchdog fired, a hardware
    /// error): the host writes nothing more to it and goes straight to its safe stop.
    Deactivate,
}

/// A driver's failure: its kind, and in its own words which device and what it said.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct DriverError {
    pub kind: FailureKind,
    pub message: String,
    /// Not this driver's own failure: the chain of joints it belongs to stopped (another
    /// joint on its bus faulted). The fault record says so (`joint-stopped`).
    pub with_chain: bool,
}

impl DriverError {
    /// A failure that ends the run at the safe action.
    pub fn stop(message: impl Into<String>) -> Self {
        Self { kind: FailureKind::Stop, message: message.into(), with_chain: false }
    }

    /// The run must stop because another joint of the chain faulted: the safe action,
    /// recorded as `joint-stopped`, not as this driver's failure.
    pub fn stopped_with_chain(message: impl Into<String>) -> Self {
        Self { with_chain: true, ..Self::stop(message) }
    }

    /// A transient failure the host may retry once.
    pub fn retry(message: impl Into<String>) -> Self {
        Self { kind: FailureKind::Retry, message: message.into(), with_chain: false }
    }

    /// A device that has stopped itself: no further command may be sent.
    pub fn deactivate(message: impl Into<String>) -> Self {
        Self { kind: FailureKind::Deactivate, message: message.into(), with_chain: false }
    }
}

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

/// One joint's hardware (or its model), with the lifecycle of ros2_control's hardware
/// interfaces:
/// - **configure**: making the driver (its constructor) opens the device, checks it,
///   sets it up and leaves the torque off;
/// - **activate**: [`Driver::activate`], called by the host once, after the start-up wait
///   and right before tick 0: only now may the actuator hold torque or a device watchdog
///   run, so a wait of any length (10 s, 60 s across hosts) holds no torque and trips
///   nothing;
/// - **run**: per tick k at t = k·h, [`Driver::read`], then (when the gate sent a new
///   torque) [`Driver::write`], then [`Driver::advance`];
/// - **deactivate**: [`Driver::safe_stop`], once on every way out, activated or not.
///
/// In the realtime clock `write` is called the moment an actuation arrives (from the
/// host's receiving thread, so a driver must be `Send`); in the stepped clock, within the
/// tick, after the gate has decided it.
pub trait Driver: Send {
    /// What to call it in messages ("simulated arm", "servo 1 on /dev/ttyUSB0").
    fn name(&self) -> String;
    /// Tick 0 is next: enable the torque and arm the device's watchdog. Called once,
    /// after the start-up wait; a failure ends the run before any state is published.
    fn activate(&mut self) -> Result<(), DriverError> {
        Ok(())
    }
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
    /// The joint has faulted (`reason`): said once, at its safe action (before the safe
    /// torque, the intake's stop and the ports' teardown), so whatever waits on this joint's
    /// fault (a chain's other joints) need not wait for the run's end. `safe_stop` follows.
    fn faulted(&mut self, _reason: &StopReason) {}
    /// The traffic on the device's bus so far, for a driver that has one (the host
    /// publishes it on arm/plant/bus about once a second and at the end).
    fn bus_stats(&self) -> Option<protocol::messages::PlantBus> {
        None
    }
    /// What a simulated plant integrated over the interval that ended at the last
    /// [`Driver::read`]: the host records it in the state, so that a replay can
    /// re-integrate the run (`arm replay --resim`). Hardware has none.
    fn interval(&self) -> Option<&Interval> {
        None
    }
}

/// The simulated arm of SPEC §1 as a driver: [`Arm`] with the torque it holds.
///
/// Stepped clock: each interval is integrated when it starts, with the torque the gate
/// decided for it (the reference's zero-order hold, bit for bit). Realtime clock
/// ([`SimulatedArm::switching_on_arrival`]): an actuation arrives during the interval,
/// some 100 µs after the sample, not at its start; so the interval is integrated when it
/// ends, with the torque switched at the instant each actuation arrived (CLOCK_MONOTONIC,
/// measured from the sample), as a real arm would feel it.
#[derive(Debug, Clone)]
pub struct SimulatedArm {
    arm: Arm,
    torque_nm: f64,
    on_arrival: bool,
    /// Realtime: when the current interval's sample was taken, ns.
    sampled_ns: Option<u64>,
    /// Realtime: the interval advanced but not yet integrated (from the instant its
    /// sample was taken, ns), with the switches that arrived during it.
    pending: Option<(u64, Interval)>,
    /// The last interval integrated, for the records.
    settled: Option<Interval>,
}

impl SimulatedArm {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            arm: Arm::new(scenario),
            torque_nm: 0.0,
            on_arrival: false,
            sampled_ns: None,
            pending: None,
            settled: None,
        }
    }

    /// Switches each torque at the instant it arrived within the interval (the realtime
    /// clock), instead of holding it from the next interval on.
    pub fn switching_on_arrival(mut self) -> Self {
        self.on_arrival = true;
        self
    }

    pub fn torque_nm(&self) -> f64 {
        self.torque_nm
    }

    /// The torque `torque_nm`, arrived at `at_ns` (CLOCK_MONOTONIC).
    fn write_at(&mut self, torque_nm: f64, at_ns: u64) {
        if let Some((start_ns, interval)) = &mut self.pending {
            interval.switches.push((at_ns.saturating_sub(*start_ns), torque_nm));
        }
        self.torque_nm = torque_nm;
    }

    /// Integrates the pending interval ([`Arm::integrate`]).
    fn settle(&mut self) {
        if let Some((_, interval)) = self.pending.take() {
            self.arm.integrate(&interval);
            self.settled = Some(interval);
        }
    }
}

impl Driver for SimulatedArm {
    fn name(&self) -> String {
        "simulated arm".into()
    }
    fn read(&mut self, _t_s: f64) -> Result<JointState, DriverError> {
        if self.on_arrival {
            self.settle();
            self.sampled_ns = Some(protocol::messages::monotonic_ns());
        }
        Ok(self.arm.state().into())
    }
    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        self.write_at(torque_nm, protocol::messages::monotonic_ns());
        Ok(())
    }
    fn advance(&mut self, t_s: f64, h_s: f64) -> Result<(), DriverError> {
        let interval = Interval { t_s, h_s, torque_nm: self.torque_nm, switches: Vec::new() };
        if !self.on_arrival {
            self.arm.step(t_s, h_s, self.torque_nm);
            self.settled = Some(interval);
            return Ok(());
        }
        self.settle();
        let start_ns = self.sampled_ns.take().unwrap_or_else(protocol::messages::monotonic_ns);
        self.pending = Some((start_ns, interval));
        Ok(())
    }
    /// The simulated arm has no torque-off: it keeps the safe torque the host wrote.
    fn safe_stop(&mut self, _reason: &StopReason) {}
    fn interval(&self) -> Option<&Interval> {
        self.settled.as_ref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arms() -> (SimulatedArm, SimulatedArm) {
        let s = Scenario::paper();
        (SimulatedArm::new(&s), SimulatedArm::new(&s).switching_on_arrival())
    }

    /// Starts interval k on the realtime arm with its sample taken at `start_ns`.
    fn begin(arm: &mut SimulatedArm, t: f64, h: f64, start_ns: u64) {
        arm.read(t).unwrap();
        arm.sampled_ns = Some(start_ns);
        arm.advance(t, h).unwrap();
    }

    #[test]
    fn without_a_switch_the_realtime_arm_is_the_stepped_arm_bit_for_bit() {
        let (mut stepped, mut realtime) = arms();
        let h = 0.001;
        for k in 0..50 {
            let t = k as f64 * h;
            if k == 0 {
                // An actuation before the interval starts: both hold it for the whole of it.
                stepped.write(3.0).unwrap();
                realtime.write(3.0).unwrap();
            }
            let a = stepped.read(t).unwrap();
            stepped.advance(t, h).unwrap();
            begin(&mut realtime, t, h, 1_000_000 * k);
            assert_eq!(realtime.arm.state(), stepped_state(a), "tick {k}");
        }
    }

    fn stepped_state(j: JointState) -> crate::arm::ArmState {
        crate::arm::ArmState { q_rad: j.q_rad, q_dot_rad_s: j.q_dot_rad_s }
    }

    #[test]
    fn a_torque_acts_from_the_instant_it_arrived() {
        let h = 0.001;
        let s = Scenario::paper();
        let x0 = Arm::new(&s).state();
        // By hand: 0 N·m for the first 300 µs, then 20 N·m for the remaining 700 µs.
        let mut by_hand = Arm::new(&s);
        by_hand.step(0.0, 0.0003, 0.0);
        by_hand.step(0.0003, 0.0007, 20.0);
        let (_, mut realtime) = arms();
        begin(&mut realtime, 0.0, h, 5_000);
        realtime.write_at(20.0, 5_000 + 300_000);
        let got = realtime.read(h).unwrap();
        assert_eq!(stepped_state(got), by_hand.state());
        // Between holding 0 N·m and holding 20 N·m over the whole interval.
        let (mut none, mut all) = (Arm::new(&s), Arm::new(&s));
        none.step(0.0, h, 0.0);
        all.step(0.0, h, 20.0);
        assert!(none.state().q_dot_rad_s < got.q_dot_rad_s && got.q_dot_rad_s < all.state().q_dot_rad_s);
        assert_ne!(got.q_dot_rad_s, x0.q_dot_rad_s);
        // One that arrives after the interval's end acts from the next one only.
        let (_, mut late) = arms();
        begin(&mut late, 0.0, h, 5_000);
        late.write_at(20.0, 5_000 + 2_000_000);
        assert_eq!(stepped_state(late.read(h).unwrap()), none.state());
        assert_eq!(late.torque_nm(), 20.0);
    }
}
