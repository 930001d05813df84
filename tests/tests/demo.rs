//! `swarm-sim demo`, the product's main job: every part a separate process on loopback Zenoh
//! (serve, three agents starting from the overhead camera, the camera). The scenario completes by
//! itself, every robot's ATE stays within 3 cm (a loose bound for a loaded 2-core machine), the
//! report lands in the output folder, and no process it started outlives it.

use std::path::PathBuf;
use std::process::Command;

use serde_json::Value;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");

#[test]
fn the_demo_completes_within_3_cm_and_leaves_its_report() {
    let swarm_sim = PathBuf::from(BUS_PEER).with_file_name("swarm-sim");
    assert!(swarm_sim.exists(), "{} is missing: build the workspace first", swarm_sim.display());
    let out = std::env::temp_dir().join(format!("swarm-demo-{}", std::process::id()));
    let swarm = format!("demotest{}", std::process::id());
    let output = Command::new(&swarm_sim)
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .args(["demo", "--swarm", &swarm, "--timeout-s", "80", "--out"])
        .arg(&out)
        .output()
        .expect("swarm-sim demo runs");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "demo failed: {stdout}\n{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains("consensus timeline"), "{stdout}");
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary.json")).expect("JSON");
    assert_eq!(summary["consensus"]["completed"], true, "{summary}");
    assert!(summary["consensus"]["master"].is_u64(), "{summary}");
    let robots = summary["robots"].as_array().expect("robots");
    assert_eq!(robots.len(), 3);
    for robot in robots {
        let ate = robot["ate_rmse_m"].as_f64().expect("an ATE");
        assert!(ate <= 0.03, "{robot}");
        for kind in ["estimate", "truth"] {
            let tum = std::fs::read_to_string(out.join(format!("robot-{}.{kind}.tum", robot["id"]))).expect("TUM file");
            let first = tum.lines().next().expect("poses");
            assert_eq!(first.split_whitespace().count(), 8, "TUM has 8 columns: {first}");
        }
    }
    assert!(std::fs::read_to_string(out.join("paths.svg")).expect("plot").contains("<polyline"));
    // Nothing it started is left running.
    let ps = Command::new("ps").args(["-eo", "args"]).output().expect("ps");
    let left: Vec<String> =
        String::from_utf8_lossy(&ps.stdout).lines().filter(|l| l.contains(&swarm)).map(str::to_owned).collect();
    assert!(left.is_empty(), "still running: {left:?}");
    std::fs::remove_dir_all(&out).ok();
}
