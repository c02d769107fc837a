//! TI ADS131M06: six-channel, simultaneous-sampling, 24-bit ΔΣ ADC (one channel
//! per strain bridge of the six-axis load cell).
//!
//! Written from the ADS131M06 datasheet (TI SBAS1012, same layout as the other
//! ADS131M0x parts). Sections cited by title, with the numbering of the ADS131M0x
//! family datasheets ("8.5.1.x" = Programming / Interface):
//!
//! * *SPI Communication Frames* / *SPI Communication Words* (8.5.1.7–8.5.1.8): a
//!   frame is one command-response word, one word per channel and one CRC word;
//!   words are 24 bits by default; 16-bit items (commands, responses, registers,
//!   CRC) are MSB-aligned and zero-padded; conversion data are 24-bit two's
//!   complement. The answer to the command of frame *n* is the first word of
//!   frame *n + 1*.
//! * *Commands* (8.5.1.10, Table "Command Definitions"): NULL `0000h` → STATUS;
//!   RESET `0011h` → `FF2xh` with x the channel count (`FF26h` here), latched only
//!   at the end of a complete frame; RREG `101a aaaa annn nnnn`; WREG
//!   `011a aaaa annn nnnn` → `010a aaaa ammm mmmm`.
//! * *Cyclic Redundancy Check (CRC)* (8.5.1.11, Table 8-7): the output CRC is
//!   always present, covers every word of the frame before it (padding included),
//!   CCITT polynomial `x^16 + x^12 + x^5 + 1` (`1021h`), seed `FFFFh`.
//! * *DRDY* (Data Ready): active low, asserted when conversion data are ready,
//!   released when the channel data have been shifted out.
//! * *Register Map*: ID `00h` (CHANCNT in bits 11:8), STATUS `01h`, MODE `02h`,
//!   CLOCK `03h` (CHx_EN 13:8, OSR 4:2, PWR 1:0), GAIN1 `04h` (PGAGAIN3..0 in
//!   14:12, 10:8, 6:4, 2:0), GAIN2 `05h` (PGAGAIN5, PGAGAIN4 in 6:4, 2:0).

use crate::traits::{AdcBank, BankError};
use embedded_hal::delay::DelayNs;
use embedded_hal::digital::InputPin;
use embedded_hal::spi::{Operation, SpiDevice};
use laxity_shared::units::DOF;

/// Channels of the ADS131M06.
pub const CHANNELS: usize = 6;
const _: () = assert!(CHANNELS == DOF);

/// Bytes per word at the 24-bit word length this driver configures.
pub const WORD_BYTES: usize = 3;
/// Words in a data frame: response/STATUS, six channels, CRC.
pub const FRAME_WORDS: usize = CHANNELS + 2;
/// Bytes in a data frame at 24-bit words.
pub const FRAME_BYTES: usize = FRAME_WORDS * WORD_BYTES;
/// Bytes clocked for the RESET frame: a complete frame even at the 32-bit word
/// length, because RESET is latched only at the end of a complete frame and the
/// word length of a chip that was not power-cycled is unknown (*RESET* command).
pub const RESET_FRAME_BYTES: usize = FRAME_WORDS * 4;

/// Nominal master clock CLKIN (Hz); the modulator runs at CLKIN / 2.
pub const F_CLKIN_HZ: u32 = 8_192_000;

/// Time the device needs after RESET before it accepts commands (tREGACQ, 5 µs
/// in *Timing Requirements*), with margin (µs).
pub const T_REGACQ_US: u32 = 10;

/// Command words (*Commands*).
pub mod cmd {
    /// No operation; the response is the STATUS register.
    pub const NULL: u16 = 0x0000;
    /// Software reset.
    pub const RESET: u16 = 0x0011;
    /// Enter standby.
    pub const STANDBY: u16 = 0x0022;
    /// Leave standby.
    pub const WAKEUP: u16 = 0x0033;
    /// Lock the interface (only NULL, RREG, UNLOCK accepted).
    pub const LOCK: u16 = 0x0555;
    /// Unlock the interface.
    pub const UNLOCK: u16 = 0x0655;

    /// RREG of `count` (1..=64) registers from `addr`: `101a aaaa annn nnnn`.
    pub const fn rreg(addr: u8, count: u8) -> u16 {
        0xA000 | ((addr as u16 & 0x3F) << 7) | ((count.saturating_sub(1)) as u16 & 0x7F)
    }

    /// WREG of `count` (1..=64) registers from `addr`: `011a aaaa annn nnnn`.
    pub const fn wreg(addr: u8, count: u8) -> u16 {
        0x6000 | ((addr as u16 & 0x3F) << 7) | ((count.saturating_sub(1)) as u16 & 0x7F)
    }

    /// Response to a WREG that wrote `count` registers from `addr`:
    /// `010a aaaa ammm mmmm`.
    pub const fn wreg_ack(addr: u8, count: u8) -> u16 {
        0x4000 | ((addr as u16 & 0x3F) << 7) | ((count.saturating_sub(1)) as u16 & 0x7F)
    }

    /// First word of the response to a multi-register RREG: `111a aaaa annn nnnn`.
    pub const fn rreg_ack(addr: u8, count: u8) -> u16 {
        0xE000 | ((addr as u16 & 0x3F) << 7) | ((count.saturating_sub(1)) as u16 & 0x7F)
    }

    /// Response to RESET on an `channels`-channel ADS131M0x: `FF2xh`.
    pub const fn reset_ack(channels: u8) -> u16 {
        0xFF20 | (channels as u16 & 0x0F)
    }
}

/// Register addresses (*Register Map*).
pub mod reg {
    /// Device ID (read only).
    pub const ID: u8 = 0x00;
    /// Status (read only).
    pub const STATUS: u8 = 0x01;
    /// Mode settings.
    pub const MODE: u8 = 0x02;
    /// Clock settings (channel enables, OSR, power mode).
    pub const CLOCK: u8 = 0x03;
    /// PGA gains of channels 0..3.
    pub const GAIN1: u8 = 0x04;
    /// PGA gains of channels 4..5.
    pub const GAIN2: u8 = 0x05;
    /// Global chop and current-detect settings.
    pub const CFG: u8 = 0x06;
    /// Register-map CRC (read only).
    pub const REGMAP_CRC: u8 = 0x3E;

    /// ID: channel-count field.
    pub const ID_CHANCNT_MASK: u16 = 0x0F00;
    /// ID reset value of a 6-channel part with revision 0.
    pub const ID_DEFAULT: u16 = 0x2600;

    /// STATUS: interface locked.
    pub const STATUS_LOCK: u16 = 1 << 15;
    /// STATUS: ADC resynchronisation fault.
    pub const STATUS_F_RESYNC: u16 = 1 << 14;
    /// STATUS: register map CRC changed.
    pub const STATUS_REG_MAP: u16 = 1 << 13;
    /// STATUS: input CRC error.
    pub const STATUS_CRC_ERR: u16 = 1 << 12;
    /// STATUS: CRC type (0 = CCITT).
    pub const STATUS_CRC_TYPE: u16 = 1 << 11;
    /// STATUS: a reset occurred (mirrors MODE.RESET; cleared by writing MODE).
    pub const STATUS_RESET: u16 = 1 << 10;
    /// STATUS: word length field.
    pub const STATUS_WLENGTH_MASK: u16 = 0x0300;
    /// STATUS: per-channel new-data flags of the six channels.
    pub const STATUS_DRDY_MASK: u16 = 0x003F;
    /// STATUS reset value (RESET set, 24-bit words).
    pub const STATUS_DEFAULT: u16 = 0x0500;

    /// MODE: register-map CRC enable.
    pub const MODE_REG_CRC_EN: u16 = 1 << 13;
    /// MODE: input (DIN) CRC enable.
    pub const MODE_RX_CRC_EN: u16 = 1 << 12;
    /// MODE: CRC type (0 = CCITT, 1 = ANSI).
    pub const MODE_CRC_TYPE: u16 = 1 << 11;
    /// MODE: reset flag; write 0 to clear so that a later reset shows.
    pub const MODE_RESET: u16 = 1 << 10;
    /// MODE: word length field.
    pub const MODE_WLENGTH_MASK: u16 = 0x0300;
    /// MODE: 16-bit words.
    pub const MODE_WLENGTH_16: u16 = 0x0000;
    /// MODE: 24-bit words (default).
    pub const MODE_WLENGTH_24: u16 = 0x0100;
    /// MODE: 32-bit words, LSBs zero padded.
    pub const MODE_WLENGTH_32_ZERO: u16 = 0x0200;
    /// MODE: 32-bit words, MSBs sign extended (data only).
    pub const MODE_WLENGTH_32_SIGN: u16 = 0x0300;
    /// MODE: SPI timeout enable.
    pub const MODE_TIMEOUT: u16 = 1 << 4;
    /// MODE: DRDY source field (00 = most lagging channel).
    pub const MODE_DRDY_SEL_MASK: u16 = 0x000C;
    /// MODE: DRDY high-impedance when not asserted.
    pub const MODE_DRDY_HIZ: u16 = 1 << 1;
    /// MODE: DRDY as fixed-width pulse instead of level.
    pub const MODE_DRDY_FMT: u16 = 1 << 0;
    /// MODE reset value.
    pub const MODE_DEFAULT: u16 = 0x0510;

    /// CLOCK: channel enables of the six channels.
    pub const CLOCK_CH_EN_MASK: u16 = 0x3F00;
    /// CLOCK: oversampling-ratio field.
    pub const CLOCK_OSR_MASK: u16 = 0x001C;
    /// CLOCK: power-mode field.
    pub const CLOCK_PWR_MASK: u16 = 0x0003;
    /// CLOCK reset value of the 6-channel part (all channels, OSR 1024, high resolution).
    pub const CLOCK_DEFAULT: u16 = 0x3F0E;
}

/// PGA gain of one channel (GAIN1/GAIN2 `PGAGAINx[2:0]`). Full scale is
/// ±1.2 V / gain with the internal reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gain {
    /// ×1.
    X1 = 0,
    /// ×2.
    X2 = 1,
    /// ×4.
    X4 = 2,
    /// ×8.
    X8 = 3,
    /// ×16.
    X16 = 4,
    /// ×32.
    X32 = 5,
    /// ×64.
    X64 = 6,
    /// ×128.
    X128 = 7,
}

impl Gain {
    /// The 3-bit register code.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// The gain factor (1..=128).
    pub const fn factor(self) -> u32 {
        1 << (self as u32)
    }
}

/// Oversampling ratio (CLOCK `OSR[2:0]`); data rate = CLKIN / 2 / OSR.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Osr {
    /// 128 (32 kSPS at 8.192 MHz).
    R128 = 0,
    /// 256 (16 kSPS).
    R256 = 1,
    /// 512 (8 kSPS).
    R512 = 2,
    /// 1024 (4 kSPS, reset default).
    R1024 = 3,
    /// 2048 (2 kSPS).
    R2048 = 4,
    /// 4096 (1 kSPS).
    R4096 = 5,
    /// 8192 (500 SPS).
    R8192 = 6,
    /// 16256 (≈252 SPS).
    R16256 = 7,
}

impl Osr {
    /// The 3-bit register code.
    pub const fn code(self) -> u16 {
        self as u16
    }

    /// The ratio itself.
    pub const fn ratio(self) -> u32 {
        match self {
            Osr::R16256 => 16256,
            o => 128 << (o as u32),
        }
    }

    /// Conversion period at the nominal clock (µs, rounded up).
    pub const fn period_us(self) -> u32 {
        // period = OSR / (CLKIN / 2) = 2 * OSR / CLKIN
        let num = 2 * self.ratio() as u64 * 1_000_000;
        num.div_ceil(F_CLKIN_HZ as u64) as u32
    }
}

/// Power mode (CLOCK `PWR[1:0]`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Power {
    /// Very low power.
    VeryLow = 0,
    /// Low power.
    Low = 1,
    /// High resolution (reset default).
    HighResolution = 2,
}

/// Configuration written by [`Ads131m06::init`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Config {
    /// PGA gain per channel.
    pub gain: [Gain; CHANNELS],
    /// Oversampling ratio (sets the data rate).
    pub osr: Osr,
    /// Power mode.
    pub power: Power,
    /// How long [`Ads131m06::read_frame`] waits for DRDY before reporting a
    /// timeout (µs). [`Config::new`] sets two conversion periods.
    pub drdy_timeout_us: u32,
}

impl Config {
    /// All channels at `gain`, data rate from `osr`, high-resolution mode, DRDY
    /// timeout of two conversion periods.
    pub const fn new(gain: Gain, osr: Osr) -> Self {
        Self {
            gain: [gain; CHANNELS],
            osr,
            power: Power::HighResolution,
            drdy_timeout_us: 2 * osr.period_us(),
        }
    }

    /// MODE value: 24-bit words, CCITT CRC, no input CRC, RESET flag cleared (so
    /// that a later unexpected reset shows in STATUS), SPI timeout on, DRDY from
    /// the most lagging channel, driven level output.
    pub const fn mode(&self) -> u16 {
        reg::MODE_WLENGTH_24 | reg::MODE_TIMEOUT
    }

    /// CLOCK value: all six channels on, OSR and power mode.
    pub const fn clock(&self) -> u16 {
        reg::CLOCK_CH_EN_MASK | (self.osr.code() << 2) | self.power as u16
    }

    /// GAIN1 value (channels 0..3).
    pub const fn gain1(&self) -> u16 {
        self.gain[0].code()
            | (self.gain[1].code() << 4)
            | (self.gain[2].code() << 8)
            | (self.gain[3].code() << 12)
    }

    /// GAIN2 value (channels 4..5).
    pub const fn gain2(&self) -> u16 {
        self.gain[4].code() | (self.gain[5].code() << 4)
    }
}

impl Default for Config {
    /// Gain 32 (±37.5 mV, a typical strain-bridge range) at 1 kSPS.
    fn default() -> Self {
        Self::new(Gain::X32, Osr::R4096)
    }
}

/// Driver errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Error<E> {
    /// The SPI bus failed.
    Spi(E),
    /// The DRDY pin could not be read.
    Pin,
    /// DRDY did not assert within [`Config::drdy_timeout_us`].
    DrdyTimeout,
    /// The output CRC did not match the frame.
    Crc {
        /// CRC computed over the received words.
        computed: u16,
        /// CRC word sent by the device.
        received: u16,
    },
    /// The response word is not what the datasheet prescribes for the previous command.
    Response {
        /// Expected response.
        expected: u16,
        /// Received response.
        got: u16,
    },
    /// The ID register names another part (channel count ≠ 6).
    WrongDevice(u16),
    /// A register read back differs from what was written.
    Readback {
        /// Register address.
        reg: u8,
        /// Value written.
        wrote: u16,
        /// Value read.
        read: u16,
    },
    /// STATUS says the device was reset since [`Ads131m06::init`].
    DeviceReset(u16),
    /// STATUS is inconsistent with the configuration (word length, lock) or
    /// not every channel has new data although DRDY was asserted.
    Status(u16),
}

impl<E> Error<E> {
    /// The [`BankError`] reported to the acquisition logic.
    pub fn bank_error(&self) -> BankError {
        match self {
            Error::Spi(_) | Error::Pin => BankError::Bus,
            Error::DrdyTimeout => BankError::DrdyTimeout,
            Error::Crc { .. } => BankError::Crc,
            Error::Response { .. }
            | Error::WrongDevice(_)
            | Error::Readback { .. }
            | Error::DeviceReset(_)
            | Error::Status(_) => BankError::Unexpected,
        }
    }
}

/// CRC-16-CCITT as the ADS131M0x computes it (poly `1021h`, seed `FFFFh`, no
/// reflection, no final XOR; catalogue name CRC-16/IBM-3740).
pub const CRC16: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

/// CRC of `bytes` as the device computes its output CRC.
pub fn crc16(bytes: &[u8]) -> u16 {
    CRC16.checksum(bytes)
}

/// Sign-extend a 24-bit two's-complement code (in the low 24 bits) to `i32`.
#[inline]
pub const fn sign_extend_24(raw: u32) -> i32 {
    ((raw << 8) as i32) >> 8
}

/// One decoded data frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    /// The response word (STATUS for a NULL command).
    pub response: u16,
    /// Sign-extended 24-bit codes of the six channels.
    pub counts: [i32; CHANNELS],
}

/// Decode a 24-bit-word data frame: check the CRC, split the words.
pub fn decode_frame<E>(buf: &[u8; FRAME_BYTES]) -> Result<Frame, Error<E>> {
    let crc_at = (FRAME_WORDS - 1) * WORD_BYTES;
    let computed = crc16(&buf[..crc_at]);
    let received = u16::from_be_bytes([buf[crc_at], buf[crc_at + 1]]);
    if computed != received {
        return Err(Error::Crc { computed, received });
    }
    let response = u16::from_be_bytes([buf[0], buf[1]]);
    let mut counts = [0i32; CHANNELS];
    for (ch, c) in counts.iter_mut().enumerate() {
        let i = (ch + 1) * WORD_BYTES;
        let raw = u32::from_be_bytes([0, buf[i], buf[i + 1], buf[i + 2]]);
        *c = sign_extend_24(raw);
    }
    Ok(Frame { response, counts })
}

/// The ADS131M06 on an SPI device (mode 1), with its DRDY pin and a delay.
pub struct Ads131m06<SPI, DRDY, D> {
    spi: SPI,
    drdy: DRDY,
    delay: D,
    config: Config,
    status: u16,
}

impl<SPI, DRDY, D, E> Ads131m06<SPI, DRDY, D>
where
    SPI: SpiDevice<u8, Error = E>,
    DRDY: InputPin,
    D: DelayNs,
{
    /// Wrap the bus, DRDY pin and delay. Call [`Self::init`] before reading.
    pub fn new(spi: SPI, drdy: DRDY, delay: D, config: Config) -> Self {
        Self {
            spi,
            drdy,
            delay,
            config,
            status: 0,
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// STATUS of the last data frame.
    pub fn last_status(&self) -> u16 {
        self.status
    }

    /// Give the bus, pin and delay back.
    pub fn release(self) -> (SPI, DRDY, D) {
        (self.spi, self.drdy, self.delay)
    }

    /// One full-duplex frame: `words` (16-bit items, MSB-aligned in 24-bit
    /// words) out, the received frame back.
    fn frame(&mut self, words: &[u16]) -> Result<[u8; FRAME_BYTES], Error<E>> {
        let mut buf = [0u8; FRAME_BYTES];
        for (i, w) in words.iter().take(FRAME_WORDS).enumerate() {
            buf[i * WORD_BYTES..i * WORD_BYTES + 2].copy_from_slice(&w.to_be_bytes());
        }
        self.spi
            .transaction(&mut [Operation::TransferInPlace(&mut buf)])
            .map_err(Error::Spi)?;
        Ok(buf)
    }

    /// A frame whose response must be `expected`.
    fn frame_expect(&mut self, words: &[u16], expected: u16) -> Result<Frame, Error<E>> {
        let f = decode_frame(&self.frame(words)?)?;
        if f.response != expected {
            return Err(Error::Response {
                expected,
                got: f.response,
            });
        }
        Ok(f)
    }

    /// Reset and configure the device, checking every answer:
    ///
    /// 1. RESET in a frame long enough for any word length (*RESET* command),
    ///    then tREGACQ;
    /// 2. RREG ID, whose frame must carry the RESET answer `FF26h`;
    /// 3. WREG MODE, CLOCK, GAIN1, GAIN2 in one frame, whose frame must carry the
    ///    ID with CHANCNT = 6;
    /// 4. RREG of each written register, pipelined, whose frames carry the WREG
    ///    answer `010a aaaa ammm mmmm` and then each register's read-back value,
    ///    compared with what was written;
    /// 5. the last frame sends NULL, so that every later frame answers STATUS.
    pub fn init(&mut self) -> Result<(), Error<E>> {
        // 1. RESET (response of this frame is whatever the previous command was).
        let mut rst = [0u8; RESET_FRAME_BYTES];
        rst[..2].copy_from_slice(&cmd::RESET.to_be_bytes());
        self.spi
            .transaction(&mut [Operation::TransferInPlace(&mut rst)])
            .map_err(Error::Spi)?;
        self.delay.delay_us(T_REGACQ_US);

        // 2. RREG ID; this frame answers the RESET.
        self.frame_expect(&[cmd::rreg(reg::ID, 1)], cmd::reset_ack(CHANNELS as u8))?;

        // 3. WREG MODE..GAIN2; this frame answers with ID.
        let c = self.config;
        let values = [c.mode(), c.clock(), c.gain1(), c.gain2()];
        let f = decode_frame(&self.frame(&[
            cmd::wreg(reg::MODE, 4),
            values[0],
            values[1],
            values[2],
            values[3],
        ])?)?;
        if f.response & reg::ID_CHANCNT_MASK != (CHANNELS as u16) << 8 {
            return Err(Error::WrongDevice(f.response));
        }

        // 4. Read back, pipelined: each frame answers the previous command.
        let regs = [reg::MODE, reg::CLOCK, reg::GAIN1, reg::GAIN2];
        self.frame_expect(&[cmd::rreg(regs[0], 1)], cmd::wreg_ack(reg::MODE, 4))?;
        for i in 0..regs.len() {
            let next = if i + 1 < regs.len() {
                cmd::rreg(regs[i + 1], 1)
            } else {
                cmd::NULL
            };
            let f = decode_frame(&self.frame(&[next])?)?;
            if f.response != values[i] {
                return Err(Error::Readback {
                    reg: regs[i],
                    wrote: values[i],
                    read: f.response,
                });
            }
        }
        self.status = 0;
        Ok(())
    }

    /// Wait for DRDY (polled every µs, up to [`Config::drdy_timeout_us`]).
    fn wait_drdy(&mut self) -> Result<(), Error<E>> {
        let mut waited = 0u32;
        loop {
            if self.drdy.is_low().map_err(|_| Error::Pin)? {
                return Ok(());
            }
            if waited >= self.config.drdy_timeout_us {
                return Err(Error::DrdyTimeout);
            }
            self.delay.delay_us(1);
            waited += 1;
        }
    }

    /// Wait for DRDY, clock one NULL frame and check it: CRC, then STATUS (no
    /// reset since init, not locked, 24-bit words, new data on every channel).
    pub fn read_frame(&mut self) -> Result<Frame, Error<E>> {
        self.wait_drdy()?;
        let f = decode_frame(&self.frame(&[cmd::NULL])?)?;
        let s = f.response;
        self.status = s;
        if s & reg::STATUS_RESET != 0 {
            return Err(Error::DeviceReset(s));
        }
        if s & reg::STATUS_LOCK != 0
            || s & reg::STATUS_WLENGTH_MASK != reg::MODE_WLENGTH_24
            || s & reg::STATUS_DRDY_MASK != reg::STATUS_DRDY_MASK
        {
            return Err(Error::Status(s));
        }
        Ok(f)
    }
}

impl<SPI, DRDY, D, E> AdcBank for Ads131m06<SPI, DRDY, D>
where
    SPI: SpiDevice<u8, Error = E>,
    DRDY: InputPin,
    D: DelayNs,
{
    fn read(&mut self) -> Result<[i32; DOF], BankError> {
        self.read_frame()
            .map(|f| f.counts)
            .map_err(|e| e.bank_error())
    }
}
