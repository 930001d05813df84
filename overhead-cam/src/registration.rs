//! Arena registration: the camera's pose in the `map` frame from anchor markers lying at surveyed
//! positions, by OpenCV's solvePnP (IPPE for anchors on one plane) refined with
//! Levenberg–Marquardt over every anchor corner of every frame given.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};
use swarm_protocols::Pose2;
use swarm_robot::se2;

use crate::camera::CameraModel;
use crate::cv::{camera_matrix, distortion, CvError};
use crate::planar::canonical_corners;

/// An anchor marker at a surveyed place (the `[[anchors]]` tables of the config).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Anchor {
    /// Marker id (same family as the robots').
    pub id: u32,
    /// World pose of its centre, `[x_m, y_m, theta_rad]` (θ: where the printed marker's up points).
    pub pose: [f64; 3],
    /// Side of its black square, metres.
    pub size_m: f64,
    /// Height of its surface, metres (0: on the floor).
    #[serde(default)]
    pub height_m: f64,
}

impl Anchor {
    /// Its four corners in the `map` frame, canonical order.
    pub fn corners_in_map(&self) -> [Point3<f64>; 4] {
        let pose = Pose2::new(self.pose[0], self.pose[1], self.pose[2]);
        canonical_corners(self.size_m).map(|m| {
            let p = se2::compose(&pose, &Pose2::new(m.x, m.y, 0.0));
            Point3::new(p.x, p.y, self.height_m)
        })
    }
}

/// The camera's pose and how well it explains the anchors.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    /// The camera's pose in the `map` frame.
    pub map_from_camera: Isometry3<f64>,
    /// RMS reprojection error of the anchor corners, pixels.
    pub rms_px: f64,
    /// Distinct anchors seen.
    pub anchors: usize,
    /// Corner observations used.
    pub corners: usize,
}

/// Why registration failed.
#[derive(Debug, thiserror::Error)]
pub enum RegistrationError {
    /// Too few anchors seen.
    #[error("{0} anchors seen: registration needs at least 2 (4 spread over the arena are better)")]
    TooFewAnchors(usize),
    /// PnP found no pose.
    #[error("solvePnP found no camera pose")]
    NoSolution,
    /// The pose explains the anchors badly.
    #[error("the camera pose leaves {0:.2} px RMS on the anchors: a misplaced anchor or a wrong calibration")]
    PoorFit(f64),
    /// OpenCV failed.
    #[error(transparent)]
    Cv(#[from] CvError),
}

impl From<opencv::Error> for RegistrationError {
    fn from(error: opencv::Error) -> Self {
        RegistrationError::Cv(CvError::OpenCv(error))
    }
}

/// The largest RMS reprojection error accepted, pixels.
pub const MAX_RMS_PX: f64 = 2.0;

/// Registers the camera from anchor observations (anchor, its four image corners in canonical
/// order), possibly the same anchor in several frames.
pub fn register(
    camera: &CameraModel,
    observations: &[(Anchor, [Vector2<f64>; 4])],
) -> Result<Registration, RegistrationError> {
    let mut ids: Vec<u32> = observations.iter().map(|(a, _)| a.id).collect();
    ids.sort_unstable();
    ids.dedup();
    if ids.len() < 2 {
        return Err(RegistrationError::TooFewAnchors(ids.len()));
    }
    let mut object: Vector<Point3d> = Vector::new();
    let mut image: Vector<Point2d> = Vector::new();
    for (anchor, corners) in observations {
        for (world, pixel) in anchor.corners_in_map().iter().zip(corners) {
            object.push(Point3d::new(world.x, world.y, world.z));
            image.push(Point2d::new(pixel.x, pixel.y));
        }
    }
    let coplanar = observations.windows(2).all(|w| (w[0].0.height_m - w[1].0.height_m).abs() < 1e-9);
    let k = camera_matrix(camera)?;
    let d = distortion(camera)?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let method = if coplanar { calib3d::SOLVEPNP_IPPE } else { calib3d::SOLVEPNP_SQPNP };
    if !calib3d::solve_pnp(&object, &image, &k, &d, &mut rvec, &mut tvec, false, method)? {
        return Err(RegistrationError::NoSolution);
    }
    let criteria = TermCriteria::new(opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS, 100, 1e-12)?;
    calib3d::solve_pnp_refine_lm(&object, &image, &k, &d, &mut rvec, &mut tvec, criteria)?;
    let camera_from_world = isometry_from_rt(&rvec, &tvec)?;
    let map_from_camera = camera_from_world.inverse();
    let mut sum = 0.0;
    for (world, pixel) in object.iter().zip(image.iter()) {
        let p = camera_from_world * Point3::new(world.x, world.y, world.z);
        let projected = camera.project(&p).ok_or(RegistrationError::NoSolution)?;
        sum += (projected - Vector2::new(pixel.x, pixel.y)).norm_squared();
    }
    let rms_px = (sum / object.len() as f64).sqrt();
    if !rms_px.is_finite() || rms_px > MAX_RMS_PX {
        return Err(RegistrationError::PoorFit(rms_px));
    }
    Ok(Registration { map_from_camera, rms_px, anchors: ids.len(), corners: object.len() })
}

/// The isometry of an OpenCV rotation vector and translation.
fn isometry_from_rt(rvec: &Mat, tvec: &Mat) -> Result<Isometry3<f64>, RegistrationError> {
    let mut r = Mat::default();
    calib3d::rodrigues(rvec, &mut r, &mut opencv::core::no_array())?;
    let mut m = Matrix3::zeros();
    for row in 0..3 {
        for col in 0..3 {
            m[(row, col)] = *r.at_2d::<f64>(row as i32, col as i32)?;
        }
    }
    let t = Vector3::new(*tvec.at::<f64>(0)?, *tvec.at::<f64>(1)?, *tvec.at::<f64>(2)?);
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    Ok(Isometry3::from_parts(Translation3::from(t), rotation))
}
