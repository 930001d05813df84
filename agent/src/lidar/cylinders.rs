//! Upright cylinders in a scan: runs of consecutive returns that stand in front of what lies on
//! either side, a circle fitted to each (geometric least squares, centre and radius with their
//! covariance), and the target told from the peer robots, which are circles too, by its known
//! radius and by the peers' shared poses.

/// Detector parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CylinderConfig {
    /// Neighbouring returns farther apart than this (plus `gap_per_m` × range) start a new run;
    /// it must exceed the range noise of two returns (4σ√2 with σ = 1 cm).
    pub gap_m: f64,
    /// Range-proportional part of the gap, metres per metre of range.
    pub gap_per_m: f64,
    /// A run must stand at least this much in front of the returns on both sides, metres
    /// (a free-standing object, not a bend of a wall).
    pub min_depth_jump_m: f64,
    /// Fewest returns in a run.
    pub min_points: usize,
    /// Radii accepted from the free fit, metres.
    pub min_radius_m: f64,
    /// Radii accepted from the free fit, metres.
    pub max_radius_m: f64,
    /// Largest RMS distance of the returns from the fitted circle, metres.
    pub max_rms_m: f64,
    /// Range noise of the LiDAR, metres (the covariance's floor).
    pub range_sigma_m: f64,
}

impl Default for CylinderConfig {
    fn default() -> Self {
        CylinderConfig {
            gap_m: 0.06,
            gap_per_m: 0.02,
            min_depth_jump_m: 0.08,
            min_points: 6,
            min_radius_m: 0.015,
            max_radius_m: 0.3,
            max_rms_m: 0.02,
            range_sigma_m: 0.01,
        }
    }
}

/// A circle found in a scan, in the scan's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, metres.
    pub centre: [f64; 2],
    /// Radius, metres.
    pub radius_m: f64,
    /// Covariance of the centre, m².
    pub centre_covariance: [[f64; 2]; 2],
    /// Variance of the radius, m² (0 when the radius was given).
    pub radius_variance: f64,
    /// RMS distance of the returns from the circle, metres.
    pub rms_m: f64,
    /// Returns in the run.
    pub points: usize,
}

/// Runs of consecutive returns (in scan order) that could be a free-standing object: their
/// indices into `points`. A 360° scan wraps around.
pub fn runs(points: &[[f64; 2]], config: &CylinderConfig) -> Vec<Vec<usize>> {
    let n = points.len();
    if n < config.min_points {
        return Vec::new();
    }
    let range = |p: &[f64; 2]| p[0].hypot(p[1]);
    let linked = |a: &[f64; 2], b: &[f64; 2]| {
        let gap = config.gap_m + config.gap_per_m * range(a).max(range(b));
        (a[0] - b[0]).hypot(a[1] - b[1]) <= gap
    };
    // Start at a break so that no run straddles the wrap-around.
    let Some(start) = (0..n).find(|&i| !linked(&points[(i + n - 1) % n], &points[i])) else {
        return Vec::new();
    };
    let mut runs: Vec<Vec<usize>> = Vec::new();
    let mut current = vec![start];
    for step in 1..n {
        let i = (start + step) % n;
        let previous = (i + n - 1) % n;
        if linked(&points[previous], &points[i]) {
            current.push(i);
        } else {
            runs.push(std::mem::take(&mut current));
            current.push(i);
        }
    }
    runs.push(current);
    // Keep runs long enough that stand in front of both neighbours.
    let count = runs.len();
    (0..count)
        .filter(|&k| runs[k].len() >= config.min_points)
        .filter(|&k| {
            let run = &runs[k];
            let (first, last) = (run[0], run[run.len() - 1]);
            let before = points[(first + n - 1) % n];
            let after = points[(last + 1) % n];
            range(&before) - range(&points[first]) >= config.min_depth_jump_m
                && range(&after) - range(&points[last]) >= config.min_depth_jump_m
        })
        .map(|k| runs[k].clone())
        .collect()
}

/// A circle through points by geometric least squares (Gauss–Newton from the algebraic fit),
/// with the radius free, or held at `known_radius_m`. The centre must lie beyond the points as
/// seen from the origin (the sensor sees the near side of a cylinder).
pub fn fit_circle(points: &[[f64; 2]], known_radius_m: Option<f64>, range_sigma_m: f64) -> Option<Circle> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let mean = points.iter().fold([0.0, 0.0], |a, p| [a[0] + p[0] / n as f64, a[1] + p[1] / n as f64]);
    // Algebraic (Kåsa) fit around the mean: x² + y² + D x + E y + F = 0.
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz, mut sz, mut sx, mut sy) =
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (x, y) = (p[0] - mean[0], p[1] - mean[1]);
        let z = x * x + y * y;
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        sxz += x * z;
        syz += y * z;
        sz += z;
        sx += x;
        sy += y;
    }
    let m = nalgebra::Matrix3::new(sxx, sxy, sx, sxy, syy, sy, sx, sy, n as f64);
    let rhs = nalgebra::Vector3::new(-sxz, -syz, -sz);
    let solution = m.lu().solve(&rhs);
    let mut centre = match solution {
        Some(s) => [mean[0] - s[0] / 2.0, mean[1] - s[1] / 2.0],
        None => mean,
    };
    // A nearly straight run has its algebraic centre far away: start from the known radius
    // behind the mean instead.
    let mean_range = mean[0].hypot(mean[1]).max(1e-9);
    let guess_radius = known_radius_m.unwrap_or(0.05);
    let start_bad = !(centre[0].is_finite() && centre[1].is_finite())
        || (centre[0] - mean[0]).hypot(centre[1] - mean[1]) > 10.0 * guess_radius.max(0.05);
    if start_bad || known_radius_m.is_some() {
        centre = [mean[0] + mean[0] / mean_range * guess_radius, mean[1] + mean[1] / mean_range * guess_radius];
    }
    let mut radius = known_radius_m
        .unwrap_or_else(|| points.iter().map(|p| (p[0] - centre[0]).hypot(p[1] - centre[1])).sum::<f64>() / n as f64);
    let free_radius = known_radius_m.is_none();
    let unknowns = if free_radius { 3 } else { 2 };
    let mut normal = nalgebra::DMatrix::<f64>::zeros(unknowns, unknowns);
    for _ in 0..30 {
        normal.fill(0.0);
        let mut gradient = nalgebra::DVector::<f64>::zeros(unknowns);
        for p in points {
            let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
            let d = dx.hypot(dy).max(1e-12);
            let residual = d - radius;
            // ∂residual/∂(cx, cy, r).
            let j = [-dx / d, -dy / d, -1.0];
            for a in 0..unknowns {
                gradient[a] += j[a] * residual;
                for b in 0..unknowns {
                    normal[(a, b)] += j[a] * j[b];
                }
            }
        }
        let step = normal.clone().lu().solve(&(-gradient))?;
        centre[0] += step[0];
        centre[1] += step[1];
        if free_radius {
            radius += step[2];
        }
        if step.norm() < 1e-9 {
            break;
        }
    }
    let residual_sq: f64 = points.iter().map(|p| ((p[0] - centre[0]).hypot(p[1] - centre[1]) - radius).powi(2)).sum();
    let dof = (n as f64 - unknowns as f64).max(1.0);
    let variance = (residual_sq / dof).max(range_sigma_m * range_sigma_m / 4.0);
    let covariance = normal.try_inverse()? * variance;
    let beyond = centre[0].hypot(centre[1]) > mean_range;
    let valid = centre.iter().all(|c| c.is_finite()) && radius.is_finite() && radius > 0.0 && beyond;
    valid.then(|| Circle {
        centre,
        radius_m: radius,
        centre_covariance: [[covariance[(0, 0)], covariance[(0, 1)]], [covariance[(1, 0)], covariance[(1, 1)]]],
        radius_variance: if free_radius { covariance[(2, 2)] } else { 0.0 },
        rms_m: (residual_sq / n as f64).sqrt(),
        points: n,
    })
}

/// Every circle in a scan (points in the scan's frame and order) whose free-fit radius lies in
/// the configured range and whose fit is tight enough.
pub fn detect(points: &[[f64; 2]], config: &CylinderConfig) -> Vec<Circle> {
    runs(points, config)
        .iter()
        .filter_map(|run| {
            let run_points: Vec<[f64; 2]> = run.iter().map(|&i| points[i]).collect();
            fit_circle(&run_points, None, config.range_sigma_m)
        })
        .filter(|c| {
            c.radius_m >= config.min_radius_m && c.radius_m <= config.max_radius_m && c.rms_m <= config.max_rms_m
        })
        .collect()
}

/// The inverse-covariance weighted mean of several sightings of one cylinder (centres in a
/// common frame, each with its covariance), and the covariance of that mean; `None` without a
/// usable sighting.
pub fn fuse(sightings: &[([f64; 2], [[f64; 2]; 2])]) -> Option<([f64; 2], [[f64; 2]; 2])> {
    let mut information = nalgebra::Matrix2::zeros();
    let mut weighted = nalgebra::Vector2::zeros();
    for (centre, covariance) in sightings {
        let c = nalgebra::Matrix2::new(covariance[0][0], covariance[0][1], covariance[1][0], covariance[1][1]);
        let Some(inverse) = c.try_inverse() else { continue };
        if !inverse.iter().all(|v| v.is_finite()) {
            continue;
        }
        information += inverse;
        weighted += inverse * nalgebra::Vector2::new(centre[0], centre[1]);
    }
    let covariance = information.try_inverse()?;
    let mean = covariance * weighted;
    Some(([mean.x, mean.y], [[covariance[(0, 0)], covariance[(0, 1)]], [covariance[(1, 0)], covariance[(1, 1)]]]))
}

/// What a circle is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Identity {
    /// The target object.
    Target,
    /// A peer robot (its id).
    Peer(u32),
    /// Something else.
    Unknown,
}

/// Tells a circle (in the `map` frame) apart: a peer when a peer's shared pose lies within
/// `peer_gate_m` of its centre, the target when its radius matches `target_radius_m` within
/// `radius_tolerance_m` less one standard deviation of the fit (an uncertain fit, of a thin post
/// seen from afar say, must not pass for the target), something else otherwise.
pub fn classify(
    centre_in_map: [f64; 2],
    circle: &Circle,
    target_radius_m: f64,
    radius_tolerance_m: f64,
    peers: &[(u32, [f64; 2])],
    peer_gate_m: f64,
) -> Identity {
    if let Some((id, _)) =
        peers.iter().find(|(_, p)| (p[0] - centre_in_map[0]).hypot(p[1] - centre_in_map[1]) <= peer_gate_m)
    {
        return Identity::Peer(*id);
    }
    let allowed = radius_tolerance_m - circle.radius_variance.sqrt();
    if (circle.radius_m - target_radius_m).abs() <= allowed {
        Identity::Target
    } else {
        Identity::Unknown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Returns of a circle of radius `r` at `(cx, cy)` seen from the origin every `step` rad,
    /// with a wall 1 m behind it.
    fn scan_of(cx: f64, cy: f64, r: f64, step: f64) -> Vec<[f64; 2]> {
        let n = (std::f64::consts::TAU / step) as usize;
        (0..n)
            .map(|k| {
                let a = k as f64 * step;
                let (s, c) = a.sin_cos();
                // Ray–circle intersection.
                let b = c * cx + s * cy;
                let disc = b * b - (cx * cx + cy * cy - r * r);
                let t = if disc >= 0.0 && b > 0.0 { b - disc.sqrt() } else { 3.0 };
                [t * c, t * s]
            })
            .collect()
    }

    #[test]
    fn an_exact_arc_gives_the_exact_circle() {
        let points = scan_of(1.2, 0.4, 0.055, 0.002);
        let found = detect(&points, &CylinderConfig::default());
        assert_eq!(found.len(), 1, "{found:?}");
        let c = found[0];
        assert!((c.centre[0] - 1.2).abs() < 1e-6 && (c.centre[1] - 0.4).abs() < 1e-6, "{c:?}");
        assert!((c.radius_m - 0.055).abs() < 1e-6);
        let arc: Vec<[f64; 2]> = points.iter().filter(|p| p[0].hypot(p[1]) < 2.0).copied().collect();
        let known = fit_circle(&arc, Some(0.055), 0.01).expect("fits");
        assert!((known.centre[0] - 1.2).abs() < 1e-6);
    }

    #[test]
    fn a_straight_wall_is_no_cylinder() {
        let points: Vec<[f64; 2]> = (0..400).map(|k| [1.0, -1.0 + k as f64 * 0.005]).collect();
        assert!(detect(&points, &CylinderConfig::default()).is_empty());
    }

    #[test]
    fn fusing_sightings_weights_them_by_their_covariance() {
        let sure = ([1.0, 0.0], [[1e-6, 0.0], [0.0, 1e-6]]);
        let vague = ([2.0, 0.0], [[1e-2, 0.0], [0.0, 1e-2]]);
        let (mean, covariance) = fuse(&[sure, vague]).expect("fuses");
        assert!((mean[0] - 1.0001).abs() < 1e-4 && covariance[0][0] < 1e-6);
        assert!(fuse(&[]).is_none());
    }

    #[test]
    fn peers_are_told_from_the_target() {
        let circle = Circle {
            centre: [0.0; 2],
            radius_m: 0.1,
            centre_covariance: [[1e-6, 0.0], [0.0, 1e-6]],
            radius_variance: 1e-6,
            rms_m: 0.003,
            points: 40,
        };
        assert_eq!(classify([1.0, 1.0], &circle, 0.055, 0.015, &[(2, [1.01, 0.99])], 0.05), Identity::Peer(2));
        assert_eq!(classify([1.0, 1.0], &circle, 0.055, 0.015, &[], 0.05), Identity::Unknown);
        let target = Circle { radius_m: 0.058, ..circle };
        assert_eq!(classify([1.0, 1.0], &target, 0.055, 0.015, &[(2, [0.0, 0.0])], 0.05), Identity::Target);
    }
}
