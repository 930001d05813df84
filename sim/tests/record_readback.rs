//! `record` read back: run.clf and run.relations parsed with our readers and checked against the
//! recorded truth and scans, message by message; run.mcap read back as a subscriber would, and
//! against the same run in JSON lines.

use std::path::{Path, PathBuf};

use swarm_protocols::{Pose2, RobotId, Scan, SimMessage, Stamp, SwarmName};
use swarm_robot::se2;
use swarm_sim::engine::SimConfig;
use swarm_sim::logs::carmen::parse_log;
use swarm_sim::logs::relations::parse_relations;
use swarm_sim::record::{pose_at, record, Format, RecordOptions};
use swarm_sim::recording::{read_messages, RecordingError, RunWriter};
use swarm_sim::script::{ScriptConfig, Trajectory};
use swarm_sim::world::World;

fn out_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Recording options for the default arena; tests change what they need.
fn options(out: &Path, seconds: f64, trajectory: Trajectory, seed: u64) -> RecordOptions {
    RecordOptions {
        world: World::default_arena().expect("valid"),
        world_source: "<default arena>".into(),
        seconds,
        trajectory,
        out: out.to_path_buf(),
        sim: SimConfig { seed, ..SimConfig::default() },
        robot: None,
        relation_gap_s: 10.0,
        script: ScriptConfig::default(),
        format: Format::Mcap,
        swarm: SwarmName::new("swarm").expect("valid"),
    }
}

fn heading_error(a: f64, b: f64) -> f64 {
    se2::wrap_angle(a - b).abs()
}

#[test]
fn clf_and_relations_agree_with_the_recorded_truth() {
    let out = out_dir("record-readback");
    let options = RecordOptions { robot: Some(RobotId(2)), ..options(&out, 23.0, Trajectory::RandomWalk, 4) };
    let summary = record(&options).expect("recording works");

    // The recorded truth and scans of robot 2.
    let recorded = read_messages(&out).expect("run.mcap reads back");
    let truth: Vec<(Stamp, Pose2)> = recorded
        .iter()
        .filter_map(|m| match m {
            SimMessage::TruePoses(t) => Some((t.stamp, t.robots.iter().find(|r| r.robot_id == RobotId(2))?.pose)),
            _ => None,
        })
        .collect();
    let scans: Vec<Scan> = recorded
        .iter()
        .filter_map(|m| match m {
            SimMessage::Scan(s) if s.robot_id == RobotId(2) => Some(s.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(truth.len(), summary.truth_messages);
    assert_eq!(scans.len(), 230, "10 Hz for 23 s");

    // run.clf: one ROBOTLASER1 record per scan, at the scan's time, with its ranges.
    let clf_text = std::fs::read_to_string(out.join("run.clf")).expect("run.clf");
    let records = parse_log(&clf_text).expect("run.clf parses");
    // Scans before every encoder is tracked have no odometry and stay out of the log.
    assert_eq!(records.len() + summary.clf_skipped, scans.len());
    assert!(summary.clf_skipped < 40, "odometry started after {} scans", summary.clf_skipped);
    let scans = &scans[summary.clf_skipped..];
    assert!(clf_text.lines().filter(|l| !l.starts_with('#')).all(|l| l.starts_with("ROBOTLASER1 ")));
    for (record, scan) in records.iter().zip(scans) {
        assert!((record.timestamp_s - scan.stamp.as_secs_f64()).abs() < 1e-6);
        assert_eq!(record.ranges_m.len(), 3200);
        assert!((record.field_of_view_rad - std::f64::consts::TAU).abs() < 1e-5);
        let mut returns = 0;
        for point in &scan.points.0 {
            let bearing = f64::from(point.angle_rad);
            let index = ((bearing - record.start_angle_rad) / record.resolution_rad).round() as usize % 3200;
            assert!(heading_error(record.bearing(index), bearing) < 1e-4);
            if point.range_m > 0.0 {
                returns += 1;
                assert!((record.ranges_m[index] - f64::from(point.range_m)).abs() < 1e-4);
            } else {
                assert!(!record.is_return(index), "a dropout must not become a return");
            }
        }
        assert!(returns > 3000, "{returns} returns of 3200");
        // The laser sits on the base as configured (at its centre, by default).
        assert_eq!(record.laser_pose, record.robot_pose);
    }

    // Its poses are wheel odometry, not truth: they start at the origin, follow the true
    // motion closely over a tenth of a second, and drift over the run.
    // (The odometry may start a step before the first scan: within encoder noise of it.)
    let first = records[0].robot_pose;
    assert!(first.x.hypot(first.y) < 1e-3 && first.theta.abs() < 2e-3, "{first:?}");
    let true_at = |t: f64| pose_at(&truth, Stamp((t * 1e9).round() as u64)).expect("truth covers the run");
    let relative = |a: &Pose2, b: &Pose2| se2::compose(&se2::inverse(a), b);
    let (mut moved, mut worst_step, mut worst_turn) = (0.0, 0.0f64, 0.0f64);
    for pair in records.windows(2) {
        let odom = relative(&pair[0].robot_pose, &pair[1].robot_pose);
        let real = relative(&true_at(pair[0].timestamp_s), &true_at(pair[1].timestamp_s));
        moved += real.x.hypot(real.y);
        worst_step = worst_step.max((odom.x - real.x).hypot(odom.y - real.y));
        worst_turn = worst_turn.max(heading_error(odom.theta, real.theta));
        assert!((odom.x - real.x).hypot(odom.y - real.y) < 0.01, "odometry {odom:?} vs truth {real:?}");
        assert!(heading_error(odom.theta, real.theta) < 2f64.to_radians());
    }
    assert!(moved > 1.0, "the robot drove {moved:.2} m");
    // The odometry frame starts at the first logged scan.
    let start = true_at(records[0].timestamp_s);
    let (first, last) = (records[0].robot_pose, records[records.len() - 1].robot_pose);
    let end_odom = relative(&first, &last);
    let end_true = relative(&start, &true_at(records[records.len() - 1].timestamp_s));
    let drift = (end_odom.x - end_true.x).hypot(end_odom.y - end_true.y);
    assert!(drift > 1e-4, "odometry equal to truth: the truth leaked into the log");
    eprintln!(
        "wheel odometry over {moved:.2} m: worst 0.1 s step error {:.2} mm and {:.3}°, end drift {:.1} mm; {} scans before odometry",
        worst_step * 1e3,
        worst_turn.to_degrees(),
        drift * 1e3,
        summary.clf_skipped
    );

    // run.relations: every consecutive pair, then every pair 10 s apart, each the true motion.
    let text = std::fs::read_to_string(out.join("run.relations")).expect("relations");
    // The published format: eight numbers on every line, no comment or header lines (other
    // tools' readers take every line as a relation).
    for (i, line) in text.lines().enumerate() {
        let numbers = line.split_whitespace().filter(|w| w.parse::<f64>().is_ok_and(f64::is_finite)).count();
        assert!(numbers == 8 && line.split_whitespace().count() == 8, "run.relations line {}: {line:?}", i + 1);
    }
    let relations = parse_relations(&text).expect("run.relations parses");
    // Logged scans at t and t + 10 s.
    let long_pairs = records.len() - 100;
    assert_eq!(relations.len(), records.len() - 1 + long_pairs);
    assert_eq!(relations.len(), summary.relations);
    for (i, r) in relations.iter().enumerate() {
        let gap = if i < records.len() - 1 { 0.1 } else { 10.0 };
        assert!((r.t2_s - r.t1_s - gap).abs() < 1e-6, "relation {i}: {r:?}");
        let expected = relative(&true_at(r.t1_s), &true_at(r.t2_s));
        assert!((r.t1_from_t2.x - expected.x).abs() < 1e-8 && (r.t1_from_t2.y - expected.y).abs() < 1e-8);
        assert!(heading_error(r.t1_from_t2.theta, expected.theta) < 1e-8);
    }
    // run.json says what was recorded.
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).expect("run.json")).expect("json");
    assert_eq!(meta["robot"], 2);
    assert_eq!(meta["trajectory"], "random-walk");
    assert_eq!(meta["counts"]["relations"], summary.relations);
}

#[test]
fn the_same_seed_records_the_same_bytes() {
    let run = |name: &str, seed: u64| {
        let out = out_dir(name);
        record(&options(&out, 2.0, Trajectory::FigureEight, seed)).expect("recording works");
        ["run.mcap", "run.clf", "run.relations"].map(|f| std::fs::read(out.join(f)).expect("written"))
    };
    assert_eq!(run("seed-a", 11), run("seed-b", 11));
    assert_ne!(run("seed-c", 11)[0], run("seed-d", 12)[0]);
}

#[test]
fn an_unknown_robot_is_refused_before_anything_is_written() {
    let out = out_dir("record-unknown-robot");
    let options = RecordOptions { robot: Some(RobotId(42)), ..options(&out, 1.0, Trajectory::Stationary, 1) };
    let err = record(&options).expect_err("robot 42 is not in the default arena");
    assert!(err.to_string().contains("no robot 42") && err.to_string().contains("1, 2, 3"), "{err}");
    assert!(!out.exists());
}

/// The payloads of each family (scans, wheel readings, true poses) in a run.mcap, in order.
fn mcap_payloads(path: &Path) -> [Vec<Vec<u8>>; 3] {
    let bytes = std::fs::read(path).expect("run.mcap");
    let mut families: [Vec<Vec<u8>>; 3] = Default::default();
    let mut last_log_time = [0u64; 3];
    for message in mcap::MessageStream::new(&bytes).expect("valid MCAP") {
        let message = message.expect("valid message");
        assert_eq!(message.channel.message_encoding, "json");
        assert_eq!(message.log_time, message.publish_time);
        let family = match SimMessage::decode(&message.data).expect("a protocol message") {
            SimMessage::Scan(scan) => {
                assert_eq!(message.channel.topic, format!("sim/swarm/robot/{}/scan", scan.robot_id));
                // Available when the revolution ends.
                let end = scan.stamp.as_nanos() + u64::from(scan.points.0.last().expect("points").offset_ns);
                assert_eq!(message.log_time, end);
                0
            }
            SimMessage::WheelReadings(w) => {
                assert_eq!(message.channel.topic, format!("sim/swarm/robot/{}/wheels", w.robot_id));
                assert_eq!(message.log_time, w.stamp.as_nanos());
                1
            }
            SimMessage::TruePoses(t) => {
                assert_eq!(message.channel.topic, "sim/swarm/truth");
                assert_eq!(message.log_time, t.stamp.as_nanos());
                2
            }
            other => panic!("unexpected {} in a recording", other.kind()),
        };
        if family > 0 {
            assert!(message.log_time >= last_log_time[family], "time order within a family");
        }
        last_log_time[family] = message.log_time;
        families[family].push(message.data.into_owned());
    }
    families
}

#[test]
fn mcap_holds_the_json_lines_payloads_byte_for_byte() {
    let (mcap_dir, jsonl_dir) = (out_dir("record-format-mcap"), out_dir("record-format-jsonl"));
    let a = record(&options(&mcap_dir, 3.0, Trajectory::FigureEight, 7)).expect("mcap recording");
    let b = record(&RecordOptions { format: Format::Jsonl, ..options(&jsonl_dir, 3.0, Trajectory::FigureEight, 7) })
        .expect("jsonl recording");
    assert_eq!((a.scans, a.wheel_messages, a.truth_messages), (b.scans, b.wheel_messages, b.truth_messages));
    assert_eq!((a.scans, a.wheel_messages, a.truth_messages), (90, 450, 151), "3 s of 3 robots");

    let payloads = mcap_payloads(&mcap_dir.join("run.mcap"));
    for (family, name) in ["scans.jsonl", "wheels.jsonl", "truth.jsonl"].iter().enumerate() {
        let text = std::fs::read_to_string(jsonl_dir.join(name)).expect("jsonl");
        let lines: Vec<Vec<u8>> = text.lines().map(|l| l.as_bytes().to_vec()).collect();
        assert_eq!(lines, payloads[family], "{name}");
    }
    for name in ["run.clf", "run.relations"] {
        let read = |dir: &Path| std::fs::read(dir.join(name)).expect("written");
        assert_eq!(read(&mcap_dir), read(&jsonl_dir), "{name}");
    }
    // Both read back as the same messages, family by family.
    let family = |messages: &[SimMessage], kind: &str| -> Vec<SimMessage> {
        messages.iter().filter(|m| m.kind() == kind).cloned().collect()
    };
    let (from_mcap, from_jsonl) = (read_messages(&mcap_dir).expect("mcap"), read_messages(&jsonl_dir).expect("jsonl"));
    assert_eq!(from_mcap.len(), a.scans + a.wheel_messages + a.truth_messages);
    for kind in ["scan", "wheel_readings", "true_poses"] {
        assert_eq!(family(&from_mcap, kind), family(&from_jsonl, kind), "{kind}");
    }
    // Smaller than the JSON lines.
    let size = |dir: &Path, names: &[&str]| -> u64 {
        names.iter().map(|n| std::fs::metadata(dir.join(n)).expect("file").len()).sum()
    };
    let (mcap_bytes, jsonl_bytes) =
        (size(&mcap_dir, &["run.mcap"]), size(&jsonl_dir, &["scans.jsonl", "wheels.jsonl", "truth.jsonl"]));
    assert!(mcap_bytes < jsonl_bytes, "run.mcap {mcap_bytes} bytes, JSON lines {jsonl_bytes}");
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mcap_dir.join("run.json")).expect("run.json")).expect("json");
    assert_eq!(meta["files"]["messages"], "run.mcap");
    assert_eq!(meta["swarm"], "swarm");

    // Recording again in the other form leaves no stale files for a reader to take.
    record(&options(&jsonl_dir, 1.0, Trajectory::Stationary, 7)).expect("mcap over jsonl");
    assert!(["scans.jsonl", "wheels.jsonl", "truth.jsonl"].iter().all(|n| !jsonl_dir.join(n).exists()));
    record(&RecordOptions { format: Format::Jsonl, ..options(&mcap_dir, 1.0, Trajectory::Stationary, 7) })
        .expect("jsonl over mcap");
    assert!(!mcap_dir.join("run.mcap").exists());
    // A complete recording leaves no partial file behind.
    assert!(!jsonl_dir.join("run.mcap.partial").exists());
}

#[test]
fn a_damaged_or_forged_recording_is_a_clear_error() {
    let out = out_dir("record-damaged");
    record(&options(&out, 2.0, Trajectory::FigureEight, 3)).expect("recording works");
    let path = out.join("run.mcap");
    let good = std::fs::read(&path).expect("run.mcap");
    assert!(read_messages(&out).is_ok());

    // Cut short: the reader says so, naming the file.
    std::fs::write(&path, &good[..good.len() / 2]).expect("write");
    let err = read_messages(&out).expect_err("a truncated file");
    assert!(matches!(err, RecordingError::Mcap { .. }) && err.to_string().contains("run.mcap"), "{err}");

    // A flipped byte inside a compressed chunk: the chunk's CRC catches it.
    let mut flipped = good.clone();
    let middle = flipped.len() / 3;
    flipped[middle] ^= 0x40;
    std::fs::write(&path, &flipped).expect("write");
    let err = read_messages(&out).expect_err("a damaged chunk");
    assert!(err.to_string().contains("run.mcap"), "{err}");

    // A message on another robot's key, as a forger would put it.
    std::fs::write(&path, &good).expect("restore");
    let robot2_scan = read_messages(&out)
        .expect("restored")
        .into_iter()
        .find(|m| matches!(m, SimMessage::Scan(s) if s.robot_id == RobotId(2)))
        .expect("a scan of robot 2");
    {
        let file = std::io::BufWriter::new(std::fs::File::create(&path).expect("create"));
        let mut writer = mcap::Writer::new(file).expect("writer");
        let channel = writer.add_channel(0, "sim/swarm/robot/1/scan", "json", &Default::default()).expect("channel");
        let header = mcap::records::MessageHeader { channel_id: channel, sequence: 0, log_time: 0, publish_time: 0 };
        writer.write_to_known_channel(&header, &robot2_scan.encode().expect("encodes")).expect("message");
        writer.finish().expect("finish");
    }
    let err = read_messages(&out).expect_err("robot 2's scan on robot 1's key");
    let text = err.to_string();
    assert!(matches!(err, RecordingError::BadMessage { index: 1, .. }), "{text}");
    assert!(text.contains("sim/swarm/robot/1/scan") && text.contains("run.mcap"), "{text}");

    // Nothing recorded at all.
    let empty = out_dir("record-empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let err = read_messages(&empty).expect_err("an empty folder");
    assert!(matches!(err, RecordingError::NoMessages { .. }), "{err}");
}

#[test]
fn an_unfinished_recording_leaves_no_run_mcap() {
    let out = out_dir("record-unfinished");
    record(&options(&out, 1.0, Trajectory::Stationary, 5)).expect("an earlier, complete recording");
    assert!(out.join("run.mcap").exists());
    // A recording that stops before it finishes (an error, a panic elsewhere): the writer is
    // dropped unfinished.
    let swarm = SwarmName::new("swarm").expect("valid");
    let writer = RunWriter::create(&out, Format::Mcap, &swarm, &out.join("run.clf"), &[]).expect("writer");
    drop(writer);
    assert!(!out.join("run.mcap").exists(), "neither the earlier run.mcap nor this one's");
    assert!(out.join("run.mcap.partial").exists());
    assert!(matches!(read_messages(&out), Err(RecordingError::NoMessages { .. })));
}
