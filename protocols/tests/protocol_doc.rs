//! docs/protocol.md cannot drift from the code: every JSON example in it decodes on the key
//! written above it, every message kind has an example, and every documented key parses.

use swarm_protocols::{decode_on_key, Received, SimMessage, SwarmMessage, SwarmName};

/// (key, JSON) for every ```json block, the key taken from the nearest `Key: `…`` line above.
fn documented_examples() -> Vec<(String, String)> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/protocol.md");
    let text = std::fs::read_to_string(path).expect("docs/protocol.md exists");
    let mut out = Vec::new();
    let mut key: Option<String> = None;
    let mut block: Option<String> = None;
    for line in text.lines() {
        if let Some(body) = block.as_mut() {
            if line.trim() == "```" {
                let json = block.take().unwrap_or_default();
                out.push((key.take().expect("a Key: line before every example"), json));
            } else {
                body.push_str(line);
                body.push('\n');
            }
        } else if line.trim() == "```json" {
            block = Some(String::new());
        } else if let Some(rest) = line.strip_prefix("Key: `") {
            key = Some(rest.trim_end_matches('`').to_owned());
        }
    }
    out
}

#[test]
fn every_example_in_the_protocol_doc_decodes_on_its_key() {
    let swarm = SwarmName::new("lab").expect("valid");
    let examples = documented_examples();
    assert!(!examples.is_empty());
    let mut kinds = Vec::new();
    for (key, json) in &examples {
        let (_, received) = decode_on_key(&swarm, key, json.as_bytes())
            .unwrap_or_else(|e| panic!("example on {key} is refused: {e}\n{json}"));
        kinds.push(match received {
            Received::Swarm(m) => m.kind(),
            Received::Sim(m) => m.kind(),
        });
    }
    kinds.sort();
    let mut all: Vec<&str> = SwarmMessage::KINDS.iter().chain(SimMessage::KINDS).copied().collect();
    all.sort();
    assert_eq!(kinds, all, "exactly one example of every kind");
}

#[test]
fn documented_examples_equal_the_crate_examples() {
    let swarm = SwarmName::new("lab").expect("valid");
    let documented = documented_examples();
    for (key, payload) in swarm_protocols::examples::encoded_examples(&swarm).expect("examples are valid") {
        let ours = decode_on_key(&swarm, &key, &payload).expect("crate example is valid").1;
        let found = documented.iter().any(|(k, json)| {
            k == &key && decode_on_key(&swarm, k, json.as_bytes()).map(|(_, m)| m == ours).unwrap_or(false)
        });
        assert!(found, "the doc has no example equal to the crate's on {key}");
    }
}
