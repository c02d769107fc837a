//! Host toolkit of the laxity instrument.
//!
//! Modules in data-flow order: acquire → session → preprocess → fit → validate
//! → decompose → personalise → report. The `laxity` binary (`src/main.rs`) maps
//! one subcommand to one module.
#![deny(missing_docs)]

pub mod csv;
pub mod error;
pub mod pseudonym;
pub mod session;
