//! Subcommands of `cpggym-server` that are not the server itself.

pub mod bench;
pub mod dxl;
pub mod fidelity;
pub mod rollout;
pub mod trace;
