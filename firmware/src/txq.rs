//! Bounded transmit queue of encoded frames with an explicit drop policy.
//!
//! Frames are encoded when they are produced and stored as bytes in a ring
//! (`heapless::Deque`), so the sampler never waits for the link. Policy:
//!
//! * a frame is stored whole or not at all (the link never sees half a frame
//!   from the queue's side; a partial write by the link leaves the rest queued);
//! * **samples** may fill the ring only up to `CAP − RESERVE` bytes; when they
//!   do not fit they are dropped and counted;
//! * **control frames** (Hello, Ack/Nak, events) may use the whole ring, so the
//!   answer to a command and a safety event still go out when samples are being
//!   dropped; if even they do not fit, they are dropped and counted too;
//! * the count is reported to the host as an `Event::FramesDropped` as soon as
//!   it fits (see `App`), and the sequence numbers of dropped samples show as gaps.

use heapless::Deque;
use laxity_shared::framing::{encode, MAX_FRAME_LEN};
use laxity_shared::protocol::DeviceMsg;

use crate::traits::ByteLink;

/// Bytes of the transmit ring.
pub const TX_QUEUE_BYTES: usize = 2048;
/// Bytes of the ring that only control frames may use.
pub const TX_RESERVE_BYTES: usize = 512;

/// Frame class, for the drop policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// A sample: dropped first.
    Sample,
    /// Hello, Ack/Nak or an event: may use the reserve.
    Control,
}

/// The transmit queue.
pub struct TxQueue {
    ring: Deque<u8, TX_QUEUE_BYTES>,
    dropped: u32,
    dropped_total: u64,
}

impl Default for TxQueue {
    fn default() -> Self {
        Self::new()
    }
}

impl TxQueue {
    /// An empty queue.
    pub const fn new() -> Self {
        Self {
            ring: Deque::new(),
            dropped: 0,
            dropped_total: 0,
        }
    }

    /// Encode `msg` and queue it if the policy allows; returns whether it was queued.
    pub fn push(&mut self, msg: &DeviceMsg, class: Class) -> bool {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = match encode(msg, &mut buf) {
            Ok(n) => n,
            Err(_) => {
                // Cannot happen: every message fits MAX_FRAME_LEN (compile-time check
                // in framing). Count it rather than panic.
                self.count_drop();
                return false;
            }
        };
        let limit = match class {
            Class::Sample => TX_QUEUE_BYTES - TX_RESERVE_BYTES,
            Class::Control => TX_QUEUE_BYTES,
        };
        if self.ring.len() + n > limit {
            self.count_drop();
            return false;
        }
        for &b in &buf[..n] {
            // Cannot fail: checked above.
            let _ = self.ring.push_back(b);
        }
        true
    }

    fn count_drop(&mut self) {
        self.dropped = self.dropped.saturating_add(1);
        self.dropped_total += 1;
    }

    /// Frames dropped since the last [`TxQueue::take_dropped`].
    pub fn dropped(&self) -> u32 {
        self.dropped
    }

    /// Frames dropped since power-up.
    pub fn dropped_total(&self) -> u64 {
        self.dropped_total
    }

    /// Read and reset the drop count (after reporting it).
    pub fn take_dropped(&mut self) -> u32 {
        core::mem::take(&mut self.dropped)
    }

    /// Put back a count that could not be reported.
    pub fn restore_dropped(&mut self, n: u32) {
        self.dropped = self.dropped.saturating_add(n);
    }

    /// Whether a sample of the largest size would be queued now.
    pub fn has_sample_room(&self) -> bool {
        self.ring.len() + MAX_FRAME_LEN <= TX_QUEUE_BYTES - TX_RESERVE_BYTES
    }

    /// Queued bytes.
    pub fn len(&self) -> usize {
        self.ring.len()
    }

    /// Whether nothing is queued.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Write as much as the link accepts now; returns the bytes written.
    pub fn flush(&mut self, link: &mut impl ByteLink) -> usize {
        let mut total = 0;
        loop {
            let (a, _) = self.ring.as_slices();
            if a.is_empty() {
                break;
            }
            let want = a.len();
            let n = link.write(a).min(want);
            for _ in 0..n {
                self.ring.pop_front();
            }
            total += n;
            if n < want {
                break;
            }
        }
        total
    }
}
