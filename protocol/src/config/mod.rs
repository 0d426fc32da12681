//! Scenario configuration: every parameter of SPEC §1–5, read from TOML, overridden from
//! the command line, validated once.
//!
//! Two layers, as in ripgrep's `lowargs`/`hiargs`: [`RawScenario`] is what the file and
//! the flags say (serde, every key optional with the paper's default), [`Scenario`] is
//! the validated form the cores use. Every key carries its unit in its name where it has
//! one. A value that breaks a rule is rejected with the key, the value and the rule.
//!
//! `tables` holds the tables a scenario file has (one struct a `[section]`, the paper's
//! defaults); `rules` checks each rule of SPEC §3 once, naming the key, the value and the rule.

mod rules;
mod tables;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::reference::Trajectory;

pub use tables::*;

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The scenario file could not be read.
    #[error("reading scenario file {path}: {cause}")]
    Read { path: PathBuf, cause: std::io::Error },
    /// A relative scenario path found neither here nor in the workspace.
    #[error("scenario file {path} not found: looked in {}", looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(" and "))]
    NotFound { path: PathBuf, looked: Vec<PathBuf> },
    /// The scenario file is not valid TOML or has unknown keys / wrong types.
    #[error("parsing scenario file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// A table passed through to the crate that reads it (`[dynamixel]`, a driver's
    /// `[device.NAME]`) is not what that crate expects: an unknown key, a wrong type.
    #[error("scenario table [{table}]: {message}")]
    Table { table: String, message: String },
    /// The scenario file is larger than [`MAX_SCENARIO_BYTES`].
    #[error("scenario file {path} is {bytes} bytes: a scenario is at most {MAX_SCENARIO_BYTES} bytes (1 MiB)")]
    TooLarge { path: PathBuf, bytes: u64 },
    /// The `[reference]` table describes no motion, or one outside the safety limits.
    #[error("invalid scenario: {0}")]
    Reference(String),
    /// A parameter breaks one of the rules of SPEC §3 or an obvious physical rule.
    #[error("invalid scenario: `{key}` = {value} breaks the rule: {rule}")]
    Invalid {
        /// The TOML key, `section.key`.
        key: &'static str,
        /// The offending value as written.
        value: String,
        /// The rule in words.
        rule: String,
    },
}

/// A scenario as the file says it, before validation. Every section and key may be
/// omitted; what is omitted takes the paper's value.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawScenario {
    /// A one-line name for reports.
    pub name: Option<String>,
    pub plant: PlantParams,
    pub disturbance: Disturbance,
    pub reference: Reference,
    pub initial: InitialState,
    pub controller: ControllerParams,
    pub rbf: RbfParams,
    pub trigger: TriggerParams,
    /// The PID baseline's gains (used only by `controller.law = "pid"`).
    pub pid: crate::law::PidParams,
    pub simulation: SimulationParams,
    pub safety: SafetyParams,
    /// The `[dynamixel]` table, passed through as written: the device settings of the
    /// Dynamixel backend, read and checked by the `dynamixel` crate (the simulated plant
    /// ignores them).
    pub dynamixel: Option<toml::Table>,
    /// `[device.NAME]`: each driver's own table, passed through as written to the driver
    /// that names it ([`DeviceTable`]), so a new driver adds no field here.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub device: std::collections::BTreeMap<String, toml::Table>,
}

impl RawScenario {
    /// Reads a TOML scenario file (unknown keys are an error: a typo must not silently
    /// fall back to a default).
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text = read_text(path)?;
        let mut raw = Self::from_toml(&text).map_err(|message| ConfigError::Parse { path: path.to_owned(), message })?;
        raw.read_waypoints_file(path)?;
        Ok(raw)
    }

    /// `[reference] file`, read into `waypoints` (relative to the scenario's directory).
    fn read_waypoints_file(&mut self, scenario: &Path) -> Result<(), ConfigError> {
        let Some(file) = self.reference.file.take() else { return Ok(()) };
        if self.reference.kind != ReferenceKind::Waypoints || !self.reference.waypoints.is_empty() {
            return Err(ConfigError::Reference(
                "`reference.file` gives the points of kind = \"waypoints\", and only it: not beside a `waypoints` list \
                 or under another kind"
                    .into(),
            ));
        }
        let at = scenario.parent().map(|dir| dir.join(&file)).unwrap_or(file);
        let text = read_text(&at)?;
        self.reference.waypoints = crate::reference::waypoints_from_csv(&text)
            .map_err(|e| ConfigError::Reference(format!("reference.file {}: {e}", at.display())))?;
        Ok(())
    }

    /// Parses TOML text; the error is the parser's message. A file that sets nothing is
    /// refused: it would run the defaults without saying so.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        let table: toml::Table = toml::from_str(text).map_err(|e| e.to_string())?;
        if table.contains_key(crate::chain::JOINTS) {
            return Err("the file lists [[joints]]: it is a chain of several joints, each the plant of its own \
                        stack; `arm run --config` launches it (docs/bus.md), and a single process reads one \
                        joint's scenario"
                .into());
        }
        Self::from_table(table)
    }

    /// A parsed TOML table as a scenario; the error names the key it failed on.
    pub fn from_table(table: toml::Table) -> Result<Self, String> {
        if table.is_empty() {
            return Err("the file sets no key at all, so every value would silently be a default; \
                        write the values out (config/paper-tc3.toml spells every one) or at least a `name`"
                .into());
        }
        from_toml_value(table)
    }

    /// Checks every rule once; the result is the configuration the cores use.
    pub fn validate(self) -> Result<Scenario, ConfigError> {
        self.validate_numbers()?;
        self.validate_law()?;
        self.pid.validate()?;
        self.validate_rules()?;
        self.validate_magnitudes()?;
        let ticks = self.validate_ticks()?;
        self.validate_safety(self.simulation.sample_period_s)?;
        let trajectory = self.validate_reference()?;
        Ok(Scenario { raw: self, ticks, trajectory })
    }

}

/// The largest scenario file read: 1 MiB (the shipped ones are a few kB).
pub const MAX_SCENARIO_BYTES: u64 = 1 << 20;

/// The longest stall bound, s, for sample periods up to 0.1 s (longer periods allow 10 of them).
pub const MAX_STALL_S: f64 = 1.0;

/// The longest the last torque is held after a fault, s.
pub const MAX_HOLD_S: f64 = 1.0;

/// The torque limits accepted, N·m: from a micro servo to a large industrial joint.
pub const TORQUE_LIMIT_RANGE_NM: (f64, f64) = (1e-3, 1e5);

/// The most ticks a run may have: 1e8 (28 hours at 1 kHz), so counts and times stay
/// exact in f64 and a typo in a duration cannot start a run of years.
pub const MAX_TICKS: u64 = 100_000_000;

/// `Ok` when `ok`, else the [`ConfigError::Invalid`] naming `key`, `value` and `rule`.
pub fn require(ok: bool, key: &'static str, value: f64, rule: &str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid { key, value: value.to_string(), rule: rule.to_owned() })
    }
}

/// The text of a scenario file, at most [`MAX_SCENARIO_BYTES`].
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    use std::io::Read;
    let read = |cause| ConfigError::Read { path: path.to_owned(), cause };
    let file = std::fs::File::open(path).map_err(read)?;
    // Read one byte past the limit, so a file that grows while it is read is caught too.
    let mut text = String::new();
    file.take(MAX_SCENARIO_BYTES + 1).read_to_string(&mut text).map_err(read)?;
    if text.len() as u64 > MAX_SCENARIO_BYTES {
        let bytes = std::fs::metadata(path).map_or(text.len() as u64, |m| m.len());
        return Err(ConfigError::TooLarge { path: path.to_owned(), bytes });
    }
    Ok(text)
}

/// A validated scenario: every rule of SPEC §3 holds. Built only by [`RawScenario::validate`].
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    raw: RawScenario,
    ticks: u64,
    trajectory: Trajectory,
}

impl Scenario {
    /// Reads the scenario file at `path` (as given) and validates it.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        RawScenario::from_file(path)?.validate()
    }

    /// The paper's scenario (every default), validated.
    pub fn paper() -> Self {
        // The defaults are the paper's and satisfy every rule; a failure here is a bug
        // in this file, caught by the tests.
        RawScenario::default().validate().unwrap_or_else(|e| panic!("paper defaults invalid: {e}"))
    }

    pub fn name(&self) -> &str {
        self.raw.name.as_deref().unwrap_or("unnamed scenario")
    }
    pub fn plant(&self) -> &PlantParams {
        &self.raw.plant
    }
    pub fn disturbance(&self) -> &Disturbance {
        &self.raw.disturbance
    }
    pub fn reference(&self) -> &Reference {
        &self.raw.reference
    }
    /// The reference's motion, checked against the safety limits.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }
    pub fn initial(&self) -> &InitialState {
        &self.raw.initial
    }
    pub fn controller(&self) -> &ControllerParams {
        &self.raw.controller
    }
    pub fn rbf(&self) -> &RbfParams {
        &self.raw.rbf
    }
    pub fn trigger(&self) -> &TriggerParams {
        &self.raw.trigger
    }
    pub fn pid(&self) -> &crate::law::PidParams {
        &self.raw.pid
    }
    pub fn simulation(&self) -> &SimulationParams {
        &self.raw.simulation
    }
    /// The `[device.NAME]` table as written, if the file has one.
    pub fn device(&self, name: &str) -> Option<&toml::Table> {
        self.raw.device.get(name)
    }

    /// The `[dynamixel]` table as written, if the file has one.
    pub fn dynamixel(&self) -> Option<&toml::Table> {
        self.raw.dynamixel.as_ref()
    }

    pub fn safety(&self) -> &SafetyParams {
        &self.raw.safety
    }
    /// Sample period h, s.
    pub fn h_s(&self) -> f64 {
        self.raw.simulation.sample_period_s
    }
    /// Sample period h, ns: [`period_ns`] of [`Self::h_s`].
    pub fn period_ns(&self) -> u64 {
        period_ns(self.h_s())
    }
    /// Number of ticks N = round(duration / h).
    pub fn ticks(&self) -> u64 {
        self.ticks
    }
    /// The settling-time bound 2·Tc, s.
    pub fn settling_bound_s(&self) -> f64 {
        2.0 * self.raw.controller.tc_s
    }
    /// The run time t = k·h of tick k, s. Computed by multiplication, never by
    /// accumulation, so every process agrees on it bit for bit.
    pub fn time_of_tick(&self, tick: u64) -> f64 {
        tick as f64 * self.raw.simulation.sample_period_s
    }
    /// The effective (overridden) scenario as TOML, for records.
    pub fn to_toml(&self) -> String {
        toml::to_string(&self.raw).unwrap_or_default()
    }
}

/// A TOML table (or value) as a `T`, the error naming the key it failed on
/// (`watchdog_ms: invalid value: integer `-100`, expected u32`), not the value alone.
pub fn from_toml_value<T: serde::de::DeserializeOwned>(value: impl Into<toml::Value>) -> Result<T, String> {
    serde_path_to_error::deserialize(value.into()).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path == "." || path.is_empty() {
            inner.message().to_owned()
        } else {
            format!("{path}: {}", inner.message())
        }
    })
}

/// A driver's own settings, owned by the driver's crate: the scenario's `[device.NAME]`
/// table typed (unknown keys and wrong types refused by serde) and checked by the driver's
/// rules. `arm check` and the driver's `--check` read it the same way; the simulated
/// plant ignores every device table.
pub trait DeviceTable: serde::de::DeserializeOwned + Default {
    /// The driver's name: its table is `[device.NAME]`.
    const NAME: &'static str;

    /// The table's path in the scenario, for errors: `device.NAME`.
    fn path() -> String {
        format!("device.{}", Self::NAME)
    }

    /// The table as written in `scenario`, if it has one.
    fn table(scenario: &Scenario) -> Option<&toml::Table> {
        scenario.device(Self::NAME)
    }

    /// The driver's rules over its values (the types are serde's): a value that breaks
    /// one is refused with its key, the value and the rule ([`require`]).
    fn check(&self) -> Result<(), ConfigError> {
        Ok(())
    }

    /// The table of `scenario`, typed and checked; the defaults when it has none.
    fn from_scenario(scenario: &Scenario) -> Result<Self, ConfigError> {
        let table: Self = match Self::table(scenario) {
            Some(t) => {
                from_toml_value(t.clone()).map_err(|message| ConfigError::Table { table: Self::path(), message })?
            }
            None => Self::default(),
        };
        table.check()?;
        Ok(table)
    }
}

/// A sample period of `h_s` seconds in ns, rounded to the nearest: the one conversion
/// every clock, tick grid and check uses (h = 0.26 ms is 260 000 ns, not the 259 999 a
/// truncation gives).
pub fn period_ns(h_s: f64) -> u64 {
    (h_s * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_period_in_ns_is_rounded_not_truncated() {
        assert_eq!((0.26e-3 * 1e9) as u64, 259_999, "the product truncation gets wrong");
        assert_eq!(period_ns(0.26e-3), 260_000);
        assert_eq!(period_ns(1e-3), 1_000_000);
        let s = RawScenario::from_toml("[simulation]\nsample_period_s = 0.00026\nduration_s = 0.26").unwrap().validate().unwrap();
        assert_eq!(s.period_ns(), 260_000);
    }

    fn rejects(toml_text: &str, key: &str) {
        let raw = RawScenario::from_toml(toml_text).expect("test TOML parses");
        match raw.validate() {
            Err(ConfigError::Invalid { key: k, ref rule, ref value }) => {
                assert_eq!(k, key, "wrong key blamed (rule: {rule}, value: {value})");
                let msg = raw_err_message(toml_text);
                assert!(msg.contains(key), "message does not name the key: {msg}");
            }
            other => panic!("expected {key} to be rejected, got {other:?}"),
        }
    }

    fn raw_err_message(toml_text: &str) -> String {
        RawScenario::from_toml(toml_text).unwrap().validate().unwrap_err().to_string()
    }

    #[test]
    fn paper_defaults_are_valid_and_are_the_papers() {
        let s = Scenario::paper();
        assert_eq!(s.ticks(), 20_000);
        assert_eq!(s.controller().beta, 4.0 / 9.0);
        assert_eq!(s.plant().input_gain(), 3.0);
        assert_eq!(s.trigger().r_bar1_nm, 11.0);
        assert_eq!(s.settling_bound_s(), 6.0);
    }

    #[test]
    fn a_reference_outside_its_rules_or_the_safety_limits_is_refused_with_the_reason() {
        let moves = "[reference]\nkind = \"moves\"\nmax_velocity_rad_s = 1.0\nmax_acceleration_rad_s2 = 2.0\n";
        let cases = [
            (format!("{moves}moves = [{{ to_rad = 7.0 }}]"), "rad at t = 13.125 s, outside safety.q_limit_rad"),
            ("[reference]\nmoves = [{ to_rad = 1.0 }]".to_owned(), "`reference.moves` = given breaks the rule: `moves` belongs to kind = \"moves\", and this reference is kind = sine"),
            ("[reference]\nkind = \"moves\"\nmoves = [{ to_rad = 1.0 }]".to_owned(), "`reference.max_velocity_rad_s` = missing"),
            (format!("{moves}moves = [{{ to_rad = 1.0, hold_s = -1.0 }}]"), "`reference.moves.hold_s` of move 1 = -1"),
            (
                "[reference]\nkind = \"waypoints\"\nwaypoints = [{ t_s = 0.0, q_rad = 0.0 }, { t_s = 0.01, q_rad = 3.0 }]".to_owned(),
                "outside safety.q_dot_limit_rad_s = 100 rad/s",
            ),
            (
                "[reference]\nkind = \"waypoints\"\nwaypoints = [{ t_s = 0.0, q_rad = 0.0 }, { t_s = 2.0, q_rad = 0.5 }, { t_s = 1.0, q_rad = 0.2 }]".to_owned(),
                "`reference.waypoints.t_s` of waypoint 3 = 1 breaks the rule: times increase",
            ),
        ];
        for (text, want) in cases {
            let raw = RawScenario::from_toml(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
            let e = raw.validate().expect_err(&text).to_string();
            assert!(e.contains(want), "{text}\n{e:?} does not say {want:?}");
        }
    }

    #[test]
    fn a_waypoints_file_is_read_relative_to_its_scenario_and_written_back_inline() {
        let dir = tempfile::tempdir().unwrap();
        let scenario = dir.path().join("s.toml");
        let write = |csv: &str| {
            std::fs::write(dir.path().join("path.csv"), csv).unwrap();
            std::fs::write(&scenario, "[reference]\nkind = \"waypoints\"\nfile = \"path.csv\"\n").unwrap();
        };
        write("t_s, q_rad\n0, 0\n1.5, 0.4\n3, -0.2\n4, -0.2\n");
        let s = Scenario::load(&scenario).unwrap();
        for (t, q) in [(0.0, 0.0), (1.5, 0.4), (3.0, -0.2)] {
            assert!((s.trajectory().at(t).y_rad - q).abs() < 1e-12, "through ({t}, {q})");
        }
        let written = toml::to_string(&s.raw).unwrap();
        assert!(written.contains("q_rad = 0.4") && !written.contains("path.csv"), "{written}");
        write("t_s,q_rad,q_dot_rad_s,q_ddot_rad_s2\n0,0,0,0\n1,0.3,x,0\n");
        let e = Scenario::load(&scenario).unwrap_err().to_string();
        assert!(e.contains("path.csv: row 3:"), "{e}");
        write("t_s,q_rad\n0,0\n2,0.3\n1,0.1\n");
        let e = Scenario::load(&scenario).unwrap_err().to_string();
        assert!(e.contains("`reference.waypoints.t_s` of waypoint 3 = 1 breaks the rule: times increase"), "{e}");
    }

    #[test]
    fn the_moves_scenario_holds_its_three_targets() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let s = Scenario::load(&dir.join("moves.toml")).unwrap_or_else(|e| panic!("moves.toml: {e}"));
        let targets: Vec<f64> = s.trajectory().moves().iter().map(|m| m.target_rad).collect();
        assert_eq!(targets.len(), 3, "{targets:?}");
        for (got, want) in targets.iter().zip([1.0, -0.5, 0.3]) {
            assert!((got - want).abs() < 1e-12, "{targets:?}");
        }
        assert!((s.trajectory().end_s() - 24.2072).abs() < 1e-3, "{}", s.trajectory().end_s());
        // Written back (the records' scenario.toml) and read again: the same motion.
        let again = RawScenario::from_toml(&toml::to_string(&s.raw).unwrap()).unwrap().validate().unwrap();
        assert_eq!(again.trajectory(), s.trajectory());
    }

    #[test]
    fn shipped_scenarios_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        for (file, tc, rule) in [
            ("paper-tc3.toml", 3.0, TriggerRule::Relative),
            ("paper-tc6.toml", 6.0, TriggerRule::Relative),
            ("fixed-threshold.toml", 3.0, TriggerRule::Fixed),
            ("periodic.toml", 3.0, TriggerRule::Periodic),
        ] {
            let s = Scenario::load(&dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(s.controller().tc_s, tc, "{file}");
            assert_eq!(s.trigger().rule, rule, "{file}");
            // Every shipped file spells out the paper's parameters.
            assert_eq!(s.controller().beta, 4.0 / 9.0, "{file}");
        }
    }

    #[test]
    fn unknown_keys_are_errors() {
        let e = RawScenario::from_toml("[controller]\ntc = 3.0\n").unwrap_err();
        assert!(e.contains("tc"), "{e}");
    }

    #[test]
    fn every_rule_rejects_with_the_key() {
        rejects("[controller]\nbeta = 1.0", "controller.beta");
        rejects("[controller]\nbeta = 0.0", "controller.beta");
        rejects("[controller]\ntc_s = 0.0", "controller.tc_s");
        rejects("[controller]\ntc_s = -3.0", "controller.tc_s");
        rejects("[controller]\nrho = 0.0", "controller.rho");
        rejects("[controller]\nepsilon1 = 0.0", "controller.epsilon1");
        rejects("[controller]\nepsilon2 = -1e-3", "controller.epsilon2");
        rejects("[controller]\nr = 0.0", "controller.r");
        rejects("[controller]\nzeta = 0.0", "controller.zeta");
        rejects("[controller]\ntheta_hat0 = -1.0", "controller.theta_hat0");
        rejects("[controller]\ntc_s = nan", "controller.tc_s");
        rejects("[controller]\nrho = inf", "controller.rho");
        rejects("[trigger]\nnu = 1.0", "trigger.nu");
        rejects("[trigger]\nnu = 0.0", "trigger.nu");
        rejects("[trigger]\nr1_nm = 0.0", "trigger.r1_nm");
        // r̄1 must exceed r1 / (1 − ν) = 0.5 / 0.8 = 0.625.
        rejects("[trigger]\nr_bar1_nm = 0.625", "trigger.r_bar1_nm");
        rejects("[trigger]\nfixed_threshold_nm = 0.0", "trigger.fixed_threshold_nm");
        rejects("[rbf]\nnodes = 0", "rbf.nodes");
        rejects("[rbf]\nwidth = 0.0", "rbf.width");
        rejects("[rbf]\ncentre_min = 1.0\ncentre_max = -1.0", "rbf.centre_max");
        rejects("[simulation]\nsample_period_s = 0.0", "simulation.sample_period_s");
        rejects("[simulation]\nduration_s = 0.0", "simulation.duration_s");
        rejects("[simulation]\nduration_s = 1e-9", "simulation.duration_s");
        rejects("[simulation]\nrk4_substeps = 0", "simulation.rk4_substeps");
        rejects("[plant]\nmass_kg = 0.0", "plant.mass_kg");
        rejects("[plant]\nlength_m = -0.5", "plant.length_m");
        rejects("[plant]\nfriction_nm_s_rad = -1.0", "plant.friction_nm_s_rad");
        rejects("[plant]\ngravity_m_s2 = -9.8", "plant.gravity_m_s2");
        rejects("[initial]\nq_rad = nan", "initial.q_rad");
        rejects("[disturbance]\namplitude_nm = inf", "disturbance.amplitude_nm");
        rejects("[reference]\namplitude_rad = nan", "reference.amplitude_rad");
    }

    #[test]
    fn rejection_message_names_value_and_rule() {
        let msg = raw_err_message("[trigger]\nr_bar1_nm = 0.6");
        assert!(msg.contains("trigger.r_bar1_nm") && msg.contains("0.6") && msg.contains("0.625"), "{msg}");
        let msg = raw_err_message("[controller]\nbeta = 1.5");
        assert!(msg.contains("1.5") && msg.contains("0 < β < 1"), "{msg}");
    }

    /// The values that passed validation once and then ran into NaN or forever.
    #[test]
    fn scenarios_that_would_misbehave_are_refused() {
        assert!(RawScenario::from_toml("").unwrap_err().contains("sets no key"));
        assert!(RawScenario::from_toml("# only a comment\n").unwrap_err().contains("sets no key"));
        for (toml, key, rule) in [
            ("[simulation]\nduration_s = 1.0005", "simulation.duration_s", "whole number of sample periods"),
            ("[simulation]\nduration_s = 4e6", "simulation.duration_s", "100000000 ticks"),
            ("[simulation]\nsample_period_s = 1e-9\nduration_s = 1e-6", "simulation.sample_period_s", "within"),
            ("[controller]\ntc_s = 1e-300", "controller.tc_s", "Tc ≥ 10 sample periods"),
            ("[plant]\nlength_m = 1e200", "plant.length_m", "within"),
            ("[controller]\ntheta_hat0 = 1e308", "controller.theta_hat0", "within"),
            ("[safety]\nstall_s = 0.0005", "safety.stall_s", "2 sample periods"),
            ("[safety]\ntorque_limit_nm = -1.0", "safety.torque_limit_nm", "positive"),
            (
                "[safety]\ntorque_limit_nm = 5.0\nsafe_torque_nm = 6.0",
                "safety.safe_torque_nm",
                "within the torque limit",
            ),
            ("[safety]\nmax_rejects = 0", "safety.max_rejects", "at least 1"),
            ("[safety]\nrestart_wait_s = -1.0", "safety.restart_wait_s", "between 0"),
            ("[initial]\nq_rad = 7.0", "initial.q_rad", "inside safety.q_limit_rad"),
            ("[initial]\nq_dot_rad_s = 150.0", "initial.q_dot_rad_s", "inside safety.q_dot_limit_rad_s"),
            ("[initial]\nq_dot_rad_s = -100.0", "initial.q_dot_rad_s", "inside safety.q_dot_limit_rad_s"),
            ("[safety]\nstall_s = 1e9", "safety.stall_s", "at most 1 s"),
            ("[safety]\nstall_s = 1.5", "safety.stall_s", "at most 1 s"),
            ("[safety]\nhold_s = 1e9", "safety.hold_s", "at most 1 s"),
            ("[safety]\nhold_s = 0.5\n[simulation]\nduration_s = 0.2", "safety.hold_s", "within the run"),
            ("[safety]\ntorque_limit_nm = 1e-300", "safety.torque_limit_nm", "within [1e-3, 1e5]"),
            ("[safety]\ntorque_limit_nm = 1e6", "safety.torque_limit_nm", "within [1e-3, 1e5]"),
        ] {
            let msg = raw_err_message(toml);
            assert!(msg.contains(key) && msg.contains(rule), "{toml:?}: {msg}");
        }
        // The paper's own values stay accepted, and each bound's edge with them.
        assert!(RawScenario::from_toml("name = \"paper\"").unwrap().validate().is_ok());
        for edge in [
            "[safety]\nstall_s = 1.0\nhold_s = 1.0",
            "[safety]\ntorque_limit_nm = 1e-3",
            "[safety]\ntorque_limit_nm = 1e5",
            "[initial]\nq_dot_rad_s = 99.9",
            "[safety]\nstall_s = 20.0\n[simulation]\nsample_period_s = 2.0\nduration_s = 40.0\n[controller]\ntc_s = 20.0",
        ] {
            let r = RawScenario::from_toml(edge).unwrap().validate();
            assert!(r.is_ok(), "{edge:?}: {r:?}");
        }
    }

    #[test]
    fn a_scenario_file_over_a_mebibyte_is_refused_unread() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("big.toml");
        let mut text = String::from("name = \"big\"\n");
        while text.len() as u64 <= MAX_SCENARIO_BYTES {
            text.push_str("# padding padding padding padding padding padding padding padding\n");
        }
        std::fs::write(&path, &text).unwrap();
        match RawScenario::from_file(&path) {
            Err(e @ ConfigError::TooLarge { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains(&text.len().to_string()) && msg.contains("1 MiB"), "{msg}");
            }
            other => panic!("a {} byte file: {other:?}", text.len()),
        }
        // Just under the limit is read.
        text.truncate(MAX_SCENARIO_BYTES as usize - 100);
        std::fs::write(&path, &text).unwrap();
        assert!(RawScenario::from_file(&path).is_ok());
    }
}
