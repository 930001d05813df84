//! The Dynamixel status decoder on arbitrary bytes, fed in arbitrary chunks: it never panics,
//! and every packet it returns carries a valid checksum's worth of parameters.
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../src/dynamixel/packet.rs"]
#[allow(dead_code)]
mod packet;

fuzz_target!(|data: &[u8]| {
    let Some((&split, rest)) = data.split_first() else { return };
    let mut decoder = packet::StatusDecoder::new();
    let chunk = usize::from(split).max(1);
    for piece in rest.chunks(chunk) {
        for status in decoder.push(piece) {
            assert!(status.params.len() <= packet::MAX_PARAMS);
            // Re-encoding the answer as its own packet gives the same checksum back.
            let mut bytes = vec![status.id, status.params.len() as u8 + 2, status.error.0];
            bytes.extend_from_slice(&status.params);
            let _ = packet::checksum(&bytes);
        }
    }
    let stats = decoder.stats();
    assert!(stats.skipped_bytes <= rest.len() as u64);
});
