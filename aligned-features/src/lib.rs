//! No code. This crate's dependencies ask, in every build of the workspace, for the
//! features that the tests' dependencies turn on in crates the binaries share: the test
//! build then finds every shared crate already built (see its Cargo.toml).
