//! Prints one example of every message with its key, as docs/protocol.md shows them; with
//! `--corpus DIR`, writes them as fuzz seeds instead (each payload alone, and as key + newline +
//! payload for the `decode_on_key` path).
use swarm_protocols::{examples::encoded_examples, SwarmName};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let swarm = SwarmName::new("lab").expect("valid swarm name");
    let args: Vec<String> = std::env::args().collect();
    let corpus = match args.as_slice() {
        [_] => None,
        [_, flag, dir] if flag == "--corpus" => Some(std::path::PathBuf::from(dir)),
        _ => {
            eprintln!("usage: print-examples [--corpus DIR]");
            std::process::exit(2);
        }
    };
    let examples = encoded_examples(&swarm)?;
    match corpus {
        None => {
            for (key, payload) in examples {
                println!("{key}\n{}\n", String::from_utf8_lossy(&payload));
            }
        }
        Some(dir) => {
            std::fs::create_dir_all(&dir)?;
            for (i, (key, payload)) in examples.iter().enumerate() {
                std::fs::write(dir.join(format!("example-{i:02}")), payload)?;
                let mut keyed = key.clone().into_bytes();
                keyed.push(b'\n');
                keyed.extend_from_slice(payload);
                std::fs::write(dir.join(format!("keyed-{i:02}")), keyed)?;
            }
            println!("wrote {} seeds to {}", examples.len() * 2, dir.display());
        }
    }
    Ok(())
}
