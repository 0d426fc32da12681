//! The event-triggered mechanism, eq. (34)–(35): the actuator holds u(t) = ψ(t_k) on
//! [t_k, t_k+1), and a new u is sent only when the error e = ψ − u reaches the threshold.
//! A pure value with a `decide`; no clock, no I/O.
//!
//! Saturation (`safety.torque_limit_nm` = ū; the paper has none): the gate decides on
//! what the actuator can hold. With sat(ψ) = clamp(ψ, −ū, ū), an event fires when
//! |sat(ψ) − u| ≥ threshold(u), and the torque sent is sat(ψ). So an event always
//! changes the actuator, a ψ beyond the limit does not fire every tick, and the threshold
//! is computed from a torque the actuator really holds. Without a limit sat is the
//! identity: eq. (34)–(35) as written.

pub mod policy;
pub mod process;
pub mod rules;

use protocol::config::Scenario;
use protocol::messages::ControllerCommand;

pub use rules::{Rule, Seen};

/// The gate's decision for one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// Whether a new u is sent this sample.
    pub event: bool,
    /// The torque held after the decision, N·m.
    pub u_nm: f64,
    /// Whether ψ lay beyond the torque limit this sample (the gate decided on the limit).
    pub saturated: bool,
}

/// The trigger gate: the rule and the value the actuator holds.
#[derive(Debug)]
pub struct Gate {
    rule: Box<dyn Rule>,
    /// The actuator's torque limit ū, N·m (None: no saturation, the paper's case).
    limit_nm: Option<f64>,
    held_nm: Option<f64>,
    events: u64,
}

impl Gate {
    pub fn new(scenario: &Scenario) -> Self {
        Self::with_rule(rules::for_scenario(scenario)).saturating_at(scenario.safety().torque_limit_nm)
    }

    pub fn with_rule(rule: Box<dyn Rule>) -> Self {
        Self { rule, limit_nm: None, held_nm: None, events: 0 }
    }

    /// The gate for an actuator that saturates at ±`limit_nm` (None: none).
    pub fn saturating_at(self, limit_nm: Option<f64>) -> Self {
        Self { limit_nm, ..self }
    }

    /// Applies the rule to sat(ψ(t)) of command `c`. The first sample is always an event
    /// (t = 0: the actuator holds nothing yet).
    pub fn decide_on(&mut self, c: &ControllerCommand) -> Decision {
        let (psi_nm, saturated) = match self.limit_nm {
            Some(limit) if c.psi_nm.abs() > limit => (limit.copysign(c.psi_nm), true),
            _ => (c.psi_nm, false),
        };
        let seen = Seen { command: c, psi_nm, held_nm: self.held_nm };
        // The rule is asked at every sample (one with memory sees them all), the first too.
        let event = self.rule.fires(&seen) || self.held_nm.is_none();
        if event {
            self.held_nm = Some(psi_nm);
            self.events += 1;
        }
        // After the first sample something is always held.
        Decision { event, u_nm: self.held_nm.unwrap_or(psi_nm), saturated }
    }

    /// [`Gate::decide_on`] a command that carries only ψ (t = 0, no errors): for rules
    /// that need nothing else, and tests.
    pub fn decide(&mut self, psi_nm: f64) -> Decision {
        self.decide_on(&ControllerCommand { psi_nm, ..Default::default() })
    }

    /// Makes the actuator's torque `u_nm` without an event (the safe action): the rule
    /// compares ψ with it from now on.
    pub fn hold(&mut self, u_nm: f64) {
        self.held_nm = Some(u_nm);
    }

    /// Forgets the held torque (a restarted controller): the next sample is an event, as
    /// at t = 0, since what the actuator holds now is the plant's safe action, not a ψ.
    /// The rule starts afresh too.
    pub fn restart(&mut self) {
        self.held_nm = None;
        self.rule = self.rule.fresh();
    }

    /// Events so far.
    pub fn events(&self) -> u64 {
        self.events
    }

    /// The torque held, N·m (None before the first event).
    pub fn held_nm(&self) -> Option<f64> {
        self.held_nm
    }

    /// Which rule the gate applies.
    pub fn rule(&self) -> protocol::TriggerRule {
        self.rule.kind()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rules::{fixed::Fixed, periodic::Periodic, relative::Relative};

    const RELATIVE: Relative = Relative { nu: 0.2, r1_nm: 0.5 };

    #[test]
    fn first_sample_is_an_event() {
        let rules: [Box<dyn Rule>; 3] = [Box::new(RELATIVE), Box::new(Fixed { m_nm: 1e9 }), Box::new(Periodic)];
        for rule in rules {
            let mut g = Gate::with_rule(rule.fresh());
            let d = g.decide(0.0);
            assert!(d.event, "{:?}", g.rule());
            assert_eq!(d.u_nm, 0.0);
            assert_eq!(g.events(), 1);
        }
    }

    #[test]
    fn relative_rule_fires_exactly_at_the_threshold() {
        let mut g = Gate::with_rule(Box::new(RELATIVE));
        g.decide(10.0);
        // threshold = 0.2·10 + 0.5 = 2.5: 12.5 is exactly on it (all values exact in f64).
        let below = g.decide(12.499_999_999);
        assert!(!below.event);
        assert_eq!(below.u_nm, 10.0, "held value is reported while no event");
        let at = g.decide(12.5);
        assert!(at.event, "|e| = threshold must fire (eq. 35 uses ≥)");
        assert_eq!(at.u_nm, 12.5);
        // Now the held u is 12.5: threshold 3.0, both directions.
        assert!(!g.decide(9.6).event);
        assert!(g.decide(9.5).event);
        assert_eq!(g.events(), 3);
    }

    #[test]
    fn relative_threshold_grows_with_u_fixed_does_not() {
        let rel = RELATIVE;
        let fixed = Fixed { m_nm: 0.5 };
        assert_eq!(rel.threshold_nm(0.0), 0.5);
        assert_eq!(rel.threshold_nm(-20.0), 4.5);
        // Same drift of 1 N·m from a held 20 N·m: the fixed rule fires, the relative does not.
        let mut r = Gate::with_rule(Box::new(rel));
        let mut f = Gate::with_rule(Box::new(fixed));
        r.decide(20.0);
        f.decide(20.0);
        assert!(!r.decide(21.0).event);
        assert!(f.decide(21.0).event);
        // Near u = 0 both thresholds are 0.5.
        let mut r = Gate::with_rule(Box::new(rel));
        let mut f = Gate::with_rule(Box::new(fixed));
        r.decide(0.0);
        f.decide(0.0);
        assert_eq!(r.decide(0.4999).event, f.decide(0.4999).event);
        assert!(r.decide(0.5).event && f.decide(0.5).event);
    }

    #[test]
    fn periodic_sends_every_tick() {
        let mut g = Gate::with_rule(Box::new(Periodic));
        for k in 0..100 {
            let d = g.decide(1.0);
            assert!(d.event && d.u_nm == 1.0, "tick {k}");
        }
        assert_eq!(g.events(), 100);
    }

    #[test]
    fn a_constant_signal_fires_once() {
        let mut g = Gate::with_rule(Box::new(Fixed { m_nm: 0.1 }));
        for _ in 0..1000 {
            g.decide(3.0);
        }
        assert_eq!(g.events(), 1);
        assert_eq!(g.held_nm(), Some(3.0));
    }

    /// The saturation rule at its edges: the gate decides on sat(ψ) against the clamped
    /// torque it holds, so an event changes the actuator and ψ beyond the limit is quiet.
    #[test]
    fn a_saturated_gate_decides_on_what_the_actuator_holds() {
        let mut g = Gate::with_rule(Box::new(RELATIVE)).saturating_at(Some(5.0));
        let d = g.decide(100.0);
        assert_eq!((d.event, d.u_nm, d.saturated), (true, 5.0, true));
        // Beyond the limit and growing: unclamped, |200 − 100| ≥ 20.5 would fire; the
        // actuator already holds 5, so nothing changes and nothing is sent.
        for psi in [200.0, 1e6, 5.000_000_1] {
            let d = g.decide(psi);
            assert_eq!((d.event, d.u_nm, d.saturated), (false, 5.0, true), "ψ = {psi}");
        }
        // Exactly at the limit: not saturated, no change.
        assert_eq!(g.decide(5.0), Decision { event: false, u_nm: 5.0, saturated: false });
        // The threshold is the held clamped torque's: 0.2·5 + 0.5 = 1.5.
        assert!(!g.decide(3.500_000_1).event);
        let d = g.decide(3.5);
        assert_eq!((d.event, d.u_nm, d.saturated), (true, 3.5, false), "|e| = 1.5 fires (≥)");
        // To the other side: −100 is held as −5.
        let d = g.decide(-100.0);
        assert_eq!((d.event, d.u_nm, d.saturated), (true, -5.0, true));
        assert_eq!(g.events(), 3);
    }

    #[test]
    fn saturated_periodic_and_fixed_rules_send_only_reachable_torques() {
        let mut p = Gate::with_rule(Box::new(Periodic)).saturating_at(Some(2.0));
        for psi in [-3.0, 1.0, 9.0] {
            assert_eq!(p.decide(psi).u_nm, psi.clamp(-2.0, 2.0));
        }
        assert_eq!(p.events(), 3);
        // A fixed threshold on a ψ pinned beyond the limit fires once, not every tick.
        let mut f = Gate::with_rule(Box::new(Fixed { m_nm: 0.1 })).saturating_at(Some(2.0));
        for k in 0..1000 {
            f.decide(50.0 + k as f64);
        }
        assert_eq!((f.events(), f.held_nm()), (1, Some(2.0)));
    }

    /// Without a limit (the paper), sat is the identity: the same decisions bit for bit.
    #[test]
    fn no_limit_is_the_papers_rule_bit_for_bit() {
        let mut plain = Gate::with_rule(Box::new(RELATIVE));
        let mut none = Gate::with_rule(Box::new(RELATIVE)).saturating_at(None);
        let mut wide = Gate::with_rule(Box::new(RELATIVE)).saturating_at(Some(1e5));
        for k in 0..10_000 {
            let psi = 30.0 * (k as f64 * 0.013).sin() + (k as f64 * 0.7).cos();
            let (a, b, c) = (plain.decide(psi), none.decide(psi), wide.decide(psi));
            assert_eq!(a, b);
            assert_eq!((a.event, a.u_nm.to_bits()), (c.event, c.u_nm.to_bits()));
            assert!(!a.saturated && !c.saturated);
        }
        assert!(plain.events() > 100);
    }
}
