//! The emulated board's whole chain on the host, without QEMU: virtual knee →
//! chip models → real drivers → the real application → framed bytes → host
//! decoder, with the same host script and checks as `qemu_e2e`.

mod common;

use core::cell::{Cell, RefCell};
use embedded_hal::delay::DelayNs;
use laxity_firmware::chips::ads131m06::{Ads131m06Model, Drdy};
use laxity_firmware::chips::as5047p::As5047pModel;
use laxity_firmware::chips::rig::{self, Rig, ScriptClock};
use laxity_firmware::chips::SimSpi;
use laxity_firmware::drivers::ads131m06::Ads131m06;
use laxity_firmware::drivers::as5047p::As5047pBank;
use laxity_firmware::traits::{ByteLink, Clock};
use laxity_firmware::App;
use std::collections::VecDeque;

struct NoDelay;
impl DelayNs for NoDelay {
    fn delay_ns(&mut self, _ns: u32) {}
}

struct SimClock<'a>(&'a Cell<u64>);
impl Clock for SimClock<'_> {
    fn now_us(&mut self) -> u64 {
        self.0.get()
    }
}

struct Link<'a> {
    to_dev: &'a RefCell<VecDeque<u8>>,
    from_dev: &'a RefCell<Vec<u8>>,
}
impl ByteLink for Link<'_> {
    fn write(&mut self, bytes: &[u8]) -> usize {
        self.from_dev.borrow_mut().extend_from_slice(bytes);
        bytes.len()
    }
    fn read(&mut self, buf: &mut [u8]) -> usize {
        let mut q = self.to_dev.borrow_mut();
        let n = buf.len().min(q.len());
        for b in buf.iter_mut().take(n) {
            *b = q.pop_front().unwrap();
        }
        n
    }
}

#[test]
fn emulated_chain_on_the_host_meets_every_check() {
    let adc_m = RefCell::new(Ads131m06Model::new());
    let enc_m: [RefCell<As5047pModel>; 6] =
        core::array::from_fn(|_| RefCell::new(As5047pModel::new()));
    let mut rig = Rig::emulated(rig::ADC_CONFIG.gain[0].factor());
    let now = Cell::new(0u64);
    let to_dev = RefCell::new(VecDeque::new());
    let from_dev = RefCell::new(Vec::new());

    let mut adc = Ads131m06::new(
        SimSpi::new(&adc_m),
        Drdy::new(&adc_m),
        NoDelay,
        rig::ADC_CONFIG,
    );
    adc.init().expect("ADC init against the model");
    let enc = As5047pBank::new(core::array::from_fn(|i| SimSpi::new(&enc_m[i])));
    let cfg = rig::app_config("host-rig", &rig);
    let mut app = App::new(
        adc,
        enc,
        SimClock(&now),
        Link {
            to_dev: &to_dev,
            from_dev: &from_dev,
        },
        cfg,
    );
    let mut session = common::Session::default();
    let mut script = ScriptClock::new();
    let period_us = 1_000_000 / rig::TICK_RATE_HZ as u64;
    let mut max_iter = 0;
    for _ in 0..20_000 {
        now.set(now.get() + period_us);
        let t = script.script_s(now.get(), app.is_tared());
        let st = rig.step(t, &adc_m, &enc_m);
        assert!(
            st.encoder_counts.is_some(),
            "inverse kinematics failed at t = {t}"
        );
        max_iter = max_iter.max(rig.linkage.iterations);
        app.sample();
        app.poll();
        let bytes: Vec<u8> = from_dev.borrow_mut().drain(..).collect();
        let cmds = session.feed(&bytes);
        to_dev.borrow_mut().extend(cmds);
        if script.finished(now.get()) {
            break;
        }
    }
    app.poll();
    let bytes: Vec<u8> = from_dev.borrow_mut().drain(..).collect();
    session.feed(&bytes);
    session.finish();
    let report = common::check(&session, "host-rig", 1000).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("host rig: {report:?}, max IK iterations per sample {max_iter}");
}
