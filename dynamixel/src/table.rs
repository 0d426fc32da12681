//! The control table of the XM540-W270 (protocol 2.0) that this backend uses, with the
//! units of each field. Source: the ROBOTIS e-Manual, XM540-W270-T/R, "Control Table of
//! EEPROM Area" and "Control Table of RAM Area" (emanual.robotis.com/docs/en/dxl/x/xm540-w270/),
//! and its "Protocol 2.0" page for instructions and status errors. The same addresses hold
//! for every X-series servo with current control (XM430, XM540, XH430, XH540).

/// Model Number (0, 2 bytes, R): 1120 for the XM540-W270.
pub const MODEL_NUMBER: u16 = 0;
/// Return Delay Time (9, 1 byte, RW, EEPROM): the servo waits this × 2 µs before its
/// status packet. Default 250 (500 µs): far too long for a 1 kHz loop; 0 is the fastest.
pub const RETURN_DELAY_TIME: u16 = 9;
/// Operating Mode (11, 1 byte, RW, EEPROM): 0 = current control.
pub const OPERATING_MODE: u16 = 11;
/// Homing Offset (20, 4 bytes, RW, EEPROM): added by the servo to Present Position, pulses.
pub const HOMING_OFFSET: u16 = 20;
/// Current Limit (38, 2 bytes, RW, EEPROM): |Goal Current| is limited to it, units of 2.69 mA.
pub const CURRENT_LIMIT: u16 = 38;
/// Torque Enable (64, 1 byte, RW): 1 = the motor drives; EEPROM is locked while it is 1.
pub const TORQUE_ENABLE: u16 = 64;
/// Hardware Error Status (70, 1 byte, R): the [`HardwareError`] bits.
pub const HARDWARE_ERROR_STATUS: u16 = 70;
/// Bus Watchdog (98, 1 byte, RW): 1–127 in units of 20 ms, 0 off. With torque on, a gap
/// between instruction packets longer than this stops the servo and sets the watchdog to
/// −1 (255); Goal values then refuse writes with a Data Range Error until 0 is written.
pub const BUS_WATCHDOG: u16 = 98;
/// The Bus Watchdog's value once it has stopped the servo (−1).
pub const WATCHDOG_FIRED: u8 = 255;
/// Goal Current (102, 2 bytes signed, RW): units of 2.69 mA.
pub const GOAL_CURRENT: u16 = 102;
/// Present Current (126, 2 bytes signed, R): units of 2.69 mA.
pub const PRESENT_CURRENT: u16 = 126;
/// Present Velocity (128, 4 bytes signed, R): units of 0.229 rev/min.
pub const PRESENT_VELOCITY: u16 = 128;
/// Present Position (132, 4 bytes signed, R): 4096 pulses per revolution.
pub const PRESENT_POSITION: u16 = 132;
/// The block read every tick: Present Current, Present Velocity, Present Position.
pub const STATE_BLOCK: (u16, u16) = (PRESENT_CURRENT, 10);

/// The XM540-W270's model number.
pub const XM540_W270: u16 = 1120;
/// The most a Current Limit may be (2047 × 2.69 mA = 5.5 A).
pub const CURRENT_LIMIT_MAX: u16 = 2047;
/// Operating Mode value for current control.
pub const MODE_CURRENT: u8 = 0;

/// One unit of current (Goal, Present, Limit), A.
pub const CURRENT_UNIT_A: f64 = 2.69e-3;
/// One unit of velocity, rad/s (0.229 rev/min).
pub const VELOCITY_UNIT_RAD_S: f64 = 0.229 * 2.0 * std::f64::consts::PI / 60.0;
/// One pulse of position, rad.
pub const POSITION_UNIT_RAD: f64 = 2.0 * std::f64::consts::PI / 4096.0;
/// One unit of Bus Watchdog, ms.
pub const WATCHDOG_UNIT_MS: u32 = 20;

/// The XM540-W270's torque per ampere at the output shaft, from its stall point at 12 V
/// (10.6 N·m at 4.4 A), N·m/A. The servo's torque is not linear in current near stall, so
/// a calibration table in the scenario overrides this (`[dynamixel] calibration`).
pub const XM540_W270_TORQUE_CONSTANT_NM_A: f64 = 10.6 / 4.4;

/// Protocol 2.0 instruction ids.
pub mod instruction {
    pub const PING: u8 = 0x01;
    pub const READ: u8 = 0x02;
    pub const WRITE: u8 = 0x03;
    pub const REBOOT: u8 = 0x08;
    pub const STATUS: u8 = 0x55;
    pub const SYNC_READ: u8 = 0x82;
    pub const SYNC_WRITE: u8 = 0x83;
}

/// The error number of a status packet (its low 7 bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum StatusError {
    ResultFail = 1,
    InstructionError = 2,
    CrcError = 3,
    DataRangeError = 4,
    DataLengthError = 5,
    DataLimitError = 6,
    AccessError = 7,
}

/// Bit 7 of a status packet's error byte: the servo has a hardware error (read
/// [`HARDWARE_ERROR_STATUS`]). `dynamixel2`'s `MotorError::check` ignores it.
pub const ALERT: u8 = 0x80;

/// The bits of Hardware Error Status (70).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HardwareError(pub u8);

impl HardwareError {
    pub const INPUT_VOLTAGE: u8 = 0x01;
    pub const OVERHEATING: u8 = 0x04;
    pub const MOTOR_ENCODER: u8 = 0x08;
    pub const ELECTRICAL_SHOCK: u8 = 0x10;
    pub const OVERLOAD: u8 = 0x20;

    /// The set bits by name.
    pub fn names(&self) -> Vec<&'static str> {
        [
            (Self::INPUT_VOLTAGE, "input voltage error"),
            (Self::OVERHEATING, "overheating"),
            (Self::MOTOR_ENCODER, "motor encoder error"),
            (Self::ELECTRICAL_SHOCK, "electrical shock"),
            (Self::OVERLOAD, "overload"),
        ]
        .into_iter()
        .filter(|(bit, _)| self.0 & bit != 0)
        .map(|(_, name)| name)
        .collect()
    }
}

impl std::fmt::Display for HardwareError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names = self.names();
        if names.is_empty() {
            write!(f, "hardware error status 0x{:02x}", self.0)
        } else {
            write!(f, "{} (hardware error status 0x{:02x})", names.join(", "), self.0)
        }
    }
}

impl StatusError {
    pub fn from_byte(error: u8) -> Option<Self> {
        use StatusError::*;
        [ResultFail, InstructionError, CrcError, DataRangeError, DataLengthError, DataLimitError, AccessError]
            .into_iter()
            .find(|e| *e as u8 == error & 0x7f)
    }

    pub fn name(&self) -> &'static str {
        match self {
            StatusError::ResultFail => "result fail",
            StatusError::InstructionError => "instruction error",
            StatusError::CrcError => "CRC error",
            StatusError::DataRangeError => "data range error",
            StatusError::DataLengthError => "data length error",
            StatusError::DataLimitError => "data limit error",
            StatusError::AccessError => "access error",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn units_match_the_e_manual() {
        // 4096 pulses are one revolution; 0.229 rev/min ≈ 0.02398 rad/s; 2047 units ≈ 5.5 A.
        assert!((POSITION_UNIT_RAD * 4096.0 - 2.0 * std::f64::consts::PI).abs() < 1e-12);
        assert!((VELOCITY_UNIT_RAD_S - 0.023980).abs() < 1e-6);
        assert!((CURRENT_LIMIT_MAX as f64 * CURRENT_UNIT_A - 5.506).abs() < 1e-3);
        assert_eq!(STATE_BLOCK, (126, 10), "Present Current .. Present Position is one 10-byte block");
        assert_eq!(PRESENT_POSITION + 4 - PRESENT_CURRENT, 10);
    }

    #[test]
    fn hardware_errors_are_named() {
        assert_eq!(HardwareError(0x24).names(), ["overheating", "overload"]);
        assert_eq!(StatusError::from_byte(0x84), Some(StatusError::DataRangeError), "the alert bit is apart");
    }
}
