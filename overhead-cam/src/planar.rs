//! A marker's planar pose from its four image corners: each corner's ray meets the horizontal
//! plane at the marker's height, each point is moved back along the marker's motion to the
//! fix's instant (a rolling shutter reads the corners at their own rows' times), and a rigid 2D
//! fit of the marker square to those four points gives x, y, θ with a covariance from the
//! corners' noise. No 6-DoF PnP per marker (it flips between two solutions when the tag faces
//! the camera).

use nalgebra::{Isometry3, Matrix2, Matrix3, Point3, Vector2, Vector3};

use swarm_protocols::Pose2;
use swarm_robot::se2;

use crate::camera::{CameraModel, UndistortError};

/// An angle brought into (-π, π] (the protocol crate's).
pub use swarm_protocols::wrap_angle;

/// What the fit needs to know about one marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerGeometry {
    /// Side of the black square, metres.
    pub size_m: f64,
    /// Height of the marker's surface above the floor (z = 0), metres.
    pub height_m: f64,
}

/// How a marker moved while the rows that saw it were read out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowMotion {
    /// The marker centre's velocity in `map`, m/s.
    pub velocity_m_s: Vector2<f64>,
    /// Its turn rate, rad/s.
    pub omega_rad_s: f64,
    /// Covariance of (vx, vy, ω): how well the velocity is known.
    pub covariance: Matrix3<f64>,
    /// When each corner (canonical order) was read, seconds after the fix's instant.
    pub corner_dt_s: [f64; 4],
}

impl RowMotion {
    /// Still, or a global shutter: nothing to correct.
    pub const NONE: RowMotion = RowMotion {
        velocity_m_s: Vector2::new(0.0, 0.0),
        omega_rad_s: 0.0,
        covariance: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        corner_dt_s: [0.0; 4],
    };

    /// Moves each corner on the plane back (or on) to the fix's instant.
    fn undo(&self, points: &mut [Vector2<f64>; 4], velocity: &Vector2<f64>, omega: f64) {
        let centre = points.iter().sum::<Vector2<f64>>() / 4.0;
        for (p, dt) in points.iter_mut().zip(self.corner_dt_s) {
            let r = *p - centre;
            *p -= (velocity + Vector2::new(-r.y, r.x) * omega) * dt;
        }
    }
}

/// The result of one marker's fit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarFit {
    /// The marker's pose in the `map` frame (x forward = the printed marker's up).
    pub map_from_marker: Pose2,
    /// Covariance of (x, y, θ): the claimed corner noise through the fit, and the motion's
    /// uncertainty through the rolling shutter's correction.
    pub covariance: Matrix3<f64>,
    /// Root mean square distance of the four corners from the fitted square, metres.
    pub rms_residual_m: f64,
    /// The corners' own noise this fit shows, variance per image coordinate in pixels²: the
    /// residual of an affine fit over its two degrees of freedom. A square seen a little large,
    /// stretched along its blur or sheared by the shutter is no corner noise and turns it not
    /// at all; what no linear map explains comes from the same edge angles that turn it.
    pub shape_var_px2: f64,
    /// The residual of a similarity fit (centre, angle, size) split along each corner's
    /// bisector and across it, pixels² summed over the corners: how a detector's noise leans
    /// (for independent corners of σ_r along, σ_t across, the expectations are
    /// 1.5 σ_r² + 0.5 σ_t² and 0.5 σ_r² + 1.5 σ_t²).
    pub bisector_split_px2: [f64; 2],
    /// Floor metres per image pixel at the marker (its range over the focal length).
    pub metres_per_px: f64,
    /// What the motion's uncertainty adds to the covariance.
    pub motion_covariance: Matrix3<f64>,
    /// The corners on the marker's plane at the fix's instant, `map` frame, canonical order.
    pub corners_in_map: [Vector2<f64>; 4],
    /// The corners' undistorted rays in the camera frame, canonical order (to re-fit the
    /// sighting under another camera pose or height without undistorting again).
    pub rays_in_camera: [Vector3<f64>; 4],
}

/// Why a fit failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum PlanarError {
    /// A corner could not be undistorted.
    #[error(transparent)]
    Undistort(#[from] UndistortError),
    /// A corner's ray runs parallel to the plane or meets it behind the camera.
    #[error("corner {0}'s ray does not meet the plane z = {1} m in front of the camera")]
    MissesPlane(usize, f64),
    /// The fit produced a non-finite pose.
    #[error("the fit is degenerate")]
    Degenerate,
}

/// The marker's corners in its own frame, canonical order: the printed marker's top-left,
/// top-right, bottom-right, bottom-left, seen from above with x = up and y = left.
pub fn canonical_corners(size_m: f64) -> [Vector2<f64>; 4] {
    let h = size_m / 2.0;
    [Vector2::new(h, h), Vector2::new(h, -h), Vector2::new(-h, -h), Vector2::new(-h, h)]
}

/// Where the ray through `pixel` meets the plane z = `height_m` (`map` frame).
pub fn pixel_on_plane(
    camera: &CameraModel,
    map_from_camera: &Isometry3<f64>,
    pixel: Vector2<f64>,
    height_m: f64,
) -> Result<Option<Point3<f64>>, UndistortError> {
    let ray = map_from_camera.rotation * camera.ray_in_camera(pixel)?;
    Ok(intersect_plane(&Point3::from(map_from_camera.translation.vector), &ray, height_m))
}

/// Where the ray `origin + t·direction`, t > 0, meets the plane z = `height_m`.
pub fn intersect_plane(origin: &Point3<f64>, direction: &Vector3<f64>, height_m: f64) -> Option<Point3<f64>> {
    if direction.z.abs() < 1e-12 {
        return None;
    }
    let t = (height_m - origin.z) / direction.z;
    (t > 0.0 && t.is_finite()).then(|| origin + direction * t)
}

/// Fits the marker's planar pose to four image corners in canonical order.
///
/// `corner_sigma_px` is the corner noise the covariance claims (per image coordinate), and
/// `motion` how the marker moved while its corners were read: each corner is moved to the
/// fix's instant before the fit, and the velocity's own uncertainty enters the covariance.
pub fn fit_marker(
    camera: &CameraModel,
    map_from_camera: &Isometry3<f64>,
    corners_px: &[Vector2<f64>; 4],
    marker: &MarkerGeometry,
    corner_sigma_px: f64,
    motion: &RowMotion,
) -> Result<PlanarFit, PlanarError> {
    let origin = Point3::from(map_from_camera.translation.vector);
    let mut rays_in_camera = [Vector3::zeros(); 4];
    for (ray, corner) in rays_in_camera.iter_mut().zip(corners_px) {
        *ray = camera.ray_in_camera(*corner)?;
    }
    let rays = rays_in_camera.map(|r| map_from_camera.rotation * r);
    let read = points_on_plane(&origin, &rays, marker.height_m)?;
    let range_sum: f64 = read.iter().map(|p| (Point3::new(p.x, p.y, marker.height_m) - origin).norm()).sum();
    let at_instant = |velocity: &Vector2<f64>, omega: f64| {
        let mut points = read;
        motion.undo(&mut points, velocity, omega);
        points
    };
    let on_plane = at_instant(&motion.velocity_m_s, motion.omega_rad_s);
    let square = fit_square(&on_plane, marker.size_m);
    if !(square.theta.is_finite()
        && square.centroid.x.is_finite()
        && square.centroid.y.is_finite()
        && square.residual_sq.is_finite()
        && square.shape_residual_sq.is_finite())
    {
        return Err(PlanarError::Degenerate);
    }
    let metres_per_px = (range_sum / 4.0) / camera.fx.min(camera.fy);
    // The correction is linear in the velocity: one unit step per component gives its Jacobian.
    let mut motion_covariance = Matrix3::zeros();
    if motion.covariance.iter().any(|v| *v != 0.0) {
        let pose_of = |velocity: Vector2<f64>, omega: f64| {
            let fit = fit_square(&at_instant(&velocity, omega), marker.size_m);
            Vector3::new(fit.centroid.x, fit.centroid.y, fit.theta)
        };
        let base = Vector3::new(square.centroid.x, square.centroid.y, square.theta);
        let (v, w) = (motion.velocity_m_s, motion.omega_rad_s);
        let columns =
            [pose_of(v + Vector2::x(), w) - base, pose_of(v + Vector2::y(), w) - base, pose_of(v, w + 1.0) - base];
        let columns = columns.map(|mut c| {
            c.z = wrap_angle(c.z);
            c
        });
        let jacobian = Matrix3::from_columns(&columns);
        motion_covariance = jacobian * motion.covariance * jacobian.transpose();
    }
    let mut fit = PlanarFit {
        map_from_marker: Pose2::new(square.centroid.x, square.centroid.y, square.theta),
        covariance: Matrix3::zeros(),
        rms_residual_m: (square.residual_sq / 4.0).sqrt(),
        shape_var_px2: square.shape_residual_sq / 2.0 / (metres_per_px * metres_per_px),
        bisector_split_px2: square.bisector_split_sq.map(|v| v / (metres_per_px * metres_per_px)),
        metres_per_px,
        motion_covariance,
        corners_in_map: on_plane,
        rays_in_camera,
    };
    let var = corner_sigma_px * corner_sigma_px;
    fit.claim_corner_noise(&CornerNoise { position_var_px2: var, across_var_px2: var }, marker.size_m);
    Ok(fit)
}

/// The corner noise a fix claims, per image coordinate in pixels².
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CornerNoise {
    /// The mean over both directions: what moves the position.
    pub position_var_px2: f64,
    /// Across each corner's bisector: the only direction that turns the square.
    pub across_var_px2: f64,
}

impl PlanarFit {
    /// Sets the covariance for independent corners of noise `noise`, on a marker of side
    /// `size_m`, plus the motion's part.
    pub fn claim_corner_noise(&mut self, noise: &CornerNoise, size_m: f64) {
        let m2 = self.metres_per_px * self.metres_per_px;
        let spread: f64 = canonical_corners(size_m).iter().map(|m| m.norm_squared()).sum();
        let position = noise.position_var_px2 * m2 / 4.0;
        self.covariance = Matrix3::from_diagonal(&Vector3::new(position, position, noise.across_var_px2 * m2 / spread))
            + self.motion_covariance;
    }
}

/// Where four rays from `origin` (`map` frame) meet the plane z = `height_m`.
fn points_on_plane(
    origin: &Point3<f64>,
    rays: &[Vector3<f64>; 4],
    height_m: f64,
) -> Result<[Vector2<f64>; 4], PlanarError> {
    let mut on_plane = [Vector2::zeros(); 4];
    for (i, ray) in rays.iter().enumerate() {
        on_plane[i] = intersect_plane(origin, ray, height_m).ok_or(PlanarError::MissesPlane(i, height_m))?.xy().coords;
    }
    Ok(on_plane)
}

/// A square fitted to four points.
struct SquareFit {
    centroid: Vector2<f64>,
    theta: f64,
    /// Sum of squared distances from the rigid square of the given side.
    residual_sq: f64,
    /// Sum of squared distances from the best affine image of the square.
    shape_residual_sq: f64,
    /// The similarity fit's residual along and across the corners' bisectors.
    bisector_split_sq: [f64; 2],
}

/// The rigid fit of the square of side `size_m` (canonical corner order) to four points, and
/// what an affine fit leaves.
fn fit_square(points: &[Vector2<f64>; 4], size_m: f64) -> SquareFit {
    let model = canonical_corners(size_m);
    let centroid = points.iter().sum::<Vector2<f64>>() / 4.0;
    // Model corners are centred on the origin: θ from the summed cross and dot products.
    let (mut cross, mut dot) = (0.0, 0.0);
    let (mut spread_points, mut moment) = (0.0, Matrix2::zeros());
    for (m, q) in model.iter().zip(points) {
        let d = q - centroid;
        cross += m.x * d.y - m.y * d.x;
        dot += m.x * d.x + m.y * d.y;
        spread_points += d.norm_squared();
        moment += d * m.transpose();
    }
    let theta = cross.atan2(dot);
    let (s, c) = theta.sin_cos();
    let residual_sq = model
        .iter()
        .zip(points)
        .map(|(m, q)| (q - (centroid + Vector2::new(c * m.x - s * m.y, s * m.x + c * m.y))).norm_squared())
        .sum();
    // The model's second moment is (spread / 2)·I, so the affine fit A = moment / (spread / 2)
    // explains |moment|²_F / (spread / 2) of the points' spread.
    let half_spread: f64 = model.iter().map(|m| m.norm_squared()).sum::<f64>() / 2.0;
    let shape_residual_sq = (spread_points - moment.norm_squared() / half_spread).max(0.0);
    // The similarity fit: centre, and a·m + b·J·m with a, b from the same sums.
    let (a, b) = (dot / (2.0 * half_spread), cross / (2.0 * half_spread));
    let mut bisector_split_sq = [0.0; 2];
    for (m, q) in model.iter().zip(points) {
        let residual = q - centroid - Vector2::new(a * m.x - b * m.y, b * m.x + a * m.y);
        let along = Vector2::new(c * m.x - s * m.y, s * m.x + c * m.y).normalize();
        let r = residual.dot(&along);
        bisector_split_sq[0] += r * r;
        bisector_split_sq[1] += residual.norm_squared() - r * r;
    }
    SquareFit { centroid, theta, residual_sq, shape_residual_sq, bisector_split_sq }
}

/// The marker's planar pose from its corners' rays (`map` frame) cast from `origin`: the fit
/// of [`fit_marker`] without its covariance, for re-fitting one sighting under other camera
/// poses or marker heights.
pub fn marker_pose_from_rays(
    origin: &Point3<f64>,
    rays_in_map: &[Vector3<f64>; 4],
    marker: &MarkerGeometry,
) -> Result<Pose2, PlanarError> {
    let square = fit_square(&points_on_plane(origin, rays_in_map, marker.height_m)?, marker.size_m);
    if !(square.theta.is_finite() && square.centroid.x.is_finite() && square.centroid.y.is_finite()) {
        return Err(PlanarError::Degenerate);
    }
    Ok(Pose2::new(square.centroid.x, square.centroid.y, square.theta))
}

/// The robot's pose and covariance from its marker's fit and where the marker sits on it.
pub fn robot_pose(fit: &PlanarFit, robot_from_marker: &Pose2) -> (Pose2, Matrix3<f64>) {
    let map_from_robot = se2::compose(&fit.map_from_marker, &se2::inverse(robot_from_marker));
    // map_from_robot = map_from_marker ∘ marker_from_robot; its Jacobian with respect to
    // the marker pose moves the covariance through the lever arm.
    let marker_from_robot = se2::inverse(robot_from_marker);
    let (s, c) = fit.map_from_marker.theta.sin_cos();
    let dx = -s * marker_from_robot.x - c * marker_from_robot.y;
    let dy = c * marker_from_robot.x - s * marker_from_robot.y;
    let jacobian = Matrix3::new(1.0, 0.0, dx, 0.0, 1.0, dy, 0.0, 0.0, 1.0);
    (map_from_robot, jacobian * fit.covariance * jacobian.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn overhead() -> (CameraModel, Isometry3<f64>) {
        let camera = CameraModel {
            distortion: [-0.1, 0.03, 0.0, 0.0, 0.0],
            ..CameraModel::pinhole(1280, 720, 1000.0, 1000.0, 640.0, 360.0)
        };
        // Looking straight down from 2.5 m: camera z = world −z, camera x = world x.
        let rotation = UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), std::f64::consts::PI)
            * UnitQuaternion::from_axis_angle(&nalgebra::Vector3::x_axis(), 0.05);
        (camera, Isometry3::from_parts(Translation3::new(0.1, -0.05, 2.5), rotation))
    }

    fn corners_of(
        camera: &CameraModel,
        map_from_camera: &Isometry3<f64>,
        pose: &Pose2,
        marker: &MarkerGeometry,
    ) -> [Vector2<f64>; 4] {
        canonical_corners(marker.size_m).map(|m| {
            let p = se2::compose(pose, &Pose2::new(m.x, m.y, 0.0));
            camera
                .project(&map_from_camera.inverse_transform_point(&Point3::new(p.x, p.y, marker.height_m)))
                .expect("visible")
        })
    }

    #[test]
    fn exact_corners_give_the_exact_pose() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        for pose in [Pose2::new(0.8, 0.5, 2.0), Pose2::new(-0.9, -0.6, -3.0), Pose2::new(0.0, 0.0, 0.0)] {
            let corners = corners_of(&camera, &map_from_camera, &pose, &marker);
            let fit = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &RowMotion::NONE).expect("fits");
            let got = fit.map_from_marker;
            assert!((got.x - pose.x).abs() < 1e-9 && (got.y - pose.y).abs() < 1e-9, "{got:?} vs {pose:?}");
            assert!(wrap_angle(got.theta - pose.theta).abs() < 1e-9);
            assert!(fit.rms_residual_m < 1e-9);
            // The floor: 0.1 px at ~2.4 m and f = 1000 is 0.24 mm per corner.
            assert!(fit.covariance[(0, 0)].sqrt() > 1e-4 && fit.covariance[(0, 0)].sqrt() < 2e-4);
        }
    }

    #[test]
    fn ignoring_the_height_costs_centimetres_off_axis() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let pose = Pose2::new(0.9, 0.55, 0.3);
        let corners = corners_of(&camera, &map_from_camera, &pose, &marker);
        let flat = fit_marker(
            &camera,
            &map_from_camera,
            &corners,
            &MarkerGeometry { height_m: 0.0, ..marker },
            0.1,
            &RowMotion::NONE,
        )
        .expect("fits");
        let error = ((flat.map_from_marker.x - pose.x).powi(2) + (flat.map_from_marker.y - pose.y).powi(2)).sqrt();
        assert!(error > 0.03, "parallax only {error} m");
    }

    #[test]
    fn the_shape_residual_sees_corner_noise_but_not_a_square_of_another_size() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let pose = Pose2::new(0.2, 0.1, 1.0);
        let mut corners = corners_of(&camera, &map_from_camera, &pose, &marker);
        let clean = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &RowMotion::NONE).expect("fits");
        assert!(clean.shape_var_px2 < 1e-12);
        // Printed 5 % large: the rigid fit's residual sees it, the shape's does not.
        let large = corners_of(&camera, &map_from_camera, &pose, &MarkerGeometry { size_m: 0.084, ..marker });
        let scaled = fit_marker(&camera, &map_from_camera, &large, &marker, 0.1, &RowMotion::NONE).expect("fits");
        assert!(scaled.rms_residual_m > 1e-3 && scaled.shape_var_px2 < 1e-6, "{scaled:?}");
        // Two corners 3 px off: of their 18 px² no affine map explains a quarter, 4.5 px² over
        // two degrees of freedom.
        corners[0].x += 3.0;
        corners[2].y -= 3.0;
        let noisy = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &RowMotion::NONE).expect("fits");
        assert!((noisy.shape_var_px2 - 2.25).abs() < 0.25, "{}", noisy.shape_var_px2);
        // The claim is the σ it is given, not this fit's residual.
        assert!((noisy.covariance[(2, 2)] / clean.covariance[(2, 2)] - 1.0).abs() < 0.01);
        let mut claimed = noisy;
        claimed.claim_corner_noise(&CornerNoise { position_var_px2: 0.01, across_var_px2: 0.04 }, marker.size_m);
        assert!((claimed.covariance[(2, 2)] / noisy.covariance[(2, 2)] - 4.0).abs() < 1e-9);
        assert!((claimed.covariance[(0, 0)] / noisy.covariance[(0, 0)] - 1.0).abs() < 1e-9);
    }

    #[test]
    fn the_bisector_split_finds_noise_that_leans_across_the_corners() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let pose = Pose2::new(-0.3, 0.2, 0.4);
        let truth = corners_of(&camera, &map_from_camera, &pose, &marker);
        let centre = truth.iter().sum::<Vector2<f64>>() / 4.0;
        let (sigma_along, sigma_across) = (0.02, 0.13);
        let mut rng = crate::effects::SplitMix::new(11);
        let (mut split, draws) = ([0.0; 2], 3000);
        for _ in 0..draws {
            let noisy = truth.map(|t| {
                let along = (t - centre).normalize();
                let across = Vector2::new(-along.y, along.x);
                t + along * rng.normal() * sigma_along + across * rng.normal() * sigma_across
            });
            let fit = fit_marker(&camera, &map_from_camera, &noisy, &marker, 0.1, &RowMotion::NONE).expect("fits");
            for (s, v) in split.iter_mut().zip(fit.bisector_split_px2) {
                *s += v / draws as f64;
            }
        }
        let (a2, t2) = (sigma_along * sigma_along, sigma_across * sigma_across);
        let expected = [1.5 * a2 + 0.5 * t2, 0.5 * a2 + 1.5 * t2];
        for (got, want) in split.iter().zip(expected) {
            assert!((got / want - 1.0).abs() < 0.08, "{split:?} against {expected:?}");
        }
    }

    /// The corners of `pose` moving at `velocity` and `omega`, each read `dt` after the instant.
    fn moving_corners(
        camera: &CameraModel,
        map_from_camera: &Isometry3<f64>,
        pose: &Pose2,
        marker: &MarkerGeometry,
        velocity: Vector2<f64>,
        omega: f64,
        dt: [f64; 4],
    ) -> [Vector2<f64>; 4] {
        let mut out = [Vector2::zeros(); 4];
        for (i, m) in canonical_corners(marker.size_m).iter().enumerate() {
            let at = Pose2::new(pose.x + velocity.x * dt[i], pose.y + velocity.y * dt[i], pose.theta + omega * dt[i]);
            let p = se2::compose(&at, &Pose2::new(m.x, m.y, 0.0));
            out[i] = camera
                .project(&map_from_camera.inverse_transform_point(&Point3::new(p.x, p.y, marker.height_m)))
                .expect("visible");
        }
        out
    }

    #[test]
    fn a_rolling_shutters_shear_is_undone_by_the_markers_motion() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let pose = Pose2::new(0.4, -0.3, 0.6);
        // 0.3 m/s across the rows and 1 rad/s, the corners read up to 0.9 ms either side.
        let (velocity, omega) = (Vector2::new(0.3, 0.05), 1.0);
        let dt = [-0.0009, -0.0004, 0.0009, 0.0004];
        let corners = moving_corners(&camera, &map_from_camera, &pose, &marker, velocity, omega, dt);
        let sheared = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &RowMotion::NONE).expect("fits");
        let motion =
            RowMotion { velocity_m_s: velocity, omega_rad_s: omega, covariance: Matrix3::zeros(), corner_dt_s: dt };
        let undone = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &motion).expect("fits");
        let heading_err = |fit: &PlanarFit| wrap_angle(fit.map_from_marker.theta - pose.theta).abs();
        assert!(heading_err(&sheared) > 1e-3, "the shear turns the square: {}", heading_err(&sheared));
        assert!(heading_err(&undone) < 1e-6, "{}", heading_err(&undone));
        let (ex, ey) = (undone.map_from_marker.x - pose.x, undone.map_from_marker.y - pose.y);
        assert!(ex.abs() < 1e-6 && ey.abs() < 1e-6, "within a micrometre: {ex} {ey}");
        // The shear is a linear map of the square: no corner noise.
        assert!(sheared.shape_var_px2 < 1e-3, "{}", sheared.shape_var_px2);
        // A velocity known to σ 0.05 m/s per axis and 0.2 rad/s: the claim's added heading
        // variance matches the spread of fits corrected with velocities drawn that far off.
        let sigmas = Vector3::new(0.05, 0.05, 0.2);
        let unsure = RowMotion { covariance: Matrix3::from_diagonal(&sigmas.component_mul(&sigmas)), ..motion };
        let claimed = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &unsure).expect("fits");
        let added = claimed.covariance - undone.covariance;
        let mut rng = crate::effects::SplitMix::new(7);
        let draws = 2000;
        let mut spread = Matrix3::zeros();
        for _ in 0..draws {
            let off = RowMotion {
                velocity_m_s: velocity + Vector2::new(rng.normal() * sigmas.x, rng.normal() * sigmas.y),
                omega_rad_s: omega + rng.normal() * sigmas.z,
                ..motion
            };
            let fit = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &off).expect("fits");
            let d = Vector3::new(
                fit.map_from_marker.x - pose.x,
                fit.map_from_marker.y - pose.y,
                wrap_angle(fit.map_from_marker.theta - pose.theta),
            );
            spread += d * d.transpose() / draws as f64;
        }
        for k in 0..3 {
            assert!((added[(k, k)] / spread[(k, k)] - 1.0).abs() < 0.15, "{k}: {added} against {spread}");
        }
        assert!(added[(2, 2)].sqrt() > 1e-4, "the heading's claim grows: {}", added[(2, 2)].sqrt());
    }

    #[test]
    fn a_marker_off_the_robot_centre_moves_the_robot_pose() {
        let (camera, map_from_camera) = overhead();
        let marker = MarkerGeometry { size_m: 0.08, height_m: 0.1 };
        let map_from_robot = Pose2::new(0.3, -0.2, 0.7);
        let robot_from_marker = Pose2::new(0.02, -0.01, std::f64::consts::FRAC_PI_2);
        let corners =
            corners_of(&camera, &map_from_camera, &se2::compose(&map_from_robot, &robot_from_marker), &marker);
        let fit = fit_marker(&camera, &map_from_camera, &corners, &marker, 0.1, &RowMotion::NONE).expect("fits");
        let (got, covariance) = robot_pose(&fit, &robot_from_marker);
        assert!((got.x - map_from_robot.x).abs() < 1e-9 && (got.y - map_from_robot.y).abs() < 1e-9);
        assert!(wrap_angle(got.theta - map_from_robot.theta).abs() < 1e-9);
        assert!(covariance[(0, 2)].abs() > 0.0, "the lever arm couples x and θ");
    }

    #[test]
    fn rays_that_miss_the_plane_are_refused() {
        assert!(intersect_plane(&Point3::new(0.0, 0.0, 2.5), &Vector3::new(0.0, 0.0, 1.0), 0.1).is_none());
        assert!(intersect_plane(&Point3::new(0.0, 0.0, 2.5), &Vector3::new(1.0, 0.0, 0.0), 0.1).is_none());
    }
}
