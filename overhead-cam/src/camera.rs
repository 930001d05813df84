//! The pinhole camera with Brown–Conrady lens distortion, as OpenCV models it: projection,
//! distortion and its inverse. Pure arithmetic; reading OpenCV's YAML files is `calibration_file`.
//!
//! Frames follow OpenCV: the camera's x points right in the image, y down, z along the optical
//! axis. A normalized point is (x/z, y/z) before distortion.

use nalgebra::{Point3, Vector2, Vector3};

/// Intrinsics and distortion of one camera at one resolution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraModel {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion (k1, k2, p1, p2, k3), OpenCV's order.
    pub distortion: [f64; 5],
}

/// Why a pixel could not be turned into a ray.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum UndistortError {
    /// The pixel is NaN or infinite.
    #[error("pixel ({0}, {1}) is not finite")]
    NotFinite(f64, f64),
    /// The distortion model has no inverse there (far outside the calibrated field).
    #[error("undistortion of pixel ({0:.1}, {1:.1}) did not converge")]
    NoConvergence(f64, f64),
}

impl CameraModel {
    /// A camera without distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraModel { width, height, fx, fy, cx, cy, distortion: [0.0; 5] }
    }

    /// Applies the lens distortion to a normalized point.
    pub fn distort(&self, normalized: Vector2<f64>) -> Vector2<f64> {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (normalized.x, normalized.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// The Jacobian of [`distort`](Self::distort) at a normalized point, row-major.
    fn distort_jacobian(&self, normalized: Vector2<f64>) -> [[f64; 2]; 2] {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let (x, y) = (normalized.x, normalized.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        let dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3);
        [
            [
                radial + 2.0 * x * x * dradial_dr2 + 2.0 * p1 * y + 6.0 * p2 * x,
                2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y,
            ],
            [
                2.0 * x * y * dradial_dr2 + 2.0 * p1 * x + 2.0 * p2 * y,
                radial + 2.0 * y * y * dradial_dr2 + 6.0 * p1 * y + 2.0 * p2 * x,
            ],
        ]
    }

    /// The pixel of a normalized point (distortion applied).
    pub fn pixel_from_normalized(&self, normalized: Vector2<f64>) -> Vector2<f64> {
        let d = self.distort(normalized);
        Vector2::new(self.fx * d.x + self.cx, self.fy * d.y + self.cy)
    }

    /// The pixel where a point in the camera frame appears, or `None` behind the camera.
    pub fn project(&self, point_in_camera: &Point3<f64>) -> Option<Vector2<f64>> {
        if point_in_camera.z <= 1e-9 {
            return None;
        }
        Some(self.pixel_from_normalized(Vector2::new(
            point_in_camera.x / point_in_camera.z,
            point_in_camera.y / point_in_camera.z,
        )))
    }

    /// The normalized point whose distorted image is `pixel` (Gauss–Newton on the distortion,
    /// to 1e-12 of the normalized plane).
    pub fn normalized_from_pixel(&self, pixel: Vector2<f64>) -> Result<Vector2<f64>, UndistortError> {
        if !pixel.x.is_finite() || !pixel.y.is_finite() {
            return Err(UndistortError::NotFinite(pixel.x, pixel.y));
        }
        let target = Vector2::new((pixel.x - self.cx) / self.fx, (pixel.y - self.cy) / self.fy);
        if self.distortion.iter().all(|&k| k == 0.0) {
            return Ok(target);
        }
        let mut guess = target;
        for _ in 0..30 {
            let residual = self.distort(guess) - target;
            if residual.norm() < 1e-12 {
                return Ok(guess);
            }
            let [[a, b], [c, d]] = self.distort_jacobian(guess);
            let det = a * d - b * c;
            if det.abs() < 1e-12 || !det.is_finite() {
                break;
            }
            let step = Vector2::new(d * residual.x - b * residual.y, -c * residual.x + a * residual.y) / det;
            guess -= step;
        }
        let residual = self.distort(guess) - target;
        if residual.norm() < 1e-9 && guess.x.is_finite() && guess.y.is_finite() {
            Ok(guess)
        } else {
            Err(UndistortError::NoConvergence(pixel.x, pixel.y))
        }
    }

    /// The direction (not normalized: z = 1) in the camera frame of the ray through `pixel`.
    pub fn ray_in_camera(&self, pixel: Vector2<f64>) -> Result<Vector3<f64>, UndistortError> {
        let n = self.normalized_from_pixel(pixel)?;
        Ok(Vector3::new(n.x, n.y, 1.0))
    }

    /// The same camera at another resolution (a camera scaled by `factor` in both axes).
    pub fn scaled(&self, factor: f64) -> Self {
        CameraModel {
            width: (f64::from(self.width) * factor).round() as u32,
            height: (f64::from(self.height) * factor).round() as u32,
            fx: self.fx * factor,
            fy: self.fy * factor,
            cx: (self.cx + 0.5) * factor - 0.5,
            cy: (self.cy + 0.5) * factor - 0.5,
            distortion: self.distortion,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> CameraModel {
        CameraModel {
            distortion: [-0.12, 0.04, 0.0008, -0.0005, -0.005],
            ..CameraModel::pinhole(1280, 720, 1000.0, 1002.0, 641.0, 359.0)
        }
    }

    #[test]
    fn undistortion_inverts_distortion_over_the_whole_image() {
        let camera = lens();
        for v in (0..=720).step_by(40) {
            for u in (0..=1280).step_by(40) {
                let pixel = Vector2::new(f64::from(u), f64::from(v));
                let n = camera.normalized_from_pixel(pixel).expect("inside the image");
                let back = camera.pixel_from_normalized(n);
                assert!((back - pixel).norm() < 1e-8, "{pixel:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let camera = lens();
        let p = Vector2::new(0.4, -0.3);
        let j = camera.distort_jacobian(p);
        let h = 1e-7;
        for (axis, step) in [Vector2::new(h, 0.0), Vector2::new(0.0, h)].into_iter().enumerate() {
            let d = (camera.distort(p + step) - camera.distort(p - step)) / (2.0 * h);
            assert!((d.x - j[0][axis]).abs() < 1e-6 && (d.y - j[1][axis]).abs() < 1e-6, "{d:?} vs {j:?}");
        }
    }

    #[test]
    fn projection_and_ray_agree() {
        let camera = lens();
        let point = Point3::new(0.3, -0.2, 2.4);
        let pixel = camera.project(&point).expect("in front");
        let ray = camera.ray_in_camera(pixel).expect("valid");
        let on_ray = ray * point.z;
        assert!((on_ray - point.coords).norm() < 1e-9);
        assert!(camera.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn bad_pixels_are_refused() {
        assert!(matches!(
            lens().normalized_from_pixel(Vector2::new(f64::NAN, 1.0)),
            Err(UndistortError::NotFinite(..))
        ));
    }
}
