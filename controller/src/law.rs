//! The extension point for laws: a [`Law`] turns the joint's state and its reference into
//! ψ and its named diagnostics ([`protocol::law`]'s slot table), and can be checkpointed
//! and restored for a warm restart. The controller process, `arm sim`, `arm replay` and
//! `arm bench` hold a `Box<dyn Law>` from [`for_scenario`], which the table of laws
//! ([`protocol::laws!`]) writes: a new law is a module here (its type, with a
//! `new(&Scenario)`) and one line in that table.

use protocol::law::{LawKind, LAW_SLOTS};
use protocol::messages::ControllerCommand;
use protocol::reference::Trajectory;
use protocol::Scenario;

/// What one sample of any law gives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawOutput {
    /// Reference y_d(t), rad.
    pub yd_rad: f64,
    /// Reference velocity y_d'(t), rad/s.
    pub yd_dot_rad_s: f64,
    /// Tracking error z1 = x1 − y_d, rad.
    pub z1_rad: f64,
    /// The continuous control signal the gate samples, N·m.
    pub psi_nm: f64,
    /// The law's diagnostics, named by [`LawKind::slots`].
    pub slots: [f64; LAW_SLOTS],
}

impl LawOutput {
    /// The command that carries this output at `tick`, `t_s` (the caller adds the stamps
    /// and flags): the one place an output becomes a command, for the controller process
    /// and the in-process runs alike.
    pub fn command(&self, tick: u64, t_s: f64) -> ControllerCommand {
        ControllerCommand {
            tick,
            t_s,
            psi_nm: self.psi_nm,
            z1_rad: self.z1_rad,
            slots: self.slots,
            yd_rad: self.yd_rad,
            yd_dot_rad_s: self.yd_dot_rad_s,
            ..Default::default()
        }
    }
}

/// A tracking law for one joint: a pure value, no clock and no I/O.
pub trait Law: Send + std::fmt::Debug {
    /// Which law this is (its slot table).
    fn kind(&self) -> LawKind;
    /// One sample at tick time `t_s` and state (q, q'): ψ, then the law's state advanced
    /// by one period, whatever the values (the reference run keeps going on a NaN, and
    /// `sim --check` finds it).
    fn step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> LawOutput;
    /// [`Law::step`], but only when ψ and the next state are finite: otherwise None and
    /// the state unchanged, so one bad sample cannot poison the rest of the run.
    fn try_step(&mut self, t_s: f64, q_rad: f64, q_dot_rad_s: f64) -> Option<LawOutput>;
    /// The reference y_d follows; live trajectories replace it ([`protocol::live`]).
    fn reference_mut(&mut self) -> &mut Trajectory;
    /// The law's state after the last step, in its slot layout (the end-of-run marker's
    /// slots; what [`Law::restore`] takes).
    fn state(&self) -> [f64; LAW_SLOTS];
    /// Resumes from a command's slots (a restarted controller, a replay's fork), as
    /// copper's `Freezable` thaws a task: the slots of tick k hold the state before its
    /// update, so the next step re-runs tick k.
    fn restore(&mut self, slots: &[f64; LAW_SLOTS]);
}

/// `for_scenario` from the table of laws ([`protocol::laws!`]): each line's type, built
/// by its `new(&Scenario)`.
macro_rules! law_for_scenario {
    ($( $(#[$doc:meta])* $Variant:ident = $name:literal => $module:ident :: $Type:ident with $slots:ident ),+ $(,)?) => {
        /// The law `scenario` names (`controller.law`), at its initial state.
        pub fn for_scenario(scenario: &Scenario) -> Box<dyn Law> {
            match scenario.controller().law {
                $( LawKind::$Variant => Box::new(crate::$module::$Type::new(scenario)), )+
            }
        }
    };
}

protocol::laws!(law_for_scenario);
