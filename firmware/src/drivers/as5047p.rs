//! AMS AS5047P: 14-bit on-axis magnetic rotary position sensor (one per joint of
//! the six-joint linkage).
//!
//! Written from the AS5047P datasheet (ams, v1-xx), section *SPI Interface
//! (Slave)* and *Register Description*:
//!
//! * SPI mode 1 (CPOL = 0, CPHA = 1), 16-bit frames, MSB first, one frame per
//!   CSn low period.
//! * *SPI Command Frame*: bit 15 PARC (even parity over bits 14:0), bit 14 R/W
//!   (1 = read), bits 13:0 address.
//! * *SPI Read Data Frame*: bit 15 PARD (even parity over bits 14:0), bit 14 EF
//!   (an error occurred in a previous host transmission; cleared by reading
//!   ERRFL), bits 13:0 data.
//! * The answer to a read command arrives in the **next** frame (the register is
//!   latched at the CSn rising edge of the command frame).
//! * *Volatile registers*: NOP `0x0000`, ERRFL `0x0001` (bit 2 PARERR, bit 1
//!   INVCOMM, bit 0 FRERR; cleared on read), PROG `0x0003`, DIAAGC `0x3FFC`
//!   (bit 11 MAGL magnet too weak, bit 10 MAGH magnet too strong, bit 9 COF
//!   CORDIC overflow, bit 8 LF offset loops finished, bits 7:0 AGC), MAG
//!   `0x3FFD`, ANGLEUNC `0x3FFE`, ANGLECOM `0x3FFF` (DAEC-compensated angle).

use crate::traits::{BankError, EncoderBank};
use embedded_hal::spi::{Operation, SpiDevice};
use laxity_shared::units::DOF;

/// Counts per revolution of the 14-bit angle.
pub const COUNTS_PER_REV: u32 = 1 << 14;

/// Register addresses.
pub mod reg {
    /// No operation (reads as 0).
    pub const NOP: u16 = 0x0000;
    /// Error register (cleared on read).
    pub const ERRFL: u16 = 0x0001;
    /// OTP programming register.
    pub const PROG: u16 = 0x0003;
    /// Zero position, 8 MSBs (non-volatile shadow).
    pub const ZPOSM: u16 = 0x0016;
    /// Zero position, 6 LSBs (non-volatile shadow).
    pub const ZPOSL: u16 = 0x0017;
    /// Settings 1 (non-volatile shadow).
    pub const SETTINGS1: u16 = 0x0018;
    /// Settings 2 (non-volatile shadow).
    pub const SETTINGS2: u16 = 0x0019;
    /// Diagnostics and AGC.
    pub const DIAAGC: u16 = 0x3FFC;
    /// CORDIC magnitude.
    pub const MAG: u16 = 0x3FFD;
    /// Angle without dynamic angle error compensation.
    pub const ANGLEUNC: u16 = 0x3FFE;
    /// Angle with dynamic angle error compensation.
    pub const ANGLECOM: u16 = 0x3FFF;

    /// ERRFL: parity error in a command frame.
    pub const ERRFL_PARERR: u16 = 1 << 2;
    /// ERRFL: invalid command (address not readable/writable).
    pub const ERRFL_INVCOMM: u16 = 1 << 1;
    /// ERRFL: framing error (not a whole 16-bit frame).
    pub const ERRFL_FRERR: u16 = 1 << 0;

    /// DIAAGC: magnetic field too weak.
    pub const DIAAGC_MAGL: u16 = 1 << 11;
    /// DIAAGC: magnetic field too strong.
    pub const DIAAGC_MAGH: u16 = 1 << 10;
    /// DIAAGC: CORDIC overflow (angle invalid).
    pub const DIAAGC_COF: u16 = 1 << 9;
    /// DIAAGC: internal offset loops finished (0 = not ready).
    pub const DIAAGC_LF: u16 = 1 << 8;
    /// DIAAGC: automatic gain control value.
    pub const DIAAGC_AGC_MASK: u16 = 0x00FF;
}

/// Frame bit 15: even parity over bits 14:0.
pub const PARITY_BIT: u16 = 1 << 15;
/// Command frame bit 14: read.
pub const READ_BIT: u16 = 1 << 14;
/// Read data frame bit 14: error flag.
pub const EF_BIT: u16 = 1 << 14;
/// Frame bits 13:0.
pub const DATA_MASK: u16 = 0x3FFF;

/// `true` if the 16-bit frame has even parity (its parity bit makes the number
/// of ones even).
#[inline]
pub const fn parity_ok(frame: u16) -> bool {
    frame.count_ones() % 2 == 0
}

/// Set bit 15 so that the frame has even parity.
#[inline]
pub const fn with_parity(frame: u16) -> u16 {
    let f = frame & !PARITY_BIT;
    if f.count_ones() % 2 == 1 {
        f | PARITY_BIT
    } else {
        f
    }
}

/// Command frame reading `addr`.
#[inline]
pub const fn read_command(addr: u16) -> u16 {
    with_parity(READ_BIT | (addr & DATA_MASK))
}

/// Command frame writing `addr` (the data follow in the next frame).
#[inline]
pub const fn write_command(addr: u16) -> u16 {
    with_parity(addr & DATA_MASK)
}

/// Data frame carrying `data` for a write (bit 14 is 0).
#[inline]
pub const fn write_data(data: u16) -> u16 {
    with_parity(data & DATA_MASK)
}

/// Decoded DIAAGC.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Diagnostics(pub u16);

impl Diagnostics {
    /// Magnet too weak.
    pub const fn magnet_low(self) -> bool {
        self.0 & reg::DIAAGC_MAGL != 0
    }
    /// Magnet too strong.
    pub const fn magnet_high(self) -> bool {
        self.0 & reg::DIAAGC_MAGH != 0
    }
    /// CORDIC overflow.
    pub const fn cordic_overflow(self) -> bool {
        self.0 & reg::DIAAGC_COF != 0
    }
    /// Offset compensation finished.
    pub const fn loops_finished(self) -> bool {
        self.0 & reg::DIAAGC_LF != 0
    }
    /// AGC value (0 = strong field, 255 = weak field).
    pub const fn agc(self) -> u8 {
        (self.0 & reg::DIAAGC_AGC_MASK) as u8
    }
    /// The angle can be trusted: loops finished, field in range, no overflow.
    pub const fn is_ok(self) -> bool {
        self.loops_finished()
            && !self.magnet_low()
            && !self.magnet_high()
            && !self.cordic_overflow()
    }
}

/// Driver errors of one encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error<E> {
    /// The SPI bus failed.
    Spi(E),
    /// A received frame failed its even-parity check.
    Parity(u16),
    /// A received frame had EF set; ERRFL (read and thereby cleared) says why.
    ErrorFlag {
        /// ERRFL content (PARERR, INVCOMM, FRERR).
        errfl: u16,
    },
    /// DIAAGC reports a magnet out of range, CORDIC overflow or unfinished
    /// offset loops: the angle is not trustworthy.
    Magnet(Diagnostics),
}

impl<E> Error<E> {
    /// The [`BankError`] for encoder `ch`.
    pub fn bank_error(&self, ch: u8) -> BankError {
        match self {
            Error::Spi(_) => BankError::Bus,
            Error::Parity(_) => BankError::Parity(ch),
            Error::ErrorFlag { .. } | Error::Magnet(_) => BankError::ErrorFlag(ch),
        }
    }
}

/// A reading of one encoder.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Reading {
    /// ANGLECOM, 14-bit counts.
    pub angle: u16,
    /// DIAAGC latched at the end of the previous reading (one sample old).
    pub diagnostics: Diagnostics,
}

/// One AS5047P on its own SPI device (own chip select), mode 1.
///
/// [`Self::read`] uses the pipelining of the interface: two frames per reading,
/// `READ ANGLECOM` (answered by the DIAAGC requested at the end of the previous
/// reading) and `READ DIAAGC` (answered by the fresh angle), so every frame
/// carries useful data and the angle is never one sample late.
pub struct As5047p<SPI> {
    spi: SPI,
    /// The register whose content the next received frame carries, if known.
    pending: Option<u16>,
    diagnostics: Diagnostics,
}

impl<SPI, E> As5047p<SPI>
where
    SPI: SpiDevice<u8, Error = E>,
{
    /// Wrap the SPI device.
    pub fn new(spi: SPI) -> Self {
        Self {
            spi,
            pending: None,
            diagnostics: Diagnostics(0),
        }
    }

    /// Give the SPI device back.
    pub fn release(self) -> SPI {
        self.spi
    }

    /// DIAAGC of the last reading.
    pub fn diagnostics(&self) -> Diagnostics {
        self.diagnostics
    }

    /// One 16-bit frame: send `frame`, return what the chip sent meanwhile.
    pub fn transfer(&mut self, frame: u16) -> Result<u16, Error<E>> {
        let mut buf = frame.to_be_bytes();
        let r = self
            .spi
            .transaction(&mut [Operation::TransferInPlace(&mut buf)]);
        if let Err(e) = r {
            self.pending = None;
            return Err(Error::Spi(e));
        }
        Ok(u16::from_be_bytes(buf))
    }

    /// Check a received read-data frame; on EF read ERRFL (which clears it).
    fn check(&mut self, rx: u16) -> Result<u16, Error<E>> {
        if !parity_ok(rx) {
            self.pending = None;
            return Err(Error::Parity(rx));
        }
        if rx & EF_BIT != 0 {
            self.pending = None;
            let errfl = self.read_register(reg::ERRFL)?;
            return Err(Error::ErrorFlag { errfl });
        }
        Ok(rx & DATA_MASK)
    }

    /// Read one register, not pipelined: `READ addr`, then `NOP` to fetch the answer.
    pub fn read_register(&mut self, addr: u16) -> Result<u16, Error<E>> {
        self.pending = None;
        let _ = self.transfer(read_command(addr))?;
        let rx = self.transfer(read_command(reg::NOP))?;
        self.pending = Some(reg::NOP);
        if !parity_ok(rx) {
            self.pending = None;
            return Err(Error::Parity(rx));
        }
        // EF in the answer to an ERRFL read only mirrors what is being read.
        if rx & EF_BIT != 0 && addr != reg::ERRFL {
            self.pending = None;
            let errfl = self.read_register(reg::ERRFL)?;
            return Err(Error::ErrorFlag { errfl });
        }
        Ok(rx & DATA_MASK)
    }

    /// Write one register (*SPI Write Data Frame*): command frame, data frame,
    /// then a NOP whose answer is the new content, which is checked.
    pub fn write_register(&mut self, addr: u16, data: u16) -> Result<(), Error<E>> {
        self.pending = None;
        let _ = self.transfer(write_command(addr))?;
        let _ = self.transfer(write_data(data))?;
        let rx = self.transfer(read_command(reg::NOP))?;
        self.pending = Some(reg::NOP);
        let got = self.check(rx)?;
        if got != data & DATA_MASK {
            return Err(Error::ErrorFlag { errfl: 0 });
        }
        Ok(())
    }

    /// Read the compensated angle and the diagnostics (see the type docs).
    pub fn read(&mut self) -> Result<Reading, Error<E>> {
        if self.pending != Some(reg::DIAAGC) {
            // Prime the pipeline; the answer belongs to an unknown command.
            let rx = self.transfer(read_command(reg::DIAAGC))?;
            self.pending = Some(reg::DIAAGC);
            // A parity or EF fault here still matters: EF must be cleared.
            if parity_ok(rx) && rx & EF_BIT != 0 {
                self.pending = None;
                let errfl = self.read_register(reg::ERRFL)?;
                return Err(Error::ErrorFlag { errfl });
            }
        }
        let rx = self.transfer(read_command(reg::ANGLECOM))?;
        let diag = Diagnostics(self.check(rx)?);
        let rx = self.transfer(read_command(reg::DIAAGC))?;
        self.pending = Some(reg::DIAAGC);
        let angle = self.check(rx)?;
        self.diagnostics = diag;
        if !diag.is_ok() {
            return Err(Error::Magnet(diag));
        }
        Ok(Reading {
            angle,
            diagnostics: diag,
        })
    }
}

/// Six AS5047P, one per linkage joint, each on its own chip select.
pub struct As5047pBank<SPI> {
    encoders: [As5047p<SPI>; DOF],
    last_error: Option<(u8, Error<()>)>,
}

impl<SPI, E> As5047pBank<SPI>
where
    SPI: SpiDevice<u8, Error = E>,
{
    /// Wrap six SPI devices, joint 0 first.
    pub fn new(spis: [SPI; DOF]) -> Self {
        Self {
            encoders: spis.map(As5047p::new),
            last_error: None,
        }
    }

    /// Encoder of joint `i`.
    pub fn encoder(&mut self, i: usize) -> &mut As5047p<SPI> {
        &mut self.encoders[i]
    }

    /// Detailed error of the last failed [`EncoderBank::read`] (bus error payload dropped).
    pub fn last_error(&self) -> Option<(u8, Error<()>)> {
        self.last_error
    }

    /// Read all six (every encoder is read even if an earlier one failed, so
    /// that every pipeline stays primed); the first failure is returned.
    pub fn read_all(&mut self) -> Result<[Reading; DOF], (u8, Error<E>)> {
        let mut out = [Reading {
            angle: 0,
            diagnostics: Diagnostics(0),
        }; DOF];
        let mut first: Option<(u8, Error<E>)> = None;
        for (i, (enc, o)) in self.encoders.iter_mut().zip(out.iter_mut()).enumerate() {
            match enc.read() {
                Ok(r) => *o = r,
                Err(e) => {
                    if first.is_none() {
                        first = Some((i as u8, e));
                    }
                }
            }
        }
        match first {
            None => Ok(out),
            Some(f) => Err(f),
        }
    }
}

fn strip<E>(e: &Error<E>) -> Error<()> {
    match *e {
        Error::Spi(_) => Error::Spi(()),
        Error::Parity(x) => Error::Parity(x),
        Error::ErrorFlag { errfl } => Error::ErrorFlag { errfl },
        Error::Magnet(d) => Error::Magnet(d),
    }
}

impl<SPI, E> EncoderBank for As5047pBank<SPI>
where
    SPI: SpiDevice<u8, Error = E>,
{
    fn read(&mut self) -> Result<[u16; DOF], BankError> {
        match self.read_all() {
            Ok(r) => {
                self.last_error = None;
                Ok(r.map(|x| x.angle))
            }
            Err((ch, e)) => {
                self.last_error = Some((ch, strip(&e)));
                Err(e.bank_error(ch))
            }
        }
    }

    fn counts_per_rev(&self) -> u32 {
        COUNTS_PER_REV
    }
}
