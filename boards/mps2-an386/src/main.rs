//! Emulated laxity instrument on QEMU `mps2-an386` (Cortex-M4F, 25 MHz).
//!
//! * Link: CMSDK APB UART0 (`0x4000_4000`), the first `-serial` of QEMU.
//! * Clock and sample tick: SysTick on the core clock, one interrupt per tick
//!   at [`rig::TICK_RATE_HZ`]; device time is derived from the tick count and the
//!   SysTick current value.
//! * Chips: the ADS131M06 and six AS5047P models of `laxity_firmware::chips`,
//!   fed every tick by the virtual rig (knee + examiner script); the real
//!   drivers and the real application run against them unchanged.
//! * End: when the script is over and the transmit queue is empty, the board
//!   prints a summary over semihosting (samples, device time spent per sample in
//!   the simulation and in the firmware) and exits QEMU with status 0.
//!
//! Under `qemu -icount shift=0` one instruction takes 1 ns of device time, so
//! the per-sample times of the summary are instruction counts (÷ 40 for the
//! 25 MHz SysTick resolution, averaged over every sample).
#![no_std]
#![no_main]

use core::cell::RefCell;
use core::sync::atomic::{AtomicBool, AtomicU32, Ordering};

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::{debug, hprintln};
use embedded_hal::delay::DelayNs;

use laxity_firmware::chips::ads131m06::{Ads131m06Model, Drdy};
use laxity_firmware::chips::as5047p::As5047pModel;
use laxity_firmware::chips::rig::{self, Rig, ScriptClock};
use laxity_firmware::chips::SimSpi;
use laxity_firmware::drivers::ads131m06::Ads131m06;
use laxity_firmware::drivers::as5047p::As5047pBank;
use laxity_firmware::traits::{ByteLink, Clock};
use laxity_firmware::App;

/// Core (and SysTick) clock of the mps2-an386 (Hz).
const CORE_HZ: u32 = 25_000_000;
/// SysTick reload for one tick.
const RELOAD: u32 = CORE_HZ / rig::TICK_RATE_HZ - 1;
const _: () = assert!(RELOAD < (1 << 24), "SysTick is 24 bits");
/// SysTick counts per µs.
const COUNTS_PER_US: u64 = (CORE_HZ / 1_000_000) as u64;

static TICKS: AtomicU32 = AtomicU32::new(0);
static TICK_PENDING: AtomicBool = AtomicBool::new(false);

#[exception]
fn SysTick() {
    TICKS.fetch_add(1, Ordering::Relaxed);
    TICK_PENDING.store(true, Ordering::Release);
}

/// SysTick counts (40 ns) since boot. Re-reads the tick count around the
/// current value so that a reload between the two reads is never mixed up.
fn now_counts() -> u64 {
    loop {
        let t1 = TICKS.load(Ordering::Acquire);
        let cvr = SYST::get_current();
        let t2 = TICKS.load(Ordering::Acquire);
        if t1 == t2 {
            return t1 as u64 * (RELOAD as u64 + 1) + (RELOAD - cvr.min(RELOAD)) as u64;
        }
    }
}

/// Device clock (µs since boot).
struct SysClock;

impl Clock for SysClock {
    fn now_us(&mut self) -> u64 {
        now_counts() / COUNTS_PER_US
    }
}

/// Busy-wait delay on the SysTick count (40 ns resolution).
struct SysDelay;

impl DelayNs for SysDelay {
    fn delay_ns(&mut self, ns: u32) {
        let end = now_counts() + (ns as u64).div_ceil(40);
        while now_counts() < end {}
    }
}

/// CMSDK APB UART (notes/embedded.md): DATA 0x00, STATE 0x04 (b0 TXFULL, b1
/// RXFULL), CTRL 0x08 (b0 TX_EN, b1 RX_EN), BAUDDIV 0x10 (≥ 16). One-byte
/// buffers, non-blocking use.
struct CmsdkUart {
    base: usize,
}

impl CmsdkUart {
    const UART0: usize = 0x4000_4000;
    const DATA: usize = 0x00;
    const STATE: usize = 0x04;
    const CTRL: usize = 0x08;
    const BAUDDIV: usize = 0x10;
    const TXFULL: u32 = 1 << 0;
    const RXFULL: u32 = 1 << 1;

    /// Enable TX and RX at 25 MHz / 16 (QEMU does not rate-limit it anyway).
    fn new(base: usize) -> Self {
        let u = Self { base };
        u.wr(Self::BAUDDIV, 16);
        u.wr(Self::CTRL, 0b11);
        u
    }

    fn rd(&self, off: usize) -> u32 {
        // SAFETY: a device register of the CMSDK UART on this board.
        unsafe { core::ptr::read_volatile((self.base + off) as *const u32) }
    }

    fn wr(&self, off: usize, v: u32) {
        // SAFETY: a device register of the CMSDK UART on this board.
        unsafe { core::ptr::write_volatile((self.base + off) as *mut u32, v) }
    }
}

impl ByteLink for CmsdkUart {
    fn write(&mut self, bytes: &[u8]) -> usize {
        let mut n = 0;
        for &b in bytes {
            if self.rd(Self::STATE) & Self::TXFULL != 0 {
                break;
            }
            self.wr(Self::DATA, b as u32);
            n += 1;
        }
        n
    }

    fn read(&mut self, buf: &mut [u8]) -> usize {
        let mut n = 0;
        while n < buf.len() && self.rd(Self::STATE) & Self::RXFULL != 0 {
            buf[n] = self.rd(Self::DATA) as u8;
            n += 1;
        }
        n
    }
}

#[entry]
fn main() -> ! {
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        fail("core peripherals taken twice")
    };
    cp.SYST.set_clock_source(SystClkSource::Core);
    cp.SYST.set_reload(RELOAD);
    cp.SYST.clear_current();
    cp.SYST.enable_interrupt();
    cp.SYST.enable_counter();

    let adc_model = RefCell::new(Ads131m06Model::new());
    let enc_models: [RefCell<As5047pModel>; 6] = [const { RefCell::new(As5047pModel::new()) }; 6];
    let mut rig = Rig::emulated(rig::ADC_CONFIG.gain[0].factor());

    let mut adc = Ads131m06::new(
        SimSpi::new(&adc_model),
        Drdy::new(&adc_model),
        SysDelay,
        rig::ADC_CONFIG,
    );
    if adc.init().is_err() {
        fail("ADS131M06 init failed");
    }
    let encoders = As5047pBank::new(core::array::from_fn(|i| SimSpi::new(&enc_models[i])));
    let config = rig::app_config("mps2-an386", &rig);
    let mut app = App::new(
        adc,
        encoders,
        SysClock,
        CmsdkUart::new(CmsdkUart::UART0),
        config,
    );

    let mut script = ScriptClock::new();
    let mut samples: u64 = 0;
    let mut sim_counts: u64 = 0;
    let mut app_counts: u64 = 0;
    let mut ik_failures: u32 = 0;
    let mut ik_iterations: u64 = 0;
    let mut done = false;
    loop {
        if TICK_PENDING.swap(false, Ordering::AcqRel) && !done {
            let t0 = now_counts();
            let t = script.script_s(t0 / COUNTS_PER_US, app.is_tared());
            let st = rig.step(t, &adc_model, &enc_models);
            if st.encoder_counts.is_none() {
                ik_failures += 1;
            }
            ik_iterations += rig.linkage.iterations as u64;
            let t1 = now_counts();
            app.sample();
            app.poll();
            let t2 = now_counts();
            sim_counts += t1 - t0;
            app_counts += t2 - t1;
            samples += 1;
            done = script.finished(t2 / COUNTS_PER_US);
        } else {
            app.poll();
            if done && app.queued_bytes() == 0 {
                break;
            }
            cortex_m::asm::wfi();
        }
    }
    // Per-sample device time in SysTick counts → ns (= instructions under -icount shift=0).
    let per = |c: u64| c * 40 / samples.max(1);
    hprintln!(
        "mps2-an386: samples {} dropped {} ik_failures {} ik_iterations {}",
        samples,
        app.dropped_total(),
        ik_failures,
        ik_iterations
    );
    hprintln!(
        "mps2-an386: ns per sample: firmware (drivers + chip SPI models + app) {} | simulation (knee + IK + chip feeding) {}",
        per(app_counts),
        per(sim_counts)
    );
    debug::exit(if ik_failures == 0 {
        debug::EXIT_SUCCESS
    } else {
        debug::EXIT_FAILURE
    });
    loop {
        cortex_m::asm::wfi();
    }
}

fn fail(why: &str) -> ! {
    hprintln!("mps2-an386: {}", why);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("mps2-an386: panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
