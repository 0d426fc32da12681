//! The `arm` command: one tool for the stack. `arm run` launches and supervises a stack
//! (the supervisor's policy is a pure value, [`supervise::Supervisor`]); the other
//! subcommands are the stack's tools: the light ones built in, the heavy ones programs of
//! their own that `arm` runs ([`tools`]).

pub mod chain;
pub mod command;
pub mod domain;
pub mod idle;
pub mod keeper;
pub mod options;
pub mod placement;
pub mod post;
pub mod run;
pub mod shutdown;
pub mod signals;
pub mod stagger;
pub mod steal;
pub mod supervise;
pub mod tools;
pub mod validate;
