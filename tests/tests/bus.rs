//! The Zenoh bus between real processes on loopback: lossless, ordered delivery under
//! congestion control Block, and liveliness that notices a killed or a frozen peer.

use std::process::Command;
use std::time::Duration;

use serde_json::Value;
use swarm_protocols::loopback::free_loopback_endpoint;
use swarm_tests::process::TestChild;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

fn bus_peer(args: &[&str]) -> Command {
    let mut command = Command::new(BUS_PEER);
    command.args(args);
    command
}

fn result_line(child: &TestChild, timeout: Duration) -> Value {
    let line = child.wait_line(timeout, |l| l.contains("\"result\"")).expect("a result line");
    serde_json::from_str(&line).expect("the result is JSON")
}

#[test]
fn hundred_thousand_probes_cross_processes_without_loss_or_reordering() {
    let endpoint = free_loopback_endpoint().expect("a free port");
    let swarm = "bus100k";
    let mut sink = TestChild::spawn(
        "sink",
        bus_peer(&["--swarm", swarm, "sink", "--listen", &endpoint, "--expect", "100000", "--timeout-s", "240"]),
    )
    .expect("sink starts");
    sink.wait_line(Duration::from_secs(30), |l| l.contains("\"ready\"")).expect("sink ready");
    let mut source = TestChild::spawn(
        "source",
        bus_peer(&[
            "--swarm",
            swarm,
            "source",
            "--connect",
            &endpoint,
            "--count",
            "100000",
            "--robots",
            "2",
            "--timeout-s",
            "240",
        ]),
    )
    .expect("source starts");

    let result = result_line(&sink, Duration::from_secs(260));
    assert_eq!(result["received"], 100_000, "{result}");
    assert_eq!(result["lost"], 0, "{result}");
    assert_eq!(result["reordered"], 0, "{result}");
    assert_eq!(result["decode_errors"], 0, "{result}");
    let publishers = result["publishers"].as_array().expect("per-publisher stats");
    assert_eq!(publishers.len(), 2, "{result}");
    for publisher in publishers {
        assert_eq!(publisher["received"], 50_000, "{publisher}");
        assert_eq!(publisher["last_id"], 49_999, "{publisher}");
    }
    assert!(sink.wait_exit(Duration::from_secs(30)).expect("sink exits").success());
    assert!(source.wait_exit(Duration::from_secs(30)).expect("source exits after the sink goes").success());
}

fn detect(signal: &str, lease_ms: Option<u64>) -> f64 {
    let mut args = vec![
        "--swarm".to_owned(),
        format!("live{signal}{}", lease_ms.unwrap_or(0)),
        "liveliness-detect".to_owned(),
        "--signal".to_owned(),
        signal.to_owned(),
        "--timeout-s".to_owned(),
        "40".to_owned(),
    ];
    if let Some(lease) = lease_ms {
        args.extend(["--lease-ms".to_owned(), lease.to_string()]);
    }
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut child = TestChild::spawn("liveliness-detect", bus_peer(&refs)).expect("starts");
    let result = result_line(&child, Duration::from_secs(90));
    assert!(child.wait_exit(Duration::from_secs(10)).expect("exits").success(), "{result}");
    assert_eq!(result["detected"], true, "{result}");
    result["detection_ms"].as_f64().expect("a detection time")
}

#[test]
fn killed_peer_vanishes_at_once_with_the_default_lease() {
    // The kernel closes a SIGKILLed process's sockets, so no lease has to run out.
    let ms = detect("kill", None);
    assert!(ms < 2_000.0, "took {ms} ms");
}

#[test]
fn frozen_peer_vanishes_when_a_tuned_lease_runs_out() {
    let ms = detect("stop", Some(1_000));
    assert!(ms < 3_000.0, "took {ms} ms");
}

#[test]
fn frozen_peer_outlives_a_short_wait_under_the_default_lease() {
    // Sockets stay open: only the 10 s lease reveals the frozen peer.
    let ms = detect("stop", None);
    assert!((5_000.0..20_000.0).contains(&ms), "took {ms} ms");
}
