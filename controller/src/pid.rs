//! A PID baseline on the tracking error e = y_d − q, for comparing schemes on the same
//! footing: u = kp e + ki ∫e dt + kd ė_f, with ė = y_d' − q' (the velocity is measured,
//! so the derivative needs no difference quotient) through a first-order filter of time
//! constant τ, and two anti-windup rules: the integral term is clamped to
//! ±`integral_limit_nm`, and the integral does not grow while the output is beyond
//! `output_limit_nm` in the direction of the error (conditional integration). The
//! defaults and how to tune them: `protocol::law::PidParams`, docs/bench.md.

use protocol::config::Scenario;
use protocol::law::{LawKind, PidParams, LAW_SLOTS};
use protocol::reference::{Setpoint, Trajectory};

use crate::law::{Law, LawOutput};

/// The PID's state: ∫e dt (rad·s) and the filtered ė (rad/s).
#[derive(Debug, Clone)]
pub struct Pid {
    gains: PidParams,
    reference: Trajectory,
    h_s: f64,
    integral_rad_s: f64,
    derivative_rad_s: f64,
}

/// One sample's output and the state it leaves.
struct Next {
    out: LawOutput,
    integral_rad_s: f64,
    derivative_rad_s: f64,
}

impl Pid {
    pub fn new(scenario: &Scenario) -> Self {
        Self {
            gains: *scenario.pid(),
            reference: scenario.trajectory().clone(),
            h_s: scenario.h_s(),
            integral_rad_s: 0.0,
            derivative_rad_s: 0.0,
        }
    }

    fn evaluate(&self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Next {
        let g = &self.gains;
        let Setpoint { y_rad: yd, y_dot_rad_s: yd_dot, .. } = self.reference.at(t_s);
        let (e, e_dot) = (yd - q_rad, yd_dot - q_dot_rad_s);
        // Backward-Euler first-order filter: τ D' = ė − D.
        let d = self.derivative_rad_s + self.h_s / (g.derivative_filter_s + self.h_s) * (e_dot - self.derivative_rad_s);
        let pd = g.kp_nm_rad * e + g.kd_nm_s_rad * d;
        let clamp_i = |i: f64| {
            if g.ki_nm_rad_s > 0.0 {
                let bound = g.integral_limit_nm / g.ki_nm_rad_s;
                i.clamp(-bound, bound)
            } else {
                i
            }
        };
        let grown = clamp_i(self.integral_rad_s + self.h_s * e);
        let unclamped = pd + g.ki_nm_rad_s * grown;
        // Conditional integration: beyond the output limit, the integral may only shrink.
        let winding_up = unclamped.abs() > g.output_limit_nm && unclamped * e > 0.0;
        let integral = if winding_up { clamp_i(self.integral_rad_s) } else { grown };
        let u = pd + g.ki_nm_rad_s * integral;
        let psi = u.clamp(-g.output_limit_nm, g.output_limit_nm);
        Next {
            out: LawOutput {
                yd_rad: yd,
                yd_dot_rad_s: yd_dot,
                z1_rad: q_rad - yd,
                psi_nm: psi,
                slots: [self.integral_rad_s, self.derivative_rad_s, u],
            },
            integral_rad_s: integral,
            derivative_rad_s: d,
        }
    }

    fn commit(&mut self, n: &Next) {
        self.integral_rad_s = n.integral_rad_s;
        self.derivative_rad_s = n.derivative_rad_s;
    }
}

impl Law for Pid {
    fn kind(&self) -> LawKind {
        LawKind::Pid
    }
    fn step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> LawOutput {
        let n = self.evaluate(t_s, q_rad, q_dot_rad_s);
        self.commit(&n);
        n.out
    }
    fn try_step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Option<LawOutput> {
        let n = self.evaluate(t_s, q_rad, q_dot_rad_s);
        if !(n.out.psi_nm.is_finite() && n.integral_rad_s.is_finite() && n.derivative_rad_s.is_finite()) {
            return None;
        }
        self.commit(&n);
        Some(n.out)
    }
    fn reference_mut(&mut self) -> &mut Trajectory {
        &mut self.reference
    }
    fn state(&self) -> [f64; LAW_SLOTS] {
        [self.integral_rad_s, self.derivative_rad_s, 0.0]
    }
    fn restore(&mut self, slots: &[f64; LAW_SLOTS]) {
        self.integral_rad_s = slots[0];
        self.derivative_rad_s = slots[1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pid(set: impl FnOnce(&mut protocol::RawScenario)) -> Pid {
        let mut raw = protocol::RawScenario::default();
        raw.controller.law = LawKind::Pid;
        set(&mut raw);
        Pid::new(&raw.validate().unwrap())
    }

    /// A constant error far beyond what the output can answer: the integral term stops
    /// at its bound, and ψ at the output limit; the error's sign flips and the integral
    /// unwinds at once (no windup to burn off).
    #[test]
    fn the_integral_clamps_and_does_not_wind_up() {
        let mut p = pid(|_| {});
        let g = PidParams::default();
        let y0 = p.reference.at(0.0).y_rad;
        for k in 0..20_000 {
            let o = p.step(0.0, y0 - 0.5, 0.0);
            assert!(g.ki_nm_rad_s * o.slots[0] <= g.integral_limit_nm * (1.0 + 1e-12), "tick {k}: {:?}", o.slots);
            assert!(o.psi_nm.abs() <= g.output_limit_nm);
        }
        let o = p.step(0.0, y0 - 0.5, 0.0);
        assert_eq!(o.psi_nm, g.output_limit_nm, "e = 0.5 rad: kp e alone is past the limit");
        // kp·0.5 = 50 > the 30 N·m limit: the integral did not grow at all.
        assert_eq!(o.slots[0], 0.0, "conditional integration held the integral");
        // Within the output limit the integral grows, up to its clamp exactly.
        let mut p = pid(|r| r.pid.kp_nm_rad = 0.0);
        for _ in 0..20_000 {
            p.step(0.0, y0 - 0.01, 0.0);
        }
        let o = p.step(0.0, y0 - 0.01, 0.0);
        assert!((o.slots[0] * g.ki_nm_rad_s - g.integral_limit_nm).abs() < 1e-12, "{:?}", o.slots);
        p.step(0.0, y0 + 0.01, 0.0);
        assert!(p.state()[0] < o.slots[0], "a sign change unwinds from the clamp, not from beyond it");
    }

    /// The filter: a step of ė reaches 1 − (τ/(τ+h))^n of it after n samples.
    #[test]
    fn the_derivative_is_filtered_by_its_time_constant() {
        let mut p = pid(|r| r.pid.derivative_filter_s = 0.004);
        let y = p.reference.at(0.0);
        let a: f64 = 0.004 / 0.005;
        for n in 1..=10 {
            let o = p.step(0.0, y.y_rad, y.y_dot_rad_s - 1.0);
            assert!((o.slots[1] - (1.0 - a.powi(n - 1))).abs() < 1e-12, "the slot holds the state before the tick");
            let expect = 1.0 - a.powi(n);
            assert!((p.state()[1] - expect).abs() < 1e-12, "n = {n}: {} vs {expect}", p.state()[1]);
        }
        let mut raw = pid(|r| r.pid.derivative_filter_s = 0.0);
        raw.step(0.0, y.y_rad, y.y_dot_rad_s - 1.0);
        assert_eq!(raw.state()[1], 1.0, "τ = 0: unfiltered");
    }

    #[test]
    fn restore_resumes_the_state_bit_for_bit_and_bad_values_are_refused() {
        let mut a = pid(|_| {});
        for k in 0..500 {
            a.step(k as f64 * 1e-3, 1.0 - k as f64 * 1e-3, 1.5);
        }
        let mut b = pid(|_| {});
        b.restore(&a.state());
        for k in 500..700 {
            let t = k as f64 * 1e-3;
            assert_eq!(a.step(t, 0.5, 0.2), b.step(t, 0.5, 0.2));
        }
        let before = a.state();
        assert!(a.try_step(0.7, f64::NAN, 0.0).is_none());
        assert_eq!(a.state(), before);
    }
}
