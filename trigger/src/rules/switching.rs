//! The switching threshold of Xing, Wen, Liu, Su and Cai (IEEE TAC 62(4), 2017): the
//! relative threshold while the held torque is small, so small torques are sent
//! precisely, and a fixed one once |u| ≥ D, so large torques do not buy an ever wider
//! band: |e| ≥ ν|u| + r1 while |u| < D, |e| ≥ m_D once |u| ≥ D.

use protocol::config::{Scenario, TriggerRule};

use super::relative::Relative;
use super::{Rule, Seen};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Switching {
    /// The rule below the switch.
    pub relative: Relative,
    /// D, N·m.
    pub above_nm: f64,
    /// m_D, N·m.
    pub m_nm: f64,
}

impl Switching {
    /// The relative rule of `[trigger]`, switched to `switched_threshold_nm` from
    /// `switch_above_nm` on.
    pub fn new(scenario: &Scenario) -> Self {
        let p = scenario.trigger();
        Self { relative: Relative::new(scenario), above_nm: p.switch_above_nm, m_nm: p.switched_threshold_nm }
    }

    /// The threshold on |e| while `u_nm` is held, N·m.
    pub fn threshold_nm(&self, u_nm: f64) -> f64 {
        if u_nm.abs() < self.above_nm {
            self.relative.threshold_nm(u_nm)
        } else {
            self.m_nm
        }
    }
}

impl Rule for Switching {
    fn kind(&self) -> TriggerRule {
        TriggerRule::Switching
    }
    fn fires(&mut self, s: &Seen) -> bool {
        s.held_nm.is_none_or(|u| s.error_nm() >= self.threshold_nm(u))
    }
    fn fresh(&self) -> Box<dyn Rule> {
        Box::new(*self)
    }
}
