//! Surface normals of a scan: for each point, the line through its neighbours in bearing order
//! (a scan is a polyline, so no spatial search is needed), kept only where they look like a line.

/// How a normal is estimated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NormalConfig {
    /// Neighbours taken on each side, in bearing order.
    pub half_window: usize,
    /// Neighbours farther than this from the point are left out (depth jumps).
    pub radius_m: f64,
    /// Largest ratio of the small to the large spread for the neighbourhood to count as a line.
    pub max_flatness: f64,
}

impl Default for NormalConfig {
    fn default() -> Self {
        Self { half_window: 8, radius_m: 0.1, max_flatness: 0.1 }
    }
}

/// The unit normal at `points[i]`, or `None` where the neighbourhood is too small or not a line
/// (a corner, a cylinder seen close, clutter).
pub fn normal_at(points: &[[f64; 2]], i: usize, config: &NormalConfig) -> Option<[f64; 2]> {
    let center = *points.get(i)?;
    let from = i.saturating_sub(config.half_window);
    let to = (i + config.half_window + 1).min(points.len());
    let r2 = config.radius_m * config.radius_m;
    // One pass of sums over the neighbours' offsets from the centre (small numbers, so the
    // scatter taken from the sums loses nothing to cancellation).
    let mut sums = Sums::default();
    for p in &points[from..to] {
        let (dx, dy) = (p[0] - center[0], p[1] - center[1]);
        if dx * dx + dy * dy <= r2 {
            sums.add(dx, dy);
        }
    }
    if sums.n < 3.0 {
        return None;
    }
    sums.normal(config.max_flatness)
}

/// First and second moments of a set of offsets: the total-least-squares line through them.
#[derive(Debug, Default, Clone, Copy)]
struct Sums {
    n: f64,
    x: f64,
    y: f64,
    xx: f64,
    xy: f64,
    yy: f64,
}

impl Sums {
    fn add(&mut self, dx: f64, dy: f64) {
        self.n += 1.0;
        self.x += dx;
        self.y += dy;
        self.xx += dx * dx;
        self.xy += dx * dy;
        self.yy += dy * dy;
    }

    /// The normal of the line the offsets lie on, if they look like one.
    fn normal(&self, max_flatness: f64) -> Option<[f64; 2]> {
        let (mx, my) = (self.x / self.n, self.y / self.n);
        // The scatter matrix about the mean.
        let cxx = self.xx - self.n * mx * mx;
        let cxy = self.xy - self.n * mx * my;
        let cyy = self.yy - self.n * my * my;
        // Eigen-decomposition of the symmetric 2×2 scatter matrix in closed form.
        let half_trace = 0.5 * (cxx + cyy);
        let root = (0.25 * (cxx - cyy) * (cxx - cyy) + cxy * cxy).sqrt();
        let (large, small) = (half_trace + root, (half_trace - root).max(0.0));
        if large <= 0.0 || small > max_flatness * large {
            return None;
        }
        // Normal: the eigenvector of the small eigenvalue.
        let (nx, ny) = if cxy.abs() > 1e-15 {
            (cxy, small - cxx)
        } else if cxx <= cyy {
            (1.0, 0.0)
        } else {
            (0.0, 1.0)
        };
        let norm = (nx * nx + ny * ny).sqrt();
        (norm > 0.0).then(|| [nx / norm, ny / norm])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_gets_its_normal_and_a_corner_gets_none() {
        let wall: Vec<[f64; 2]> = (0..9).map(|i| [1.0, -0.04 + 0.01 * i as f64]).collect();
        let n = normal_at(&wall, 4, &NormalConfig::default()).expect("a wall is a line");
        assert!((n[0].abs() - 1.0).abs() < 1e-9 && n[1].abs() < 1e-9);
        let slanted: Vec<[f64; 2]> = (0..9).map(|i| [0.01 * i as f64, 0.01 * i as f64]).collect();
        let m = normal_at(&slanted, 4, &NormalConfig::default()).expect("a line");
        assert!((m[0] + m[1]).abs() < 1e-9 && (m[0].abs() - 0.5f64.sqrt()).abs() < 1e-9);
        let corner: Vec<[f64; 2]> =
            (0..9).map(|i| if i < 5 { [0.01 * i as f64, 0.0] } else { [0.04, 0.01 * (i - 4) as f64] }).collect();
        assert!(normal_at(&corner, 4, &NormalConfig::default()).is_none());
    }

    #[test]
    fn isolated_points_get_none() {
        let sparse = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        assert!(normal_at(&sparse, 1, &NormalConfig::default()).is_none());
    }
}
