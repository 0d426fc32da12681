//! The paper's relative threshold, eq. (35): an event when |ψ − u| ≥ ν |u| + r1.

use protocol::config::{Scenario, TriggerRule};

use super::{Rule, Seen};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relative {
    /// ν, dimensionless.
    pub nu: f64,
    /// r1, N·m.
    pub r1_nm: f64,
}

impl Relative {
    /// ν and r̄1 of `[trigger]`.
    pub fn new(scenario: &Scenario) -> Self {
        let p = scenario.trigger();
        Self { nu: p.nu, r1_nm: p.r1_nm }
    }

    /// The threshold on |e| while `u_nm` is held, N·m.
    pub fn threshold_nm(&self, u_nm: f64) -> f64 {
        self.nu * u_nm.abs() + self.r1_nm
    }
}

impl Rule for Relative {
    fn kind(&self) -> TriggerRule {
        TriggerRule::Relative
    }
    fn fires(&mut self, s: &Seen) -> bool {
        s.held_nm.is_none_or(|u| s.error_nm() >= self.threshold_nm(u))
    }
    fn fresh(&self) -> Box<dyn Rule> {
        Box::new(*self)
    }
}
