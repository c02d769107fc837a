//! Model of the TI ADS131M06 SPI interface (see [`crate::drivers::ads131m06`] for
//! the datasheet sections).
//!
//! Deliberately written apart from the driver: its own constants and its own
//! bit-by-bit CRC straight from the datasheet's polynomial description, so that
//! a mistake in the driver is not mirrored here.
//!
//! What it models: the register map with reset values and read-only registers;
//! word lengths 16/24/32 bits (MODE.WLENGTH) with MSB alignment, zero padding
//! and sign extension; the pipelined command/response (the answer to frame *n*
//! is word 0 of frame *n + 1*); NULL, RESET (latched only after a complete frame),
//! STANDBY, WAKEUP, LOCK, UNLOCK, single and multi-register RREG and WREG with
//! their exact answers; STATUS (LOCK, CRC_TYPE, RESET, WLENGTH, DRDYx); the
//! output CRC (CCITT, seed FFFFh, padding included); DRDY (asserted on a new
//! conversion, released once the channel data are shifted out); the PGA gain and
//! channel enables in the conversion codes.

use super::SpiModel;

const CHANNELS: usize = 6;
/// Largest frame the model buffers: WREG of 64 registers + command + CRC, 32-bit words.
pub const MAX_FRAME_BYTES: usize = 66 * 4;

const ID: u8 = 0x00;
const STATUS: u8 = 0x01;
const MODE: u8 = 0x02;
const CLOCK: u8 = 0x03;
const GAIN1: u8 = 0x04;
const GAIN2: u8 = 0x05;
const REGMAP_CRC: u8 = 0x3E;
const LAST_REG: u8 = 0x3F;

/// Register reset values (datasheet *Register Map*, 6-channel part, revision 0).
const fn reset_registers() -> [u16; 64] {
    let mut r = [0u16; 64];
    r[ID as usize] = 0x2600;
    r[STATUS as usize] = 0x0500;
    r[MODE as usize] = 0x0510;
    r[CLOCK as usize] = 0x3F0E;
    r[0x06] = 0x0600; // CFG
    r[0x07] = 0x0000; // THRSHLD_MSB
    r[0x08] = 0x0000; // THRSHLD_LSB
    let mut ch = 0;
    while ch < CHANNELS {
        let base = 0x09 + 5 * ch;
        r[base] = 0x0000; // CHx_CFG
        r[base + 1] = 0x0000; // CHx_OCAL_MSB
        r[base + 2] = 0x0000; // CHx_OCAL_LSB
        r[base + 3] = 0x8000; // CHx_GCAL_MSB (gain 1.0)
        r[base + 4] = 0x0000; // CHx_GCAL_LSB
        ch += 1;
    }
    r
}

/// CRC-16-CCITT bit by bit: polynomial x^16 + x^12 + x^5 + 1, seed FFFFh, MSB first.
pub fn crc16_ccitt(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        for i in (0..8).rev() {
            let bit = (b >> i) & 1 != 0;
            let top = crc & 0x8000 != 0;
            crc <<= 1;
            if bit != top {
                crc ^= 0x1021;
            }
        }
    }
    crc
}

/// What word 0 of the next frame carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Answer {
    /// STATUS as it is when the frame starts (NULL and invalid commands).
    Status,
    /// A fixed 16-bit word (command acknowledgements, single-register data).
    Word(u16),
    /// A multi-register RREG: acknowledgement, then `count` registers from `start`.
    Registers { ack: u16, start: u8, count: u8 },
}

/// Faults to inject.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Faults {
    /// Corrupt the output CRC of this many coming frames.
    pub bad_crc_frames: u32,
    /// Never assert DRDY (conversions still happen).
    pub drdy_stuck_high: bool,
    /// Fail this many coming SPI transactions with a bus error.
    pub bus_errors: u32,
}

/// The ADS131M06 model.
#[derive(Debug, Clone)]
pub struct Ads131m06Model {
    regs: [u16; 64],
    locked: bool,
    standby: bool,
    codes: [i32; CHANNELS],
    new_data: u8,
    drdy_low: bool,
    answer: Answer,
    // Frame in progress.
    out: [u8; MAX_FRAME_BYTES],
    din: [u8; MAX_FRAME_BYTES],
    pos: usize,
    word_bytes: usize,
    data_frame: bool,
    /// Faults to inject; edit freely.
    pub faults: Faults,
    /// Frames clocked so far.
    pub frames: u32,
    /// Conversions delivered so far.
    pub conversions: u32,
}

impl Default for Ads131m06Model {
    fn default() -> Self {
        Self::new()
    }
}

impl Ads131m06Model {
    /// A device just after power-up.
    pub const fn new() -> Self {
        Self {
            regs: reset_registers(),
            locked: false,
            standby: false,
            codes: [0; CHANNELS],
            new_data: 0,
            drdy_low: false,
            answer: Answer::Status,
            out: [0; MAX_FRAME_BYTES],
            din: [0; MAX_FRAME_BYTES],
            pos: 0,
            word_bytes: 3,
            data_frame: false,
            faults: Faults {
                bad_crc_frames: 0,
                drdy_stuck_high: false,
                bus_errors: 0,
            },
            frames: 0,
            conversions: 0,
        }
    }

    /// Register content (for tests).
    pub fn register(&self, addr: u8) -> u16 {
        self.read_reg(addr)
    }

    /// `true` while DRDY is asserted (low).
    pub fn drdy_low(&self) -> bool {
        self.drdy_low && !self.faults.drdy_stuck_high
    }

    /// PGA gain of channel `ch` from GAIN1/GAIN2.
    pub fn gain(&self, ch: usize) -> u32 {
        let (r, shift) = if ch < 4 {
            (self.regs[GAIN1 as usize], 4 * ch)
        } else {
            (self.regs[GAIN2 as usize], 4 * (ch - 4))
        };
        1 << ((r >> shift) & 0x7)
    }

    /// Deliver a conversion of raw codes (clipped to 24 bits); DRDY asserts.
    /// Disabled channels (CLOCK.CHx_EN = 0) convert to 0. No conversion in standby.
    pub fn convert_codes(&mut self, codes: [i32; CHANNELS]) {
        if self.standby {
            return;
        }
        let en = (self.regs[CLOCK as usize] >> 8) & 0x3F;
        for (ch, (dst, src)) in self.codes.iter_mut().zip(codes).enumerate() {
            *dst = if en & (1 << ch) != 0 {
                src.clamp(-(1 << 23), (1 << 23) - 1)
            } else {
                0
            };
        }
        self.new_data = en as u8;
        self.drdy_low = true;
        self.conversions = self.conversions.wrapping_add(1);
    }

    /// Deliver a conversion of differential input voltages (V): code =
    /// round(v · gain / 1.2 V · 2^23), saturating at the 24-bit limits (internal
    /// 1.2 V reference, *Nominal Output Codes*).
    pub fn convert_volts(&mut self, volts: [f32; CHANNELS]) {
        let mut codes = [0i32; CHANNELS];
        for (ch, (c, v)) in codes.iter_mut().zip(volts).enumerate() {
            let x = v * self.gain(ch) as f32 / 1.2 * 8_388_608.0;
            *c = if x.is_nan() {
                0
            } else {
                libm::roundf(x.clamp(-8_388_608.0, 8_388_607.0)) as i32
            };
        }
        self.convert_codes(codes);
    }

    /// A spontaneous reset (brown-out): registers back to their reset values.
    pub fn power_cycle(&mut self) {
        let faults = self.faults;
        *self = Self::new();
        self.faults = faults;
    }

    fn read_reg(&self, addr: u8) -> u16 {
        match addr {
            STATUS => self.status(),
            a if a <= LAST_REG => self.regs[a as usize],
            _ => 0,
        }
    }

    fn status(&self) -> u16 {
        let mode = self.regs[MODE as usize];
        let mut s = mode & 0x0F00; // CRC_TYPE, RESET, WLENGTH mirror MODE
        if self.locked {
            s |= 1 << 15;
        }
        s | self.new_data as u16
    }

    fn word_bytes_now(&self) -> usize {
        match (self.regs[MODE as usize] >> 8) & 0x3 {
            0 => 2,
            1 => 3,
            _ => 4,
        }
    }

    /// Place a 16-bit item MSB-aligned into word `i`.
    fn put16(&mut self, i: usize, v: u16) {
        let w = self.word_bytes;
        let at = i * w;
        if at + w <= MAX_FRAME_BYTES {
            self.out[at..at + w].fill(0);
            self.out[at..at + 2].copy_from_slice(&v.to_be_bytes());
        }
    }

    /// Place a conversion code into word `i` in the current word format.
    fn put_code(&mut self, i: usize, code: i32) {
        let w = self.word_bytes;
        let at = i * w;
        let c = code as u32;
        let bytes: [u8; 4] = match (self.regs[MODE as usize] >> 8) & 0x3 {
            // 16-bit: the 16 MSBs (truncated).
            0 => [(c >> 16) as u8, (c >> 8) as u8, 0, 0],
            1 => [(c >> 16) as u8, (c >> 8) as u8, c as u8, 0],
            2 => [(c >> 16) as u8, (c >> 8) as u8, c as u8, 0],
            // 32-bit sign extended: sign byte first.
            _ => [(c >> 24) as u8, (c >> 16) as u8, (c >> 8) as u8, c as u8],
        };
        self.out[at..at + w].copy_from_slice(&bytes[..w]);
    }

    fn build_output(&mut self) {
        self.word_bytes = self.word_bytes_now();
        self.out.fill(0);
        let words = match self.answer {
            Answer::Registers { ack, start, count } => {
                self.put16(0, ack);
                for k in 0..count as usize {
                    let v = self.read_reg(start.wrapping_add(k as u8));
                    self.put16(1 + k, v);
                }
                self.data_frame = false;
                1 + count as usize
            }
            a => {
                let first = match a {
                    Answer::Word(w) => w,
                    _ => self.status(),
                };
                self.put16(0, first);
                for ch in 0..CHANNELS {
                    self.put_code(1 + ch, self.codes[ch]);
                }
                self.data_frame = true;
                1 + CHANNELS
            }
        };
        let n = words * self.word_bytes;
        let mut crc = crc16_ccitt(&self.out[..n]);
        if self.faults.bad_crc_frames > 0 {
            self.faults.bad_crc_frames -= 1;
            crc ^= 0x0001;
        }
        self.put16(words, crc);
    }

    fn writable(addr: u8) -> bool {
        (MODE..REGMAP_CRC).contains(&addr)
    }

    fn word16(&self, i: usize) -> u16 {
        let at = i * self.word_bytes;
        u16::from_be_bytes([self.din[at], self.din[at + 1]])
    }

    fn execute(&mut self) {
        let w = self.word_bytes;
        let clocked = self.pos;
        // Channel data fully shifted out: DRDY releases, new-data flags clear.
        if self.data_frame && clocked >= (1 + CHANNELS) * w {
            self.drdy_low = false;
            self.new_data = 0;
        }
        if clocked < 2 {
            self.answer = Answer::Status;
            return;
        }
        let c = self.word16(0);
        let allowed_locked = c == 0x0000 || c == 0x0655 || c & 0xE000 == 0xA000;
        if self.locked && !allowed_locked {
            self.answer = Answer::Status;
            return;
        }
        self.answer = match c {
            0x0011 => {
                if clocked >= (CHANNELS + 2) * w {
                    let faults = self.faults;
                    let frames = self.frames;
                    *self = Self::new();
                    self.faults = faults;
                    self.frames = frames;
                    Answer::Word(0xFF20 | CHANNELS as u16)
                } else {
                    Answer::Status
                }
            }
            0x0022 => {
                self.standby = true;
                Answer::Word(0x0022)
            }
            0x0033 => {
                self.standby = false;
                Answer::Word(0x0033)
            }
            0x0555 => {
                self.locked = true;
                Answer::Word(0x0555)
            }
            0x0655 => {
                self.locked = false;
                Answer::Word(0x0655)
            }
            c if c & 0xE000 == 0xA000 => {
                let addr = ((c >> 7) & 0x3F) as u8;
                let n = (c & 0x7F) as u8;
                if n == 0 {
                    Answer::Word(self.read_reg(addr))
                } else {
                    Answer::Registers {
                        ack: 0xE000 | (c & 0x1FFF),
                        start: addr,
                        count: n + 1,
                    }
                }
            }
            c if c & 0xE000 == 0x6000 => {
                let addr = ((c >> 7) & 0x3F) as u8;
                let n = (c & 0x7F) as usize + 1;
                let mut written = 0u16;
                for k in 0..n {
                    // Only fully clocked data words count.
                    if (k + 2) * w > clocked || (k + 2) * w > MAX_FRAME_BYTES {
                        break;
                    }
                    let a = addr as usize + k;
                    if a > LAST_REG as usize {
                        break;
                    }
                    if Self::writable(a as u8) {
                        self.regs[a] = self.word16(k + 1);
                        written += 1;
                    }
                }
                Answer::Word(0x4000 | (c & 0x1F80) | written.saturating_sub(1))
            }
            _ => Answer::Status,
        };
    }
}

impl SpiModel for Ads131m06Model {
    fn begin(&mut self) {
        self.pos = 0;
        self.build_output();
    }

    fn clock(&mut self, din: u8) -> u8 {
        let i = self.pos;
        self.pos += 1;
        if i < MAX_FRAME_BYTES {
            self.din[i] = din;
            self.out[i]
        } else {
            0
        }
    }

    fn end(&mut self) {
        self.frames = self.frames.wrapping_add(1);
        // Pad unclocked input with zeros so partial words read as zero.
        let n = self.pos.min(MAX_FRAME_BYTES);
        self.din[n..].fill(0);
        self.execute();
    }

    fn take_bus_fault(&mut self) -> bool {
        if self.faults.bus_errors > 0 {
            self.faults.bus_errors -= 1;
            true
        } else {
            false
        }
    }
}

/// The DRDY pin of a shared model (an `embedded_hal::digital::InputPin`).
pub struct Drdy<'a> {
    model: &'a core::cell::RefCell<Ads131m06Model>,
}

impl<'a> Drdy<'a> {
    /// The DRDY pin of `model`.
    pub const fn new(model: &'a core::cell::RefCell<Ads131m06Model>) -> Self {
        Self { model }
    }
}

impl embedded_hal::digital::ErrorType for Drdy<'_> {
    type Error = core::convert::Infallible;
}

impl embedded_hal::digital::InputPin for Drdy<'_> {
    fn is_high(&mut self) -> Result<bool, Self::Error> {
        Ok(!self.model.borrow().drdy_low())
    }

    fn is_low(&mut self) -> Result<bool, Self::Error> {
        Ok(self.model.borrow().drdy_low())
    }
}
