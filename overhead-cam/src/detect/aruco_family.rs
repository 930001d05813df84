//! ArUco detection through OpenCV 4.6's aruco module (contrib), with predefined dictionaries or
//! one read from an OpenCV YAML file, and printing a marker with OpenCV's `drawMarker`.

use opencv::aruco;
use opencv::core::{FileStorage, FileStorage_READ, Mat, Point2f, Ptr, Vector};
use opencv::prelude::*;

use super::{ArucoRefinement, DetectError, Detection, DetectorConfig, FamilySpec, ARUCO_DICTIONARIES};
use crate::image::GrayImage;
use crate::render::Texture;

/// An OpenCV ArUco detector for one dictionary.
pub struct ArucoDetector {
    name: String,
    dictionary: Ptr<aruco::Dictionary>,
    parameters: Ptr<aruco::DetectorParameters>,
}

impl std::fmt::Debug for ArucoDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ArucoDetector").field("dictionary", &self.name).finish()
    }
}

/// Loads the dictionary a family names.
pub(crate) fn dictionary(family: &FamilySpec) -> Result<Ptr<aruco::Dictionary>, DetectError> {
    match family {
        FamilySpec::ArucoPredefined(name) => {
            let index = ARUCO_DICTIONARIES
                .iter()
                .position(|d| d == name)
                .ok_or_else(|| DetectError::UnknownFamily(name.clone()))?;
            Ok(aruco::get_predefined_dictionary_i32(index as i32)?)
        }
        FamilySpec::ArucoFile(path) => {
            let fail = |detail: String| DetectError::Dictionary { path: path.clone(), detail };
            if !path.is_file() {
                return Err(fail("no such file".into()));
            }
            let storage = FileStorage::new_def(path.as_os_str(), FileStorage_READ).map_err(|e| fail(e.to_string()))?;
            if !storage.is_opened().map_err(|e| fail(e.to_string()))? {
                return Err(fail("OpenCV cannot open it".into()));
            }
            let mut dictionary = aruco::Dictionary::new_def()?;
            let root = storage.root_def()?;
            let read = dictionary.read_dictionary(&root).map_err(|e| fail(e.to_string()))?;
            if !read || dictionary.bytes_list().rows() == 0 || dictionary.marker_size() <= 0 {
                return Err(fail("expected nmarkers, markersize and marker_0… (OpenCV's dictionary format)".into()));
            }
            Ok(Ptr::new(dictionary))
        }
        FamilySpec::AprilTag(name) => Err(DetectError::UnknownFamily(format!("{name} is not an ArUco dictionary"))),
    }
}

impl ArucoDetector {
    /// A detector for an ArUco family.
    pub fn new(family: &FamilySpec, config: &DetectorConfig) -> Result<Self, DetectError> {
        let dictionary = dictionary(family)?;
        let mut parameters = aruco::DetectorParameters::create()?;
        if config.refine {
            parameters.set_corner_refinement_method(match config.aruco_refinement {
                ArucoRefinement::Subpix => aruco::CORNER_REFINE_SUBPIX,
                ArucoRefinement::Contour => aruco::CORNER_REFINE_CONTOUR,
                ArucoRefinement::Apriltag => aruco::CORNER_REFINE_APRILTAG,
            });
            parameters.set_corner_refinement_win_size(config.refine_window_px.max(1));
            parameters.set_corner_refinement_max_iterations(50);
            parameters.set_corner_refinement_min_accuracy(0.01);
        }
        opencv::core::set_num_threads(i32::from(config.threads.max(1)))?;
        Ok(ArucoDetector { name: family.to_string(), dictionary, parameters })
    }

    /// The family's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Every marker of the dictionary in the image.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<Detection>, DetectError> {
        let mat = Mat::new_rows_cols_with_data::<u8>(image.height() as i32, image.width() as i32, image.pixels())?;
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(&mat, &self.dictionary, &mut corners, &mut ids, &self.parameters, &mut rejected)?;
        let mut found = Vec::with_capacity(ids.len());
        for (id, quad) in ids.iter().zip(corners.iter()) {
            if quad.len() != 4 || id < 0 {
                continue;
            }
            let mut c = [[0.0; 2]; 4];
            for (slot, p) in c.iter_mut().zip(quad.iter()) {
                *slot = [f64::from(p.x), f64::from(p.y)];
            }
            found.push(Detection { family: self.name.clone(), id: id as u32, corners: c, quality: None });
        }
        Ok(found)
    }

    /// Marker `id` as printed: its bits and black border with a one-cell white quiet zone, and
    /// the ratio of the print's side to the black square's.
    pub fn marker_texture(&self, id: u32) -> Result<(Texture, f64), DetectError> {
        let count = self.dictionary.bytes_list().rows().max(0) as u32;
        if id >= count {
            return Err(DetectError::NoSuchMarker { family: self.name.clone(), id, count });
        }
        let bits = self.dictionary.marker_size();
        let side = (bits + 2) as usize;
        let mut mat = Mat::default();
        aruco::draw_marker(&self.dictionary, id as i32, side as i32, &mut mat, 1)?;
        let data = mat.data_bytes()?;
        if data.len() != side * side {
            return Err(DetectError::Library {
                library: "OpenCV",
                detail: format!("drawMarker gave {} bytes", data.len()),
            });
        }
        let cells: Vec<bool> = data.iter().map(|&v| v > 127).collect();
        Ok((Texture::from_cells(&cells, side, 1), (side + 2) as f64 / side as f64))
    }
}
