//! Host timing of the per-sample work (a figure, not a pass/fail): one
//! `App::sample` + `App::poll` with streaming on and a link that takes every
//! byte, and the pieces it is made of. Run: `cargo bench -p laxity-firmware --bench sample`.
//! The device figure (instructions per sample under `qemu -icount`) comes from
//! the emulated board.

use std::hint::black_box;
use std::time::Instant;

use laxity_firmware::traits::{AdcBank, BankError, ByteLink, Clock, EncoderBank};
use laxity_firmware::{App, AppConfig};
use laxity_shared::calibration::LoadCalibration;
use laxity_shared::kinematics::{inverse, linkage_state, pose_from_jcs, Geometry, IkOptions};
use laxity_shared::protocol::{Command, HostMsg};

struct Adc(i32);
impl AdcBank for Adc {
    fn read(&mut self) -> Result<[i32; 6], BankError> {
        self.0 = self.0.wrapping_add(17) & 0xFFFF;
        Ok([self.0, -self.0, 3 * self.0, 100, -100, self.0 / 2])
    }
}
struct Enc(u16);
impl EncoderBank for Enc {
    fn read(&mut self) -> Result<[u16; 6], BankError> {
        self.0 = (self.0 + 1) % 64;
        Ok([self.0, 16380, 5, 16000 + self.0, 300, 12])
    }
    fn counts_per_rev(&self) -> u32 {
        16384
    }
}
struct Clk(u64);
impl Clock for Clk {
    fn now_us(&mut self) -> u64 {
        self.0 += 1000;
        self.0
    }
}
struct Sink {
    rx: Vec<u8>,
    n: usize,
}
impl ByteLink for Sink {
    fn write(&mut self, b: &[u8]) -> usize {
        self.n += b.len();
        b.len()
    }
    fn read(&mut self, buf: &mut [u8]) -> usize {
        let k = self.rx.len().min(buf.len());
        buf[..k].copy_from_slice(&self.rx[..k]);
        self.rx.drain(..k);
        k
    }
}

fn time<F: FnMut()>(name: &str, n: u32, mut f: F) {
    for _ in 0..n / 10 {
        f();
    }
    let t = Instant::now();
    for _ in 0..n {
        f();
    }
    let ns = t.elapsed().as_nanos() as f64 / n as f64;
    println!("{name:<48} {ns:>10.0} ns/iter  ({n} iterations)");
}

fn main() {
    let mut buf = [0u8; 256];
    let k = laxity_shared::framing::encode(
        &HostMsg {
            id: 1,
            cmd: Command::StartStream { rate_hz: 1000 },
        },
        &mut buf,
    )
    .unwrap();
    let link = Sink {
        rx: buf[..k].to_vec(),
        n: 0,
    };
    let mut app = App::new(Adc(0), Enc(0), Clk(0), link, AppConfig::new("bench"));
    app.poll();
    assert!(app.is_streaming());
    time("App::sample + App::poll (stream 1 kHz)", 200_000, || {
        app.sample();
        app.poll();
    });
    println!(
        "  bytes on the link per sample: {:.1}",
        app.link_mut().n as f64 / (app.next_seq() as f64)
    );

    let g32 = Geometry::<f32>::nominal();
    let counts = [5u16, 16380, 5, 16010, 300, 12];
    time(
        "linkage_state f32 (angles, FK+Jacobian, JCS)",
        200_000,
        || {
            black_box(linkage_state(&g32, black_box(&counts), 16384));
        },
    );
    let cal = LoadCalibration::<f32>::from_wire(&AppConfig::nominal_calibration()).unwrap();
    time("LoadCalibration<f32>::apply", 1_000_000, || {
        black_box(cal.apply(black_box(&[1, 2, 3, 4, 5, 6])));
    });
    let g = Geometry::<f64>::nominal();
    let target = pose_from_jcs(&[5.0, -1.0, 2.0, 0.05, 0.1, -0.5]);
    time("inverse kinematics f64 from neutral seed", 20_000, || {
        black_box(inverse(&g, black_box(&target), &[0.0; 6], &IkOptions::default()).unwrap());
    });
}
