//! `swarm-sim scale`, the measurement behind docs/PERFORMANCE.md's scale table, kept working:
//! a short run of three agents against the simulator writes scale.json with a CPU %, a resident
//! size and a probe rate near 20/s for every agent, and leaves no process behind.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

#[test]
fn a_short_scale_run_reports_every_agent() {
    let swarm_sim = PathBuf::from(BUS_PEER).with_file_name("swarm-sim");
    let out = std::env::temp_dir().join(format!("swarm-scale-{}", std::process::id()));
    let swarm = format!("scaletest{}", std::process::id());
    let output = Command::new(&swarm_sim)
        .args(["scale", "--robots", "3", "--seconds", "4", "--warmup-s", "4", "--swarm", &swarm, "--out"])
        .arg(&out)
        .output()
        .expect("swarm-sim scale runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "scale failed: {stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scale.json")).expect("scale.json")).expect("JSON");
    let agents = report["agents"].as_array().expect("agents");
    assert_eq!(agents.len(), 3, "{report}");
    for agent in agents {
        assert!(agent["cpu_pct"].as_f64().expect("cpu") > 0.0, "{agent}");
        assert!(agent["rss_mib"].as_f64().expect("rss") > 1.0, "{agent}");
        let rate = agent["probes_per_s"].as_f64().expect("rate");
        assert!((15.0..=21.0).contains(&rate), "{agent}");
        assert!(agent["max_error_m"].as_f64().expect("an error") < 0.05, "{agent}");
    }
    assert!(report["serve_cpu_pct"].as_f64().expect("serve") > 0.0, "{report}");
    let ps = Command::new("ps").args(["-eo", "args"]).output().expect("ps");
    let left: Vec<String> =
        String::from_utf8_lossy(&ps.stdout).lines().filter(|l| l.contains(&swarm)).map(str::to_owned).collect();
    assert!(left.is_empty(), "still running: {left:?}");
    std::fs::remove_dir_all(&out).ok();
}
