//! The controller's laws as pure values with a `step` (no clock, no I/O), and the
//! controller process that runs one of them per plant state.
//!
//! - [`law`]: the [`Law`] trait every law implements, and [`for_scenario`], the one line
//!   a new law adds.
//! - [`paper`]: the paper's predefined-time adaptive neural law, eq. (10)–(33).
//! - [`frozen`]: the paper's law with θ̂ held (its adaptation off).
//! - [`pid`]: the PID baseline with anti-windup and a filtered derivative.
//! - [`process`]: the law as a stack process.

pub mod frozen;
pub mod law;
pub mod paper;
pub mod pid;
pub mod process;

pub use law::{for_scenario, Law, LawOutput};
pub use paper::{sig, ControlOutput, Controller, RbfNetwork};
