//! The real laser logs of ../shared/data as a regression guard: `swarm-eval carmen` on each, the
//! relation metric (Kümmerle et al. 2009) against relations built from the log's corrected
//! poses, in each band of time apart, kept within 1.1 times the figures docs/ACCURACY.md records,
//! so that no real-data figure can get 10 % worse unnoticed.

use std::path::Path;
use std::process::Command;

/// A log, its scans, and per band (under 1 s, 1-5 s, over 5 s) the relations it holds and the
/// translation (m) and rotation (°) means measured on the current code.
struct Figures {
    log: &'static str,
    scans: u64,
    bands: [(&'static str, u64, f64, f64); 3],
}

const LOGS: [Figures; 3] = [
    Figures {
        log: "intel-corrected.log.gz",
        scans: 910,
        bands: [("under_1s", 59, 0.0274, 0.501), ("1_to_5s", 867, 0.0308, 0.495), ("over_5s", 908, 0.0382, 0.592)],
    },
    Figures {
        log: "aces-corrected.log.gz",
        scans: 440,
        bands: [("under_1s", 78, 0.0359, 0.511), ("1_to_5s", 396, 0.0458, 0.339), ("over_5s", 437, 0.0532, 0.430)],
    },
    Figures {
        log: "freiburg-079-corrected.log.gz",
        scans: 4_791,
        bands: [
            ("under_1s", 4_781, 0.0249, 0.498),
            ("1_to_5s", 4_787, 0.0311, 0.606),
            ("over_5s", 4_778, 0.0397, 0.759),
        ],
    },
];

/// How much worse than the recorded figure a run may be.
const SLACK: f64 = 1.1;

#[test]
fn lidar_odometry_on_the_real_logs_gets_no_figure_a_tenth_worse() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data");
    let out = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let mut worse = Vec::new();
    for figures in LOGS {
        let path = data.join(figures.log);
        assert!(path.is_file(), "{} is part of the shared data this test needs", path.display());
        let output = Command::new(env!("CARGO_BIN_EXE_swarm-eval"))
            .args(["carmen", "--log"])
            .arg(&path)
            .arg("--traj-out")
            .arg(out.join(format!("{}.traj", figures.log)))
            .output()
            .expect("swarm-eval runs");
        assert!(output.status.success(), "{}: {}", figures.log, String::from_utf8_lossy(&output.stderr));
        let stdout = String::from_utf8_lossy(&output.stdout);
        let report: serde_json::Value =
            serde_json::from_str(stdout.lines().last().expect("a line")).expect("one JSON line");
        assert_eq!(report["scans"], figures.scans, "{}: every scan read", figures.log);
        for (band, given, translation_m, rotation_deg) in figures.bands {
            let entry = &report["relations"][band];
            assert_eq!(entry["given"], given, "{} {band}: the relations built", figures.log);
            let lidar = &entry["lidar"];
            let t = lidar["trans_mean_m"].as_f64().expect("m");
            let r = lidar["rot_mean_deg"].as_f64().expect("°");
            eprintln!("{} {band}: {t:.4} m, {r:.3}° (recorded {translation_m} m, {rotation_deg}°)", figures.log);
            if t > SLACK * translation_m || r > SLACK * rotation_deg {
                worse.push(format!(
                    "{} {band}: {t:.4} m {r:.3}° against {translation_m} m {rotation_deg}°",
                    figures.log
                ));
            }
        }
    }
    assert!(worse.is_empty(), "worse than recorded by more than a tenth: {worse:#?}");
}

#[test]
fn relations_from_a_corrected_trajectory_take_its_poses_in_the_order_of_time() {
    let out = Path::new(env!("CARGO_TARGET_TMPDIR"));
    let poses = out.join("corrected.poses");
    // The third pose is written last although it comes second in time (a logger's stamp that
    // stepped back): it must still start and end relations.
    std::fs::write(&poses, "0.0 0 0 0\n2.0 2 0 0\n0.5 0.5 0 0.1\n\n8.0 8 0 0\n").expect("written");
    let relations = out.join("corrected.relations");
    let run = Command::new(env!("CARGO_BIN_EXE_swarm-eval"))
        .args(["relations", "--poses"])
        .arg(&poses)
        .arg("--out")
        .arg(&relations)
        .output()
        .expect("swarm-eval runs");
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let text = std::fs::read_to_string(&relations).expect("relations written");
    let lines: Vec<Vec<f64>> =
        text.lines().map(|l| l.split_whitespace().map(|v| v.parse().expect("a number")).collect()).collect();
    assert!(lines.iter().all(|l| l.len() == 8), "{text}");
    // Under 1 s: 0 -> 0.5 only; 1 to 5 s: 0 -> 2 and 0.5 -> 2; over 5 s: 0, 0.5 and 2 -> 8.
    let starts = |lo: f64, hi: f64| -> Vec<f64> {
        lines.iter().filter(|l| lo <= l[1] - l[0] && l[1] - l[0] < hi).map(|l| l[0]).collect()
    };
    assert_eq!(starts(0.0, 1.0), vec![0.0]);
    assert_eq!(starts(1.0, 5.0), vec![0.0, 0.5]);
    assert_eq!(starts(5.0, f64::INFINITY), vec![0.0, 0.5, 2.0]);
    let short = &lines[0];
    assert!((short[2] - 0.5).abs() < 1e-9 && (short[7] - 0.1).abs() < 1e-9, "{short:?}");

    std::fs::write(&poses, "0.0 0 0 0\n1.0 1 0\n").expect("written");
    let bad = Command::new(env!("CARGO_BIN_EXE_swarm-eval"))
        .args(["relations", "--poses"])
        .arg(&poses)
        .arg("--out")
        .arg(out.join("bad.relations"))
        .output()
        .expect("swarm-eval runs");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("line 2"), "{}", String::from_utf8_lossy(&bad.stderr));
}
