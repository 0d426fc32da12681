//! The servo as a plant driver: current control, the joint state read every tick, the
//! torque written as Goal Current on events only, and the servo's own safety (Bus
//! Watchdog, Torque Enable off on every way out).

use std::time::Duration;

use crate::params::DynamixelParams;
use plant::{Driver, DriverError, JointState, StopReason};

use crate::client::{BusError, BusStats, Kind, Servo};
use crate::table::{self, HardwareError};

/// The torque → current map: the torque constant, or the scenario's calibration table.
#[derive(Debug, Clone, PartialEq)]
pub struct CurrentMap {
    torque_constant_nm_a: f64,
    table: Option<Vec<[f64; 2]>>,
}

impl CurrentMap {
    pub fn new(p: &DynamixelParams) -> Self {
        Self { torque_constant_nm_a: p.torque_constant_nm_a, table: p.calibration.clone() }
    }

    /// The current that makes `torque_nm`, A (odd: −τ needs −i).
    pub fn current_a(&self, torque_nm: f64) -> f64 {
        let Some(t) = &self.table else { return torque_nm / self.torque_constant_nm_a };
        let tau = torque_nm.abs();
        // Piecewise linear through the points (and the origin), the end slopes beyond them.
        let mut pts: Vec<[f64; 2]> = vec![[0.0, 0.0]];
        pts.extend(t.iter().filter(|p| p[0] > 0.0).copied());
        let i = pts.windows(2).position(|w| tau <= w[1][0]).unwrap_or(pts.len().saturating_sub(2));
        let (a, b) = (pts[i], pts[(i + 1).min(pts.len() - 1)]);
        let slope = if b[0] > a[0] { (b[1] - a[1]) / (b[0] - a[0]) } else { 1.0 / self.torque_constant_nm_a };
        (a[1] + (tau - a[0]) * slope).copysign(torque_nm)
    }
}

/// A Dynamixel servo driving the joint.
pub struct DynamixelArm {
    servo: Servo,
    port: String,
    map: CurrentMap,
    limit_units: i16,
    zero_pulse: i64,
    torque_on: bool,
    watchdog_ms: u32,
}

/// A bus error in words, saying what was being done (the host names the driver:
/// "dynamixel id 1 on /dev/ttyUSB0"), of the kind that says what the host must do.
fn fail(what: &str) -> impl Fn(BusError) -> DriverError + '_ {
    move |e| driver_error(&e, format!("{what}: {e}"))
}

/// A servo that reports a hardware error has shut itself down: it takes no further
/// command until rebooted. Any other bus failure (no reply within the retry budget, a
/// refusal, the port) stops the run at the safe action.
pub(crate) fn driver_error(e: &BusError, message: String) -> DriverError {
    match e {
        BusError::Hardware(_) => DriverError::deactivate(message),
        _ => DriverError::stop(message),
    }
}

/// Whether a silence of the bus this long may have let a Bus Watchdog of `watchdog_ms`
/// fire: half of it or more. The servo times the gap between packets as they arrive, the
/// host between sending them; the margin covers the difference (a packet's transfer, a
/// late write), and a false alarm costs one read.
fn may_have_fired(silence: Option<Duration>, watchdog_ms: u32) -> bool {
    silence.is_some_and(|s| s.as_micros() * 2 >= u128::from(watchdog_ms) * 1000)
}

/// After a `silence` of the bus that servo `id`'s Bus Watchdog of `watchdog_ms` may have
/// counted ([`may_have_fired`]), reads that watchdog: a servo it stopped still answers its
/// state reads, so this read, not a refused Goal Current, tells it. The fault if it fired
/// (or if the read failed); nothing is read after a shorter silence.
pub(crate) fn check_watchdog(
    servo: &mut Servo,
    id: u8,
    silence: Option<Duration>,
    watchdog_ms: u32,
) -> Result<(), DriverError> {
    if !may_have_fired(silence, watchdog_ms) {
        return Ok(());
    }
    match servo.watchdog_fired(id) {
        Ok(false) => Ok(()),
        Ok(true) => {
            let ms = silence.map_or(0.0, |s| s.as_secs_f64() * 1e3);
            Err(watchdog_stopped(&format!("reading the state after {ms:.0} ms without a packet"), watchdog_ms))
        }
        Err(e) => Err(driver_error(&e, format!("reading the Bus Watchdog: {e}"))),
    }
}

/// The servo's Bus Watchdog has stopped it (found while `what`): it takes no Goal Current
/// until the watchdog is cleared, so the joint is deactivated.
fn watchdog_stopped(what: &str, watchdog_ms: u32) -> DriverError {
    DriverError::deactivate(format!(
        "{what}: the servo's Bus Watchdog has stopped it: no packet reached it for longer than \
         dynamixel.watchdog_ms = {watchdog_ms} ms (the host stalled)"
    ))
}

/// Before tick 0 nothing names the driver yet: a set-up error names the servo.
pub(crate) fn setup_error<'a>(id: u8, port: &'a str, what: &'static str) -> impl Fn(BusError) -> DriverError + 'a {
    move |err: BusError| driver_error(&err, format!("dynamixel id {id} on {port}: {what}: {err}"))
}

/// Opens the bus of `p` on `port`.
pub(crate) fn open_bus(p: &DynamixelParams, port: &str) -> Result<Servo, DriverError> {
    let mut servo = Servo::open(port, p.baud_rate, p.id, Duration::from_secs_f64(p.reply_timeout_ms / 1e3), p.retries)
        .map_err(setup_error(p.id, port, "opening the port"))?;
    // Before set-up the servo may still use the factory Return Delay Time (500 µs).
    servo.set_return_delay(Duration::from_micros(508));
    Ok(servo)
}

/// Sets up servo `p.id` on `servo`'s bus with the torque off: checks the model, refuses a
/// servo with a hardware error, clears a watchdog error, sets current control, the
/// Current Limit and the Return Delay Time. Returns the Current Limit, units.
pub(crate) fn configure(servo: &mut Servo, p: &DynamixelParams, port: &str) -> Result<i16, DriverError> {
    let id = p.id;
    servo.id = id;
    let e = |what| setup_error(id, port, what);
    let model = servo.ping().map_err(e("ping"))?;
    if model != p.model {
        return Err(DriverError::stop(format!(
            "dynamixel id {id} on {port}: Model Number {model}, but the scenario expects {} (dynamixel.model)",
            p.model
        )));
    }
    servo.write(Kind::Other, table::TORQUE_ENABLE, &[0]).map_err(e("torque off"))?;
    let hw = servo.read_u8(table::HARDWARE_ERROR_STATUS).map_err(e("reading Hardware Error Status"))?;
    if hw != 0 {
        return Err(DriverError::stop(format!(
            "dynamixel id {id} on {port}: {}: fix the cause, then reboot the servo (power or the Reboot instruction)",
            HardwareError(hw)
        )));
    }
    servo.write(Kind::Other, table::BUS_WATCHDOG, &[0]).map_err(e("clearing the Bus Watchdog"))?;
    servo
        .write(Kind::Other, table::RETURN_DELAY_TIME, &[(p.return_delay_us / 2) as u8])
        .map_err(e("setting Return Delay Time"))?;
    servo.set_return_delay(Duration::from_micros(u64::from(p.return_delay_us)));
    servo.write(Kind::Other, table::OPERATING_MODE, &[table::MODE_CURRENT]).map_err(e("current control mode"))?;
    let limit_units = ((p.current_limit_a / table::CURRENT_UNIT_A).floor() as u16).min(table::CURRENT_LIMIT_MAX);
    servo.write(Kind::Other, table::CURRENT_LIMIT, &limit_units.to_le_bytes()).map_err(e("setting Current Limit"))?;
    Ok(limit_units as i16)
}

/// The joint state in the state block `b` (Present Current, Velocity, Position), with
/// q = 0 at `zero_pulse`.
pub(crate) fn joint_state(b: &[u8], zero_pulse: i64) -> JointState {
    let velocity = i32::from_le_bytes([b[2], b[3], b[4], b[5]]);
    let position = i32::from_le_bytes([b[6], b[7], b[8], b[9]]);
    JointState {
        q_rad: (i64::from(position) - zero_pulse) as f64 * table::POSITION_UNIT_RAD,
        q_dot_rad_s: f64::from(velocity) * table::VELOCITY_UNIT_RAD_S,
    }
}

/// Goal Current units for `torque_nm` through `map`, clamped to `limit_units` (and whether
/// it was).
pub(crate) fn goal_units(map: &CurrentMap, limit_units: i16, torque_nm: f64) -> (i16, bool) {
    let units = (map.current_a(torque_nm) / table::CURRENT_UNIT_A).round();
    let limit = f64::from(limit_units);
    if units.abs() > limit {
        ((limit.copysign(units)) as i16, true)
    } else {
        (units as i16, false)
    }
}

impl DynamixelArm {
    /// Configures the servo: opens the bus, checks the model, clears a watchdog error,
    /// sets current control, the Current Limit and the Return Delay Time, reads the first
    /// state and zeroes Goal Current, all with the torque off. The torque comes on, with
    /// the Bus Watchdog armed, only at [`Driver::activate`], right before tick 0.
    pub fn open(p: &DynamixelParams, port: &str) -> Result<Self, DriverError> {
        let id = p.id;
        let mut servo = open_bus(p, port)?;
        let limit_units = configure(&mut servo, p, port)?;
        let mut arm = Self {
            servo,
            port: port.to_owned(),
            map: CurrentMap::new(p),
            limit_units,
            zero_pulse: p.zero_position_pulse,
            torque_on: false,
            watchdog_ms: p.watchdog_ms,
        };
        arm.read_state()?;
        arm.servo.write(Kind::Other, table::GOAL_CURRENT, &0i16.to_le_bytes()).map_err(setup_error(
            id,
            port,
            "zero Goal Current",
        ))?;
        Ok(arm)
    }

    fn read_state(&mut self) -> Result<JointState, DriverError> {
        let (address, len) = table::STATE_BLOCK;
        let b = self.servo.read(Kind::StateRead, address, len).map_err(fail("reading the state"))?;
        Ok(joint_state(&b, self.zero_pulse))
    }

    pub fn stats(&self) -> &BusStats {
        &self.servo.stats
    }

    /// Goal Current units for `torque_nm`, clamped to the Current Limit (and whether it was).
    pub fn goal_units(&self, torque_nm: f64) -> (i16, bool) {
        goal_units(&self.map, self.limit_units, torque_nm)
    }
}

impl Driver for DynamixelArm {
    fn name(&self) -> String {
        format!("dynamixel id {} on {}", self.servo.id, self.port)
    }

    /// Arms the Bus Watchdog, then enables the torque (Goal Current is 0): from here on
    /// a host that stops talking for `dynamixel.watchdog_ms` is stopped by the servo.
    fn activate(&mut self) -> Result<(), DriverError> {
        let units = (self.watchdog_ms / table::WATCHDOG_UNIT_MS) as u8;
        self.servo.write(Kind::Other, table::BUS_WATCHDOG, &[units]).map_err(fail("arming the Bus Watchdog"))?;
        self.servo.write(Kind::Other, table::TORQUE_ENABLE, &[1]).map_err(fail("torque on"))?;
        self.torque_on = true;
        Ok(())
    }

    /// The state, and after a silence the Bus Watchdog ([`check_watchdog`]): a run whose
    /// gate sends no event after a stall writes no Goal Current that could be refused.
    fn read(&mut self, _t_s: f64) -> Result<JointState, DriverError> {
        let silence = self.servo.take_silence();
        let state = self.read_state()?;
        if self.torque_on {
            let id = self.servo.id;
            check_watchdog(&mut self.servo, id, silence, self.watchdog_ms)?;
        }
        Ok(state)
    }

    fn write(&mut self, torque_nm: f64) -> Result<(), DriverError> {
        let (units, clamped) = self.goal_units(torque_nm);
        if clamped {
            self.servo.stats.counts.clamped += 1;
        }
        match self.servo.write(Kind::GoalWrite, table::GOAL_CURRENT, &units.to_le_bytes()) {
            // Goal Current refuses writes after the Bus Watchdog fired: say that.
            Err(BusError::Refused(e)) if e == table::StatusError::DataRangeError.name() => {
                let fired = self.servo.watchdog_fired(self.servo.id).is_ok_and(|f| f);
                Err(if fired {
                    watchdog_stopped("writing Goal Current", self.watchdog_ms)
                } else {
                    DriverError::stop(format!("writing Goal Current {units}: the servo refused it: {e}"))
                })
            }
            other => other.map_err(fail("writing Goal Current")),
        }
    }

    fn safe_stop(&mut self, reason: &StopReason) {
        // Torque Enable = 0 on every way out: the servo's own safe state. Errors are
        // reported, not returned: the next line of defence is the Bus Watchdog.
        if let Err(e) = self.servo.write(Kind::Other, table::GOAL_CURRENT, &0i16.to_le_bytes()) {
            if !matches!(e, BusError::Hardware(_)) {
                runtime::say!("plant: dynamixel id {}: zero Goal Current at the safe stop failed: {e}", self.servo.id);
            }
        }
        match self.servo.write(Kind::Other, table::TORQUE_ENABLE, &[0]) {
            Ok(()) => self.torque_on = false,
            // The write went through; the alert says the servo shut down by itself.
            Err(BusError::Hardware(h)) => {
                self.torque_on = false;
                runtime::say!(
                    "plant: dynamixel id {}: {h}: the servo turned its torque off; reboot it (power, or the Reboot \
                     instruction) once the cause is fixed",
                    self.servo.id
                );
            }
            Err(e) => runtime::say!(
                "plant: dynamixel id {}: torque off at the safe stop ({reason}) failed: {e}; the Bus Watchdog stops the servo",
                self.servo.id
            ),
        }
    }

    fn bus_stats(&self) -> Option<protocol::messages::PlantBus> {
        Some(self.servo.stats.sample())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Bus Watchdog is read after a silence of half its period or more, never
    /// before the first packet.
    #[test]
    fn a_silence_of_half_the_watchdog_may_have_fired_it() {
        let ms = |m| Some(Duration::from_millis(m));
        assert!(!may_have_fired(None, 100));
        assert!(!may_have_fired(ms(49), 100));
        assert!(may_have_fired(ms(50), 100));
        assert!(may_have_fired(ms(300), 100));
        assert!(!may_have_fired(ms(300), 1000));
    }

    #[test]
    fn the_linear_map_is_the_torque_constant_and_the_table_interpolates() {
        let mut p = DynamixelParams::default();
        let m = CurrentMap::new(&p);
        assert!((m.current_a(10.6) - 4.4).abs() < 1e-12);
        assert!((m.current_a(-5.3) + 2.2).abs() < 1e-12);
        p.calibration = Some(vec![[1.0, 0.5], [5.0, 1.5], [10.0, 4.5]]);
        let m = CurrentMap::new(&p);
        assert!((m.current_a(0.5) - 0.25).abs() < 1e-12, "from the origin to the first point");
        assert!((m.current_a(3.0) - 1.0).abs() < 1e-12);
        assert!((m.current_a(-7.5) + 3.0).abs() < 1e-12);
        assert!((m.current_a(12.0) - 5.7).abs() < 1e-12, "the last slope beyond the table");
    }
}
