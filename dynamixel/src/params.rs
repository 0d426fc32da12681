//! The `[dynamixel]` table of a scenario, typed and checked here: the device settings of
//! one servo on its bus. `protocol` passes the table through as written, so the contract
//! crate carries no device settings.

use protocol::config::{require, ConfigError, DeviceTable};
use protocol::Scenario;
use serde::{Deserialize, Serialize};

/// The Dynamixel backend's device settings (`[dynamixel]`; the `plant-dynamixel` driver
/// and the emulated servo read them; the simulated plant ignores them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DynamixelParams {
    /// Serial port (`--port` overrides), e.g. /dev/ttyUSB0.
    pub port: Option<String>,
    /// Baud rate, bit/s (the servo's own Baud Rate (8) must match).
    pub baud_rate: u32,
    /// The servo's id on the bus.
    pub id: u8,
    /// The expected Model Number (1120: XM540-W270); a different servo is refused.
    pub model: u16,
    /// Torque per ampere at the output, N·m/A: the linear map torque → Goal Current.
    pub torque_constant_nm_a: f64,
    /// Optional calibration, pairs [torque N·m, current A] rising in both, replacing the
    /// linear map (interpolated between points, the end slopes beyond them).
    pub calibration: Option<Vec<[f64; 2]>>,
    /// Written to Current Limit (38) at start: |current| is clamped to it (each clamp
    /// counted), A.
    pub current_limit_a: f64,
    /// The Present Position that is q = 0, pulses (q = (position − zero) · 2π/4096).
    pub zero_position_pulse: i64,
    /// Bus Watchdog (98): the servo stops by itself when no packet came for this long, ms
    /// (a multiple of 20, 20–2540).
    pub watchdog_ms: u32,
    /// Written to Return Delay Time (9), µs (even, 0–508).
    pub return_delay_us: u32,
    /// How long to wait for a status packet beyond its transfer time, ms.
    pub reply_timeout_ms: f64,
    /// Retries of a transaction that timed out or came back corrupted, before the
    /// driver gives up and the plant stops on the fault.
    pub retries: u32,
}

/// A `--reply-timeout-ms` on a driver's command line: ms in (0, 1000].
pub fn reply_timeout_ms(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1000.0 => Ok(v),
        _ => Err(format!("{s}: must be a number of ms in (0, 1000]")),
    }
}

impl Default for DynamixelParams {
    fn default() -> Self {
        Self {
            port: None,
            baud_rate: 1_000_000,
            id: 1,
            model: 1120,
            torque_constant_nm_a: 10.6 / 4.4,
            calibration: None,
            current_limit_a: 4.4,
            zero_position_pulse: 0,
            watchdog_ms: 100,
            return_delay_us: 0,
            reply_timeout_ms: 1.0,
            retries: 2,
        }
    }
}

/// The Dynamixel backend's device table. It is `[dynamixel]` (older than the scenario's
/// `[device.NAME]` tables, and kept where every shipped scenario has it).
impl DeviceTable for DynamixelParams {
    const NAME: &'static str = "dynamixel";

    fn path() -> String {
        Self::NAME.into()
    }

    fn table(scenario: &Scenario) -> Option<&toml::Table> {
        scenario.dynamixel()
    }

    /// The rules of the servo's control table.
    fn check(&self) -> Result<(), ConfigError> {
        self.check_rules()
    }
}

impl DynamixelParams {
    /// The scenario's `[dynamixel]` table, typed (unknown keys and wrong types refused)
    /// and checked against the rules of the servo's control table; the defaults when the
    /// scenario has no such table.
    pub fn from_scenario(scenario: &Scenario) -> Result<Self, ConfigError> {
        <Self as DeviceTable>::from_scenario(scenario)
    }

    fn check_rules(&self) -> Result<(), ConfigError> {
        let d = self;
        require(
            d.baud_rate >= 9600 && d.baud_rate <= 10_500_000,
            "dynamixel.baud_rate",
            d.baud_rate as f64,
            "must be 9600–10.5 M bit/s",
        )?;
        require(d.id <= 252, "dynamixel.id", d.id as f64, "must be 0–252 (253 and up are reserved, 254 is broadcast)")?;
        require(
            d.torque_constant_nm_a.is_finite() && d.torque_constant_nm_a > 0.0,
            "dynamixel.torque_constant_nm_a",
            d.torque_constant_nm_a,
            "must be a positive number",
        )?;
        require(
            d.current_limit_a.is_finite() && d.current_limit_a > 0.0 && d.current_limit_a <= 2047.0 * 2.69e-3,
            "dynamixel.current_limit_a",
            d.current_limit_a,
            "must be in (0, 5.506] A (Current Limit is at most 2047 × 2.69 mA)",
        )?;
        require(
            d.watchdog_ms >= 20 && d.watchdog_ms <= 2540 && d.watchdog_ms.is_multiple_of(20),
            "dynamixel.watchdog_ms",
            d.watchdog_ms as f64,
            "must be a multiple of 20 ms in 20–2540 (Bus Watchdog counts 20 ms units, 1–127)",
        )?;
        require(
            d.return_delay_us <= 508 && d.return_delay_us.is_multiple_of(2),
            "dynamixel.return_delay_us",
            d.return_delay_us as f64,
            "must be even, 0–508 µs (Return Delay Time counts 2 µs units)",
        )?;
        require(
            d.reply_timeout_ms.is_finite() && d.reply_timeout_ms > 0.0 && d.reply_timeout_ms <= 1000.0,
            "dynamixel.reply_timeout_ms",
            d.reply_timeout_ms,
            "must be in (0, 1000] ms",
        )?;
        require(d.retries <= 10, "dynamixel.retries", d.retries as f64, "must be 0–10")?;
        if let Some(table) = &d.calibration {
            let rising = table.windows(2).all(|w| w[1][0] > w[0][0] && w[1][1] > w[0][1]);
            let finite = table.iter().flatten().all(|v| v.is_finite());
            require(
                table.len() >= 2 && rising && finite,
                "dynamixel.calibration",
                table.len() as f64,
                "needs at least 2 finite [torque N·m, current A] pairs, rising in both",
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(toml_text: &str) -> Result<DynamixelParams, ConfigError> {
        let raw = protocol::RawScenario::from_toml(&format!("name = \"t\"\n{toml_text}")).expect("test TOML parses");
        DynamixelParams::from_scenario(&raw.validate().expect("the rest of the scenario is valid"))
    }

    #[test]
    fn each_rule_names_its_key() {
        for (toml, key, rule) in [
            ("[dynamixel]\nwatchdog_ms = 30", "dynamixel.watchdog_ms", "multiple of 20"),
            ("[dynamixel]\nreturn_delay_us = 3", "dynamixel.return_delay_us", "even"),
            ("[dynamixel]\ncurrent_limit_a = 6.0", "dynamixel.current_limit_a", "2047"),
            ("[dynamixel]\ncalibration = [[1.0, 2.0], [0.5, 3.0]]", "dynamixel.calibration", "rising"),
            ("[dynamixel]\nid = 254", "dynamixel.id", "broadcast"),
            ("[dynamixel]\nbaud_rate = 1200", "dynamixel.baud_rate", "9600"),
            ("[dynamixel]\nretries = 11", "dynamixel.retries", "0–10"),
            ("[dynamixel]\nreply_timeout_ms = 0.0", "dynamixel.reply_timeout_ms", "(0, 1000]"),
        ] {
            let msg = read(toml).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(msg.contains(key) && msg.contains(rule), "{toml:?}: {msg}");
        }
    }

    #[test]
    fn the_table_is_typed_here_and_defaults_when_absent() {
        assert_eq!(read("").unwrap(), DynamixelParams::default());
        let d = read("[dynamixel]\nid = 7\nport = \"/dev/ttyUSB1\"").unwrap();
        assert_eq!((d.id, d.port.as_deref(), d.watchdog_ms), (7, Some("/dev/ttyUSB1"), 100));
        let e = read("[dynamixel]\nbaud = 57600").err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("[dynamixel]") && e.contains("baud"), "{e}");
    }

    #[test]
    fn the_shipped_servo_scenario_reads() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/dynamixel-xm540.toml");
        let s = Scenario::load(&path).unwrap();
        let d = DynamixelParams::from_scenario(&s).unwrap();
        assert_eq!(d.model, 1120);
    }
}
