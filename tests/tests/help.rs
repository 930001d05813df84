//! Every binary and subcommand answers `-h`, and every flag it lists has a description (on its
//! line or, when clap wraps it, on the next).

use std::path::PathBuf;
use std::process::Command;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

const COMMANDS: &[&[&str]] = &[
    &["swarm-agent"],
    &["swarm-agent", "estop"],
    &["overhead-cam", "run"],
    &["overhead-cam", "detect"],
    &["overhead-cam", "calibrate"],
    &["overhead-cam", "eval"],
    &["overhead-cam", "render-views"],
    &["overhead-cam", "render-frames"],
    &["swarm-sim", "serve"],
    &["swarm-sim", "record"],
    &["swarm-sim", "demo"],
    &["swarm-sim", "scale"],
    &["swarm-eval", "odometry"],
    &["swarm-eval", "carmen"],
    &["rogue-peer"],
    &["forger"],
    &["swarm-ctl", "keys", "init"],
    &["swarm-ctl", "keys", "issue"],
    &["swarm-ctl", "keys", "revoke"],
    &["swarm-ctl", "keys", "list"],
];

/// Whether a help line is a flag's own line (`  -x, --name <V>  text` or `      --name`).
fn is_flag(line: &str) -> bool {
    line.trim_start().starts_with('-') && line.starts_with("  ")
}

/// Whether a flag line carries its description after the flag and its value names.
fn described_inline(line: &str) -> bool {
    let mut rest = line.trim_start();
    // The flag spec: `-x, --name <V> [<W>...]`; the description follows two or more spaces.
    if let Some(at) = rest.find("  ") {
        rest = &rest[at..];
        !rest.trim().is_empty()
    } else {
        false
    }
}

#[test]
fn every_flag_of_every_command_is_described() {
    let bin_dir = PathBuf::from(BUS_PEER).parent().expect("a folder").to_owned();
    for command in COMMANDS {
        let output = Command::new(bin_dir.join(command[0])).args(&command[1..]).arg("-h").output().expect("runs");
        assert!(output.status.success(), "{command:?} -h failed");
        let text = String::from_utf8_lossy(&output.stdout);
        let lines: Vec<&str> = text.lines().collect();
        let mut flags = 0;
        for (i, line) in lines.iter().enumerate() {
            if !is_flag(line) {
                continue;
            }
            flags += 1;
            let next = lines.get(i + 1).copied().unwrap_or("");
            let wrapped = !is_flag(next) && next.starts_with("          ") && !next.trim().is_empty();
            assert!(described_inline(line) || wrapped, "{command:?}: no description for `{}`", line.trim());
        }
        assert!(flags >= 1, "{command:?}: no flags listed:\n{text}");
    }
}
