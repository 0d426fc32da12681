//! The plant: the one process that touches the world.
//!
//! - [`arm`]: the single-link manipulator model, eq. (1)–(2), integrated by RK4;
//! - [`driver`]: the [`Driver`] trait a backend implements (read the joint, apply a
//!   torque, advance time, stop safely), and the simulated arm, the first backend;
//! - [`host`]: everything else a plant process does, for any driver: both clocks, the
//!   newest actuation, telemetry, the end-of-run handshake and every exit path;
//! - [`link`]: the host's ports on the stack (iceoryx2);
//! - [`intake`]: the realtime actuation intake, one thread for one joint or several;
//! - [`cli`]: the plant's arguments and the `main` of a plant process;
//! - [`start`]: the start line of several joints served by one host.
//!
//! A Rust driver author implements [`Driver`] and writes a main of a few lines around
//! [`cli::main`]; `src/main.rs` is that main for the simulated arm.

pub mod arm;
pub mod cli;
pub mod driver;
pub mod health;
pub mod host;
pub mod intake;
pub mod link;
pub mod start;

pub use arm::{Arm, ArmState};
pub use driver::{Driver, DriverError, JointState, SimulatedArm, StopReason};
