//! Periodic: every sample is an event (the 1 kHz loop the paper compares against).

use protocol::config::{Scenario, TriggerRule};

use super::{Rule, Seen};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Periodic;

impl Periodic {
    /// The rule (it has no parameters).
    pub fn new(_: &Scenario) -> Self {
        Periodic
    }
}

impl Rule for Periodic {
    fn kind(&self) -> TriggerRule {
        TriggerRule::Periodic
    }
    fn fires(&mut self, _: &Seen) -> bool {
        true
    }
    fn fresh(&self) -> Box<dyn Rule> {
        Box::new(*self)
    }
}
