//! A dynamic rule after Girard (IEEE TAC 60(7), 2015), in the form that fits this law: the
//! relative rule's margin m = ν|u| + r1 − |e| (≥ 0 while eq. (35) would not fire) feeds an
//! internal variable η' = −λ η + m, and an event comes only once η + θ m < 0. While η has
//! credit, |e| may pass the static threshold for a while, so the rule fires later than
//! eq. (35) does, never earlier. Sampled by forward Euler with the margin after this
//! sample's decision (e = 0 after an event): η stays ≥ 0 whenever h (λ + 1/θ) ≤ 1, which
//! the scenario's validation requires.

use protocol::config::{Scenario, TriggerRule};

use super::relative::Relative;
use super::{Rule, Seen};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dynamic {
    /// The static rule whose margin η integrates.
    pub relative: Relative,
    /// λ, 1/s.
    pub decay_per_s: f64,
    /// θ, s.
    pub weight_s: f64,
    /// The sample period h, s.
    pub h_s: f64,
    /// η(0), N·m·s.
    pub eta0_nm_s: f64,
    /// η now, N·m·s.
    pub eta_nm_s: f64,
}

impl Dynamic {
    pub fn new(scenario: &Scenario) -> Self {
        let p = scenario.trigger();
        Self {
            relative: Relative::new(scenario),
            decay_per_s: p.dynamic_decay_per_s,
            weight_s: p.dynamic_weight_s,
            h_s: scenario.h_s(),
            eta0_nm_s: p.dynamic_eta0_nm_s,
            eta_nm_s: p.dynamic_eta0_nm_s,
        }
    }
}

impl Rule for Dynamic {
    fn kind(&self) -> TriggerRule {
        TriggerRule::Dynamic
    }
    fn fires(&mut self, s: &Seen) -> bool {
        let margin = |u: f64, e: f64| self.relative.threshold_nm(u) - e;
        let event = s.held_nm.is_none_or(|u| self.eta_nm_s + self.weight_s * margin(u, s.error_nm()) < 0.0);
        // The margin the interval after this sample starts from.
        let m = match (event, s.held_nm) {
            (false, Some(u)) => margin(u, s.error_nm()),
            _ => margin(s.psi_nm, 0.0),
        };
        self.eta_nm_s += self.h_s * (-self.decay_per_s * self.eta_nm_s + m);
        event
    }
    fn fresh(&self) -> Box<dyn Rule> {
        Box::new(Self { eta_nm_s: self.eta0_nm_s, ..*self })
    }
}
