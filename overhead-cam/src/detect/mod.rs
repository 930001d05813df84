//! Marker detection behind one [`Detection`] type: AprilTag families through libapriltag and
//! ArUco dictionaries (predefined or from an OpenCV YAML file) through OpenCV's aruco module.

use std::path::PathBuf;
use std::str::FromStr;

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::image::{GrayImage, Window};
use crate::render::Texture;

mod apriltag_family;
mod aruco_family;

pub use apriltag_family::AprilTagDetector;
pub(crate) use aruco_family::dictionary as aruco_dictionary;
pub use aruco_family::ArucoDetector;

/// One marker found in an image.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Detection {
    /// The family as written on the command line (`tag36h11`, `aruco:DICT_6X6_250`…).
    pub family: String,
    /// The marker's id in its family.
    pub id: u32,
    /// Corners in pixels, in the order the library reports them.
    pub corners: [[f64; 2]; 4],
    /// AprilTag's decision margin; `None` for ArUco (OpenCV 4.6 reports no quality).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub quality: Option<f64>,
}

/// Which markers to look for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FamilySpec {
    /// An AprilTag family by libapriltag's name (`tag36h11`, `tag25h9`, `tagStandard41h12`…).
    AprilTag(String),
    /// An ArUco dictionary predefined in OpenCV (`DICT_6X6_250`…).
    ArucoPredefined(String),
    /// An ArUco dictionary from an OpenCV YAML file (`nmarkers`, `markersize`, `marker_N`).
    ArucoFile(PathBuf),
}

/// The AprilTag families libapriltag ships.
pub const APRILTAG_FAMILIES: [&str; 8] = [
    "tag16h5",
    "tag25h9",
    "tag36h11",
    "tagCircle21h7",
    "tagCircle49h12",
    "tagStandard41h12",
    "tagStandard52h13",
    "tagCustom48h12",
];

/// OpenCV's predefined ArUco dictionaries, in the order of its enum.
pub const ARUCO_DICTIONARIES: [&str; 21] = [
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
];

impl FromStr for FamilySpec {
    type Err = DetectError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if let Some(dictionary) = text.strip_prefix("aruco:") {
            if ARUCO_DICTIONARIES.contains(&dictionary) {
                return Ok(FamilySpec::ArucoPredefined(dictionary.to_owned()));
            }
            if dictionary.ends_with(".yml") || dictionary.ends_with(".yaml") || dictionary.contains('/') {
                return Ok(FamilySpec::ArucoFile(PathBuf::from(dictionary)));
            }
            return Err(DetectError::UnknownFamily(format!(
                "{text}: not an OpenCV dictionary ({}) nor a .yml file",
                ARUCO_DICTIONARIES.join(", ")
            )));
        }
        if APRILTAG_FAMILIES.contains(&text) {
            return Ok(FamilySpec::AprilTag(text.to_owned()));
        }
        Err(DetectError::UnknownFamily(format!(
            "{text}: expected an AprilTag family ({}) or aruco:DICTIONARY or aruco:FILE.yml",
            APRILTAG_FAMILIES.join(", ")
        )))
    }
}

impl std::fmt::Display for FamilySpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FamilySpec::AprilTag(name) => write!(f, "{name}"),
            FamilySpec::ArucoPredefined(name) => write!(f, "aruco:{name}"),
            FamilySpec::ArucoFile(path) => write!(f, "aruco:{}", path.display()),
        }
    }
}

/// Detector parameters (the `[detector]` table of the config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorConfig {
    /// AprilTag: quads are found on an image decimated by this factor (corners are refined at
    /// full resolution). ArUco ignores it.
    pub decimation: f32,
    /// Worker threads of the library (1: single-threaded).
    pub threads: u8,
    /// AprilTag: snap quad edges to the image gradient. ArUco: sub-pixel corner refinement.
    pub refine: bool,
    /// AprilTag: Gaussian blur σ before quad detection (0: none).
    pub quad_sigma: f32,
    /// AprilTag: bit errors corrected when decoding.
    pub max_bit_errors: u8,
    /// ArUco: half-size of the sub-pixel refinement window, pixels.
    pub refine_window_px: i32,
    /// ArUco: how corners are refined when `refine` is on.
    pub aruco_refinement: ArucoRefinement,
}

/// OpenCV's ArUco corner refinement methods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArucoRefinement {
    /// `cornerSubPix` around each corner.
    Subpix,
    /// Lines fitted to the marker's contour.
    Contour,
    /// AprilTag's edge refinement.
    Apriltag,
}

impl FromStr for ArucoRefinement {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        match text {
            "subpix" => Ok(ArucoRefinement::Subpix),
            "contour" => Ok(ArucoRefinement::Contour),
            "apriltag" => Ok(ArucoRefinement::Apriltag),
            other => Err(format!("{other}: expected subpix, contour or apriltag")),
        }
    }
}

impl Default for DetectorConfig {
    fn default() -> Self {
        DetectorConfig {
            decimation: 2.0,
            threads: 1,
            refine: true,
            quad_sigma: 0.0,
            max_bit_errors: 2,
            refine_window_px: 2,
            aruco_refinement: ArucoRefinement::Subpix,
        }
    }
}

/// What can go wrong while detecting.
#[derive(Debug, thiserror::Error)]
pub enum DetectError {
    /// The family or dictionary name is unknown.
    #[error("unknown marker family {0}")]
    UnknownFamily(String),
    /// A custom dictionary file could not be read.
    #[error("ArUco dictionary {path}: {detail}")]
    Dictionary {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
    /// The marker id does not exist in the family.
    #[error("marker id {id} is not in {family} (it has {count})")]
    NoSuchMarker {
        /// The family.
        family: String,
        /// The id asked for.
        id: u32,
        /// How many markers the family has.
        count: u32,
    },
    /// The library failed.
    #[error("{library}: {detail}")]
    Library {
        /// `libapriltag` or `OpenCV`.
        library: &'static str,
        /// What it said.
        detail: String,
    },
}

impl From<opencv::Error> for DetectError {
    fn from(error: opencv::Error) -> Self {
        DetectError::Library { library: "OpenCV", detail: error.to_string() }
    }
}

/// A detector for one family.
#[derive(Debug)]
pub enum MarkerDetector {
    /// libapriltag.
    AprilTag(AprilTagDetector),
    /// OpenCV aruco.
    Aruco(ArucoDetector),
}

impl MarkerDetector {
    /// A detector for `family` with `config`.
    pub fn new(family: &FamilySpec, config: &DetectorConfig) -> Result<Self, DetectError> {
        Ok(match family {
            FamilySpec::AprilTag(name) => MarkerDetector::AprilTag(AprilTagDetector::new(name, config)?),
            FamilySpec::ArucoPredefined(_) | FamilySpec::ArucoFile(_) => {
                MarkerDetector::Aruco(ArucoDetector::new(family, config)?)
            }
        })
    }

    /// Every marker of the family in the whole image.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<Detection>, DetectError> {
        match self {
            MarkerDetector::AprilTag(d) => d.detect(image),
            MarkerDetector::Aruco(d) => d.detect(image),
        }
    }

    /// Every marker inside `window`, corners in the whole image's pixels.
    pub fn detect_in(&mut self, image: &GrayImage, window: &Window) -> Result<Vec<Detection>, DetectError> {
        let crop = image.crop(window);
        let mut found = self.detect(&crop)?;
        for detection in &mut found {
            for corner in &mut detection.corners {
                corner[0] += window.x as f64;
                corner[1] += window.y as f64;
            }
        }
        Ok(found)
    }

    /// The detection's corners in canonical order (the printed marker's top-left, top-right,
    /// bottom-right, bottom-left), whatever order the library reports.
    pub fn canonical_corners(&self, detection: &Detection) -> [Vector2<f64>; 4] {
        let c = detection.corners.map(|[x, y]| Vector2::new(x, y));
        match self {
            // libapriltag wraps counter-clockwise from the bottom-left.
            MarkerDetector::AprilTag(_) => [c[3], c[2], c[1], c[0]],
            // OpenCV reports clockwise from the top-left.
            MarkerDetector::Aruco(_) => c,
        }
    }

    /// The printed marker `id`: its cells with a one-cell white quiet zone, and the ratio of the
    /// whole print's side to the black square's.
    pub fn marker_texture(&self, id: u32) -> Result<(Texture, f64), DetectError> {
        match self {
            MarkerDetector::AprilTag(d) => d.marker_texture(id),
            MarkerDetector::Aruco(d) => d.marker_texture(id),
        }
    }

    /// The family's name as on the command line.
    pub fn family_name(&self) -> &str {
        match self {
            MarkerDetector::AprilTag(d) => d.name(),
            MarkerDetector::Aruco(d) => d.name(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn family_names_parse() {
        assert_eq!("tag36h11".parse::<FamilySpec>().expect("known"), FamilySpec::AprilTag("tag36h11".into()));
        assert_eq!(
            "aruco:DICT_6X6_250".parse::<FamilySpec>().expect("known"),
            FamilySpec::ArucoPredefined("DICT_6X6_250".into())
        );
        assert_eq!(
            "aruco:my_dict.yml".parse::<FamilySpec>().expect("file"),
            FamilySpec::ArucoFile("my_dict.yml".into())
        );
        assert!("tag99h1".parse::<FamilySpec>().is_err());
        assert!("aruco:DICT_9X9_1".parse::<FamilySpec>().is_err());
    }
}
