//! End-to-end test of the emulated instrument: build `boards/mps2-an386`, boot it
//! in `qemu-system-arm -M mps2-an386`, connect its UART0 to a TCP socket this
//! test listens on, decode the stream with the host's decoder, send the host
//! script (tare, start test, stop test) and check the session
//! (`common::check`): hello, zero bad frames, no sequence gaps, commands
//! acknowledged and visible in the stream, the scripted limit breach and its
//! event, loads following the script and `X = X0 + C F`.
//!
//! QEMU 7.2 drops guest output written before a host opens a pty, so the UART
//! is a socket *client* (`server=off`) of a listener that exists before QEMU
//! starts: nothing the guest writes can be lost. Every run is guarded by a
//! timeout, and QEMU is killed when the guard drops.

mod common;

use std::io::{ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Longest a whole emulated session may take (the script lasts ~5 s of device time).
const RUN_TIMEOUT: Duration = Duration::from_secs(120);
const BOARD: &str = "mps2-an386";
/// Fewest samples a session must stream: the script lasts 4.8 s at 250 Hz
/// (≈1200 samples); QEMU merges ticks when the host machine is loaded, so
/// only a third of them are required.
const MIN_SAMPLES: usize = 400;

fn board_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("boards")
        .join(BOARD)
}

/// Build the board image (release, locked) and return the ELF path.
fn build_board() -> PathBuf {
    let dir = board_dir();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(&cargo)
        .args(["build", "--release", "--locked"])
        .current_dir(&dir)
        // The outer `cargo test` must not leak its own target settings.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("CARGO_BUILD_TARGET")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {cargo} in {}: {e}", dir.display()));
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let hint = if err.contains("thumbv7em-none-eabihf")
            && err.contains("target may not be installed")
        {
            "the thumbv7em-none-eabihf target is missing: run `rustup target add thumbv7em-none-eabihf` (or .ci/setup)"
        } else {
            "building the emulated board failed"
        };
        panic!("{hint} ({}):\n{err}", dir.display());
    }
    dir.join("target/thumbv7em-none-eabihf/release/laxity-board-mps2-an386")
}

fn require_qemu() {
    match Command::new("qemu-system-arm").arg("--version").output() {
        Ok(o) if o.status.success() => {}
        _ => panic!(
            "qemu-system-arm not found: install the Debian package qemu-system-arm (.ci/setup does)"
        ),
    }
}

/// Kills QEMU when dropped (test failure, panic or timeout).
struct Qemu(Option<Child>);

impl Qemu {
    fn wait_output(mut self, deadline: Instant) -> Option<Output> {
        let mut child = self.0.take()?;
        loop {
            match child.try_wait() {
                Ok(Some(_)) => return child.wait_with_output().ok(),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(20))
                }
                _ => {
                    let _ = child.kill();
                    let _ = child.wait();
                    return None;
                }
            }
        }
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn_qemu(elf: &Path, port: u16, extra: &[&str]) -> Qemu {
    let child = Command::new("qemu-system-arm")
        .args(["-M", "mps2-an386", "-nographic", "-monitor", "none"])
        .args(["-semihosting-config", "enable=on,target=native"])
        .args([
            "-chardev",
            &format!("socket,id=s0,host=127.0.0.1,port={port},server=off"),
            "-serial",
            "chardev:s0",
        ])
        .args(extra)
        .arg("-kernel")
        .arg(elf)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start qemu-system-arm");
    Qemu(Some(child))
}

fn accept(listener: &TcpListener, qemu: &mut Qemu, deadline: Instant) -> TcpStream {
    listener.set_nonblocking(true).unwrap();
    loop {
        match listener.accept() {
            Ok((s, _)) => {
                s.set_nonblocking(false).unwrap();
                return s;
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if let Some(Ok(Some(st))) = qemu.0.as_mut().map(|c| c.try_wait()) {
                    panic!("QEMU exited ({st}) before connecting its UART");
                }
                assert!(
                    Instant::now() < deadline,
                    "QEMU did not connect its UART in time"
                );
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(e) => panic!("accept: {e}"),
        }
    }
}

#[test]
fn emulated_board_streams_a_checked_session() {
    require_qemu();
    let elf = build_board();
    let listener = TcpListener::bind("127.0.0.1:0").expect("listen on localhost");
    let port = listener.local_addr().unwrap().port();
    let deadline = Instant::now() + RUN_TIMEOUT;
    let mut qemu = spawn_qemu(&elf, port, &[]);
    let mut stream = accept(&listener, &mut qemu, deadline);
    stream
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();

    let mut session = common::Session::default();
    let mut buf = [0u8; 4096];
    loop {
        assert!(
            Instant::now() < deadline,
            "session did not end within {RUN_TIMEOUT:?} ({} samples so far)",
            session.samples.len()
        );
        match stream.read(&mut buf) {
            Ok(0) => break, // QEMU exited: the guest ended the session.
            Ok(n) => {
                let cmds = session.feed(&buf[..n]);
                if !cmds.is_empty() {
                    stream.write_all(&cmds).expect("send commands to the UART");
                }
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) if e.kind() == ErrorKind::ConnectionReset => break,
            Err(e) => panic!("UART socket: {e}"),
        }
    }
    session.finish();
    let out = qemu
        .wait_output(deadline)
        .expect("QEMU did not exit after the session");
    let summary = String::from_utf8_lossy(&out.stdout);
    eprintln!("{summary}");
    assert!(
        out.status.success(),
        "the board exited with {} (summary: {summary}, stderr: {})",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(session.all_sent(), "the host script did not run to its end");
    let report = common::check(&session, BOARD, MIN_SAMPLES).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("qemu e2e: {report:?}");
}
