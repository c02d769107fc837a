//! Acquisition over a serial link: handshake, streaming into a session file,
//! operator commands, live statistics, and clean stops on Ctrl-C, end of
//! duration, stall or disconnect.
//!
//! [`record`] is generic over any `Read + Write` link set to a short read
//! timeout (a `serialport` port in practice, a pseudo-terminal in the tests). It
//! never stops writing the session because of bad data: every received byte goes
//! to the file as received, and the counts of corrupt frames and lost samples are
//! kept live and exactly (`laxity_shared::framing`).

use crate::error::{Error, Result};
use crate::session::{DeviceInfo, SessionHeader, SessionWriter};
use laxity_shared::framing::{self, DecodeStats, Decoder, SeqTracker};
use laxity_shared::protocol::{
    check_hello, Command, DeviceMsg, Event, Hello, HostMsg, NakReason, Sample, TimedEvent,
};
use laxity_shared::units::TestKind;
use std::collections::{HashMap, VecDeque};
use std::io::{ErrorKind, Read, Write};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Receiver;
use std::time::{Duration, Instant};

/// No data for this long is shown and noted in the session as a stall.
pub const STALL_NOTE_AFTER: Duration = Duration::from_millis(500);

/// Bytes kept while waiting for the device's `Hello` (bounds memory on a noisy link).
const MAX_HANDSHAKE_BYTES: usize = 1024 * 1024;

/// Options of one recording.
#[derive(Debug, Clone)]
pub struct RecordOptions {
    /// Port name, for messages and the header's `source`.
    pub port_name: String,
    /// Session file to create (must not exist).
    pub out: PathBuf,
    /// Requested sample rate (Hz).
    pub rate_hz: u32,
    /// Header template: subject pseudonym, side, condition and notes filled in;
    /// device, sample rate and source are filled from the handshake.
    pub header: SessionHeader,
    /// Stop after this long (non-interactive use); `None` = until told.
    pub duration: Option<Duration>,
    /// Give up when no byte arrived for this long.
    pub stall_timeout: Duration,
    /// Give up when no `Hello` (or no answer to `StartStream`) arrived within this long.
    pub handshake_timeout: Duration,
}

/// An operator command for the device.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Zero the load cell.
    Tare,
    /// Start a labelled test at a flexion angle (deg, positive in flexion).
    StartTest(TestKind, f32),
    /// Stop the active test.
    StopTest,
    /// Stop recording.
    Quit,
}

impl Control {
    /// Parse a typed command: `tare`, `start <TEST> <FLEXION_DEG>`, `stop`, `quit`
    /// (or `t`, `s`, `x`, `q`). Returns a one-line hint on bad input.
    pub fn parse(line: &str) -> std::result::Result<Control, String> {
        let mut w = line.split_whitespace();
        let cmd = w.next().unwrap_or("");
        let hint =
            "commands: tare | start <TEST> <FLEXION_DEG> (e.g. `start AP+ 30`) | stop | quit";
        match cmd.to_ascii_lowercase().as_str() {
            "tare" | "t" => Ok(Control::Tare),
            "stop" | "x" => Ok(Control::StopTest),
            "quit" | "q" | "exit" => Ok(Control::Quit),
            "start" | "s" => {
                let label = w.next().ok_or_else(|| hint.to_string())?;
                let kind = TestKind::parse(label)
                    .ok_or_else(|| format!("unknown test `{label}`; {hint}"))?;
                let flex = w
                    .next()
                    .ok_or_else(|| format!("missing flexion angle; {hint}"))?;
                let flex: f32 = flex
                    .parse()
                    .ok()
                    .filter(|f: &f32| f.is_finite() && (-30.0..=180.0).contains(f))
                    .ok_or_else(|| format!("bad flexion angle `{flex}` (deg, -30..180)"))?;
                Ok(Control::StartTest(kind, flex))
            }
            _ => Err(hint.to_string()),
        }
    }
}

/// Why a recording ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// The operator asked (Ctrl-C, `quit`).
    User,
    /// The requested duration elapsed.
    Duration,
    /// The link failed or closed (the text says how).
    Disconnected(String),
    /// No byte arrived for the stall timeout.
    Stalled(Duration),
    /// The device refused to stream (the text says why).
    Refused(String),
}

impl StopReason {
    /// Whether the recording ended as asked (not by a failure).
    pub fn is_clean(&self) -> bool {
        matches!(self, StopReason::User | StopReason::Duration)
    }

    /// A one-line description.
    pub fn describe(&self, port: &str) -> String {
        match self {
            StopReason::User => "stopped by the operator".into(),
            StopReason::Duration => "requested duration reached".into(),
            StopReason::Disconnected(why) => format!("device disconnected ({port}: {why})"),
            StopReason::Stalled(d) => format!(
                "no data from {port} for {:.1} s: device stalled",
                d.as_secs_f64()
            ),
            StopReason::Refused(why) => format!("device refused to stream: {why}"),
        }
    }
}

/// Live statistics of a recording, updated with every received byte.
#[derive(Debug, Clone, Default)]
pub struct LiveState {
    /// Host time since streaming started.
    pub elapsed: Duration,
    /// Sample rate over the last second, from device time stamps (Hz).
    pub rate_hz: f64,
    /// Frame counts (ok, CRC, undecodable, oversize, truncated, bytes).
    pub frames: DecodeStats,
    /// Sample sequence accounting (received, lost, gaps, restarts).
    pub seq: SeqTracker,
    /// The latest sample.
    pub last_sample: Option<Sample>,
    /// The active test, its flexion (deg) and samples so far.
    pub active_test: Option<(TestKind, f32, u64)>,
    /// Limit events seen.
    pub limit_events: u64,
    /// Sensor faults seen.
    pub faults: u64,
    /// The latest events, newest last, as display text.
    pub recent: VecDeque<String>,
    /// Whether the link is currently silent for more than [`STALL_NOTE_AFTER`].
    pub stalled: bool,
    /// Stalls noted so far.
    pub stalls: u64,
    /// Session bytes written so far.
    pub session_bytes: u64,
}

impl LiveState {
    fn push_recent(&mut self, s: String) {
        if self.recent.len() == 4 {
            self.recent.pop_front();
        }
        self.recent.push_back(s);
    }
}

/// The result of a recording.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The session file written.
    pub path: PathBuf,
    /// Why it ended.
    pub reason: StopReason,
    /// Final statistics.
    pub state: LiveState,
    /// The device's identity.
    pub device: DeviceInfo,
}

/// Frame a host command.
fn frame_cmd(id: u16, cmd: Command) -> Vec<u8> {
    let mut buf = [0u8; framing::MAX_FRAME_LEN];
    let n = framing::encode(&HostMsg { id, cmd }, &mut buf).unwrap_or(0);
    buf[..n].to_vec()
}

/// A read outcome, normalised across platforms.
enum ReadResult {
    Data(usize),
    Nothing,
    Closed(String),
}

fn read_link<L: Read>(link: &mut L, buf: &mut [u8]) -> ReadResult {
    match link.read(buf) {
        Ok(0) => ReadResult::Closed("end of stream".into()),
        Ok(n) => ReadResult::Data(n),
        Err(e)
            if matches!(
                e.kind(),
                ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
            ) =>
        {
            ReadResult::Nothing
        }
        Err(e) => ReadResult::Closed(e.to_string()),
    }
}

fn write_link<L: Write>(link: &mut L, bytes: &[u8]) -> std::result::Result<(), String> {
    link.write_all(bytes)
        .and_then(|_| link.flush())
        .map_err(|e| e.to_string())
}

/// Ask for a `Hello` and wait for it; returns it with every byte received so
/// far (to be stored in the session) and the bytes sent.
pub fn handshake<L: Read + Write>(
    link: &mut L,
    port_name: &str,
    timeout: Duration,
) -> Result<(Hello, Vec<u8>, Vec<u8>)> {
    let t0 = Instant::now();
    let mut rx = Vec::new();
    let mut tx = Vec::new();
    let mut decoder = Decoder::<DeviceMsg>::new();
    let mut buf = [0u8; 4096];
    let mut last_ask: Option<Instant> = None;
    loop {
        if last_ask.is_none_or(|t| t.elapsed() >= Duration::from_millis(500)) {
            let f = frame_cmd(0, Command::GetInfo);
            write_link(link, &f)
                .map_err(|e| Error::new(format!("{port_name}: cannot write: {e}")))?;
            tx.extend_from_slice(&f);
            last_ask = Some(Instant::now());
        }
        match read_link(link, &mut buf) {
            ReadResult::Data(n) => {
                if rx.len() + n > MAX_HANDSHAKE_BYTES {
                    return Err(Error::new(format!(
                        "{port_name}: {MAX_HANDSHAKE_BYTES} bytes received without a Hello: not a laxity device?"
                    )));
                }
                rx.extend_from_slice(&buf[..n]);
                let mut hello = None;
                decoder.feed(&buf[..n], |r| {
                    if let Ok(DeviceMsg::Hello(h)) = r {
                        hello = Some(h);
                    }
                });
                if let Some(h) = hello {
                    check_hello(&h).map_err(|m| Error::new(format!("{port_name}: {m}")))?;
                    return Ok((h, rx, tx));
                }
            }
            ReadResult::Nothing => {}
            ReadResult::Closed(why) => {
                return Err(Error::new(format!(
                    "{port_name}: link closed during the handshake ({why})"
                )))
            }
        }
        if t0.elapsed() >= timeout {
            return Err(Error::new(format!(
                "{port_name}: no Hello from the device within {:.1} s ({} bytes received, {} frames rejected): check the port, the baud rate and the firmware",
                timeout.as_secs_f64(),
                rx.len(),
                decoder.stats().rejected()
            )));
        }
    }
}

/// Record a session from `link`.
///
/// `controls` carries operator commands; `stop` is raised by a signal handler;
/// `view` is called about five times a second with the live state. The session
/// file is closed cleanly whatever the reason (the reason is stored as its last
/// note); the returned [`Outcome`] says why it ended.
pub fn record<L: Read + Write>(
    link: &mut L,
    opts: &RecordOptions,
    controls: &Receiver<Control>,
    stop: &AtomicBool,
    view: &mut dyn FnMut(&LiveState),
) -> Result<Outcome> {
    let (hello, rx0, tx0) = handshake(link, &opts.port_name, opts.handshake_timeout)?;
    let device = DeviceInfo::from_hello(&hello);
    let mut header = opts.header.clone();
    header.device = Some(device.clone());
    header.sample_rate_hz = f64::from(opts.rate_hz);
    header.source = format!("serial port {}", opts.port_name);
    let mut w = SessionWriter::create(&opts.out, &header)?;
    w.append_tx(&tx0)?;

    let mut rec = Rec {
        state: LiveState::default(),
        decoder: Decoder::new(),
        pending: HashMap::new(),
        next_id: 1,
        rate_window: None,
        refused: None,
    };
    // The handshake bytes (with the Hello) go into the session first. The
    // decoder that found the Hello is discarded: counting starts here.
    rec.ingest(&rx0, &mut w)?;

    let t_start = Instant::now();
    rec.send(
        link,
        &mut w,
        Command::StartStream {
            rate_hz: opts.rate_hz,
        },
    )
    .map_err(|e| Error::new(format!("{}: cannot write: {e}", opts.port_name)))?;
    let mut buf = vec![0u8; 16 * 1024];
    let mut last_data = Instant::now();
    let mut last_view = Instant::now();
    let mut stall_noted = false;
    let reason = loop {
        if stop.load(Ordering::Relaxed) {
            break StopReason::User;
        }
        if opts.duration.is_some_and(|d| t_start.elapsed() >= d) {
            break StopReason::Duration;
        }
        if let Some(why) = rec.refused.take() {
            break StopReason::Refused(why);
        }
        let mut quit = false;
        while let Ok(c) = controls.try_recv() {
            let cmd = match c {
                Control::Quit => {
                    quit = true;
                    break;
                }
                Control::Tare => Command::Tare,
                Control::StartTest(kind, flexion_deg) => Command::StartTest { kind, flexion_deg },
                Control::StopTest => Command::StopTest,
            };
            // A write failure shows up as a closed link on the next read.
            if rec.send(link, &mut w, cmd).is_err() {
                break;
            }
        }
        if quit {
            break StopReason::User;
        }
        match read_link(link, &mut buf) {
            ReadResult::Data(n) => {
                if stall_noted {
                    let gap = last_data.elapsed();
                    w.note(
                        "stall",
                        &format!("no data for {:.3} s, then resumed", gap.as_secs_f64()),
                    )?;
                    rec.state
                        .push_recent(format!("link stalled {:.1} s", gap.as_secs_f64()));
                    stall_noted = false;
                }
                last_data = Instant::now();
                rec.state.stalled = false;
                rec.ingest(&buf[..n], &mut w)?;
            }
            ReadResult::Nothing => {}
            ReadResult::Closed(why) => break StopReason::Disconnected(why),
        }
        let silent = last_data.elapsed();
        if silent >= STALL_NOTE_AFTER && !stall_noted {
            stall_noted = true;
            rec.state.stalled = true;
            rec.state.stalls += 1;
        }
        if silent >= opts.stall_timeout {
            break StopReason::Stalled(silent);
        }
        w.tick()?;
        if last_view.elapsed() >= Duration::from_millis(200) {
            rec.state.elapsed = t_start.elapsed();
            rec.state.session_bytes = w.bytes_written();
            view(&rec.state);
            last_view = Instant::now();
        }
    };

    // Stop the stream and keep what is still in flight (unless the link is gone).
    if !matches!(reason, StopReason::Disconnected(_))
        && rec.send(link, &mut w, Command::StopStream).is_ok()
    {
        let t = Instant::now();
        while t.elapsed() < Duration::from_millis(200) {
            match read_link(link, &mut buf) {
                ReadResult::Data(n) => rec.ingest(&buf[..n], &mut w)?,
                ReadResult::Nothing => {}
                ReadResult::Closed(_) => break,
            }
        }
    }
    let text = reason.describe(&opts.port_name);
    if !reason.is_clean() {
        let kind = match reason {
            StopReason::Disconnected(_) => "disconnect",
            StopReason::Stalled(_) => "stall",
            _ => "refused",
        };
        w.note(kind, &text)?;
    }
    rec.state.elapsed = t_start.elapsed();
    let path = w.finish(&text)?;
    if let Ok(m) = std::fs::metadata(&path) {
        rec.state.session_bytes = m.len();
    }
    view(&rec.state);
    Ok(Outcome {
        path,
        reason,
        state: rec.state,
        device,
    })
}

/// Mutable recording state shared by the loop and the helpers.
struct Rec {
    state: LiveState,
    decoder: Decoder<DeviceMsg>,
    pending: HashMap<u16, Command>,
    next_id: u16,
    /// Host instant, device time (µs) and sample count at the start of the rate window.
    rate_window: Option<(Instant, u64, u64)>,
    refused: Option<String>,
}

impl Rec {
    fn send<L: Write>(
        &mut self,
        link: &mut L,
        w: &mut SessionWriter,
        cmd: Command,
    ) -> std::result::Result<(), String> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1).max(1);
        let f = frame_cmd(id, cmd);
        write_link(link, &f)?;
        w.append_tx(&f).map_err(|e| e.to_string())?;
        self.pending.insert(id, cmd);
        Ok(())
    }

    fn ingest(&mut self, bytes: &[u8], w: &mut SessionWriter) -> Result<()> {
        w.append_rx(bytes)?;
        let mut msgs = Vec::new();
        self.decoder.feed(bytes, |r| {
            if let Ok(m) = r {
                msgs.push(m);
            }
        });
        self.state.frames = *self.decoder.stats();
        for m in msgs {
            self.on_msg(m);
        }
        Ok(())
    }

    fn on_msg(&mut self, m: DeviceMsg) {
        match m {
            DeviceMsg::Sample(s) => {
                self.state.seq.observe(s.seq);
                if let Some((_, _, n)) = &mut self.state.active_test {
                    *n += 1;
                }
                let now = Instant::now();
                match self.rate_window {
                    None => self.rate_window = Some((now, s.t_us, self.state.seq.received)),
                    Some((t, us, n)) if now.duration_since(t) >= Duration::from_secs(1) => {
                        let dt = s.t_us.saturating_sub(us) as f64 * 1e-6;
                        if dt > 0.0 {
                            self.state.rate_hz = (self.state.seq.received - n) as f64 / dt;
                        }
                        self.rate_window = Some((now, s.t_us, self.state.seq.received));
                    }
                    Some(_) => {}
                }
                self.state.last_sample = Some(s);
            }
            DeviceMsg::Event(e) => self.on_event(e),
            DeviceMsg::Ack { id } => {
                if let Some(cmd) = self.pending.remove(&id) {
                    if !matches!(cmd, Command::StartStream { .. } | Command::StopStream) {
                        self.state.push_recent(format!("ok: {}", cmd_name(&cmd)));
                    }
                }
            }
            DeviceMsg::Nak { id, reason } => {
                let cmd = self.pending.remove(&id);
                let text = format!(
                    "refused: {} ({})",
                    cmd.as_ref().map_or("unknown command".into(), cmd_name),
                    nak_text(reason)
                );
                if matches!(cmd, Some(Command::StartStream { .. })) {
                    self.refused = Some(text.clone());
                }
                self.state.push_recent(text);
            }
            DeviceMsg::Hello(_) => {}
        }
    }

    fn on_event(&mut self, e: TimedEvent) {
        let text = event_text(&e.event);
        match e.event {
            Event::TestStarted { kind, flexion_deg } => {
                self.state.active_test = Some((kind, flexion_deg, 0));
            }
            Event::TestEnded { .. } => self.state.active_test = None,
            Event::LimitExceeded { .. } => self.state.limit_events += 1,
            Event::SensorFault { .. } => self.state.faults += 1,
            _ => {}
        }
        self.state.push_recent(text);
    }
}

fn cmd_name(c: &Command) -> String {
    match c {
        Command::GetInfo => "get info".into(),
        Command::Tare => "tare".into(),
        Command::StartStream { rate_hz } => format!("start stream at {rate_hz} Hz"),
        Command::StopStream => "stop stream".into(),
        Command::StartTest { kind, flexion_deg } => {
            format!("start test {kind} at {flexion_deg:.1} deg")
        }
        Command::StopTest => "stop test".into(),
        Command::SetSoftLimits(_) => "set soft limits".into(),
        Command::SetCalibration(_) => "set calibration".into(),
    }
}

/// Display text of a refusal reason.
pub fn nak_text(r: NakReason) -> String {
    match r {
        NakReason::AboveHardCap(a) => format!("limit above the hard cap on {a}"),
        NakReason::InvalidValue => "invalid value".into(),
        NakReason::RateUnsupported => "sample rate not supported".into(),
        NakReason::TestAlreadyActive => "a test is already active".into(),
        NakReason::NoTestActive => "no test is active".into(),
        NakReason::WrongStreamState => "wrong stream state".into(),
        NakReason::BadCalibration => "bad calibration".into(),
        NakReason::Faulted => "device in fault state".into(),
    }
}

/// Display text of an event, in display units (N, N·m, deg, mm).
pub fn event_text(e: &Event) -> String {
    match *e {
        Event::TestStarted { kind, flexion_deg } => {
            format!("test {kind} started at {flexion_deg:.1} deg flexion")
        }
        Event::TestEnded { kind, flexion_deg } => {
            format!("test {kind} at {flexion_deg:.1} deg ended")
        }
        Event::TargetReached { axis, value } => {
            // The value is a displacement target for position-control tests.
            format!(
                "target reached on {axis}: {:.2} {}",
                axis.display_displacement(f64::from(value)),
                axis.display_displacement_unit()
            )
        }
        Event::LimitExceeded {
            axis,
            value,
            limit,
            hard,
        } => format!(
            "{} LIMIT on {axis}: {:.2} {u} beyond {:.2} {u}",
            if hard { "HARD" } else { "soft" },
            axis.display_load(f64::from(value)),
            axis.display_load(f64::from(limit)),
            u = axis.display_load_unit()
        ),
        Event::SensorFault { sensor, kind } => format!("FAULT {sensor:?}: {kind:?}"),
        Event::TareDone { samples } => format!("tare done ({samples} samples)"),
        Event::FramesDropped { count } => format!("device dropped {count} frames"),
    }
}
