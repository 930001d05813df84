//! A scan as timed Cartesian points in the laser frame, and its deskewing into the robot's base
//! frame at the scan's stamp.

use swarm_protocols::{Pose2, Scan};

use crate::kinematics::BodyTwist;

/// One return in Cartesian form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPoint {
    /// Position, metres.
    pub xy: [f64; 2],
    /// When it was measured, seconds after the scan's stamp.
    pub t_s: f64,
}

/// The returns of one scan, in bearing order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    /// The points.
    pub points: Vec<TimedPoint>,
}

impl Cloud {
    /// Keeps the returns whose range lies in `[range_min_m, range_max_m)` (a zero or non-finite
    /// range is no return) and turns them into points of the laser frame.
    pub fn from_polar(returns: impl IntoIterator<Item = (f64, f64, f64)>, range_min_m: f64, range_max_m: f64) -> Self {
        let points = returns
            .into_iter()
            .filter(|&(angle, range, t)| {
                angle.is_finite() && t.is_finite() && range.is_finite() && range >= range_min_m && range < range_max_m
            })
            .map(|(angle, range, t_s)| {
                let (s, c) = angle.sin_cos();
                TimedPoint { xy: [range * c, range * s], t_s }
            })
            .collect();
        Self { points }
    }

    /// The returns of a scan message within both its own range limits and `range_min_m ..
    /// range_max_m`.
    pub fn from_scan(scan: &Scan, range_min_m: f64, range_max_m: f64) -> Self {
        Self::from_polar(
            scan.points.0.iter().map(|p| (f64::from(p.angle_rad), f64::from(p.range_m), f64::from(p.offset_ns) * 1e-9)),
            range_min_m.max(scan.range_min_m),
            range_max_m.min(scan.range_max_m),
        )
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points in the base frame at the scan's stamp: each point taken from the laser frame at
    /// its own time through `base_from_laser` and the motion of a body holding `twist` (base
    /// frame) since the stamp. A zero twist only applies the mounting transform.
    pub fn deskewed(&self, base_from_laser: &Pose2, twist: &BodyTwist) -> Vec<[f64; 2]> {
        let (vx, vy, w) = (twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s);
        let moving = vx != 0.0 || vy != 0.0 || w != 0.0;
        self.points
            .iter()
            .map(|p| {
                let q = transform(base_from_laser, p.xy);
                if !moving || p.t_s == 0.0 {
                    return q;
                }
                // exp(twist · t) applied to q, with one sin/cos: the rotation by u = ω·t and
                // the exact translation t·(a·vx − b·vy, b·vx + a·vy), a = sin u / u,
                // b = (1 − cos u) / u.
                let t = p.t_s;
                let u = w * t;
                let (su, cu) = small_sin_cos(u);
                let (a, b) = if u.abs() < 1e-4 {
                    (1.0 - u * u / 6.0, u / 2.0 - u * u * u / 24.0)
                } else {
                    (su / u, (1.0 - cu) / u)
                };
                [cu * q[0] - su * q[1] + t * (a * vx - b * vy), su * q[0] + cu * q[1] + t * (b * vx + a * vy)]
            })
            .collect()
    }
}

/// `u.sin_cos()`, by its Taylor series where `|u| ≤ 0.5` (the turn over one revolution at up
/// to 5 rad/s; error below 1e-12), as the libm call costs more than the rest of a deskew.
fn small_sin_cos(u: f64) -> (f64, f64) {
    if u.abs() > 0.5 {
        return u.sin_cos();
    }
    let u2 = u * u;
    // Horner form of the series to u¹³ and u¹².
    let sin = u
        * (1.0
            - u2 / 6.0
                * (1.0 - u2 / 20.0 * (1.0 - u2 / 42.0 * (1.0 - u2 / 72.0 * (1.0 - u2 / 110.0 * (1.0 - u2 / 156.0))))));
    let cos = 1.0
        - u2 / 2.0 * (1.0 - u2 / 12.0 * (1.0 - u2 / 30.0 * (1.0 - u2 / 56.0 * (1.0 - u2 / 90.0 * (1.0 - u2 / 132.0)))));
    (sin, cos)
}

/// `a_from_b · p_b`.
pub fn transform(a_from_b: &Pose2, p: [f64; 2]) -> [f64; 2] {
    let (s, c) = a_from_b.theta.sin_cos();
    [a_from_b.x + c * p[0] - s * p[1], a_from_b.y + s * p[0] + c * p[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_angle_sin_cos_matches_libm() {
        for i in -1000..=1000 {
            let u = f64::from(i) * 0.0006;
            let (s, c) = small_sin_cos(u);
            assert!((s - u.sin()).abs() < 1e-12 && (c - u.cos()).abs() < 1e-12, "u {u}");
        }
    }

    #[test]
    fn polar_filter_drops_no_returns_and_out_of_range() {
        let cloud = Cloud::from_polar(
            [(0.0, 1.0, 0.0), (0.1, 0.0, 0.0), (0.2, 50.0, 0.0), (0.3, f64::NAN, 0.0), (0.4, 0.01, 0.0)],
            0.05,
            40.0,
        );
        assert_eq!(cloud.len(), 1);
        assert!((cloud.points[0].xy[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn deskew_matches_the_exponential_map_with_a_mounting_offset() {
        let mount = Pose2::new(0.05, -0.02, 0.3);
        let twist = BodyTwist { vx_m_s: 0.3, vy_m_s: -0.1, omega_rad_s: 0.8 };
        let cloud = Cloud {
            points: (0..50).map(|i| TimedPoint { xy: [1.0 + 0.01 * i as f64, -0.5], t_s: 0.002 * i as f64 }).collect(),
        };
        for (p, got) in cloud.points.iter().zip(cloud.deskewed(&mount, &twist)) {
            let stamp_from_laser = crate::se2::compose(&crate::se2::twist_motion(&twist, p.t_s), &mount);
            let want = transform(&stamp_from_laser, p.xy);
            assert!((got[0] - want[0]).abs() < 1e-12 && (got[1] - want[1]).abs() < 1e-12, "{got:?} {want:?}");
        }
    }

    #[test]
    fn deskew_moves_late_points_by_the_motion_since_the_stamp() {
        // A point straight ahead at 1 m seen 0.1 s after the stamp by a body moving forward at
        // 1 m/s lies 1.1 m ahead of the pose at the stamp.
        let cloud = Cloud { points: vec![TimedPoint { xy: [1.0, 0.0], t_s: 0.1 }] };
        let twist = BodyTwist { vx_m_s: 1.0, vy_m_s: 0.0, omega_rad_s: 0.0 };
        let p = cloud.deskewed(&Pose2::default(), &twist)[0];
        assert!((p[0] - 1.1).abs() < 1e-12 && p[1].abs() < 1e-12);
        // Turning: after 0.1 s at 1 rad/s the laser's x axis points 0.1 rad to the left.
        let turning = BodyTwist { vx_m_s: 0.0, vy_m_s: 0.0, omega_rad_s: 1.0 };
        let q = cloud.deskewed(&Pose2::default(), &turning)[0];
        assert!((q[0] - 0.1f64.cos()).abs() < 1e-12 && (q[1] - 0.1f64.sin()).abs() < 1e-12);
    }
}
