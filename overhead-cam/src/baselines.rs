//! The two ways of turning markers into poses that this crate does not use, kept to measure
//! against: the seed team's linear pixel-to-floor map, and a 6-DoF PnP per marker
//! (`SOLVEPNP_IPPE_SQUARE`). `overhead-cam eval --method` runs them on the same frames.

use nalgebra::{Isometry3, Matrix3, Vector2, Vector3};
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;
use swarm_protocols::Pose2;

use crate::camera::CameraModel;
use crate::cv::{camera_matrix, distortion, CvError};

/// An affine map from pixels to floor metres fitted to the anchors' centres (no lens model, no
/// height), as the seed team's overhead camera did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearMap {
    /// Rows: x = a·u + b·v + c, y = d·u + e·v + f.
    rows: [[f64; 3]; 2],
}

impl LinearMap {
    /// The least-squares affine map from pixel centres to world points; `None` with fewer than
    /// three non-collinear points.
    pub fn fit(pixels: &[Vector2<f64>], world: &[Vector2<f64>]) -> Option<Self> {
        if pixels.len() < 3 || pixels.len() != world.len() {
            return None;
        }
        let mut normal = Matrix3::zeros();
        let (mut rx, mut ry) = (Vector3::zeros(), Vector3::zeros());
        for (p, w) in pixels.iter().zip(world) {
            let a = Vector3::new(p.x, p.y, 1.0);
            normal += a * a.transpose();
            rx += a * w.x;
            ry += a * w.y;
        }
        let inverse = normal.try_inverse()?;
        let (x, y) = (inverse * rx, inverse * ry);
        Some(LinearMap { rows: [[x[0], x[1], x[2]], [y[0], y[1], y[2]]] })
    }

    /// Where the map puts a pixel.
    pub fn apply(&self, p: Vector2<f64>) -> Vector2<f64> {
        let [a, b] = self.rows;
        Vector2::new(a[0] * p.x + a[1] * p.y + a[2], b[0] * p.x + b[1] * p.y + b[2])
    }

    /// A marker's pose from its canonical corners: the centre through the map, the heading
    /// along the marker's up (bottom edge to top edge).
    pub fn marker_pose(&self, corners: &[Vector2<f64>; 4]) -> Pose2 {
        let centre = self.apply(corners.iter().sum::<Vector2<f64>>() / 4.0);
        let top = self.apply((corners[0] + corners[1]) / 2.0);
        let bottom = self.apply((corners[2] + corners[3]) / 2.0);
        let up = top - bottom;
        Pose2::new(centre.x, centre.y, up.y.atan2(up.x))
    }
}

/// A marker's planar pose from a 6-DoF PnP of its own four corners (IPPE for squares), brought
/// into the world by the registration.
pub fn pnp_marker_pose(
    camera: &CameraModel,
    map_from_camera: &Isometry3<f64>,
    corners: &[Vector2<f64>; 4],
    size_m: f64,
) -> Result<Pose2, CvError> {
    let h = size_m / 2.0;
    // OpenCV's IPPE_SQUARE order: top-left, top-right, bottom-right, bottom-left, with the
    // marker's x to the print's right and y to its top.
    let object: Vector<Point3d> =
        [(-h, h), (h, h), (h, -h), (-h, -h)].iter().map(|&(x, y)| Point3d::new(x, y, 0.0)).collect();
    let image: Vector<Point2d> = corners.iter().map(|c| Point2d::new(c.x, c.y)).collect();
    let (mut rvec, mut tvec) = (Mat::default(), Mat::default());
    calib3d::solve_pnp(
        &object,
        &image,
        &camera_matrix(camera)?,
        &distortion(camera)?,
        &mut rvec,
        &mut tvec,
        false,
        calib3d::SOLVEPNP_IPPE_SQUARE,
    )?;
    let mut r = Mat::default();
    calib3d::rodrigues(&rvec, &mut r, &mut opencv::core::no_array())?;
    let at = |row: i32, col: i32| r.at_2d::<f64>(row, col).copied();
    let up_in_camera = Vector3::new(at(0, 1)?, at(1, 1)?, at(2, 1)?);
    let centre_in_camera = Vector3::new(*tvec.at::<f64>(0)?, *tvec.at::<f64>(1)?, *tvec.at::<f64>(2)?);
    let centre = map_from_camera * nalgebra::Point3::from(centre_in_camera);
    let up = map_from_camera.rotation * up_in_camera;
    Ok(Pose2::new(centre.x, centre.y, up.y.atan2(up.x)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_linear_map_recovers_an_affine_transform() {
        let truth = |p: Vector2<f64>| Vector2::new(0.002 * p.x - 0.0001 * p.y - 1.2, 0.0001 * p.x - 0.002 * p.y + 0.7);
        let pixels = [
            Vector2::new(10.0, 20.0),
            Vector2::new(1200.0, 40.0),
            Vector2::new(600.0, 700.0),
            Vector2::new(50.0, 650.0),
        ];
        let world: Vec<_> = pixels.iter().map(|p| truth(*p)).collect();
        let map = LinearMap::fit(&pixels, &world).expect("fits");
        let p = Vector2::new(333.0, 444.0);
        assert!((map.apply(p) - truth(p)).norm() < 1e-9);
        assert!(LinearMap::fit(&pixels[..2], &world[..2]).is_none());
    }
}
