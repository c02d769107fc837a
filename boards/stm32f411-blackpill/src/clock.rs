//! TIM2 (32-bit) counting microseconds as the application's [`Clock`],
//! extended to 64 bits in software.

use laxity_firmware::traits::Clock;
use stm32f4xx_hal::pac::TIM2;
use stm32f4xx_hal::prelude::*;
use stm32f4xx_hal::timer::CounterUs;

/// TIM2 at 1 MHz, free running; `now_us` must be called at least once per
/// wrap period (≈ 71.6 min), which the 1 kHz sampler does.
pub struct TimClock {
    counter: CounterUs<TIM2>,
    high: u64,
    last: u32,
}

/// Counts per wrap: `start` loads ARR = ticks − 1 with ticks = `u32::MAX`.
const PERIOD: u64 = u32::MAX as u64;

impl TimClock {
    /// Start the counter.
    pub fn new(mut counter: CounterUs<TIM2>) -> Self {
        // u32::MAX ticks is a valid duration for a 32-bit timer; an error here
        // would only leave the counter stopped (time stamps constant).
        let _ = counter.start(u32::MAX.micros());
        Self {
            counter,
            high: 0,
            last: 0,
        }
    }
}

impl Clock for TimClock {
    fn now_us(&mut self) -> u64 {
        let now = self.counter.now().ticks();
        if now < self.last {
            self.high += PERIOD;
        }
        self.last = now;
        self.high + now as u64
    }
}
