//! Long-running fuzz target for the streaming decoder (not run in CI):
//! `cargo install cargo-fuzz && cd shared/fuzz && cargo +nightly fuzz run decoder`.
//! The first byte chooses chunk sizes so that chunk boundaries are fuzzed too.
#![no_main]

use laxity_shared::framing::Decoder;
use laxity_shared::protocol::{DeviceMsg, HostMsg};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&step, rest)) = data.split_first() else {
        return;
    };
    let step = usize::from(step).max(1);
    let mut d = Decoder::<DeviceMsg>::new();
    let mut h = Decoder::<HostMsg>::new();
    let mut frames = 0u64;
    for chunk in rest.chunks(step) {
        d.feed(chunk, |_| frames += 1);
        h.feed(chunk, |_| {});
    }
    d.finish();
    let s = d.stats();
    assert_eq!(s.bytes, rest.len() as u64);
    assert!(s.ok + s.crc_errors + s.decode_errors + s.oversize == frames);
});
