//! Real photos (OpenCV's tutorial images, tests/data/opencv-tutorial): every marker of the grid
//! board found with the custom dictionary, the ChArUco photo's markers found, and a calibration
//! from the four ChArUco views close to the one OpenCV computed from them.

use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use overhead_cam::calibration::{calibrate_charuco, read_calibration, write_calibration, CharucoBoard};
use overhead_cam::cv::read_gray;
use overhead_cam::detect::{DetectorConfig, FamilySpec, MarkerDetector};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/opencv-tutorial").join(name)
}

fn ids(family: &str, image: &str) -> Vec<u32> {
    let family: FamilySpec = family.parse().expect("family");
    let mut detector = MarkerDetector::new(&family, &DetectorConfig::default()).expect("detector");
    let mut ids: Vec<u32> =
        detector.detect(&read_gray(&data(image)).expect("image")).expect("detects").iter().map(|d| d.id).collect();
    ids.sort_unstable();
    ids
}

#[test]
fn the_grid_board_shows_all_35_markers_of_the_custom_dictionary() {
    let family = format!("aruco:{}", data("tutorial_dict.yml").display());
    assert_eq!(ids(&family, "gboriginal.png"), (0..35).collect::<Vec<u32>>());
}

#[test]
fn the_charuco_photo_shows_its_17_markers() {
    assert_eq!(ids("aruco:DICT_6X6_250", "choriginal.jpg"), (0..17).collect::<Vec<u32>>());
}

#[test]
fn a_predefined_dictionary_does_not_read_the_custom_markers() {
    // The grid board's markers are not DICT_6X6_250's: at most a stray misread or two.
    assert!(ids("aruco:DICT_6X6_250", "gboriginal.png").len() <= 2);
}

#[test]
fn a_bad_dictionary_file_is_a_clear_error() {
    let err =
        MarkerDetector::new(&FamilySpec::ArucoFile(data("tutorial_camera_params.yml")), &DetectorConfig::default())
            .expect_err("not a dictionary");
    assert!(err.to_string().contains("nmarkers"), "{err}");
    let err = MarkerDetector::new(&FamilySpec::ArucoFile(data("missing.yml")), &DetectorConfig::default())
        .expect_err("missing");
    assert!(err.to_string().contains("no such file"), "{err}");
}

#[test]
fn calibrating_the_four_charuco_views_lands_close_to_opencv() {
    let views: Vec<_> = (0..4).map(|i| read_gray(&data(&format!("img_0{i}.jpg"))).expect("view")).collect();
    let board = CharucoBoard {
        squares_x: 5,
        squares_y: 7,
        square_m: 0.04,
        marker_m: 0.02,
        dictionary: "aruco:DICT_6X6_250".parse().expect("dict"),
    };
    let ours = calibrate_charuco(&views, &board).expect("calibrates");
    let reference = read_calibration(&data("tutorial_camera_charuco.yml")).expect("OpenCV's result");
    assert_eq!(ours.corners_per_view.iter().filter(|&&n| n >= 20).count(), 4, "{:?}", ours.corners_per_view);
    let c = &ours.camera;
    // Four views pin the intrinsics down to a few pixels: ours must agree with OpenCV's
    // within one standard deviation of what the calibration itself reports.
    let sigma = ours.std_devs;
    for (name, got, want, s) in [
        ("fx", c.fx, reference.fx, sigma[0]),
        ("fy", c.fy, reference.fy, sigma[1]),
        ("cx", c.cx, reference.cx, sigma[2]),
        ("cy", c.cy, reference.cy, sigma[3]),
    ] {
        assert!(s.is_finite() && s > 0.0, "{name}: σ {s}");
        assert!((got - want).abs() <= s, "{name}: {got:.2} vs OpenCV's {want:.2} (σ {s:.2})");
    }
    assert!(
        (c.fx / reference.fx - 1.0).abs() < 0.015 && (c.fy / reference.fy - 1.0).abs() < 0.015,
        "{c:?} vs {reference:?}"
    );
    assert!((ours.rms_px - 0.1823).abs() < 0.02, "RMS {} px (OpenCV: 0.182)", ours.rms_px);
    // Where the boards were, the two lenses map pixels alike: a pixel undistorted by OpenCV's
    // model and distorted again by ours lands within 6 px over the central half of the image.
    let mut worst = 0.0f64;
    for v in (120..=360).step_by(24) {
        for u in (160..=480).step_by(32) {
            let pixel = Vector2::new(f64::from(u), f64::from(v));
            let ray = reference.normalized_from_pixel(pixel).expect("undistorts");
            worst = worst.max((c.pixel_from_normalized(ray) - pixel).norm());
        }
    }
    assert!(worst < 6.0, "the models differ by {worst:.2} px");
    eprintln!("ours {c:?}, σ {sigma:?}, rms {:.4}; models differ by ≤ {worst:.2} px in the central half", ours.rms_px);
}

#[test]
fn calibration_files_round_trip_and_read_opencv_layouts() {
    let reference = read_calibration(&data("tutorial_camera_charuco.yml")).expect("1×5 distortion");
    assert_eq!((reference.width, reference.height), (640, 480));
    let other = read_calibration(&data("tutorial_camera_params.yml")).expect("5×1 distortion, no size");
    assert_eq!((other.width, other.height), (0, 0));
    assert!((other.fx - 628.158).abs() < 1e-9 && (other.distortion[2] - 0.00754589).abs() < 1e-12);
    let path = std::env::temp_dir().join(format!("overhead-cam-roundtrip-{}.yml", std::process::id()));
    write_calibration(&path, &reference, Some(0.18), "round trip").expect("writes");
    let back = read_calibration(&path).expect("reads back");
    std::fs::remove_file(&path).ok();
    assert_eq!(back, reference);
    let err = read_calibration(&data("tutorial_dict.yml")).expect_err("not a calibration");
    assert!(err.to_string().contains("camera_matrix"), "{err}");
}
