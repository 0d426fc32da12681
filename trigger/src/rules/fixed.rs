//! A fixed threshold (send-on-delta on u, the paper's Fig. 9 comparison): an event when
//! |ψ − u| ≥ m.

use protocol::config::{Scenario, TriggerRule};

use super::{Rule, Seen};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed {
    /// m, N·m.
    pub m_nm: f64,
}

impl Fixed {
    /// m of `[trigger]` (`fixed_threshold_nm`).
    pub fn new(scenario: &Scenario) -> Self {
        Self { m_nm: scenario.trigger().fixed_threshold_nm }
    }
}

impl Rule for Fixed {
    fn kind(&self) -> TriggerRule {
        TriggerRule::Fixed
    }
    fn fires(&mut self, s: &Seen) -> bool {
        s.held_nm.is_none() || s.error_nm() >= self.m_nm
    }
    fn fresh(&self) -> Box<dyn Rule> {
        Box::new(*self)
    }
}
