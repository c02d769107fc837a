//! Drivers for the instrument's chips, written from their datasheets and generic
//! over embedded-hal 1.0 (`SpiDevice`, `InputPin`, `DelayNs`).
//!
//! * [`ads131m06`]: TI ADS131M06, six simultaneous 24-bit ΔΣ channels for the six
//!   strain bridges of the load cell; implements [`crate::traits::AdcBank`].
//! * [`as5047p`]: AMS AS5047P 14-bit magnetic angle sensors, one per linkage
//!   joint; six of them implement [`crate::traits::EncoderBank`].
//!
//! Every fault the datasheets let a host detect (DRDY missing, frame CRC, frame
//! parity, error flag, magnet out of range, CORDIC overflow, an answer the
//! datasheet does not allow) becomes an error value, never silent data.

pub mod ads131m06;
pub mod as5047p;
