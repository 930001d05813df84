//! Prints one example of every message with its key, as docs/protocol.md shows them.
use swarm_protocols::{examples::encoded_examples, SwarmName};

fn main() {
    let swarm = SwarmName::new("lab").expect("valid swarm name");
    for (key, payload) in encoded_examples(&swarm) {
        println!("{key}\n{}\n", String::from_utf8_lossy(&payload));
    }
}
