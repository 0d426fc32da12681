//! The contract between the stack's processes. A hardware-driver author reads only this
//! crate: [`messages`] (the samples and their units), [`services`] (names, QoS, domains,
//! the plant's obligations) and [`config`] (the scenario every process reads).
//!
//! No maths lives here.

pub mod cli;
pub mod config;
pub mod messages;
pub mod services;

pub use config::{ConfigError, Overrides, RawScenario, Scenario, TriggerRule};
pub use services::Clock;
