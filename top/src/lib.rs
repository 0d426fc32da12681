//! `arm top`: every stack running on this host in one terminal view. Each `arm run`
//! registers itself ([`runtime::registry`]); each monitor writes its live status into its records
//! directory (`monitor::status`); `arm top` reads both, and nothing else: it never joins
//! a domain, so it cannot disturb a loop.

pub mod app;
pub mod screen;
pub mod table;

pub use screen::{run, Args};
