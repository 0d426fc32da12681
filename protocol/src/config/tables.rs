//! The tables of a scenario file, one struct a `[section]`, each key with its unit in its
//! name and the paper's value as its default (SPEC §1–5).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

pub use crate::rule::TriggerRule;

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
