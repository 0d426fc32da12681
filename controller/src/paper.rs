//! The paper's law, predefined-time adaptive neural tracking control (SPEC §2): the RBF
//! network (eq. 10–11), backstepping (eq. 14–16, 30–31), the adaptive law (eq. 32) and the
//! continuous control signal ψ (eq. 33). A pure value with a `step`; no clock, no I/O.

use nalgebra::{DVector, Matrix4xX, Vector4};
use protocol::config::Scenario;
use protocol::law::{LawKind, LAW_SLOTS};
use protocol::reference::{Setpoint, Trajectory};

use crate::law::{Law, LawOutput};

/// sig^a(z) = |z|^a · sign(z). Odd, and 0 at z = 0 for a > 0 (no NaN from 0^a).
pub fn sig(z: f64, a: f64) -> f64 {
    if z == 0.0 {
        0.0
    } else {
        z.abs().powf(a).copysign(z)
    }
}

/// The Gaussian RBF network S(X), eq. (10)–(11): node i has centre c_i·[1, 1, 1, 1].
#[derive(Debug, Clone)]
pub struct RbfNetwork {
    centres: Matrix4xX<f64>,
    inv_width_sq: f64,
    activations: DVector<f64>,
}

impl RbfNetwork {
    /// `nodes` centres evenly spaced on [min, max] (one node sits at the midpoint), width η.
    pub fn new(nodes: usize, centre_min: f64, centre_max: f64, width: f64) -> Self {
        let nodes = nodes.max(1);
        let centre = |i: usize| {
            if nodes == 1 {
                0.5 * (centre_min + centre_max)
            } else {
                centre_min + (centre_max - centre_min) * i as f64 / (nodes - 1) as f64
            }
        };
        let centres = Matrix4xX::from_fn(nodes, |_, i| centre(i));
        Self { centres, inv_width_sq: 1.0 / (width * width), activations: DVector::zeros(nodes) }
    }

    /// Sn = ||S(X)||, the only use the law makes of the network (one θ̂ replaces ||W||).
    pub fn norm(&mut self, x: &Vector4<f64>) -> f64 {
        for (i, c) in self.centres.column_iter().enumerate() {
            self.activations[i] = (-(x - c).norm_squared() * self.inv_width_sq).exp();
        }
        self.activations.norm()
    }

    /// The activations of the last [`RbfNetwork::norm`] call.
    pub fn activations(&self) -> &DVector<f64> {
        &self.activations
    }
}

/// Constants of the law derived once from the scenario.
#[derive(Debug, Clone, Copy)]
struct Gains {
    beta: f64,
    /// k = π / (β Tc).
    k: f64,
    /// 2^β (1/2)^(1+β/2): weight of sig^(1+β) in ǎ.
    w_hi: f64,
    /// (1/2)^(1−β/2): weight of sig^(1−β) in ǎ.
    w_lo: f64,
    rho: f64,
    eps1: f64,
    eps2: f64,
    r: f64,
    /// ς = k^(2/(2−β)), eq. (32).
    varsigma: f64,
    /// c = π(2+β) / (2β Tc r^(β/2) (1+β)), eq. (32).
    c: f64,
    zeta: f64,
    nu: f64,
    r_bar1: f64,
    /// g1 = 1/I, the one plant constant the controller knows.
    g1: f64,
}

impl Gains {
    fn new(s: &Scenario) -> Self {
        let c = s.controller();
        let beta = c.beta;
        let k = std::f64::consts::PI / (beta * c.tc_s);
        Self {
            beta,
            k,
            w_hi: 2f64.powf(beta) * 0.5f64.powf(1.0 + beta / 2.0),
            w_lo: 0.5f64.powf(1.0 - beta / 2.0),
            rho: c.rho,
            eps1: c.epsilon1,
            eps2: c.epsilon2,
            r: c.r,
            varsigma: k.powf(2.0 / (2.0 - beta)),
            c: std::f64::consts::PI * (2.0 + beta) / (2.0 * beta * c.tc_s * c.r.powf(beta / 2.0) * (1.0 + beta)),
            zeta: c.zeta,
            nu: s.trigger().nu,
            r_bar1: s.trigger().r_bar1_nm,
            g1: s.plant().input_gain(),
        }
    }

    /// The predefined-time part of ǎ1 and ǎ2, eq. (14)/(30):
    /// k (2^β (1/2)^(1+β/2) sig^(1+β)(z) + (1/2)^(1−β/2) sig^(1−β)(z)).
    fn predefined_time_gain(&self, z: f64) -> f64 {
        self.k * (self.w_hi * sig(z, 1.0 + self.beta) + self.w_lo * sig(z, 1.0 - self.beta))
    }
}

/// Everything one tick of the law computes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Reference y_d(t), rad.
    pub yd_rad: f64,
    /// Reference velocity y_d'(t), rad/s.
    pub yd_dot_rad_s: f64,
    /// z1 = x1 − y_d, rad.
    pub z1_rad: f64,
    /// Virtual control α1, eq. (30), rad/s.
    pub alpha1_rad_s: f64,
    /// z2 = x2 − α1, rad/s.
    pub z2_rad_s: f64,
    /// Sn = ||S(X)||, dimensionless.
    pub sn: f64,
    /// α2, eq. (31), N·m.
    pub alpha2_nm: f64,
    /// Continuous control signal ψ, eq. (33), N·m.
    pub psi_nm: f64,
    /// θ̂ used at this tick (before its update).
    pub theta_hat: f64,
    /// θ̂' from eq. (32) at this tick, 1/s.
    pub theta_hat_dot: f64,
}

impl ControlOutput {
    /// The law's output as every law gives it: z2, α1 and θ̂ in the slots
    /// ([`LawKind::Paper`]'s table).
    pub fn output(&self) -> LawOutput {
        LawOutput {
            yd_rad: self.yd_rad,
            yd_dot_rad_s: self.yd_dot_rad_s,
            z1_rad: self.z1_rad,
            psi_nm: self.psi_nm,
            slots: [self.z2_rad_s, self.alpha1_rad_s, self.theta_hat],
        }
    }
}

/// The controller: law constants, the RBF network and the adaptive state θ̂.
#[derive(Debug, Clone)]
pub struct Controller {
    gains: Gains,
    reference: Trajectory,
    rbf: RbfNetwork,
    theta_hat: f64,
    h_s: f64,
}

impl Controller {
    /// The controller of `scenario` with θ̂ = θ̂(0).
    pub fn new(scenario: &Scenario) -> Self {
        let rbf = scenario.rbf();
        Self {
            gains: Gains::new(scenario),
            reference: scenario.trajectory().clone(),
            rbf: RbfNetwork::new(rbf.nodes, rbf.centre_min, rbf.centre_max, rbf.width),
            theta_hat: scenario.controller().theta_hat0,
            h_s: scenario.h_s(),
        }
    }

    /// The current adaptive parameter θ̂.
    pub fn theta_hat(&self) -> f64 {
        self.theta_hat
    }

    /// Sets θ̂ (for tests and for starting from a saved estimate).
    pub fn set_theta_hat(&mut self, theta_hat: f64) {
        self.theta_hat = theta_hat;
    }

    /// The law at time `t_s` and state (q, q') with the current θ̂; changes nothing but the
    /// network's scratch activations.
    pub fn evaluate(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> ControlOutput {
        let g = self.gains;
        let Setpoint { y_rad: yd, y_dot_rad_s: yd_dot, .. } = self.reference.at(t_s);

        // eq. (14), (30): first error and virtual control.
        let z1 = q_rad - yd;
        let a1 = g.predefined_time_gain(z1);
        let alpha1 = -z1 * a1 * a1 / (z1 * z1 * a1 * a1 + g.eps1 * g.eps1).sqrt() + yd_dot;

        // eq. (15), (31): second error, with the network covering f(x).
        let z2 = q_dot_rad_s - alpha1;
        let sn = self.rbf.norm(&Vector4::new(q_rad, q_dot_rad_s, yd, yd_dot));
        let tanh_sn = (z2 * sn / g.rho).tanh();
        let a2 = g.predefined_time_gain(z2) + self.theta_hat * g.g1 * sn * tanh_sn;
        let alpha2 = -z2 * a2 * a2 / (g.g1 * (z2 * z2 * a2 * a2 + g.eps2 * g.eps2).sqrt());

        // eq. (33): the continuous control signal the event trigger samples.
        let psi = -(1.0 + g.nu)
            * (alpha2 * (z2 * g.g1 * alpha2 / g.zeta).tanh() + g.r_bar1 * (z2 * g.g1 * g.r_bar1 / g.zeta).tanh());

        // eq. (32): z2 tanh(z2 Sn/ρ) ≥ 0, so the first term never pulls θ̂ below 0; sig
        // keeps a rounding step below 0 from producing NaN.
        let theta_hat_dot =
            g.r * z2 * g.g1 * sn * tanh_sn - g.varsigma * self.theta_hat - g.c * sig(self.theta_hat, 1.0 + g.beta);

        ControlOutput {
            yd_rad: yd,
            yd_dot_rad_s: yd_dot,
            z1_rad: z1,
            alpha1_rad_s: alpha1,
            z2_rad_s: z2,
            sn,
            alpha2_nm: alpha2,
            psi_nm: psi,
            theta_hat: self.theta_hat,
            theta_hat_dot,
        }
    }

    /// One sample: the law at tick time `t_s` (SPEC §5 step 2), then θ̂ += h θ̂' by forward
    /// Euler (step 5, which depends only on this tick's values).
    pub fn step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> ControlOutput {
        let out = self.evaluate(t_s, q_rad, q_dot_rad_s);
        self.theta_hat = self.next_theta_hat(&out);
        out
    }

    /// [`Controller::step`], but only when ψ and the next θ̂ are finite: otherwise None,
    /// and θ̂ stays as it was, so one bad sample cannot poison the estimate for the rest
    /// of the run.
    pub fn try_step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Option<ControlOutput> {
        let out = self.evaluate(t_s, q_rad, q_dot_rad_s);
        let next = self.next_theta_hat(&out);
        if !(out.psi_nm.is_finite() && next.is_finite()) {
            return None;
        }
        self.theta_hat = next;
        Some(out)
    }

    /// θ̂ after this tick: forward Euler of eq. (32).
    fn next_theta_hat(&self, out: &ControlOutput) -> f64 {
        self.theta_hat + self.h_s * out.theta_hat_dot
    }
}

/// The paper's law: θ̂ adapts by eq. (32).
impl Law for Controller {
    fn kind(&self) -> LawKind {
        LawKind::Paper
    }
    fn step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> LawOutput {
        Controller::step(self, t_s, q_rad, q_dot_rad_s).output()
    }
    fn try_step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Option<LawOutput> {
        Controller::try_step(self, t_s, q_rad, q_dot_rad_s).map(|o| o.output())
    }
    fn reference_mut(&mut self) -> &mut Trajectory {
        &mut self.reference
    }
    fn state(&self) -> [f64; LAW_SLOTS] {
        [0.0, 0.0, self.theta_hat]
    }
    fn restore(&mut self, slots: &[f64; LAW_SLOTS]) {
        self.theta_hat = slots[2];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, what: &str) {
        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{what}: {a} vs expected {b}");
    }

    /// Values for t = 0.5 s, x = [0.3, −0.2], θ̂ = 1 with the paper's parameters, computed
    /// by a separate scalar program written from SPEC §2 (plain loops, no nalgebra).
    #[test]
    fn one_tick_matches_an_independent_computation() {
        let mut c = Controller::new(&Scenario::paper());
        let o = c.evaluate(0.5, 0.3, -0.2);
        close(o.z1_rad, -0.04518638779502615, "z1");
        close(o.alpha1_rad_s, 0.8925639000993735, "alpha1");
        close(o.z2_rad_s, -1.0925639000993734, "z2");
        close(o.sn, 2.529684118225107, "Sn");
        close(o.alpha2_nm, 3.511422558314276, "alpha2");
        close(o.psi_nm, 17.33013504314955, "psi");
        close(o.theta_hat_dot, -5.513046007049537, "theta_hat_dot");
        // step applies forward Euler with h = 1 ms.
        let before = c.theta_hat();
        c.step(0.5, 0.3, -0.2);
        close(c.theta_hat(), before + 0.001 * -5.513046007049537, "theta after Euler");
    }

    /// On the reference at t = 0 (x = [y_d, y_d'] = [0, 0.72]) both errors vanish, so
    /// α1 = y_d', α2 = 0, ψ = 0 and θ̂' = −ς θ̂ − c θ̂^(1+β) = −(ς + c) at θ̂ = 1, with
    /// ς = (3π/4)^(9/7) and c = π(22/9) / ((8/3)(0.1^(2/9))(13/9)) by hand.
    #[test]
    fn on_the_reference_the_law_is_quiet() {
        let mut c = Controller::new(&Scenario::paper());
        let o = c.evaluate(0.0, 0.0, 0.72);
        assert_eq!(o.z1_rad, 0.0);
        assert_eq!(o.alpha1_rad_s, 0.72);
        assert_eq!(o.z2_rad_s, 0.0);
        assert_eq!(o.alpha2_nm, 0.0);
        assert_eq!(o.psi_nm, 0.0);
        let varsigma = (3.0 * std::f64::consts::PI / 4.0).powf(9.0 / 7.0);
        let cc = std::f64::consts::PI * (22.0 / 9.0) / ((8.0 / 3.0) * 0.1f64.powf(2.0 / 9.0) * (13.0 / 9.0));
        close(o.theta_hat_dot, -(varsigma + cc), "theta_hat_dot");
        close(varsigma, 3.009935401472019, "varsigma");
        close(cc, 3.3256970956318743, "c");
    }

    #[test]
    fn sig_is_odd_and_finite_at_zero() {
        for a in [1.0 - 4.0 / 9.0, 1.0 + 4.0 / 9.0, 0.1, 2.0] {
            assert_eq!(sig(0.0, a), 0.0);
            assert_eq!(sig(-0.0, a), 0.0);
            for z in [1e-30, 1e-8, 0.3, 2.0, 1e6] {
                assert_eq!(sig(-z, a), -sig(z, a));
                assert!(sig(z, a).is_finite() && sig(z, a) > 0.0);
            }
        }
        // sig^(1−β) is steeper than linear near 0: that is what makes convergence predefined-time.
        assert!(sig(1e-6, 5.0 / 9.0) > 1e-6);
    }

    #[test]
    fn theta_hat_stays_non_negative() {
        let s = Scenario::paper();
        let mut c = Controller::new(&s);
        // With zero errors θ̂ only decays; it must approach 0 from above, never cross it.
        for k in 0..20_000 {
            let t = k as f64 * 0.001;
            c.step(t, 0.72 * t.sin(), 0.72 * t.cos());
            assert!(c.theta_hat() >= 0.0, "θ̂ = {} at tick {k}", c.theta_hat());
        }
        assert!(c.theta_hat() < 1e-6, "θ̂ should have decayed, is {}", c.theta_hat());
        // With large errors the estimate grows.
        c.set_theta_hat(0.0);
        let o = c.step(0.0, 1.0, 3.0);
        assert!(o.theta_hat_dot > 0.0 && c.theta_hat() > 0.0);
    }

    #[test]
    fn psi_opposes_large_z2() {
        let mut c = Controller::new(&Scenario::paper());
        for &(q, w) in &[(0.0, 5.0), (0.0, -5.0), (1.0, 3.0), (-1.0, -3.0), (0.5, 20.0), (0.5, -20.0)] {
            for theta in [0.0, 1.0, 10.0] {
                c.set_theta_hat(theta);
                let o = c.evaluate(0.3, q, w);
                assert!(o.z2_rad_s.abs() > 1.0);
                assert!(o.psi_nm * o.z2_rad_s < 0.0, "ψ = {} with z2 = {}", o.psi_nm, o.z2_rad_s);
                assert!(o.psi_nm.is_finite());
                // |ψ| ≥ (1+ν) r̄1 tanh(|z2| g1 r̄1/ζ): the robust term alone.
                let floor = 1.2 * 11.0 * (o.z2_rad_s.abs() * 3.0 * 11.0 / 5.0).tanh();
                assert!(o.psi_nm.abs() >= floor * (1.0 - 1e-12));
            }
        }
    }

    /// Remark 2: the ε-smoothed forms are finite and bounded near z = 0:
    /// |α1 − y_d'| ≤ |ǎ1| and |α2| ≤ |ǎ2| / g1, both → 0 as z → 0.
    #[test]
    fn alphas_are_bounded_near_zero() {
        let s = Scenario::paper();
        let mut c = Controller::new(&s);
        let t: f64 = 1.0;
        let (yd, yd_dot) = (0.72 * t.sin(), 0.72 * t.cos());
        let mut prev = f64::INFINITY;
        for z in [1e-1, 1e-2, 1e-4, 1e-8, 1e-12, 0.0] {
            for sign in [1.0, -1.0] {
                let o = c.evaluate(t, yd + sign * z, 0.0);
                assert!(o.alpha1_rad_s.is_finite() && o.alpha2_nm.is_finite() && o.psi_nm.is_finite());
                let dev = (o.alpha1_rad_s - yd_dot).abs();
                let k = std::f64::consts::PI / (4.0 / 9.0 * 3.0);
                let a1 = k
                    * (2f64.powf(4.0 / 9.0) * 0.5f64.powf(11.0 / 9.0) * z.powf(13.0 / 9.0)
                        + 0.5f64.powf(7.0 / 9.0) * z.powf(5.0 / 9.0));
                assert!(dev <= a1 * (1.0 + 1e-12) + 1e-300, "z = {z}: |α1 − y_d'| = {dev} > ǎ1 = {a1}");
                if sign > 0.0 {
                    assert!(dev <= prev + 1e-15);
                    prev = dev;
                }
            }
        }
        // z2 → 0 with θ̂ = 1: α2 → 0.
        let o = c.evaluate(t, yd, 0.0);
        let o2 = c.evaluate(t, yd, o.alpha1_rad_s + 1e-9);
        assert!(o2.alpha2_nm.abs() < 1e-6, "α2 = {}", o2.alpha2_nm);
    }

    #[test]
    fn rbf_centres_and_activations() {
        let mut net = RbfNetwork::new(7, -1.5, 1.5, 10.0);
        let sn = net.norm(&Vector4::new(0.0, 0.0, 0.0, 0.0));
        // Node at centre 0 is exactly 1; nodes at ±0.5 are exp(−4·0.25/100).
        assert_eq!(net.activations()[3], 1.0);
        close(net.activations()[2], (-0.01f64).exp(), "S at c = -0.5");
        close(net.activations()[0], (-0.09f64).exp(), "S at c = -1.5");
        let expect: f64 = [-1.5f64, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5]
            .iter()
            .map(|c| (-2.0 * 4.0 * c * c / 100.0).exp())
            .sum::<f64>()
            .sqrt();
        close(sn, expect, "Sn");
    }
}
