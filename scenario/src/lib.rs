//! The scenario: one TOML file that every process reads, validated at load so
//! that a bad value stops everything before anything starts; and the summaries
//! the processes write at the end of a run.

mod bounds;
pub mod cli;
pub mod commands;
mod config;
mod errors;
pub mod handshake;
pub mod output;
mod summary;
mod world;

pub use bounds::*;
pub use config::*;
pub use errors::*;
pub use summary::*;
/// How a run ended, typed (its serde form is the summaries' `exit` text).
pub use vocab::{Exit, StopSignal};
pub use world::*;
