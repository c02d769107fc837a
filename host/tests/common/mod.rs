//! A fake instrument on the master side of a pseudo-terminal: it speaks the real
//! protocol (`laxity_shared::framing` frames of `DeviceMsg`/`HostMsg`), answers
//! GetInfo / StartStream / StopStream / Tare / StartTest / StopTest, and streams
//! samples with scripted corruption, dropped frames, a stall and a disconnect.
//! It keeps an exact ledger of what it sent so tests can check the session.
#![allow(dead_code)]

use laxity_shared::framing::{self, Decoder};
use laxity_shared::protocol::{
    self, Command, DeviceMsg, Event, Hello, HostMsg, Sample, Status, TimedEvent,
};
use serialport::{SerialPort, TTYPort};
use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the fake device does.
#[derive(Debug, Clone)]
pub struct Script {
    /// Samples to send in total (then `end`).
    pub samples: u32,
    /// Sequence numbers whose frame is corrupted (one byte changed) on the wire.
    pub corrupt: BTreeSet<u32>,
    /// Sequence numbers never sent (lost on the device).
    pub drop: BTreeSet<u32>,
    /// Pause streaming for this long after sending this sequence number.
    pub stall_after: Option<(u32, Duration)>,
    /// Also pause (until `resume` is raised) after this sequence number.
    pub hold_after: Option<u32>,
    /// After the last sample: close the link (`true`) or go silent but stay open.
    pub disconnect_at_end: bool,
    /// Protocol version announced in the Hello.
    pub protocol_version: u16,
    /// Samples per write.
    pub batch: u32,
}

impl Default for Script {
    fn default() -> Self {
        Self {
            samples: 1000,
            corrupt: BTreeSet::new(),
            drop: BTreeSet::new(),
            stall_after: None,
            hold_after: None,
            disconnect_at_end: true,
            protocol_version: protocol::PROTOCOL_VERSION,
            batch: 10,
        }
    }
}

/// What the fake device sent, exactly.
#[derive(Debug, Default, Clone)]
pub struct Ledger {
    /// Sequence numbers sent intact, in order.
    pub intact: Vec<u32>,
    /// Sequence numbers sent corrupted.
    pub corrupted: Vec<u32>,
    /// Sequence numbers of intact samples sent while a test was active.
    pub in_test: Vec<u32>,
    /// Commands received (in order).
    pub commands: Vec<Command>,
}

/// Shared handles to a running fake device.
pub struct Device {
    /// Path of the pty slave to open with `serialport::new(path, baud)`.
    pub path: String,
    /// The ledger (complete once `done` is set).
    pub ledger: Arc<Mutex<Ledger>>,
    /// Samples sent so far (intact or not).
    pub sent: Arc<AtomicU32>,
    /// Raised when the device thread has finished its script.
    pub done: Arc<AtomicBool>,
    /// Raise to resume after `hold_after`.
    pub resume: Arc<AtomicBool>,
    /// Raise to make the device close the link now.
    pub hang_up: Arc<AtomicBool>,
    /// Raised while the device is holding (paused at `hold_after`) and the slave's input queue is empty.
    pub drained: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// The slave end kept open by the test so the pty stays valid; also used to
    /// see how many bytes are still waiting to be read by the recorder.
    _slave: Arc<Mutex<TTYPort>>,
}

impl Device {
    /// Wait for the device thread to finish.
    pub fn join(mut self) -> Ledger {
        if let Some(t) = self.thread.take() {
            t.join().expect("device thread panicked");
        }
        let l = self.ledger.lock().unwrap().clone();
        l
    }
}

pub fn hello(version: u16) -> Hello {
    Hello {
        protocol_version: version,
        schema_fingerprint: protocol::SCHEMA_FINGERPRINT,
        firmware_version: protocol::text("0.1.0-fake"),
        build_hash: protocol::text("deadbeef"),
        board: protocol::text("pty-fake"),
        device_serial: protocol::text("FAKE-0001"),
        calibration_id: 7,
        geometry_id: 3,
        sample_rate_hz: 1000,
    }
}

pub fn sample(seq: u32, test: bool) -> Sample {
    let x = seq as f32;
    Sample {
        seq,
        t_us: 1000 * u64::from(seq),
        bridge_counts: [seq as i32, -(seq as i32), 0x7f_ffff, -0x80_0000, 1, -1],
        encoder_counts: [(seq % 16384) as u16, 1, 2, 3, 4, 16383],
        load: [x * 0.5, -x, 3.25, 1000.0 + x, -2500.0, 12.5],
        displacement: [0.01 * x, -0.5, 1.0, 0.001 * x, -0.02, -0.5],
        status: Status(if test { Status::TEST_ACTIVE } else { 0 }),
    }
}

fn frame(msg: &DeviceMsg) -> Vec<u8> {
    let mut buf = [0u8; framing::MAX_FRAME_LEN];
    let n = framing::encode(msg, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// Change one byte of a frame (not the terminator) to another non-zero value,
/// so the frame boundaries stay put and exactly this frame is rejected.
pub fn corrupt(frame: &mut [u8]) {
    let i = frame.len() / 2;
    let b = frame[i] ^ 0x5a;
    frame[i] = if b == 0 { frame[i] ^ 0xa5 } else { b };
}

/// Start a fake device on a new pty.
pub fn start(script: Script) -> Device {
    let (mut master, slave) = TTYPort::pair().expect("openpty");
    let path = slave.name().expect("pty name");
    master.set_timeout(Duration::from_millis(5)).unwrap();
    let slave = Arc::new(Mutex::new(slave));
    let ledger = Arc::new(Mutex::new(Ledger::default()));
    let sent = Arc::new(AtomicU32::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let resume = Arc::new(AtomicBool::new(false));
    let hang_up = Arc::new(AtomicBool::new(false));
    let drained = Arc::new(AtomicBool::new(false));
    let (l2, s2, d2, r2, h2, dr2, sl2) = (
        ledger.clone(),
        sent.clone(),
        done.clone(),
        resume.clone(),
        hang_up.clone(),
        drained.clone(),
        slave.clone(),
    );
    let thread = std::thread::spawn(move || {
        run(&mut master, &script, &l2, &s2, &r2, &h2, &dr2, &sl2);
        // Let the recorder read everything before hanging up: a pty hangup
        // discards input not yet read.
        if script.disconnect_at_end {
            wait_drained(&sl2);
            drop(master);
        } else {
            // Stay silent and open until told to hang up.
            while !h2.load(Ordering::Relaxed) {
                let mut b = [0u8; 256];
                let _ = master.read(&mut b);
                std::thread::sleep(Duration::from_millis(5));
            }
            drop(master);
        }
        d2.store(true, Ordering::SeqCst);
    });
    Device {
        path,
        ledger,
        sent,
        done,
        resume,
        hang_up,
        drained,
        thread: Some(thread),
        _slave: slave,
    }
}

/// Wait until the slave's input queue is empty (the recorder has read it all).
pub fn wait_drained(slave: &Mutex<TTYPort>) {
    let t = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(20));
        let n = slave.lock().unwrap().bytes_to_read().unwrap_or(0);
        if n == 0 || t.elapsed() > Duration::from_secs(30) {
            std::thread::sleep(Duration::from_millis(50));
            return;
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run(
    master: &mut TTYPort,
    script: &Script,
    ledger: &Mutex<Ledger>,
    sent: &AtomicU32,
    resume: &AtomicBool,
    hang_up: &AtomicBool,
    drained: &AtomicBool,
    slave: &Mutex<TTYPort>,
) {
    let mut dec = Decoder::<HostMsg>::new();
    let mut streaming = false;
    let mut test: Option<(laxity_shared::units::TestKind, f32)> = None;
    let mut seq: u32 = 0;
    let mut buf = [0u8; 1024];
    let deadline = Instant::now() + Duration::from_secs(120);
    while seq < script.samples && Instant::now() < deadline {
        if hang_up.load(Ordering::Relaxed) {
            return;
        }
        // Commands from the host.
        let mut cmds = Vec::new();
        if let Ok(n) = master.read(&mut buf) {
            dec.feed(&buf[..n], |r| {
                if let Ok(m) = r {
                    cmds.push(m)
                }
            });
        }
        let mut out = Vec::new();
        for HostMsg { id, cmd } in cmds {
            ledger.lock().unwrap().commands.push(cmd);
            let t_us = 1000 * u64::from(seq);
            match cmd {
                Command::GetInfo => {
                    out.extend(frame(&DeviceMsg::Hello(hello(script.protocol_version))))
                }
                Command::StartStream { .. } => {
                    streaming = true;
                    out.extend(frame(&DeviceMsg::Ack { id }));
                }
                Command::StopStream => {
                    streaming = false;
                    out.extend(frame(&DeviceMsg::Ack { id }));
                }
                Command::Tare => {
                    out.extend(frame(&DeviceMsg::Ack { id }));
                    out.extend(frame(&DeviceMsg::Event(TimedEvent {
                        seq,
                        t_us,
                        event: Event::TareDone { samples: 100 },
                    })));
                }
                Command::StartTest { kind, flexion_deg } => {
                    test = Some((kind, flexion_deg));
                    out.extend(frame(&DeviceMsg::Ack { id }));
                    out.extend(frame(&DeviceMsg::Event(TimedEvent {
                        seq,
                        t_us,
                        event: Event::TestStarted { kind, flexion_deg },
                    })));
                }
                Command::StopTest => {
                    if let Some((kind, flexion_deg)) = test.take() {
                        out.extend(frame(&DeviceMsg::Ack { id }));
                        out.extend(frame(&DeviceMsg::Event(TimedEvent {
                            seq,
                            t_us,
                            event: Event::TestEnded { kind, flexion_deg },
                        })));
                    }
                }
                _ => out.extend(frame(&DeviceMsg::Ack { id })),
            }
        }
        if streaming {
            for _ in 0..script.batch {
                if seq >= script.samples {
                    break;
                }
                let s = seq;
                seq += 1;
                if script.drop.contains(&s) {
                    continue;
                }
                let mut f = frame(&DeviceMsg::Sample(sample(s, test.is_some())));
                let mut l = ledger.lock().unwrap();
                if script.corrupt.contains(&s) {
                    corrupt(&mut f);
                    l.corrupted.push(s);
                } else {
                    l.intact.push(s);
                    if test.is_some() {
                        l.in_test.push(s);
                    }
                }
                drop(l);
                out.extend(f);
                sent.fetch_add(1, Ordering::SeqCst);
                let pause = script
                    .stall_after
                    .filter(|(at, _)| *at == s)
                    .map(|(_, d)| d);
                let hold = script.hold_after == Some(s);
                if pause.is_some() || hold {
                    master.write_all(&out).unwrap();
                    out.clear();
                    if let Some(d) = pause {
                        std::thread::sleep(d);
                    }
                    if hold {
                        wait_drained(slave);
                        drained.store(true, Ordering::SeqCst);
                        while !resume.load(Ordering::Relaxed) && !hang_up.load(Ordering::Relaxed) {
                            // Log commands while holding (not answered).
                            if let Ok(n) = master.read(&mut buf) {
                                dec.feed(&buf[..n], |r| {
                                    if let Ok(m) = r {
                                        ledger.lock().unwrap().commands.push(m.cmd)
                                    }
                                });
                            }
                            std::thread::sleep(Duration::from_millis(5));
                        }
                    }
                }
            }
        }
        if !out.is_empty() && master.write_all(&out).is_err() {
            return;
        }
        if streaming {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}
