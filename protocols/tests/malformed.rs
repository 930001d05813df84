//! Malformed input of every sort is refused with the right error kind, naming the field, and
//! the encoder refuses what the decoder would refuse.
//!
//! The base payload of most cases is the documented probe:
//! `{"v":3,"kind":"probe","robot_id":3,"incarnation":…,"message_id":…,"stamp":…,
//!   "pose":{"x":…,"y":…,"theta":…},"covariance":[[…],[…],[…]],"source":"fused"}`

use serde_json::{json, Value};
use swarm_protocols::examples::{sim_examples, swarm_examples};
use swarm_protocols::*;

fn example_json(kind: &str) -> Value {
    let bytes = swarm_examples()
        .into_iter()
        .map(|(_, m)| m)
        .find(|m| m.kind() == kind)
        .map(|m| m.encode().expect("example encodes"))
        .or_else(|| {
            sim_examples().into_iter().map(|(_, m)| m).find(|m| m.kind() == kind).map(|m| m.encode().expect("encodes"))
        })
        .expect("an example of this kind");
    serde_json::from_slice(&bytes).expect("valid JSON")
}

fn with(kind: &str, edit: impl FnOnce(&mut Value)) -> Vec<u8> {
    let mut value = example_json(kind);
    edit(&mut value);
    serde_json::to_vec(&value).expect("serialisable")
}

/// The probe example without the field at `path` (`["pose", "theta"]`).
fn probe_without(path: &[&str]) -> Vec<u8> {
    with("probe", |v| {
        let (last, parents) = path.split_last().expect("a field path");
        let parent = parents.iter().fold(v, |node, key| &mut node[*key]);
        parent.as_object_mut().expect("an object").remove(*last);
    })
}

#[track_caller]
fn assert_swarm_error(payload: &[u8], kind: DecodeErrorKind, field: Option<&str>) {
    let err = SwarmMessage::decode(payload).expect_err("must be refused");
    assert_eq!(err.kind(), kind, "{err}");
    assert_eq!(err.field(), field, "{err}");
}

#[track_caller]
fn assert_sim_error(payload: &[u8], kind: DecodeErrorKind, field: Option<&str>) {
    let err = SimMessage::decode(payload).expect_err("must be refused");
    assert_eq!(err.kind(), kind, "{err}");
    assert_eq!(err.field(), field, "{err}");
}

use DecodeErrorKind as K;

#[test]
fn swarm_payload_over_256_kib_is_refused_before_parsing() {
    let payload = vec![b' '; SWARM_PAYLOAD_LIMIT_BYTES + 1];
    assert_swarm_error(&payload, K::TooLarge, None);
}

#[test]
fn sim_payload_over_1_mib_is_refused_but_a_large_scan_under_it_is_accepted() {
    assert_sim_error(&vec![b' '; SIM_PAYLOAD_LIMIT_BYTES + 1], K::TooLarge, None);
    // 20,000 points ≈ 350 KB: too big for a swarm payload, fine for a sim stream.
    let points =
        (0..20_000u32).map(|i| ScanPoint { angle_rad: 0.0, range_m: 1.0, offset_ns: i, intensity: 0 }).collect();
    let scan = Scan {
        robot_id: RobotId(1),
        incarnation: 1,
        message_id: 1,
        stamp: Stamp(1),
        range_min_m: 0.0,
        range_max_m: 1.0,
        points: ScanPoints(points),
    };
    let bytes = SimMessage::from(scan).encode().expect("under the sim limit");
    assert!(bytes.len() > SWARM_PAYLOAD_LIMIT_BYTES);
    assert!(SimMessage::decode(&bytes).is_ok());
}

#[test]
fn empty_payload_is_a_syntax_error() {
    assert_swarm_error(b"", K::Syntax, None);
}

#[test]
fn invalid_utf8_is_a_syntax_error() {
    assert_swarm_error(b"{\"v\":3,\"kind\":\"pro\xffbe\"}", K::Syntax, None);
}

#[test]
fn truncated_json_is_a_syntax_error() {
    let payload = with("probe", |_| {});
    assert_swarm_error(&payload[..payload.len() - 5], K::Syntax, None);
}

#[test]
fn trailing_garbage_is_a_syntax_error() {
    let mut payload = with("probe", |_| {});
    payload.extend_from_slice(b"{}");
    assert_swarm_error(&payload, K::Syntax, None);
}

#[test]
fn array_and_string_payloads_are_not_objects() {
    assert_swarm_error(b"[1,2,3]", K::NotAnObject, None);
    assert_swarm_error(b"\"probe\"", K::NotAnObject, None);
}

#[test]
fn missing_version_is_named() {
    assert_swarm_error(&probe_without(&["v"]), K::MissingField, Some("v"));
}

#[test]
fn the_old_versions_and_a_newer_one_are_unsupported() {
    // Version 1 had no `answers` and `acks`: its leases were measured differently. Version 2
    // had one emergency-stop key: its releases would land where ours only engage.
    for version in [1, 2, 4] {
        assert_swarm_error(&with("probe", |v| v["v"] = json!(version)), K::UnsupportedVersion, Some("v"));
    }
}

#[test]
fn version_as_string_is_unsupported() {
    assert_swarm_error(&with("probe", |v| v["v"] = json!("3")), K::UnsupportedVersion, Some("v"));
}

#[test]
fn missing_kind_is_named() {
    assert_swarm_error(&probe_without(&["kind"]), K::MissingField, Some("kind"));
}

#[test]
fn kind_must_be_a_string() {
    assert_swarm_error(&with("probe", |v| v["kind"] = json!(5)), K::WrongType, Some("kind"));
}

#[test]
fn unknown_kind_is_refused() {
    assert_swarm_error(&with("probe", |v| v["kind"] = json!("teleport")), K::UnknownKind, Some("kind"));
}

#[test]
fn sim_kind_is_unknown_to_the_swarm_decoder_and_back() {
    assert_swarm_error(&with("scan", |_| {}), K::UnknownKind, Some("kind"));
    assert_sim_error(&with("probe", |_| {}), K::UnknownKind, Some("kind"));
}

#[test]
fn missing_pose_is_named() {
    assert_swarm_error(&probe_without(&["pose"]), K::MissingField, Some("pose"));
}

#[test]
fn missing_nested_field_is_named_with_its_path() {
    assert_swarm_error(&probe_without(&["pose", "theta"]), K::MissingField, Some("pose.theta"));
}

#[test]
fn unknown_top_level_field_is_refused() {
    assert_swarm_error(&with("probe", |v| v["extra"] = json!(1)), K::UnknownField, Some("extra"));
}

#[test]
fn unknown_nested_field_is_refused() {
    assert_swarm_error(&with("probe", |v| v["pose"]["z"] = json!(0.0)), K::UnknownField, Some("pose.z"));
}

#[test]
fn nan_token_as_python_writes_it_is_non_finite() {
    let text = String::from_utf8(with("probe", |_| {})).unwrap().replace("\"x\":0.742", "\"x\":NaN");
    assert_swarm_error(text.as_bytes(), K::NonFinite, Some("x"));
}

#[test]
fn infinity_token_is_non_finite() {
    let text = String::from_utf8(with("probe", |_| {}))
        .unwrap()
        .replace("\"theta\":1.5707963267948966", "\"theta\":-Infinity");
    assert_swarm_error(text.as_bytes(), K::NonFinite, Some("theta"));
}

#[test]
fn overflowing_literal_is_non_finite() {
    let text = String::from_utf8(with("probe", |_| {})).unwrap().replace("\"y\":-0.311", "\"y\":1e999");
    assert_swarm_error(text.as_bytes(), K::NonFinite, Some("y"));
}

#[test]
fn null_where_a_number_belongs_is_non_finite() {
    assert_swarm_error(&with("probe", |v| v["pose"]["y"] = Value::Null), K::NonFinite, Some("pose.y"));
}

#[test]
fn nan_inside_a_covariance_is_non_finite() {
    assert_swarm_error(&with("probe", |v| v["covariance"][2][0] = Value::Null), K::NonFinite, Some("covariance[2][0]"));
}

#[test]
fn negative_variance_is_named_by_its_cell() {
    assert_swarm_error(
        &with("probe", |v| v["covariance"][1][1] = json!(-1e-4)),
        K::NegativeVariance,
        Some("covariance[1][1]"),
    );
}

#[test]
fn asymmetric_covariance_is_refused() {
    assert_swarm_error(&with("probe", |v| v["covariance"][0][1] = json!(2e-5)), K::NotSymmetric, Some("covariance"));
}

#[test]
fn indefinite_covariance_is_refused() {
    assert_swarm_error(
        &with("probe", |v| v["covariance"] = json!([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])),
        K::NotPositiveSemiDefinite,
        Some("covariance"),
    );
}

#[test]
fn covariance_with_two_rows_is_out_of_range() {
    assert_swarm_error(
        &with("probe", |v| v["covariance"] = json!([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])),
        K::OutOfRange,
        Some("covariance"),
    );
}

#[test]
fn covariance_cell_as_string_is_wrong_type() {
    assert_swarm_error(
        &with("probe", |v| v["covariance"][0][1] = json!("0.1")),
        K::WrongType,
        Some("covariance[0][1]"),
    );
}

#[test]
fn negative_robot_id_is_out_of_range() {
    assert_swarm_error(&with("probe", |v| v["robot_id"] = json!(-1)), K::OutOfRange, Some("robot_id"));
}

#[test]
fn robot_id_over_u32_is_out_of_range() {
    assert_swarm_error(&with("probe", |v| v["robot_id"] = json!(4_294_967_296u64)), K::OutOfRange, Some("robot_id"));
}

#[test]
fn fractional_robot_id_is_out_of_range() {
    assert_swarm_error(&with("probe", |v| v["robot_id"] = json!(1.5)), K::OutOfRange, Some("robot_id"));
}

#[test]
fn robot_id_as_string_is_wrong_type() {
    assert_swarm_error(&with("probe", |v| v["robot_id"] = json!("3")), K::WrongType, Some("robot_id"));
}

#[test]
fn negative_stamp_is_out_of_range() {
    assert_swarm_error(&with("probe", |v| v["stamp"] = json!(-5)), K::OutOfRange, Some("stamp"));
}

#[test]
fn unknown_pose_source_is_out_of_range() {
    assert_swarm_error(&with("probe", |v| v["source"] = json!("magic")), K::OutOfRange, Some("source"));
}

#[test]
fn pose_as_array_is_wrong_type() {
    assert_swarm_error(&with("probe", |v| v["pose"] = json!([0.0, 0.0, 0.0])), K::WrongType, Some("pose"));
}

#[test]
fn path_over_1000_waypoints_is_refused() {
    let payload = with("path_following", |v| {
        v["paths"][1]["waypoints"] =
            Value::Array(vec![json!({"x": 0.0, "y": 0.0, "theta": 0.0}); MAX_PATH_WAYPOINTS + 1]);
    });
    assert_swarm_error(&payload, K::TooManyItems, Some("paths[1].waypoints"));
}

#[test]
fn path_of_exactly_1000_waypoints_is_accepted() {
    let payload = with("path_following", |v| {
        v["paths"][1]["waypoints"] = Value::Array(vec![json!({"x": 0.0, "y": 0.0, "theta": 0.0}); MAX_PATH_WAYPOINTS]);
    });
    assert!(SwarmMessage::decode(&payload).is_ok());
}

#[test]
fn nan_deep_in_a_path_is_named_with_its_path() {
    let payload = with("path_following", |v| v["paths"][0]["waypoints"][1]["y"] = Value::Null);
    assert_swarm_error(&payload, K::NonFinite, Some("paths[0].waypoints[1].y"));
}

#[test]
fn priority_queue_longer_than_the_swarm_is_refused() {
    let payload = with("task_conflict", |v| v["priority_queue"] = Value::Array(vec![json!(1); MAX_SWARM_ROBOTS + 1]));
    assert_swarm_error(&payload, K::TooManyItems, Some("priority_queue"));
}

#[test]
fn negative_radius_is_out_of_range() {
    assert_swarm_error(&with("object_detected", |v| v["radius_m"] = json!(-0.1)), K::OutOfRange, Some("radius_m"));
}

#[test]
fn negative_radius_variance_is_refused() {
    assert_swarm_error(
        &with("object_detected", |v| v["radius_variance_m2"] = json!(-1e-6)),
        K::NegativeVariance,
        Some("radius_variance_m2"),
    );
}

#[test]
fn negative_position_variance_of_an_object_is_refused() {
    assert_swarm_error(
        &with("object_detected", |v| v["position_covariance"][0][0] = json!(-1.0)),
        K::NegativeVariance,
        Some("position_covariance[0][0]"),
    );
}

#[test]
fn scan_points_that_are_not_base64_are_refused() {
    assert_sim_error(&with("scan", |v| v["points"] = json!("not base64!")), K::BadEncoding, Some("points"));
}

#[test]
fn scan_points_that_are_not_whole_records_are_refused() {
    assert_sim_error(&with("scan", |v| v["points"] = json!("AAAAAAAAAAAAAAAAAAAA")), K::BadEncoding, Some("points"));
}

fn packed(points: &[(f32, f32, u32)]) -> String {
    use base64::Engine as _;
    let mut bytes = Vec::new();
    for (angle, range, offset) in points {
        bytes.extend_from_slice(&angle.to_le_bytes());
        bytes.extend_from_slice(&range.to_le_bytes());
        bytes.extend_from_slice(&offset.to_le_bytes());
        bytes.push(0);
    }
    base64::engine::general_purpose::STANDARD.encode(bytes)
}

#[test]
fn nan_range_inside_packed_scan_is_named() {
    assert_sim_error(
        &with("scan", |v| v["points"] = json!(packed(&[(0.0, f32::NAN, 0)]))),
        K::NonFinite,
        Some("points[0].range_m"),
    );
}

#[test]
fn negative_range_inside_packed_scan_is_out_of_range() {
    assert_sim_error(
        &with("scan", |v| v["points"] = json!(packed(&[(0.0, 1.0, 0), (0.1, -1.0, 5)]))),
        K::OutOfRange,
        Some("points[1].range_m"),
    );
}

#[test]
fn scan_time_running_backwards_is_refused() {
    assert_sim_error(
        &with("scan", |v| v["points"] = json!(packed(&[(0.0, 1.0, 10), (0.1, 1.0, 5)]))),
        K::OutOfRange,
        Some("points[1].offset_ns"),
    );
}

#[test]
fn ax12_position_beyond_1023_is_refused() {
    assert_sim_error(
        &with("wheel_readings", |v| v["wheels"][2]["position_raw"] = json!(1024)),
        K::OutOfRange,
        Some("wheels[2].position_raw"),
    );
}

#[test]
fn more_than_eight_wheel_commands_are_refused() {
    assert_sim_error(
        &with("wheel_commands", |v| v["moving_speed_raw"] = json!([0, 0, 0, 0, 0, 0, 0, 0, 0])),
        K::TooManyItems,
        Some("moving_speed_raw"),
    );
}

#[test]
fn moving_speed_word_beyond_2047_is_refused() {
    assert_sim_error(
        &with("wheel_commands", |v| v["moving_speed_raw"][3] = json!(2048)),
        K::OutOfRange,
        Some("moving_speed_raw[3]"),
    );
}

#[test]
fn deeply_nested_json_is_refused_without_overflowing_the_stack() {
    let mut text = String::from("{\"v\":3,\"kind\":\"probe\",\"pose\":");
    text.push_str(&"[".repeat(100_000));
    assert_swarm_error(text.as_bytes(), K::Syntax, None);
}

mod on_key {
    use super::*;

    fn lab() -> SwarmName {
        SwarmName::new("lab").expect("valid")
    }

    #[test]
    fn probe_on_a_task_key_is_refused() {
        let err = decode_on_key(&lab(), "swarm/lab/robot/3/task", &with("probe", |_| {})).unwrap_err();
        assert_eq!(err.kind(), K::KindNotAllowedOnKey);
    }

    #[test]
    fn spoofed_robot_id_is_refused() {
        let err = decode_on_key(&lab(), "swarm/lab/robot/4/probe", &with("probe", |_| {})).unwrap_err();
        assert_eq!(err, DecodeError::KeyIdMismatch { key_id: RobotId(4), payload_id: RobotId(3) });
        assert_eq!(err.field(), Some("robot_id"));
    }

    #[test]
    fn unknown_key_is_refused() {
        let err = decode_on_key(&lab(), "swarm/lab/robot/3/teleport", &with("probe", |_| {})).unwrap_err();
        assert_eq!(err.kind(), K::BadKey);
    }

    #[test]
    fn payload_on_a_liveliness_key_is_refused() {
        let err = decode_on_key(&lab(), "swarm/lab/alive/3", &with("probe", |_| {})).unwrap_err();
        assert_eq!(err.kind(), K::KindNotAllowedOnKey);
    }

    #[test]
    fn swarm_message_on_a_sim_key_is_refused() {
        let err = decode_on_key(&lab(), "sim/lab/robot/3/scan", &with("probe", |_| {})).unwrap_err();
        assert_eq!(err.kind(), K::UnknownKind);
    }

    #[test]
    fn ground_truth_of_another_robot_is_refused() {
        let err = decode_on_key(&lab(), "swarm/lab/groundtruth/9", &with("ground_truth", |_| {})).unwrap_err();
        assert_eq!(err.kind(), K::KeyIdMismatch);
    }

    #[test]
    fn an_estop_must_do_what_its_key_says() {
        let engage = with("estop", |v| v["engaged"] = json!(true));
        let release = with("estop", |v| v["engaged"] = json!(false));
        assert!(decode_on_key(&lab(), "swarm/lab/estop/engage", &engage).is_ok());
        assert!(decode_on_key(&lab(), "swarm/lab/estop/release", &release).is_ok());
        for (key, payload) in [("swarm/lab/estop/engage", &release), ("swarm/lab/estop/release", &engage)] {
            let err = decode_on_key(&lab(), key, payload).unwrap_err();
            assert_eq!(err.kind(), K::EstopKeyMismatch, "{key}");
            assert_eq!(err.field(), Some("engaged"));
        }
        let err = decode_on_key(&lab(), "swarm/lab/estop", &engage).unwrap_err();
        assert_eq!(err.kind(), K::BadKey);
    }
}

mod encoder {
    use super::*;

    fn probe() -> Probe {
        let Some((_, SwarmMessage::Probe(p))) = swarm_examples().into_iter().next() else {
            panic!("first example is a probe")
        };
        p
    }

    #[test]
    fn nan_in_a_pose_is_refused_naming_the_field() {
        let mut p = probe();
        p.pose.y = f64::NAN;
        let EncodeError::Invalid(err) = SwarmMessage::from(p).encode().unwrap_err();
        assert_eq!((err.kind(), err.field()), (K::NonFinite, Some("pose.y")));
    }

    #[test]
    fn infinite_radius_is_refused() {
        let Some((_, SwarmMessage::ObjectDetected(mut m))) = swarm_examples().into_iter().nth(2) else {
            panic!("third example")
        };
        m.radius_m = f64::INFINITY;
        let EncodeError::Invalid(err) = SwarmMessage::from(m).encode().unwrap_err();
        assert_eq!((err.kind(), err.field()), (K::NonFinite, Some("radius_m")));
    }

    #[test]
    fn path_over_the_limit_is_refused() {
        let path = PathFollowing {
            robot_id: RobotId(1),
            incarnation: 1,
            message_id: 1,
            term: 1,
            stamp: Stamp(1),
            paths: vec![RobotPath {
                robot_id: RobotId(2),
                depart_ns: Stamp(0),
                waypoints: vec![Pose2::default(); MAX_PATH_WAYPOINTS + 1],
            }],
            acks: Vec::new(),
        };
        let EncodeError::Invalid(err) = SwarmMessage::from(path).encode().unwrap_err();
        assert_eq!((err.kind(), err.field()), (K::TooManyItems, Some("paths[0].waypoints")));
    }

    #[test]
    fn covariance_constructor_refuses_nan_and_negative_variance() {
        assert_eq!(Covariance3::from_diagonal([f64::NAN, 0.0, 0.0]).unwrap_err().kind(), K::NonFinite);
        assert_eq!(Covariance3::from_diagonal([0.0, -1.0, 0.0]).unwrap_err().kind(), K::NegativeVariance);
    }

    #[test]
    fn scan_with_nan_range_is_refused() {
        let scan = Scan {
            robot_id: RobotId(1),
            incarnation: 1,
            message_id: 1,
            stamp: Stamp(1),
            range_min_m: 0.0,
            range_max_m: 10.0,
            points: ScanPoints(vec![ScanPoint { angle_rad: 0.0, range_m: f32::NAN, offset_ns: 0, intensity: 0 }]),
        };
        let EncodeError::Invalid(err) = SimMessage::from(scan).encode().unwrap_err();
        assert_eq!((err.kind(), err.field()), (K::NonFinite, Some("points[0].range_m")));
    }
}
