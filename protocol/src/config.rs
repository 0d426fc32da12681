//! Scenario configuration: every parameter of SPEC §1–5, read from TOML, overridden from
//! the command line, validated once.
//!
//! Two layers, as in ripgrep's `lowargs`/`hiargs`: [`RawScenario`] is what the file and
//! the flags say (serde, every key optional with the paper's default), [`Scenario`] is
//! the validated form the cores use. Every key carries its unit in its name where it has
//! one. A value that breaks a rule is rejected with the key, the value and the rule.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::reference::Trajectory;
pub use crate::rule::TriggerRule;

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
    /// A table passed through to the crate that reads it (`[dynamixel]`) is not what that
    /// crate expects: an unknown key, a wrong type.
    #[error("scenario table [{table}]: {message}")]
    Table { table: &'static str, message: String },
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

/// The manipulator, eq. (1)–(2), Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// Link mass m, kg.
    pub mass_kg: f64,
    /// Link length l, m.
    pub length_m: f64,
    /// Viscous friction c0, N·m·s/rad.
    pub friction_nm_s_rad: f64,
    /// Gravitational acceleration g, m/s².
    pub gravity_m_s2: f64,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self { mass_kg: 1.0, length_m: 0.5, friction_nm_s_rad: 1.0, gravity_m_s2: 9.8 }
    }
}

impl PlantParams {
    /// Inertia I = (4/3) m l², kg·m².
    pub fn inertia_kg_m2(&self) -> f64 {
        4.0 / 3.0 * self.mass_kg * self.length_m * self.length_m
    }
    /// Input gain g1 = 1/I, 1/(kg·m²): the one plant constant the controller knows.
    pub fn input_gain(&self) -> f64 {
        1.0 / self.inertia_kg_m2()
    }
}

/// The disturbance d(t) = amplitude · sin(frequency · t), plus a step of `step_nm` from
/// `step_at_s` on (none by default: the paper's d(t) is the sinusoid alone).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Disturbance {
    /// Amplitude of d(t), N·m.
    pub amplitude_nm: f64,
    /// Angular frequency of d(t), rad/s.
    pub frequency_rad_s: f64,
    /// A step added to d(t) from `step_at_s` on, N·m (0: none).
    #[serde(skip_serializing_if = "is_zero")]
    pub step_nm: f64,
    /// When the step comes, s, ≥ 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub step_at_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for Disturbance {
    fn default() -> Self {
        Self { amplitude_nm: 1.0, frequency_rad_s: 1.0, step_nm: 0.0, step_at_s: 0.0 }
    }
}

/// Which motion `[reference]` describes ([`crate::reference`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceKind {
    /// y_d(t) = amplitude · sin(frequency · t): the paper's.
    #[default]
    Sine,
    /// Targets with hold times, each move a minimum-jerk quintic within the limits.
    Moves,
    /// Points in time, a quintic between each pair.
    Waypoints,
}

/// The reference y_d(t): by default the paper's sinusoid, amplitude · sin(frequency · t).
/// The keys of the other kinds are left out for a sine and refused when given to it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Reference {
    /// `sine` (the default), `moves` or `waypoints`.
    pub kind: ReferenceKind,
    /// Amplitude of y_d, rad (sine).
    pub amplitude_rad: f64,
    /// Angular frequency of y_d, rad/s (sine).
    pub frequency_rad_s: f64,
    /// y_d(0), where the first move starts, at rest, rad (moves).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_rad: Option<f64>,
    /// The moves' velocity limit, rad/s (moves).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_velocity_rad_s: Option<f64>,
    /// The moves' acceleration limit, rad/s² (moves).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_acceleration_rad_s2: Option<f64>,
    /// The targets in order, each with its hold time (moves).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub moves: Vec<crate::reference::Move>,
    /// The points, the first at t = 0 (waypoints).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub waypoints: Vec<crate::reference::Waypoint>,
    /// A CSV file of the points instead (waypoints; relative to the scenario file's
    /// directory): read when the scenario is loaded, and written back as `waypoints`, so
    /// a run's records hold the motion itself.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
}

impl Default for Reference {
    fn default() -> Self {
        Self {
            kind: ReferenceKind::Sine,
            amplitude_rad: 0.72,
            frequency_rad_s: 1.0,
            start_rad: None,
            max_velocity_rad_s: None,
            max_acceleration_rad_s2: None,
            moves: Vec::new(),
            waypoints: Vec::new(),
            file: None,
        }
    }
}

impl Reference {
    /// The motion this table describes, or what is wrong with it (the key, the move or
    /// waypoint, the value and the rule). Keys of another kind are refused, so a `moves`
    /// list under a sine does not silently do nothing.
    pub fn trajectory(&self) -> Result<crate::reference::Trajectory, crate::reference::ReferenceError> {
        use crate::reference::{Broken, ReferenceError, Trajectory};
        let foreign = |key: &'static str, kinds: &str| ReferenceError {
            key,
            at: None,
            value: "given".into(),
            rule: format!("`{key}` belongs to kind = {kinds}, and this reference is kind = {:?}", self.kind).to_lowercase(),
            broken: Broken::Shape,
        };
        let moves_keys = [
            ("start_rad", self.start_rad.is_some()),
            ("max_velocity_rad_s", self.max_velocity_rad_s.is_some()),
            ("max_acceleration_rad_s2", self.max_acceleration_rad_s2.is_some()),
            ("moves", !self.moves.is_empty()),
        ];
        if self.kind != ReferenceKind::Moves {
            if let Some((key, _)) = moves_keys.iter().find(|(_, given)| *given) {
                return Err(foreign(key, "\"moves\""));
            }
        }
        if self.kind != ReferenceKind::Waypoints && !self.waypoints.is_empty() {
            return Err(foreign("waypoints", "\"waypoints\""));
        }
        if self.file.is_some() {
            return Err(ReferenceError {
                key: "file",
                at: None,
                value: "given".into(),
                rule: "a waypoints file is read when the scenario is loaded from its own file (a chain's joint lists \
                       its waypoints inline)"
                    .into(),
                broken: Broken::Shape,
            });
        }
        let needed = |key: &'static str, v: Option<f64>| {
            v.ok_or(ReferenceError {
                key,
                at: None,
                value: "missing".into(),
                rule: "a moves reference sets it".into(),
                broken: Broken::Shape,
            })
        };
        match self.kind {
            ReferenceKind::Sine => {
                Ok(Trajectory::Sine { amplitude_rad: self.amplitude_rad, frequency_rad_s: self.frequency_rad_s })
            }
            ReferenceKind::Moves => Trajectory::moves_from(
                self.start_rad.unwrap_or(0.0),
                &self.moves,
                needed("max_velocity_rad_s", self.max_velocity_rad_s)?,
                needed("max_acceleration_rad_s2", self.max_acceleration_rad_s2)?,
            ),
            ReferenceKind::Waypoints => Trajectory::through(&self.waypoints),
        }
    }
}

/// Initial plant state x(0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialState {
    /// Joint angle q(0), rad.
    pub q_rad: f64,
    /// Joint velocity q'(0), rad/s.
    pub q_dot_rad_s: f64,
}

impl Default for InitialState {
    fn default() -> Self {
        Self { q_rad: 1.0, q_dot_rad_s: 1.5 }
    }
}

/// Backstepping and adaptive-law parameters, eq. (14)–(16), (30)–(33).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerParams {
    /// Predefined-time exponent β, dimensionless, 0 < β < 1.
    pub beta: f64,
    /// Predefined-time constant Tc, s: the settling time is bounded by 2·Tc.
    pub tc_s: f64,
    /// ρ in tanh(z2 Sn / ρ), eq. (31)–(32), > 0.
    pub rho: f64,
    /// ε1 in α1, eq. (30), > 0.
    pub epsilon1: f64,
    /// ε2 in α2, eq. (31), > 0.
    pub epsilon2: f64,
    /// Adaptation gain r, eq. (32), > 0.
    pub r: f64,
    /// ζ in the tanh smoothing of ψ, eq. (33), > 0.
    pub zeta: f64,
    /// Initial adaptive parameter θ̂(0), ≥ 0.
    pub theta_hat0: f64,
    /// Which law computes ψ: the paper's (`paper`), the paper's with θ̂ held at θ̂(0)
    /// (`paper-frozen`), or the `[pid]` baseline (`pid`). See [`crate::law`].
    pub law: crate::law::LawKind,
}

impl Default for ControllerParams {
    fn default() -> Self {
        Self {
            beta: 4.0 / 9.0,
            tc_s: 3.0,
            rho: 1.0,
            epsilon1: 0.001,
            epsilon2: 0.001,
            r: 0.1,
            zeta: 5.0,
            theta_hat0: 1.0,
            law: crate::law::LawKind::Paper,
        }
    }
}

/// The radial-basis-function network, eq. (10)–(11).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RbfParams {
    /// Number of Gaussian nodes l, ≥ 1.
    pub nodes: usize,
    /// First centre c_1 (every input coordinate), same units as the inputs (rad, rad/s).
    pub centre_min: f64,
    /// Last centre c_l; the centres are evenly spaced on [centre_min, centre_max].
    pub centre_max: f64,
    /// Width η of every node, same units as the inputs, > 0.
    pub width: f64,
}

impl Default for RbfParams {
    fn default() -> Self {
        Self { nodes: 7, centre_min: -1.5, centre_max: 1.5, width: 10.0 }
    }
}

/// The event-triggered mechanism, eq. (33)–(35).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TriggerParams {
    /// Which rule the gate applies.
    pub rule: TriggerRule,
    /// ν: relative part of the threshold, also in ψ's gain (1 + ν); 0 < ν < 1.
    pub nu: f64,
    /// r1: absolute part of the relative threshold, N·m, > 0.
    pub r1_nm: f64,
    /// r̄1: robustness term of ψ, N·m, > r1 / (1 − ν).
    pub r_bar1_nm: f64,
    /// m: the fixed rule's threshold, N·m, > 0 (not given by the paper).
    pub fixed_threshold_nm: f64,
    /// D: the switching rule's magnitude of u from which its threshold is fixed, N·m, > 0.
    pub switch_above_nm: f64,
    /// m_D: the switching rule's fixed threshold at |u| ≥ D, N·m, > 0.
    pub switched_threshold_nm: f64,
    /// λ: the dynamic rule's decay rate of η, 1/s, > 0.
    pub dynamic_decay_per_s: f64,
    /// θ: the dynamic rule's weight of the margin in its test, s, > 0;
    /// h (λ + 1/θ) ≤ 1 keeps η ≥ 0 in the sampled rule.
    pub dynamic_weight_s: f64,
    /// η(0): the dynamic rule's initial credit, N·m·s, ≥ 0.
    pub dynamic_eta0_nm_s: f64,
}

impl Default for TriggerParams {
    fn default() -> Self {
        Self {
            rule: TriggerRule::Relative,
            nu: 0.2,
            r1_nm: 0.5,
            r_bar1_nm: 11.0,
            fixed_threshold_nm: 0.5,
            switch_above_nm: 10.0,
            switched_threshold_nm: 2.5,
            dynamic_decay_per_s: 20.0,
            dynamic_weight_s: 0.05,
            dynamic_eta0_nm_s: 0.0,
        }
    }
}

/// The sampled-data loop, SPEC §5.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationParams {
    /// Sample period h, s (1 ms = a 1 kHz sensor).
    pub sample_period_s: f64,
    /// Classic RK4 sub-steps per sample period, ≥ 1.
    pub rk4_substeps: u32,
    /// Length of the run, s; the run has round(duration / h) ticks.
    pub duration_s: f64,
}

impl Default for SimulationParams {
    fn default() -> Self {
        Self { sample_period_s: 0.001, rk4_substeps: 10, duration_s: 20.0 }
    }
}

/// What the stack does when something goes wrong: the bounds that make a sample or a
/// state a fault, and the safe action at the actuator. The paper has none of this; the
/// defaults stay out of the paper's way (no torque limit, joint limits far outside the
/// paper's trajectory).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyParams {
    /// No sign of progress from the controller and the gate for this long after a state
    /// went out: the loop is stalled, s.
    pub stall_s: f64,
    /// After a fault, hold the last torque this long before the safe torque, s (0: at once).
    pub hold_s: f64,
    /// The safe torque, N·m (a device maps it to its own safe stop, e.g. torque off).
    pub safe_torque_nm: f64,
    /// |q| beyond this is out of limits: the controller rejects the sample, the plant
    /// stops on a fault, rad.
    pub q_limit_rad: f64,
    /// |q'| beyond this is out of limits, rad/s.
    pub q_dot_limit_rad_s: f64,
    /// Actuator saturation: |u| is clamped to this and each clamp is counted, N·m.
    /// Absent: no saturation (the paper has none).
    pub torque_limit_nm: Option<f64>,
    /// Consecutive rejected samples after which the gate sends the safe torque.
    pub max_rejects: u32,
    /// Realtime clock: after the controller dies, the plant holds the safe action and
    /// waits this long for a restarted controller (`launch.sh --restart controller`)
    /// before it ends the run on the fault, s. 0: a lost controller ends the run.
    pub restart_wait_s: f64,
}

impl Default for SafetyParams {
    fn default() -> Self {
        Self {
            stall_s: 0.02,
            hold_s: 0.0,
            safe_torque_nm: 0.0,
            q_limit_rad: 2.0 * std::f64::consts::PI,
            q_dot_limit_rad_s: 100.0,
            torque_limit_nm: None,
            max_rejects: 3,
            restart_wait_s: 0.0,
        }
    }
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

    /// The reference's own rules, then the safety limits over the run: |y_d| within
    /// `safety.q_limit_rad` and |y_d'| within `safety.q_dot_limit_rad_s`.
    fn validate_reference(&self) -> Result<Trajectory, ConfigError> {
        let invalid = |e: crate::reference::ReferenceError| ConfigError::Reference(e.to_string());
        let trajectory = self.reference.trajectory().map_err(invalid)?;
        let until = self.simulation.duration_s.max(trajectory.end_s());
        let f = &self.safety;
        trajectory
            .check_limits(0.0, until, self.simulation.sample_period_s, f.q_limit_rad, f.q_dot_limit_rad_s)
            .map_err(|e| ConfigError::Reference(e.to_string()))?;
        Ok(trajectory)
    }

    /// Every number finite, the ones that must be positive positive, the plant's signs.
    fn validate_numbers(&self) -> Result<(), ConfigError> {
        let finite: [(&'static str, f64); 26] = [
            ("plant.mass_kg", self.plant.mass_kg),
            ("plant.length_m", self.plant.length_m),
            ("plant.friction_nm_s_rad", self.plant.friction_nm_s_rad),
            ("plant.gravity_m_s2", self.plant.gravity_m_s2),
            ("disturbance.amplitude_nm", self.disturbance.amplitude_nm),
            ("disturbance.frequency_rad_s", self.disturbance.frequency_rad_s),
            ("reference.amplitude_rad", self.reference.amplitude_rad),
            ("reference.frequency_rad_s", self.reference.frequency_rad_s),
            ("initial.q_rad", self.initial.q_rad),
            ("initial.q_dot_rad_s", self.initial.q_dot_rad_s),
            ("controller.beta", self.controller.beta),
            ("controller.tc_s", self.controller.tc_s),
            ("controller.rho", self.controller.rho),
            ("controller.epsilon1", self.controller.epsilon1),
            ("controller.epsilon2", self.controller.epsilon2),
            ("controller.r", self.controller.r),
            ("controller.zeta", self.controller.zeta),
            ("controller.theta_hat0", self.controller.theta_hat0),
            ("rbf.centre_min", self.rbf.centre_min),
            ("rbf.centre_max", self.rbf.centre_max),
            ("rbf.width", self.rbf.width),
            ("trigger.nu", self.trigger.nu),
            ("trigger.r1_nm", self.trigger.r1_nm),
            ("trigger.r_bar1_nm", self.trigger.r_bar1_nm),
            ("trigger.fixed_threshold_nm", self.trigger.fixed_threshold_nm),
            ("simulation.sample_period_s", self.simulation.sample_period_s),
        ];
        for (key, value) in finite {
            require(value.is_finite(), key, value, "must be a finite number")?;
        }
        let duration = self.simulation.duration_s;
        require(duration.is_finite(), "simulation.duration_s", duration, "must be a finite number")?;

        let positive: [(&'static str, f64, &str); 13] = [
            ("plant.mass_kg", self.plant.mass_kg, "the link mass must be > 0"),
            ("plant.length_m", self.plant.length_m, "the link length must be > 0"),
            ("controller.tc_s", self.controller.tc_s, "Tc > 0 (SPEC §3)"),
            ("controller.rho", self.controller.rho, "ρ > 0 (SPEC §3)"),
            ("controller.epsilon1", self.controller.epsilon1, "ε1 > 0 (SPEC §3)"),
            ("controller.epsilon2", self.controller.epsilon2, "ε2 > 0 (SPEC §3)"),
            ("controller.r", self.controller.r, "r > 0 (SPEC §3)"),
            ("controller.zeta", self.controller.zeta, "ζ > 0 (SPEC §3)"),
            ("trigger.r1_nm", self.trigger.r1_nm, "r1 > 0 (SPEC §3)"),
            ("trigger.fixed_threshold_nm", self.trigger.fixed_threshold_nm, "the fixed threshold m must be > 0"),
            ("rbf.width", self.rbf.width, "the RBF width η must be > 0"),
            ("simulation.sample_period_s", self.simulation.sample_period_s, "the sample period must be > 0"),
            ("simulation.duration_s", duration, "the duration must be > 0"),
        ];
        for (key, value, rule) in positive {
            require(value > 0.0, key, value, rule)?;
        }
        let p = &self.plant;
        require(p.friction_nm_s_rad >= 0.0, "plant.friction_nm_s_rad", p.friction_nm_s_rad, "friction c0 ≥ 0")?;
        require(p.gravity_m_s2 >= 0.0, "plant.gravity_m_s2", p.gravity_m_s2, "gravity g ≥ 0")?;
        Ok(())
    }

    /// The law's own rules (SPEC §3): β, θ̂(0), ν and r̄1, the RBF network.
    fn validate_law(&self) -> Result<(), ConfigError> {
        let c = &self.controller;
        require(c.beta > 0.0 && c.beta < 1.0, "controller.beta", c.beta, "0 < β < 1 (SPEC §3)")?;
        require(c.theta_hat0 >= 0.0, "controller.theta_hat0", c.theta_hat0, "θ̂(0) ≥ 0 (Lemma 6)")?;

        let t = &self.trigger;
        require(t.nu > 0.0 && t.nu < 1.0, "trigger.nu", t.nu, "0 < ν < 1 (SPEC §3)")?;
        let bound = t.r1_nm / (1.0 - t.nu);
        if t.r_bar1_nm <= bound {
            return Err(ConfigError::Invalid {
                key: "trigger.r_bar1_nm",
                value: t.r_bar1_nm.to_string(),
                rule: format!("r̄1 > r1 / (1 − ν) = {bound} (SPEC §3)"),
            });
        }

        let r = &self.rbf;
        if r.nodes == 0 {
            return Err(ConfigError::Invalid {
                key: "rbf.nodes",
                value: "0".into(),
                rule: "the RBF network needs at least one node".into(),
            });
        }
        require(r.centre_max >= r.centre_min, "rbf.centre_max", r.centre_max, "centre_max ≥ centre_min")?;
        Ok(())
    }

    /// The disturbance's step, and the switching and dynamic rules' own values: positive
    /// whichever rule is chosen; the sampled dynamic rule's bound on h only when it is.
    fn validate_rules(&self) -> Result<(), ConfigError> {
        let t = &self.trigger;
        for (key, value) in [
            ("trigger.switch_above_nm", t.switch_above_nm),
            ("trigger.switched_threshold_nm", t.switched_threshold_nm),
            ("trigger.dynamic_decay_per_s", t.dynamic_decay_per_s),
            ("trigger.dynamic_weight_s", t.dynamic_weight_s),
        ] {
            require(value.is_finite() && value > 0.0, key, value, "must be a positive number")?;
        }
        let d = &self.disturbance;
        require(d.step_nm.is_finite(), "disturbance.step_nm", d.step_nm, "must be a finite number")?;
        require(d.step_at_s.is_finite() && d.step_at_s >= 0.0, "disturbance.step_at_s", d.step_at_s, "must be ≥ 0 s")?;
        let eta0 = t.dynamic_eta0_nm_s;
        require(eta0.is_finite() && eta0 >= 0.0, "trigger.dynamic_eta0_nm_s", eta0, "η(0) ≥ 0 (Girard 2015)")?;
        if t.rule != TriggerRule::Dynamic {
            return Ok(());
        }
        let h = self.simulation.sample_period_s;
        let step = h * (t.dynamic_decay_per_s + 1.0 / t.dynamic_weight_s);
        require(
            step <= 1.0,
            "trigger.dynamic_weight_s",
            t.dynamic_weight_s,
            &format!(
                "h (λ + 1/θ) ≤ 1 keeps the sampled η ≥ 0; with h = {h} s and λ = {} 1/s it is {step}",
                t.dynamic_decay_per_s
            ),
        )
    }

    /// Magnitudes the integrator and the law can carry, and Tc against the period.
    fn validate_magnitudes(&self) -> Result<(), ConfigError> {
        // Magnitudes the integrator and the law can carry without overflow: the products
        // of these (I = 4/3 m l², g1 = 1/I, the gains ~ 1/Tc, θ̂ Sn) must stay finite.
        let ranges: [(&'static str, f64, f64, f64); 8] = [
            ("plant.mass_kg", self.plant.mass_kg, 1e-6, 1e4),
            ("plant.length_m", self.plant.length_m, 1e-4, 1e2),
            ("plant.friction_nm_s_rad", self.plant.friction_nm_s_rad, 0.0, 1e6),
            ("plant.gravity_m_s2", self.plant.gravity_m_s2, 0.0, 1e3),
            ("controller.theta_hat0", self.controller.theta_hat0, 0.0, 1e6),
            ("initial.q_rad", self.initial.q_rad, -1e3, 1e3),
            ("initial.q_dot_rad_s", self.initial.q_dot_rad_s, -1e4, 1e4),
            ("simulation.sample_period_s", self.simulation.sample_period_s, 1e-5, 10.0),
        ];
        for (key, value, lo, hi) in ranges {
            require((lo..=hi).contains(&value), key, value, &format!("must be within [{lo:e}, {hi:e}]"))?;
        }
        let h = self.simulation.sample_period_s;
        require(
            self.controller.tc_s >= 10.0 * h,
            "controller.tc_s",
            self.controller.tc_s,
            &format!("Tc ≥ 10 sample periods ({}) s: the predefined-time gains grow as 1/Tc, and a sampled law with Tc near h diverges", 10.0 * h),
        )?;
        let inertia = self.plant.inertia_kg_m2();
        require(
            inertia.is_finite() && inertia >= 1e-12,
            "plant.length_m",
            self.plant.length_m,
            "the inertia 4/3 m l² must be ≥ 1e-12 kg·m²",
        )?;
        Ok(())
    }

    /// The sub-steps, and the run's ticks: a whole number of periods, within the bound.
    fn validate_ticks(&self) -> Result<u64, ConfigError> {
        let s = &self.simulation;
        if s.rk4_substeps == 0 {
            return Err(ConfigError::Invalid {
                key: "simulation.rk4_substeps",
                value: "0".into(),
                rule: "at least one RK4 sub-step per sample".into(),
            });
        }
        let exact = s.duration_s / s.sample_period_s;
        let ticks_f = exact.round();
        if !(1.0..=MAX_TICKS as f64).contains(&ticks_f) {
            return Err(ConfigError::Invalid {
                key: "simulation.duration_s",
                value: s.duration_s.to_string(),
                rule: format!("duration / sample period must give between 1 and {MAX_TICKS} ticks (gives {ticks_f})"),
            });
        }
        // A duration that is not a whole number of periods would be rounded silently.
        if (exact - ticks_f).abs() > 1e-6 {
            return Err(ConfigError::Invalid {
                key: "simulation.duration_s",
                value: s.duration_s.to_string(),
                rule: format!(
                    "must be a whole number of sample periods ({} s); {exact} periods is not",
                    s.sample_period_s
                ),
            });
        }
        Ok(ticks_f as u64)
    }

    /// The `[safety]` rules: every bound positive, finite and within its documented
    /// maximum, the run's start inside the limits it is held to.
    fn validate_safety(&self, h: f64) -> Result<(), ConfigError> {
        let f = &self.safety;
        for (key, value) in [
            ("safety.stall_s", f.stall_s),
            ("safety.q_limit_rad", f.q_limit_rad),
            ("safety.q_dot_limit_rad_s", f.q_dot_limit_rad_s),
        ] {
            require(value.is_finite() && value > 0.0, key, value, "must be a positive number")?;
        }
        require(
            f.stall_s >= 2.0 * h,
            "safety.stall_s",
            f.stall_s,
            "the stall bound must be at least 2 sample periods",
        )?;
        let max_stall = MAX_STALL_S.max(10.0 * h);
        require(
            f.stall_s <= max_stall,
            "safety.stall_s",
            f.stall_s,
            &format!("the stall bound is at most {max_stall} s (1 s, or 10 sample periods when longer): a longer silence is not a control loop"),
        )?;
        require(f.hold_s.is_finite() && f.hold_s >= 0.0, "safety.hold_s", f.hold_s, "must be ≥ 0 s")?;
        require(
            f.hold_s <= MAX_HOLD_S,
            "safety.hold_s",
            f.hold_s,
            &format!("the last torque is held at most {MAX_HOLD_S} s after a fault before the safe torque"),
        )?;
        // The hold must end inside the run. The stall bound is not held to the run: the
        // default 20 ms must not refuse a 10-tick run; its maximum bounds it instead.
        let duration = self.simulation.duration_s;
        require(
            f.hold_s <= duration,
            "safety.hold_s",
            f.hold_s,
            &format!("must be within the run (simulation.duration_s = {duration} s)"),
        )?;
        require(
            f.restart_wait_s.is_finite() && (0.0..=3600.0).contains(&f.restart_wait_s),
            "safety.restart_wait_s",
            f.restart_wait_s,
            "must be between 0 (no restart) and 3600 s",
        )?;
        require(f.safe_torque_nm.is_finite(), "safety.safe_torque_nm", f.safe_torque_nm, "must be a finite number")?;
        validate_torque_limit(f)?;
        require(
            self.initial.q_rad.abs() < f.q_limit_rad,
            "initial.q_rad",
            self.initial.q_rad,
            "the initial angle must be inside safety.q_limit_rad",
        )?;
        require(
            self.initial.q_dot_rad_s.abs() < f.q_dot_limit_rad_s,
            "initial.q_dot_rad_s",
            self.initial.q_dot_rad_s,
            "the initial velocity must be inside safety.q_dot_limit_rad_s",
        )?;
        if f.max_rejects == 0 {
            return Err(ConfigError::Invalid {
                key: "safety.max_rejects",
                value: "0".into(),
                rule: "at least 1 rejected sample before the safe action".into(),
            });
        }
        Ok(())
    }
}

/// `safety.torque_limit_nm`: absent, or inside its range with the safe torque within it.
fn validate_torque_limit(f: &SafetyParams) -> Result<(), ConfigError> {
    if let Some(limit) = f.torque_limit_nm {
        let (lo, hi) = TORQUE_LIMIT_RANGE_NM;
        require(
            limit.is_finite() && limit > 0.0,
            "safety.torque_limit_nm",
            limit,
            "must be a positive number (omit it for no limit)",
        )?;
        require(
            (lo..=hi).contains(&limit),
            "safety.torque_limit_nm",
            limit,
            &format!("must be within [{lo:e}, {hi:e}] N·m (omit it for no limit)"),
        )?;
        require(
            f.safe_torque_nm.abs() <= limit,
            "safety.safe_torque_nm",
            f.safe_torque_nm,
            "the safe torque must be within the torque limit",
        )?;
    }
    Ok(())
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
