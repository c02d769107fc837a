//! Firmware library of the laxity instrument: drivers, on-device maths,
//! acquisition, safety. Board-independent and tested on the host.
#![cfg_attr(not(test), no_std)]
#![deny(missing_docs)]

pub mod chips;
pub mod drivers;
pub mod traits;
