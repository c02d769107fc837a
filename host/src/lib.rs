//! Host toolkit of the laxity instrument.
//!
//! Modules in data-flow order: acquire → session → preprocess → fit → validate
//! → decompose → personalise → report. The `laxity` binary (`src/main.rs`) maps
//! one subcommand to one module.
#![deny(missing_docs)]

pub mod dataset;
pub mod error;
pub mod report;
pub mod spd;
