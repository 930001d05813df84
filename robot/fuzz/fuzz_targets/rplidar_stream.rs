//! The RPLidar decoders on arbitrary bytes: the capsule streams (dense and legacy express) fed
//! in arbitrary chunks, and the descriptor, node and answer decoders on every offset. None
//! panics, and every measurement a stream returns has a bearing in [0, 360).
#![no_main]

use libfuzzer_sys::fuzz_target;

#[path = "../../src/rplidar.rs"]
#[allow(dead_code)]
mod protocol;

fuzz_target!(|data: &[u8]| {
    let Some((&split, rest)) = data.split_first() else { return };
    for kind in [protocol::CapsuleKind::Dense, protocol::CapsuleKind::Express] {
        let mut stream = protocol::CapsuleStream::of(kind);
        for piece in rest.chunks(usize::from(split).max(1)) {
            for m in stream.push(piece) {
                assert!((0.0..360.0).contains(&m.angle_deg), "{m:?}");
                assert!(m.distance_mm >= 0.0);
            }
        }
    }
    for at in 0..rest.len().min(64) {
        let tail = &rest[at..];
        let _ = protocol::Descriptor::decode(tail);
        let _ = protocol::decode_node(tail);
        let _ = protocol::DeviceInfo::decode(tail);
        let _ = protocol::Health::decode(tail);
        let _ = protocol::SampleRate::decode(tail);
        let _ = protocol::DenseCapsule::decode(tail);
        let _ = protocol::ExpressCapsule::decode(tail);
        let _ = protocol::conf_data(0x7F, tail).map(protocol::conf_name);
    }
});
