//! Fuzzes every decoder with arbitrary bytes: the swarm and sim families, and key + payload
//! through `decode_on_key`. No input may panic; whatever decodes must encode again and decode
//! to the same message (the encoder accepts all the decoder accepts).
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarm_protocols::{decode_on_key, Received, SimMessage, SwarmMessage, SwarmName};

fuzz_target!(|data: &[u8]| {
    if let Ok(message) = SwarmMessage::decode(data) {
        let bytes = message.encode().expect("a decoded message re-encodes");
        assert_eq!(SwarmMessage::decode(&bytes).expect("and decodes again"), message);
    }
    if let Ok(message) = SimMessage::decode(data) {
        let bytes = message.encode().expect("a decoded message re-encodes");
        assert_eq!(SimMessage::decode(&bytes).expect("and decodes again"), message);
    }
    // First line: the key; the rest: the payload.
    if let Some(split) = data.iter().position(|&b| b == b'\n') {
        let swarm = SwarmName::new("lab").expect("valid");
        if let Ok(key) = std::str::from_utf8(&data[..split]) {
            if let Ok((topic, received)) = decode_on_key(&swarm, key, &data[split + 1..]) {
                assert_eq!(topic.key(&swarm), key, "keys are canonical");
                match received {
                    Received::Swarm(m) => assert!(m.encode().is_ok()),
                    Received::Sim(m) => assert!(m.encode().is_ok()),
                }
            }
        }
    }
});
