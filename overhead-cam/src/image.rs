//! The 8-bit grey image the renderer writes and the detectors read, with its crops.

/// A row-major 8-bit grey image without padding.
#[derive(Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: usize,
    height: usize,
    pixels: Vec<u8>,
}

impl std::fmt::Debug for GrayImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GrayImage({}×{})", self.width, self.height)
    }
}

/// A rectangle of pixels: columns `x..x + width`, rows `y..y + height`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Window {
    /// First column.
    pub x: usize,
    /// First row.
    pub y: usize,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl Window {
    /// The window centred on (`cx`, `cy`) with half-size `half`, clipped to a
    /// `width`×`height` image; `None` when nothing of it lies inside.
    pub fn around(cx: f64, cy: f64, half: f64, width: usize, height: usize) -> Option<Window> {
        if !(cx.is_finite() && cy.is_finite() && half.is_finite()) {
            return None;
        }
        let x0 = (cx - half).floor().max(0.0);
        let y0 = (cy - half).floor().max(0.0);
        let x1 = (cx + half).ceil().min(width as f64);
        let y1 = (cy + half).ceil().min(height as f64);
        (x1 - x0 >= 8.0 && y1 - y0 >= 8.0).then_some(Window {
            x: x0 as usize,
            y: y0 as usize,
            width: (x1 - x0) as usize,
            height: (y1 - y0) as usize,
        })
    }

    /// Pixels covered.
    pub fn area(&self) -> usize {
        self.width * self.height
    }
}

impl GrayImage {
    /// A `width`×`height` image filled with `value`.
    pub fn filled(width: usize, height: usize, value: u8) -> Self {
        GrayImage { width, height, pixels: vec![value; width * height] }
    }

    /// An image from row-major pixels; `None` when the length does not match.
    pub fn from_pixels(width: usize, height: usize, pixels: Vec<u8>) -> Option<Self> {
        (pixels.len() == width * height).then_some(GrayImage { width, height, pixels })
    }

    /// Columns.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Rows.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The pixels, row-major.
    pub fn pixels(&self) -> &[u8] {
        &self.pixels
    }

    /// The pixels, row-major, mutable.
    pub fn pixels_mut(&mut self) -> &mut [u8] {
        &mut self.pixels
    }

    /// The pixel at column `x`, row `y` (which must be inside).
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.pixels[y * self.width + x]
    }

    /// A copy of the pixels inside `window` (clipped to the image).
    pub fn crop(&self, window: &Window) -> GrayImage {
        let x1 = (window.x + window.width).min(self.width);
        let y1 = (window.y + window.height).min(self.height);
        let (x0, y0) = (window.x.min(x1), window.y.min(y1));
        let mut pixels = Vec::with_capacity((x1 - x0) * (y1 - y0));
        for row in y0..y1 {
            pixels.extend_from_slice(&self.pixels[row * self.width + x0..row * self.width + x1]);
        }
        GrayImage { width: x1 - x0, height: y1 - y0, pixels }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crops_copy_the_window_and_clip_at_the_border() {
        let image = GrayImage::from_pixels(4, 3, (0..12).collect()).expect("sized");
        let crop = image.crop(&Window { x: 2, y: 1, width: 5, height: 5 });
        assert_eq!((crop.width(), crop.height()), (2, 2));
        assert_eq!(crop.pixels(), &[6, 7, 10, 11]);
        assert!(GrayImage::from_pixels(4, 3, vec![0; 11]).is_none());
    }

    #[test]
    fn windows_clip_and_vanish_outside() {
        let w = Window::around(5.0, 5.0, 20.0, 100, 50).expect("inside");
        assert_eq!((w.x, w.y, w.width, w.height), (0, 0, 25, 25));
        assert!(Window::around(500.0, 5.0, 20.0, 100, 50).is_none());
        assert!(Window::around(f64::NAN, 5.0, 20.0, 100, 50).is_none());
    }
}
