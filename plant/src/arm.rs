//! The single-link manipulator, eq. (1)–(2), integrated by classic RK4.
//!
//! `I q'' + c0 q' + m g l cos(q) = τ + d(t)`, `I = (4/3) m l²`. The torque is held over a
//! sample period (zero-order hold); the disturbance is evaluated at every RK4 stage time,
//! i.e. continuously (SPEC §5 step 4). A pure value: no clock, no I/O.

use protocol::config::{Disturbance, PlantParams, Scenario};

/// The plant state x = [x1, x2] = [q (rad), q' (rad/s)].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmState {
    pub q_rad: f64,
    pub q_dot_rad_s: f64,
}

/// The manipulator model with its current state.
#[derive(Debug, Clone)]
pub struct Arm {
    params: PlantParams,
    disturbance: Disturbance,
    inertia_kg_m2: f64,
    substeps: u32,
    state: ArmState,
}

impl Arm {
    /// The arm of `scenario` at its initial state.
    pub fn new(scenario: &Scenario) -> Self {
        Self::with(
            *scenario.plant(),
            *scenario.disturbance(),
            scenario.simulation().rk4_substeps,
            ArmState { q_rad: scenario.initial().q_rad, q_dot_rad_s: scenario.initial().q_dot_rad_s },
        )
    }

    /// An arm from its parts (`substeps` ≥ 1; 0 is treated as 1).
    pub fn with(params: PlantParams, disturbance: Disturbance, substeps: u32, state: ArmState) -> Self {
        Self { inertia_kg_m2: params.inertia_kg_m2(), params, disturbance, substeps: substeps.max(1), state }
    }

    pub fn state(&self) -> ArmState {
        self.state
    }

    /// d(t), N·m: the sinusoid, plus the step once it has come (a zero step adds nothing,
    /// not even a signed zero: the paper's d(t) bit for bit).
    pub fn disturbance_nm(&self, t_s: f64) -> f64 {
        let d = &self.disturbance;
        let sine = d.amplitude_nm * (d.frequency_rad_s * t_s).sin();
        if d.step_nm != 0.0 && t_s >= d.step_at_s {
            sine + d.step_nm
        } else {
            sine
        }
    }

    /// x' = [x2, f(x, t) + g1 τ], eq. (2).
    fn derivative(&self, t_s: f64, q: f64, q_dot: f64, torque_nm: f64) -> (f64, f64) {
        let p = &self.params;
        let accel = (torque_nm + self.disturbance_nm(t_s)
            - p.friction_nm_s_rad * q_dot
            - p.mass_kg * p.gravity_m_s2 * p.length_m * q.cos())
            / self.inertia_kg_m2;
        (q_dot, accel)
    }

    /// Integrates [t, t + h] with `torque_nm` held, by `substeps` classic RK4 steps.
    pub fn step(&mut self, t_s: f64, h_s: f64, torque_nm: f64) -> ArmState {
        let dt = h_s / self.substeps as f64;
        let (mut q, mut w) = (self.state.q_rad, self.state.q_dot_rad_s);
        for i in 0..self.substeps {
            let t = t_s + i as f64 * dt;
            let (k1q, k1w) = self.derivative(t, q, w, torque_nm);
            let (k2q, k2w) = self.derivative(t + 0.5 * dt, q + 0.5 * dt * k1q, w + 0.5 * dt * k1w, torque_nm);
            let (k3q, k3w) = self.derivative(t + 0.5 * dt, q + 0.5 * dt * k2q, w + 0.5 * dt * k2w, torque_nm);
            let (k4q, k4w) = self.derivative(t + dt, q + dt * k3q, w + dt * k3w, torque_nm);
            q += dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
            w += dt / 6.0 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
        }
        self.state = ArmState { q_rad: q, q_dot_rad_s: w };
        self.state
    }

    /// Integrates one sample interval as the plant did: [`Arm::step`] over each stretch
    /// between the torque's switches. A switch at or past the interval's end acts from the
    /// next interval on. The one copy of this rule: the realtime simulated arm runs it, and
    /// a replay re-integrates a run's recorded intervals with it.
    pub fn integrate(&mut self, interval: &Interval) -> ArmState {
        let mut at = 0.0;
        let mut torque = interval.torque_nm;
        for &(offset_ns, u) in &interval.switches {
            let offset = (offset_ns as f64 / 1e9).min(interval.h_s);
            if offset > at {
                self.step(interval.t_s + at, offset - at, torque);
                at = offset;
            }
            torque = u;
        }
        if interval.h_s > at {
            self.step(interval.t_s + at, interval.h_s - at, torque);
        }
        self.state
    }
}

/// One sample interval [t, t + h] as the arm felt it: the torque held from its start, and
/// each switch within it (ns from the start, the torque from then on in N·m).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Interval {
    pub t_s: f64,
    pub h_s: f64,
    pub torque_nm: f64,
    pub switches: Vec<(u64, f64)>,
}

impl Interval {
    /// Written into a state's replay fields ([`protocol::messages::FLAG_INTERVAL`]).
    pub fn record_into(&self, state: &mut protocol::messages::PlantState) {
        state.flags |= protocol::messages::FLAG_INTERVAL;
        state.interval_torque_nm = self.torque_nm;
        state.interval_switches = u32::try_from(self.switches.len()).unwrap_or(u32::MAX);
        for (i, &(offset_ns, u)) in self.switches.iter().take(protocol::messages::RECORDED_SWITCHES).enumerate() {
            state.switch_offset_ns[i] = offset_ns;
            state.switch_torque_nm[i] = u;
        }
    }

    /// The interval that ended at `state` ([`Interval::record_into`] read back), from its
    /// start at `t_s`; None if the state has no record of it, or a partial one (more
    /// switches than a state holds).
    pub fn recorded_in(state: &protocol::messages::PlantState, t_s: f64, h_s: f64) -> Option<Self> {
        let n = state.interval_switches as usize;
        if state.flags & protocol::messages::FLAG_INTERVAL == 0 || n > protocol::messages::RECORDED_SWITCHES {
            return None;
        }
        let switches = (0..n).map(|i| (state.switch_offset_ns[i], state.switch_torque_nm[i])).collect();
        Some(Self { t_s, h_s, torque_nm: state.interval_torque_nm, switches })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gravity and disturbance off: I q'' + c q' = τ, linear with a closed form.
    fn linear_arm(substeps: u32) -> Arm {
        let params = PlantParams { mass_kg: 1.0, length_m: 0.5, friction_nm_s_rad: 1.0, gravity_m_s2: 0.0 };
        let off = Disturbance { amplitude_nm: 0.0, frequency_rad_s: 1.0, ..Default::default() };
        Arm::with(params, off, substeps, ArmState { q_rad: 1.0, q_dot_rad_s: 1.5 })
    }

    /// q(t), q'(t) of I q'' + c q' = τ from (q0, w0): with a = c/I, w∞ = τ/c,
    /// w(t) = w∞ + (w0 − w∞) e^(−a t), q(t) = q0 + w∞ t + (w0 − w∞)(1 − e^(−a t)) / a.
    fn exact(t: f64, tau: f64) -> (f64, f64) {
        let (i, c) = (4.0 / 3.0 * 0.25, 1.0);
        let a = c / i;
        let w_inf = tau / c;
        let e = (-a * t).exp();
        (1.0 + w_inf * t + (1.5 - w_inf) * (1.0 - e) / a, w_inf + (1.5 - w_inf) * e)
    }

    fn error_after_one_second(substeps: u32, h: f64) -> f64 {
        let mut arm = linear_arm(substeps);
        let n = (1.0 / h).round() as u64;
        for k in 0..n {
            arm.step(k as f64 * h, h, 2.0);
        }
        let (q, w) = exact(1.0, 2.0);
        let s = arm.state();
        (s.q_rad - q).abs().max((s.q_dot_rad_s - w).abs())
    }

    #[test]
    fn rk4_matches_the_closed_form() {
        let err = error_after_one_second(10, 0.001);
        assert!(err < 1e-12, "error {err}");
    }

    #[test]
    fn rk4_is_fourth_order() {
        // Coarse steps so the truncation error dominates rounding: halving the sub-step
        // must divide the error by about 2^4 = 16.
        let e1 = error_after_one_second(1, 0.1);
        let e2 = error_after_one_second(2, 0.1);
        let e4 = error_after_one_second(4, 0.1);
        let order1 = (e1 / e2).log2();
        let order2 = (e2 / e4).log2();
        assert!((3.7..4.3).contains(&order1), "observed order {order1} (errors {e1:e}, {e2:e})");
        assert!((3.7..4.3).contains(&order2), "observed order {order2} (errors {e2:e}, {e4:e})");
    }

    #[test]
    fn disturbance_is_evaluated_inside_the_step() {
        // With only d(t) = sin t acting from rest at q = π/2 (gravity term cos q = 0 is not
        // exactly 0 in f64, so switch gravity off), one RK4 step of a pure quadrature
        // q'' = sin(t)/I integrates exactly to 4th order: w(h) = (1 − cos h)/I.
        let params = PlantParams { mass_kg: 1.0, length_m: 0.5, friction_nm_s_rad: 0.0, gravity_m_s2: 0.0 };
        let d = Disturbance { amplitude_nm: 1.0, frequency_rad_s: 1.0, ..Default::default() };
        let mut arm = Arm::with(params, d, 10, ArmState { q_rad: 0.0, q_dot_rad_s: 0.0 });
        let h = 0.5;
        let s = arm.step(0.0, h, 0.0);
        let i = 1.0 / 3.0;
        let w = (1.0 - h.cos()) / i;
        let q = (h - h.sin()) / i;
        assert!((s.q_dot_rad_s - w).abs() < 1e-9, "{} vs {w}", s.q_dot_rad_s);
        assert!((s.q_rad - q).abs() < 1e-7, "{} vs {q}", s.q_rad);
        // A zero-order hold of d(0) = 0 would leave the arm at rest.
        assert!(s.q_dot_rad_s > 0.3);
    }

    #[test]
    fn gravity_pulls_down_from_horizontal() {
        // At q = 0 (horizontal), at rest, no torque: q'' = −m g l / I = −9.8·0.5/(1/3) = −14.7
        // (friction c0 q'/I takes 0.015 % off over the step).
        let s = Scenario::paper();
        let mut arm = Arm::with(
            *s.plant(),
            Disturbance { amplitude_nm: 0.0, frequency_rad_s: 1.0, ..Default::default() },
            10,
            ArmState { q_rad: 0.0, q_dot_rad_s: 0.0 },
        );
        let h = 1e-4;
        let after = arm.step(0.0, h, 0.0);
        assert!((after.q_dot_rad_s / h + 14.7).abs() < 5e-3, "{}", after.q_dot_rad_s / h);
    }
}
