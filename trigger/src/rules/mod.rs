//! The extension point for event rules: a [`Rule`] sees one sample (ψ as the actuator
//! could hold it, the torque held, the command with t, the errors and the law's slots)
//! and its own memory, and says whether this sample is an event. The gate holds a
//! `Box<dyn Rule>` from [`for_scenario`], which the table of rules
//! ([`protocol::trigger_rules!`]) writes: a new rule is a module here (its type, with a
//! `new(&Scenario)`) and one line in that table.
//!
//! Every rule keeps the one-sample minimum inter-event time: the gate asks once per
//! sample, so two events are at least h apart.

pub mod dynamic;
pub mod fixed;
pub mod periodic;
pub mod relative;
pub mod switching;

use protocol::config::{Scenario, TriggerRule};
use protocol::messages::ControllerCommand;

/// What a rule sees at one sample.
#[derive(Debug, Clone, Copy)]
pub struct Seen<'a> {
    /// The command of this sample: t, ψ as computed, z1, y_d and the law's slots.
    pub command: &'a ControllerCommand,
    /// sat(ψ): what the actuator would hold if this sample were an event, N·m.
    pub psi_nm: f64,
    /// The torque the actuator holds (None at the first sample, which is always an event).
    pub held_nm: Option<f64>,
}

impl Seen<'_> {
    /// |e| = |sat(ψ) − u|, N·m (0 while nothing is held).
    pub fn error_nm(&self) -> f64 {
        self.held_nm.map_or(0.0, |u| (self.psi_nm - u).abs())
    }
}

/// An event-triggering rule for one joint: a pure value, no clock and no I/O.
pub trait Rule: Send + std::fmt::Debug {
    /// Which rule this is.
    fn kind(&self) -> TriggerRule;
    /// Whether this sample is an event. Asked at every sample, the first too (whose
    /// answer the gate overrides: it is an event), so a rule with memory sees them all.
    fn fires(&mut self, s: &Seen) -> bool;
    /// A fresh copy at its initial state (a restarted gate, a bench's next cell).
    fn fresh(&self) -> Box<dyn Rule>;
}

/// `for_scenario` from the table of rules ([`protocol::trigger_rules!`]): each line's
/// type, built by its `new(&Scenario)`.
macro_rules! rule_for_scenario {
    ($( $(#[$doc:meta])* $Variant:ident = $name:literal => $module:ident :: $Type:ident ),+ $(,)?) => {
        /// The rule `scenario` names (`trigger.rule`), at its initial state.
        pub fn for_scenario(scenario: &Scenario) -> Box<dyn Rule> {
            match scenario.trigger().rule {
                $( TriggerRule::$Variant => Box::new($module::$Type::new(scenario)), )+
            }
        }
    };
}

protocol::trigger_rules!(rule_for_scenario);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Gate;

    /// A deterministic ψ signal with slow swings, fast ripple and jumps.
    fn psi(k: usize) -> f64 {
        let t = k as f64 * 1e-3;
        let jump = if (k / 700).is_multiple_of(2) { 0.0 } else { 14.0 };
        12.0 * (1.3 * t).sin() + 0.8 * (97.0 * t).sin() + jump
    }

    fn every_rule() -> Vec<Box<dyn Rule>> {
        TriggerRule::ALL
            .iter()
            .map(|&rule| {
                let mut raw = protocol::RawScenario::default();
                raw.trigger.rule = rule;
                for_scenario(&raw.validate().unwrap())
            })
            .collect()
    }

    #[test]
    fn every_rule_fires_at_most_once_a_sample_and_at_the_first() {
        for rule in every_rule() {
            let kind = rule.kind();
            let mut g = Gate::with_rule(rule);
            assert!(g.decide(psi(0)).event, "{kind}: the first sample is an event");
            for k in 1..20_000 {
                let before = g.events();
                let d = g.decide(psi(k));
                assert_eq!(g.events() - before, u64::from(d.event), "{kind}: tick {k}");
            }
            assert!(g.events() > 1 && g.events() <= 20_000, "{kind}: {} events", g.events());
        }
    }

    #[test]
    fn the_fixed_rule_never_fires_inside_its_band_and_always_outside() {
        let m = 0.7;
        let mut g = Gate::with_rule(Box::new(fixed::Fixed { m_nm: m }));
        g.decide(psi(0));
        for k in 1..20_000 {
            let u = g.held_nm().unwrap();
            let e = (psi(k) - u).abs();
            assert_eq!(g.decide(psi(k)).event, e >= m, "tick {k}: |e| = {e}");
        }
    }

    #[test]
    fn the_switching_rule_is_relative_below_d_and_fixed_above() {
        let s = switching::Switching {
            relative: relative::Relative { nu: 0.2, r1_nm: 0.5 },
            above_nm: 10.0,
            m_nm: 2.5,
        };
        assert_eq!(s.threshold_nm(0.0), 0.5);
        assert_eq!(s.threshold_nm(-9.0), 0.2 * 9.0 + 0.5);
        assert_eq!(s.threshold_nm(10.0), 2.5, "at D the fixed threshold holds");
        assert_eq!(s.threshold_nm(-40.0), 2.5, "the relative one would be 8.5");
        let mut g = Gate::with_rule(Box::new(s));
        g.decide(20.0);
        assert!(!g.decide(22.4).event && g.decide(17.5).event, "above D: the band is ±2.5");
    }

    /// Girard's invariant: η ≥ 0 at every sample, and the dynamic rule fires only where
    /// the static rule it integrates would fire too (η ≥ 0 and η + θ m < 0 give m < 0).
    #[test]
    fn the_dynamic_rules_eta_stays_non_negative_and_it_never_fires_before_the_static_rule() {
        let mut raw = protocol::RawScenario::default();
        raw.trigger.rule = TriggerRule::Dynamic;
        let scenario = raw.validate().unwrap();
        let mut rule = dynamic::Dynamic::new(&scenario);
        let stat = rule.relative;
        let mut held: Option<f64> = None;
        let (mut events, mut static_would) = (0, 0);
        for k in 0..50_000 {
            let c = ControllerCommand { psi_nm: psi(k), ..Default::default() };
            let seen = Seen { command: &c, psi_nm: c.psi_nm, held_nm: held };
            let static_fires = held.is_none_or(|u| seen.error_nm() >= stat.threshold_nm(u));
            let fires = rule.fires(&seen);
            assert!(!fires || static_fires, "tick {k}: the dynamic rule fired where eq. (35) would not");
            assert!(rule.eta_nm_s >= 0.0, "tick {k}: η = {}", rule.eta_nm_s);
            static_would += u64::from(static_fires);
            if fires || held.is_none() {
                held = Some(c.psi_nm);
                events += 1;
            }
        }
        assert!(events > 10 && events < static_would, "{events} events, the static rule at {static_would} samples");
        // A fresh copy starts from η(0) again.
        let fresh = rule.fresh();
        assert_eq!(format!("{fresh:?}"), format!("{:?}", dynamic::Dynamic::new(&scenario)));
    }
}
