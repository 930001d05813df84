//! AprilTag detection through libapriltag (the `apriltag` crate), and printing a tag from its
//! family's codes (libapriltag's own `apriltag_to_image`).

use apriltag::{Detector, Family, Image};

use super::{DetectError, Detection, DetectorConfig};
use crate::image::GrayImage;
use crate::render::Texture;

/// A libapriltag detector for one family.
pub struct AprilTagDetector {
    name: String,
    detector: Detector,
}

impl std::fmt::Debug for AprilTagDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AprilTagDetector").field("family", &self.name).finish()
    }
}

fn library_error(detail: impl std::fmt::Display) -> DetectError {
    DetectError::Library { library: "libapriltag", detail: detail.to_string() }
}

impl AprilTagDetector {
    /// A detector for the family `name` (libapriltag's names).
    pub fn new(name: &str, config: &DetectorConfig) -> Result<Self, DetectError> {
        let family: Family = name.parse().map_err(|_| DetectError::UnknownFamily(name.to_owned()))?;
        let mut detector = Detector::builder()
            .add_family_bits(family, usize::from(config.max_bit_errors))
            .build()
            .map_err(library_error)?;
        detector.set_decimation(config.decimation.max(1.0));
        detector.set_thread_number(config.threads.max(1));
        detector.set_refine_edges(config.refine);
        detector.set_sigma(config.quad_sigma);
        Ok(AprilTagDetector { name: name.to_owned(), detector })
    }

    /// The family's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Every tag of the family in the image.
    pub fn detect(&mut self, image: &GrayImage) -> Result<Vec<Detection>, DetectError> {
        let (w, h) = (image.width(), image.height());
        let mut buffer =
            Image::zeros_with_alignment(w, h, apriltag::image_buf::DEFAULT_ALIGNMENT_U8).map_err(library_error)?;
        let stride = buffer.stride();
        let data = buffer.as_slice_mut();
        for (row, source) in image.pixels().chunks_exact(w.max(1)).enumerate() {
            data[row * stride..row * stride + w].copy_from_slice(source);
        }
        Ok(self
            .detector
            .detect(&buffer)
            .into_iter()
            .map(|d| Detection {
                family: self.name.clone(),
                id: d.id() as u32,
                corners: d.corners(),
                quality: Some(f64::from(d.decision_margin())),
            })
            .collect())
    }

    /// Tag `id` as printed: the family's full image (white outer ring included) and the ratio of
    /// its side to the black square's.
    pub fn marker_texture(&self, id: u32) -> Result<(Texture, f64), DetectError> {
        print_tag(&self.name, id)
    }
}

/// Renders tag `id` of family `name` with libapriltag.
fn print_tag(name: &str, id: u32) -> Result<(Texture, f64), DetectError> {
    type Create = unsafe extern "C" fn() -> *mut apriltag_sys::apriltag_family_t;
    type Destroy = unsafe extern "C" fn(*mut apriltag_sys::apriltag_family_t);
    let (create, destroy): (Create, Destroy) = match name {
        "tag16h5" => (apriltag_sys::tag16h5_create, apriltag_sys::tag16h5_destroy),
        "tag25h9" => (apriltag_sys::tag25h9_create, apriltag_sys::tag25h9_destroy),
        "tag36h11" => (apriltag_sys::tag36h11_create, apriltag_sys::tag36h11_destroy),
        "tagCircle21h7" => (apriltag_sys::tagCircle21h7_create, apriltag_sys::tagCircle21h7_destroy),
        "tagCircle49h12" => (apriltag_sys::tagCircle49h12_create, apriltag_sys::tagCircle49h12_destroy),
        "tagStandard41h12" => (apriltag_sys::tagStandard41h12_create, apriltag_sys::tagStandard41h12_destroy),
        "tagStandard52h13" => (apriltag_sys::tagStandard52h13_create, apriltag_sys::tagStandard52h13_destroy),
        "tagCustom48h12" => (apriltag_sys::tagCustom48h12_create, apriltag_sys::tagCustom48h12_destroy),
        other => return Err(DetectError::UnknownFamily(other.to_owned())),
    };
    // SAFETY: the family comes from libapriltag's constructor and is destroyed once, below; the
    // tag image is read within its bounds (height × stride) and destroyed before returning.
    unsafe {
        let family = create();
        if family.is_null() {
            return Err(library_error(format!("{name}_create() returned null")));
        }
        let count = (*family).ncodes;
        if id >= count {
            destroy(family);
            return Err(DetectError::NoSuchMarker { family: name.to_owned(), id, count });
        }
        let ratio = f64::from((*family).total_width) / f64::from((*family).width_at_border);
        let image = apriltag_sys::apriltag_to_image(family, id as i32);
        destroy(family);
        if image.is_null() {
            return Err(library_error("apriltag_to_image() returned null"));
        }
        let (w, h, stride) = ((*image).width as usize, (*image).height as usize, (*image).stride as usize);
        let data = std::slice::from_raw_parts((*image).buf, h * stride);
        let mut pixels = Vec::with_capacity(w * h);
        for row in 0..h {
            pixels.extend_from_slice(&data[row * stride..row * stride + w]);
        }
        apriltag_sys::image_u8_destroy(image);
        Ok((Texture { width: w, height: h, pixels }, ratio))
    }
}
