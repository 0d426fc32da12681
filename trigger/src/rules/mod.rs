//! The extension point for event rules: a [`Rule`] sees one sample (ψ as the actuator
//! could hold it, the torque held, the command with t, the errors and the law's slots)
//! and its own memory, and says whether this sample is an event. The gate holds a
//! `Box<dyn Rule>` from [`for_scenario`], so a new rule is a module and one line there.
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

/// The rule `scenario` names (`trigger.rule`), at its initial state.
pub fn for_scenario(scenario: &Scenario) -> Box<dyn Rule> {
    let p = scenario.trigger();
    match p.rule {
        TriggerRule::Periodic => Box::new(periodic::Periodic),
        TriggerRule::Relative => Box::new(relative::Relative { nu: p.nu, r1_nm: p.r1_nm }),
        TriggerRule::Fixed => Box::new(fixed::Fixed { m_nm: p.fixed_threshold_nm }),
        TriggerRule::Switching => Box::new(switching::Switching {
            relative: relative::Relative { nu: p.nu, r1_nm: p.r1_nm },
            above_nm: p.switch_above_nm,
            m_nm: p.switched_threshold_nm,
        }),
        TriggerRule::Dynamic => Box::new(dynamic::Dynamic::new(p, scenario.h_s())),
    }
}
