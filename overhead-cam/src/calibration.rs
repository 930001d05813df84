//! Camera intrinsics: OpenCV's YAML calibration files (read and write), and calibration from
//! ChArUco views with OpenCV's aruco module (`interpolateCornersCharuco`,
//! `calibrateCameraCharuco`).

use std::path::Path;

use opencv::aruco;
use opencv::core::{
    FileStorage, FileStorage_FORMAT_YAML, FileStorage_READ, FileStorage_WRITE, Mat, Point2f, Ptr, Size, TermCriteria,
    Vector,
};
use opencv::prelude::*;

use crate::camera::CameraModel;
use crate::cv::{camera_from_mats, camera_matrix, distortion, CvError};
use crate::detect::{DetectError, FamilySpec};
use crate::image::GrayImage;
use crate::render::Texture;

/// What can go wrong while calibrating or reading a calibration.
#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    /// The file is missing, unreadable or lacks a key.
    #[error("{path}: {detail}")]
    File {
        /// The file.
        path: String,
        /// What is wrong.
        detail: String,
    },
    /// Too few usable views.
    #[error("only {usable} of {total} views show enough ChArUco corners (at least {needed} views of ≥ 6 corners are needed)")]
    TooFewViews {
        /// Views with enough corners.
        usable: usize,
        /// Views given.
        total: usize,
        /// Views needed.
        needed: usize,
    },
    /// The images differ in size.
    #[error("view {index} is {got:?}, the first was {expected:?}")]
    SizeMismatch {
        /// Which view.
        index: usize,
        /// Its size.
        got: (usize, usize),
        /// The first view's size.
        expected: (usize, usize),
    },
    /// The dictionary could not be loaded.
    #[error(transparent)]
    Detect(#[from] DetectError),
    /// OpenCV failed.
    #[error(transparent)]
    Cv(#[from] CvError),
}

impl From<opencv::Error> for CalibrationError {
    fn from(error: opencv::Error) -> Self {
        CalibrationError::Cv(CvError::OpenCv(error))
    }
}

/// Reads OpenCV's YAML calibration (`camera_matrix`, `distortion_coefficients`, and
/// `image_width`/`image_height` when present: 0 otherwise, for the caller to set from frames).
pub fn read_calibration(path: &Path) -> Result<CameraModel, CalibrationError> {
    let fail = |detail: String| CalibrationError::File { path: path.display().to_string(), detail };
    if !path.is_file() {
        return Err(fail("no such file".into()));
    }
    let storage = FileStorage::new_def(path.as_os_str(), FileStorage_READ).map_err(|e| fail(e.to_string()))?;
    if !storage.is_opened()? {
        return Err(fail("OpenCV cannot parse it".into()));
    }
    let matrix = |key: &str| -> Result<Mat, CalibrationError> {
        let node = storage.get(key)?;
        if node.empty()? || node.is_none()? {
            return Err(fail(format!("missing key {key}")));
        }
        let mat = node.mat()?;
        if mat.empty() {
            return Err(fail(format!("{key} is not a matrix")));
        }
        Ok(mat)
    };
    let k = matrix("camera_matrix")?;
    let dist = matrix("distortion_coefficients")?;
    let dimension = |key: &str| -> Result<u32, CalibrationError> {
        let node = storage.get(key)?;
        if node.empty()? || node.is_none()? {
            return Ok(0);
        }
        let value = node.to_i32()?;
        u32::try_from(value).map_err(|_| fail(format!("{key} = {value}")))
    };
    let (width, height) = (dimension("image_width")?, dimension("image_height")?);
    camera_from_mats(width, height, &k, &dist).map_err(|e| fail(e.to_string()))
}

/// Writes a calibration in OpenCV's YAML format (readable by OpenCV and by [`read_calibration`]).
pub fn write_calibration(
    path: &Path,
    camera: &CameraModel,
    rms_px: Option<f64>,
    info: &str,
) -> Result<(), CalibrationError> {
    let mut storage = FileStorage::new_def(path.as_os_str(), FileStorage_WRITE | FileStorage_FORMAT_YAML)
        .map_err(|e| CalibrationError::File { path: path.display().to_string(), detail: e.to_string() })?;
    storage.write_i32("image_width", camera.width as i32)?;
    storage.write_i32("image_height", camera.height as i32)?;
    storage.write_mat("camera_matrix", &camera_matrix(camera)?)?;
    storage.write_mat("distortion_coefficients", &distortion(camera)?)?;
    if let Some(rms) = rms_px {
        storage.write_f64("avg_reprojection_error", rms)?;
    }
    storage.write_str("info", info)?;
    storage.release()?;
    Ok(())
}

/// A ChArUco board: a chessboard with ArUco markers in its white squares.
#[derive(Debug, Clone, PartialEq)]
pub struct CharucoBoard {
    /// Squares along x (columns).
    pub squares_x: u32,
    /// Squares along y (rows).
    pub squares_y: u32,
    /// Side of a square, metres.
    pub square_m: f64,
    /// Side of a marker, metres.
    pub marker_m: f64,
    /// The markers' dictionary (an ArUco family).
    pub dictionary: FamilySpec,
}

impl CharucoBoard {
    fn opencv(&self) -> Result<Ptr<aruco::CharucoBoard>, CalibrationError> {
        let dictionary = crate::detect::aruco_dictionary(&self.dictionary)?;
        Ok(aruco::CharucoBoard::create(
            self.squares_x as i32,
            self.squares_y as i32,
            self.square_m as f32,
            self.marker_m as f32,
            &dictionary,
        )?)
    }

    /// The board as printed, `px_per_square` texels per square, no margin.
    pub fn texture(&self, px_per_square: u32) -> Result<Texture, CalibrationError> {
        let mut board = self.opencv()?;
        let size = Size::new((self.squares_x * px_per_square) as i32, (self.squares_y * px_per_square) as i32);
        let mut mat = Mat::default();
        board.draw(size, &mut mat, 0, 1)?;
        let image = crate::cv::gray_from_mat(&mat)?;
        Ok(Texture { width: image.width(), height: image.height(), pixels: image.pixels().to_vec() })
    }
}

/// A finished calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// The camera.
    pub camera: CameraModel,
    /// OpenCV's RMS reprojection error, pixels.
    pub rms_px: f64,
    /// ChArUco corners found in each view (0 for views left out).
    pub corners_per_view: Vec<usize>,
    /// Standard deviations OpenCV estimates for (fx, fy, cx, cy, k1, k2, p1, p2, k3).
    pub std_devs: [f64; 9],
}

/// Calibrates a camera from views of a ChArUco board (OpenCV's default model: k1 k2 p1 p2 k3).
pub fn calibrate_charuco(views: &[GrayImage], board: &CharucoBoard) -> Result<Calibration, CalibrationError> {
    let first = views.first().ok_or(CalibrationError::TooFewViews { usable: 0, total: 0, needed: 3 })?;
    let expected = (first.width(), first.height());
    let cv_board = board.opencv()?;
    let dictionary = crate::detect::aruco_dictionary(&board.dictionary)?;
    let mut parameters = aruco::DetectorParameters::create()?;
    parameters.set_corner_refinement_method(aruco::CORNER_REFINE_NONE);
    let mut all_corners: Vector<Mat> = Vector::new();
    let mut all_ids: Vector<Mat> = Vector::new();
    let mut corners_per_view = Vec::with_capacity(views.len());
    for (index, view) in views.iter().enumerate() {
        let got = (view.width(), view.height());
        if got != expected {
            return Err(CalibrationError::SizeMismatch { index, got, expected });
        }
        let mat = Mat::new_rows_cols_with_data::<u8>(view.height() as i32, view.width() as i32, view.pixels())?;
        let mut marker_corners: Vector<Vector<Point2f>> = Vector::new();
        let mut marker_ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(&mat, &dictionary, &mut marker_corners, &mut marker_ids, &parameters, &mut rejected)?;
        if marker_ids.is_empty() {
            corners_per_view.push(0);
            continue;
        }
        let mut charuco_corners = Mat::default();
        let mut charuco_ids = Mat::default();
        let found = aruco::interpolate_corners_charuco(
            &marker_corners,
            &marker_ids,
            &mat,
            &cv_board,
            &mut charuco_corners,
            &mut charuco_ids,
            &opencv::core::no_array(),
            &opencv::core::no_array(),
            2,
        )?;
        let found = found.max(0) as usize;
        if found >= 6 {
            all_corners.push(charuco_corners);
            all_ids.push(charuco_ids);
            corners_per_view.push(found);
        } else {
            corners_per_view.push(0);
        }
    }
    let usable = all_corners.len();
    if usable < 3 {
        return Err(CalibrationError::TooFewViews { usable, total: views.len(), needed: 3 });
    }
    let mut k = Mat::default();
    let mut dist = Mat::default();
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let criteria =
        TermCriteria::new(opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS, 100, f64::EPSILON)?;
    let mut std_intrinsics = Mat::default();
    let rms = aruco::calibrate_camera_charuco_extended(
        &all_corners,
        &all_ids,
        &cv_board,
        Size::new(expected.0 as i32, expected.1 as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut std_intrinsics,
        &mut opencv::core::no_array(),
        &mut opencv::core::no_array(),
        0,
        criteria,
    )?;
    let mut std_devs = [f64::NAN; 9];
    for (i, slot) in std_devs.iter_mut().enumerate() {
        if (i as i32) < std_intrinsics.rows() {
            *slot = *std_intrinsics.at::<f64>(i as i32)?;
        }
    }
    let camera = camera_from_mats(expected.0 as u32, expected.1 as u32, &k, &dist)?;
    Ok(Calibration { camera, rms_px: rms, corners_per_view, std_devs })
}
