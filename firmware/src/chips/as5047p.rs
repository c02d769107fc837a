//! Model of the AMS AS5047P SPI interface (see [`crate::drivers::as5047p`] for the
//! datasheet sections), written apart from the driver with its own constants.
//!
//! What it models: 16-bit frames with even parity in bit 15; command frames
//! (R/W bit 14, address 13:0); read data frames (EF bit 14, data 13:0) answered
//! in the *next* frame; write = command frame, data frame (answered by the old
//! content), then the new content in the following frame; ERRFL (PARERR on a
//! command or data frame with odd parity, INVCOMM on an unknown address, FRERR on
//! a frame that is not exactly 16 bits), cleared when read, and EF set in every
//! answer while ERRFL is non-zero; DIAAGC (MAGL, MAGH, COF, LF, AGC); ANGLECOM and
//! ANGLEUNC with the programmed zero position (ZPOSM/ZPOSL) subtracted.

use super::SpiModel;

const NOP: u16 = 0x0000;
const ERRFL: u16 = 0x0001;
const PROG: u16 = 0x0003;
const ZPOSM: u16 = 0x0016;
const ZPOSL: u16 = 0x0017;
const SETTINGS1: u16 = 0x0018;
const SETTINGS2: u16 = 0x0019;
const DIAAGC: u16 = 0x3FFC;
const MAG: u16 = 0x3FFD;
const ANGLEUNC: u16 = 0x3FFE;
const ANGLECOM: u16 = 0x3FFF;

const PARERR: u16 = 1 << 2;
const INVCOMM: u16 = 1 << 1;
const FRERR: u16 = 1 << 0;

/// State of the magnetic field seen by the chip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Magnet {
    /// Field in range.
    #[default]
    Ok,
    /// Field too strong (MAGH, AGC at its minimum).
    TooStrong,
    /// Field too weak or magnet lost (MAGL, AGC at its maximum).
    TooWeak,
}

/// Faults to inject.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Faults {
    /// Flip the parity bit of this many coming answers (a corrupted MISO line).
    pub bad_parity_frames: u32,
    /// Report a CORDIC overflow (DIAAGC.COF).
    pub cordic_overflow: bool,
    /// Report the offset loops as not finished (DIAAGC.LF = 0).
    pub loops_not_ready: bool,
    /// Fail this many coming SPI transactions with a bus error.
    pub bus_errors: u32,
}

/// The AS5047P model.
#[derive(Debug, Clone)]
pub struct As5047pModel {
    /// Mechanical angle of the magnet (14-bit counts).
    angle: u16,
    zposm: u16,
    zposl: u16,
    settings1: u16,
    settings2: u16,
    prog: u16,
    errfl: u16,
    /// Data and EF of the answer the next frame carries.
    next_data: u16,
    next_ef: bool,
    /// A write command was received: the next frame is its data frame.
    write_to: Option<u16>,
    out: u16,
    din: [u8; 2],
    pos: usize,
    /// Magnet state; edit freely.
    pub magnet: Magnet,
    /// Faults to inject; edit freely.
    pub faults: Faults,
    /// Frames clocked so far.
    pub frames: u32,
}

impl Default for As5047pModel {
    fn default() -> Self {
        Self::new()
    }
}

const fn even(frame: u16) -> u16 {
    let f = frame & 0x7FFF;
    if f.count_ones() & 1 == 1 {
        f | 0x8000
    } else {
        f
    }
}

impl As5047pModel {
    /// A chip after power-up, magnet in range, angle 0.
    pub const fn new() -> Self {
        Self {
            angle: 0,
            zposm: 0,
            zposl: 0,
            settings1: 0x0001,
            settings2: 0,
            prog: 0,
            errfl: 0,
            next_data: 0,
            next_ef: false,
            write_to: None,
            out: 0,
            din: [0; 2],
            pos: 0,
            magnet: Magnet::Ok,
            faults: Faults {
                bad_parity_frames: 0,
                cordic_overflow: false,
                loops_not_ready: false,
                bus_errors: 0,
            },
            frames: 0,
        }
    }

    /// Set the magnet angle in counts (wrapped to 14 bits).
    pub fn set_angle_counts(&mut self, counts: u32) {
        self.angle = (counts & 0x3FFF) as u16;
    }

    /// Set the magnet angle in radians (any value; wrapped to one turn and
    /// rounded to the nearest count).
    pub fn set_angle_rad(&mut self, rad: f32) {
        let turns = rad / core::f32::consts::TAU;
        let frac = turns - libm::floorf(turns);
        let c = libm::roundf(frac * 16384.0) as u32;
        self.set_angle_counts(c);
    }

    /// ERRFL as it is now (for tests).
    pub fn errfl(&self) -> u16 {
        self.errfl
    }

    fn zero_position(&self) -> u16 {
        ((self.zposm & 0xFF) << 6) | (self.zposl & 0x3F)
    }

    fn diaagc(&self) -> u16 {
        let (flags, agc) = match self.magnet {
            Magnet::Ok => (0, 0x80),
            Magnet::TooStrong => (1 << 10, 0x00),
            Magnet::TooWeak => (1 << 11, 0xFF),
        };
        let mut d = flags | agc;
        if self.faults.cordic_overflow {
            d |= 1 << 9;
        }
        if !self.faults.loops_not_ready {
            d |= 1 << 8;
        }
        d
    }

    fn read_reg(&self, addr: u16) -> Option<u16> {
        Some(match addr {
            NOP => 0,
            ERRFL => self.errfl,
            PROG => self.prog,
            ZPOSM => self.zposm,
            ZPOSL => self.zposl,
            SETTINGS1 => self.settings1,
            SETTINGS2 => self.settings2,
            DIAAGC => self.diaagc(),
            MAG => match self.magnet {
                Magnet::Ok => 0x1000,
                Magnet::TooStrong => 0x3FFF,
                Magnet::TooWeak => 0x0040,
            },
            ANGLEUNC | ANGLECOM => self.angle.wrapping_sub(self.zero_position()) & 0x3FFF,
            _ => return None,
        })
    }

    fn write_reg(&mut self, addr: u16, data: u16) {
        let d = data & 0x3FFF;
        match addr {
            PROG => self.prog = d & 0x4D,
            ZPOSM => self.zposm = d & 0xFF,
            ZPOSL => self.zposl = d & 0xFF,
            SETTINGS1 => self.settings1 = d & 0xFF,
            SETTINGS2 => self.settings2 = d & 0xFF,
            _ => {}
        }
    }

    fn writable(addr: u16) -> bool {
        matches!(addr, PROG | ZPOSM | ZPOSL | SETTINGS1 | SETTINGS2)
    }

    /// Latch `data` as the next answer; reading ERRFL clears it.
    fn latch(&mut self, addr: u16, data: u16) {
        self.next_data = data;
        self.next_ef = self.errfl != 0;
        if addr == ERRFL {
            self.errfl = 0;
        }
    }
}

impl SpiModel for As5047pModel {
    fn begin(&mut self) {
        self.pos = 0;
        let mut f = self.next_data & 0x3FFF;
        if self.next_ef || self.errfl != 0 {
            f |= 1 << 14;
        }
        let mut f = even(f);
        if self.faults.bad_parity_frames > 0 {
            self.faults.bad_parity_frames -= 1;
            f ^= 0x8000;
        }
        self.out = f;
    }

    fn clock(&mut self, din: u8) -> u8 {
        let i = self.pos;
        self.pos += 1;
        if i < 2 {
            self.din[i] = din;
            self.out.to_be_bytes()[i]
        } else {
            0
        }
    }

    fn end(&mut self) {
        self.frames = self.frames.wrapping_add(1);
        if self.pos != 2 {
            self.errfl |= FRERR;
            self.write_to = None;
            return;
        }
        let frame = u16::from_be_bytes(self.din);
        let parity_ok = frame.count_ones() % 2 == 0;
        if let Some(addr) = self.write_to.take() {
            // Data frame of a write; its own answer was the old content.
            if parity_ok {
                self.write_reg(addr, frame);
            } else {
                self.errfl |= PARERR;
            }
            let new = self.read_reg(addr).unwrap_or(0);
            self.latch(addr, new);
            return;
        }
        if !parity_ok {
            self.errfl |= PARERR;
            self.latch(NOP, 0);
            return;
        }
        let addr = frame & 0x3FFF;
        let read = frame & 0x4000 != 0;
        if read {
            match self.read_reg(addr) {
                Some(v) => self.latch(addr, v),
                None => {
                    self.errfl |= INVCOMM;
                    self.latch(NOP, 0);
                }
            }
        } else if Self::writable(addr) {
            self.write_to = Some(addr);
            let old = self.read_reg(addr).unwrap_or(0);
            self.latch(addr, old);
        } else {
            self.errfl |= INVCOMM;
            self.latch(NOP, 0);
        }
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
