//! `swarm-sim demo` stops every process it started when it is interrupted (SIGINT) and when one
//! of them fails (an agent SIGKILLed mid-run): it says why it ended, exits with an error since
//! the task did not complete, and leaves nothing running.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

/// Processes whose command line mentions `needle`, as (pid, command line).
fn processes_with(needle: &str) -> Vec<(i32, String)> {
    let ps = Command::new("ps").args(["-eo", "pid=,args="]).output().expect("ps");
    String::from_utf8_lossy(&ps.stdout)
        .lines()
        .filter(|l| l.contains(needle) && !l.contains(" ps "))
        .filter_map(|l| {
            let l = l.trim_start();
            let (pid, args) = l.split_once(' ')?;
            Some((pid.parse().ok()?, args.to_owned()))
        })
        .collect()
}

/// Runs the demo, calls `strike` once it has started its processes, and returns its stdout and
/// whether it succeeded, after checking that it ended within 30 s and left nothing running.
fn demo_with(tag: &str, strike: impl FnOnce(u32, &str)) -> (String, bool) {
    let swarm_sim = PathBuf::from(BUS_PEER).with_file_name("swarm-sim");
    let swarm = format!("stop{tag}{}", std::process::id());
    let out = std::env::temp_dir().join(format!("swarm-{swarm}"));
    let mut demo = Command::new(&swarm_sim)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(["demo", "--swarm", &swarm, "--timeout-s", "60", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("swarm-sim demo runs");
    let stdout = demo.stdout.take().expect("piped");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut text = String::new();
    loop {
        let line = rx.recv_timeout(Duration::from_secs(60)).expect("the demo starts its processes");
        text.push_str(&line);
        text.push('\n');
        if line.starts_with("demo: ") {
            break;
        }
    }
    // Let the agents and the camera come up.
    std::thread::sleep(Duration::from_secs(3));
    assert!(processes_with(&swarm).len() >= 4, "the demo's processes run: {:?}", processes_with(&swarm));
    strike(demo.id(), &swarm);
    let started = Instant::now();
    let status = loop {
        if let Some(status) = demo.try_wait().expect("wait") {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the demo did not end");
        std::thread::sleep(Duration::from_millis(100));
    };
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(2)) {
        text.push_str(&line);
        text.push('\n');
    }
    let left = processes_with(&swarm);
    assert!(left.is_empty(), "still running: {left:?}");
    std::fs::remove_dir_all(&out).ok();
    (text, status.success())
}

#[test]
fn the_demo_stops_everything_on_sigint_and_when_a_process_fails() {
    let (text, ok) = demo_with("int", |pid, _| {
        // SAFETY: kill(2) on our own child's pid; no memory is involved.
        unsafe { libc::kill(pid as i32, libc::SIGINT) };
    });
    assert!(!ok, "an interrupted demo is not a success: {text}");
    assert!(text.contains("demo ended: SIGINT"), "{text}");

    let (text, ok) = demo_with("kill", |_, swarm| {
        let agent = processes_with(swarm)
            .into_iter()
            .find(|(_, args)| args.contains("swarm-agent") && args.contains("--id 2"))
            .expect("agent 2 runs");
        // SAFETY: kill(2) on a process the demo started; no memory is involved.
        unsafe { libc::kill(agent.0, libc::SIGKILL) };
    });
    assert!(!ok, "{text}");
    assert!(text.contains("demo ended: swarm-agent 2 exited"), "{text}");
}
