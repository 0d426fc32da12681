//! The contract between the stack's processes, and nothing else: [`messages`] (the
//! samples, their layout and units), [`services`] (names, QoS, event ids, node names,
//! exit statuses, the domain rule) and [`config`] (the scenario file every process reads).
//! `docs/driver-contract.md` says what a plant does with them, in any language.
//!
//! No maths lives here.

pub mod chain;
mod kinds;
pub mod law;
pub mod config;
pub mod live;
pub mod messages;
pub mod reference;
pub mod rule;
pub mod services;
pub mod tick;
pub mod topology;

pub use config::{period_ns, ConfigError, RawScenario, Scenario, TriggerRule};
pub use services::Clock;
pub use tick::TickGrid;
