//! The whole pipeline on rendered frames (calibration from rendered ChArUco views, registration
//! from rendered floor anchors, then robots at random poses): millimetre poses for both marker
//! families, and centimetres lost when the marker's height is ignored, so the parallax
//! correction is real.

use overhead_cam::detect::FamilySpec;
use overhead_cam::eval::{evaluate, EvalConfig};
use overhead_cam::profile::CameraProfile;

fn quick(family: &str, ignore_height: bool) -> overhead_cam::eval::EvalReport {
    let ideal = CameraProfile::load("ideal").expect("built in");
    let mut config = EvalConfig::standard(family.parse::<FamilySpec>().expect("family"), 4, ideal);
    config.calibration_views = 15;
    config.ignore_height = ignore_height;
    evaluate(&config).expect("the pipeline runs")
}

#[test]
fn apriltag_poses_are_millimetre_accurate_and_ignoring_height_costs_centimetres() {
    let corrected = quick("tag36h11", false);
    assert_eq!(corrected.detected, corrected.expected, "{corrected:?}");
    assert_eq!(corrected.misread, 0, "{corrected:?}");
    // Measured 0.23 mm median, 0.36 mm max, 0.058° (4 frames, 15 calibration views).
    assert!(corrected.position_err_mm_median < 0.6 && corrected.position_err_mm_max < 1.0, "{corrected:?}");
    assert!(corrected.heading_err_deg_median < 0.15, "{corrected:?}");
    // Measured 28.6 mm median, 39.9 mm max.
    let flat = quick("tag36h11", true);
    assert!(
        flat.position_err_mm_median > 14.0,
        "ignoring the 10 cm height only cost {} mm",
        flat.position_err_mm_median
    );
    assert!(flat.position_err_mm_max > 30.0, "{flat:?}");
}

#[test]
fn aruco_poses_are_millimetre_accurate() {
    let report = quick("aruco:DICT_6X6_250", false);
    assert_eq!(report.detected, report.expected, "{report:?}");
    // Measured 0.20 mm median, 0.31 mm max, 0.112°.
    assert!(report.position_err_mm_median < 0.6 && report.position_err_mm_max < 1.0, "{report:?}");
    assert!(report.heading_err_deg_median < 0.3, "{report:?}");
}

/// A few frames under the webcam profile, robots driving at 0.3 m/s through the exposure.
fn moving_datasheet(
    service_shutter: Option<overhead_cam::shutter::Shutter>,
    velocity_known: bool,
) -> overhead_cam::eval::EvalReport {
    let datasheet = CameraProfile::load("datasheet").expect("built in");
    let mut config = EvalConfig::standard("tag36h11".parse::<FamilySpec>().expect("family"), FRAMES, datasheet);
    config.calibration_views = 15;
    config.speed_m_s = 0.3;
    config.service_shutter = service_shutter;
    config.velocity_known = velocity_known;
    evaluate(&config).expect("the pipeline runs")
}

const FRAMES: usize = 4;

#[test]
fn under_the_webcam_profile_moving_robots_are_fixed_to_millimetres_at_their_rows_time() {
    let report = moving_datasheet(None, true);
    assert_eq!(report.detected_intact, report.expected_intact, "{report:?}");
    assert_eq!(report.misread, 0, "{report:?}");
    assert!(report.position_err_mm_median < 1.5 && report.position_err_mm_max < 3.0, "{report:?}");
    // Told a global shutter exposing at the frame's stamp, the same fixes are stamped 10-40 ms
    // early: at 0.3 m/s, millimetres off.
    let unstamped = moving_datasheet(Some(overhead_cam::shutter::Shutter::INSTANT), true);
    eprintln!(
        "at the rows' time: median {:.2} mm, max {:.2} mm; at the frame's stamp: median {:.2} mm",
        report.position_err_mm_median, report.position_err_mm_max, unstamped.position_err_mm_median
    );
    assert!(unstamped.position_err_mm_median > 4.0, "{unstamped:?}");
}

#[test]
fn the_rolling_shutters_shear_is_undone_with_the_robots_velocity() {
    let told = moving_datasheet(None, true);
    let untold = moving_datasheet(None, false);
    eprintln!(
        "heading median with the velocity {:.3} deg, without {:.3} deg",
        told.heading_err_deg_median, untold.heading_err_deg_median
    );
    // Measured 0.063° told and 0.108° untold (the shear of 0.3 m/s across 30 ms of readout
    // turns the fitted square by up to 0.15°).
    assert!(told.heading_err_deg_median < 0.085, "{told:?}");
    assert!(untold.heading_err_deg_median > 0.09, "{untold:?}");
    assert!(untold.heading_err_deg_median > 1.3 * told.heading_err_deg_median);
}
