//! The paper's law with the adaptation off: ψ of eq. (33) with θ̂ held at θ̂(0), so what
//! the network's estimate buys is the difference to the paper's law on the same run.

use protocol::config::Scenario;
use protocol::law::{LawKind, LAW_SLOTS};
use protocol::reference::Trajectory;

use crate::law::{Law, LawOutput};
use crate::paper::Controller;

/// The paper's law whose θ̂ never moves.
#[derive(Debug, Clone)]
pub struct Frozen {
    law: Controller,
}

impl Frozen {
    pub fn new(scenario: &Scenario) -> Self {
        Self { law: Controller::new(scenario) }
    }
}

impl Law for Frozen {
    fn kind(&self) -> LawKind {
        LawKind::PaperFrozen
    }
    fn step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> LawOutput {
        self.law.evaluate(t_s, q_rad, q_dot_rad_s).output()
    }
    fn try_step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Option<LawOutput> {
        Some(self.step(t_s, q_rad, q_dot_rad_s)).filter(|o| o.psi_nm.is_finite())
    }
    fn reference_mut(&mut self) -> &mut Trajectory {
        self.law.reference_mut()
    }
    fn state(&self) -> [f64; LAW_SLOTS] {
        self.law.state()
    }
    fn restore(&mut self, slots: &[f64; LAW_SLOTS]) {
        self.law.restore(slots);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn theta_stays_at_its_start_and_psi_is_the_papers_at_that_theta() {
        let s = Scenario::paper();
        let mut frozen = Frozen::new(&s);
        let mut paper = Controller::new(&s);
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let (q, w) = (1.0 - t * 0.3, 1.5 - t);
            let o = frozen.step(t, q, w);
            assert_eq!(o.slots[2], s.controller().theta_hat0, "θ̂ moved at tick {k}");
            // The paper's law evaluated at the same θ̂ gives the same ψ, bit for bit.
            paper.set_theta_hat(s.controller().theta_hat0);
            assert_eq!(o.psi_nm.to_bits(), paper.evaluate(t, q, w).psi_nm.to_bits());
        }
        // The adapting law on the same inputs does move θ̂: the two laws differ.
        let mut adapting = Controller::new(&s);
        adapting.step(0.0, 1.0, 1.5);
        assert_ne!(adapting.theta_hat(), s.controller().theta_hat0);
    }
}
