//! Small hardware traits of our own where embedded-hal 1.0 has none.
//!
//! Drivers implement them on top of embedded-hal SPI/GPIO; boards implement them
//! for their peripherals; host tests implement them with mocks. The acquisition
//! logic ([`crate`]) is written against these traits only (Tock's "capsules").

use laxity_shared::units::DOF;

/// Why a bank read failed or is not trustworthy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BankError {
    /// The converter did not signal data-ready within the expected period.
    DrdyTimeout,
    /// A frame failed its CRC check.
    Crc,
    /// A frame failed its parity check (channel index where known).
    Parity(u8),
    /// The chip set its error flag (channel index where known).
    ErrorFlag(u8),
    /// The bus reported an error.
    Bus,
    /// The chip answered something its datasheet does not allow.
    Unexpected,
}

/// Six simultaneous strain-bridge channels (e.g. one ADS131M06).
pub trait AdcBank {
    /// Wait for the next conversion (DRDY) and read all six channels as
    /// sign-extended 24-bit counts.
    fn read(&mut self) -> Result<[i32; DOF], BankError>;
}

/// Six joint encoders of the linkage (e.g. six AS5047P on one bus).
pub trait EncoderBank {
    /// Raw counts of every encoder (14-bit for the AS5047P). A per-channel error
    /// makes the whole read fail with the channel named.
    fn read(&mut self) -> Result<[u16; DOF], BankError>;
    /// Counts per revolution (16384 for a 14-bit encoder).
    fn counts_per_rev(&self) -> u32;
}

/// Monotonic clock.
pub trait Clock {
    /// Microseconds since boot.
    fn now_us(&mut self) -> u64;
}

/// A byte link to the host (UART, USB CDC). Non-blocking.
pub trait ByteLink {
    /// Write as many bytes as the link accepts now; returns how many were taken.
    fn write(&mut self, bytes: &[u8]) -> usize;
    /// Read the bytes available now into `buf`; returns how many.
    fn read(&mut self, buf: &mut [u8]) -> usize;
}
