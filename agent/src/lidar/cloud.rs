//! A scan as timed Cartesian points in the laser frame, and its deskewing into the robot's base
//! frame at the scan's stamp.

use swarm_protocols::{Pose2, Scan};

use swarm_robot::kinematics::BodyTwist;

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
        let returns = returns.into_iter();
        let mut points = Vec::with_capacity(returns.size_hint().1.unwrap_or(0));
        // Bearings come in order, a small step apart.
        let mut bearing = Rotor::default();
        for (angle, range, t_s) in returns {
            if angle.is_finite() && t_s.is_finite() && range.is_finite() && range >= range_min_m && range < range_max_m
            {
                let (s, c) = bearing.sin_cos(angle);
                points.push(TimedPoint { xy: [range * c, range * s], t_s });
            }
        }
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
        let base_from_laser = transformer(base_from_laser);
        // The turn since the stamp grows a little from one return to the next.
        let mut turn = Rotor::default();
        let inverse_w = if w.abs() >= MIN_TURN_RATE { 1.0 / w } else { 0.0 };
        self.points
            .iter()
            .map(|p| {
                let q = base_from_laser(p.xy);
                if !moving {
                    return q;
                }
                // exp(twist · t) applied to q: the rotation by u = ω·t and the exact translation
                // (sin u · vx − (1 − cos u) · vy, (1 − cos u) · vx + sin u · vy) / ω, which is
                // t·(vx, vy) to first order where the robot hardly turns.
                let t = p.t_s;
                let u = w * t;
                let (su, cu) = turn.sin_cos(u);
                let (along, across) = if inverse_w != 0.0 {
                    (su * inverse_w, (1.0 - cu) * inverse_w)
                } else {
                    (t * (1.0 - u * u / 6.0), t * (u / 2.0 - u * u * u / 24.0))
                };
                [cu * q[0] - su * q[1] + along * vx - across * vy, su * q[0] + cu * q[1] + across * vx + along * vy]
            })
            .collect()
    }
}

/// `u.sin_cos()` without the libm call, which costs more than the rest of a return's conversion
/// or deskew: `u` reduced by quarter turns to `|r| ≤ π/4`, then the Taylor series to r¹⁷ and r¹⁶
/// (error below 2e-15 for `|u| ≤ 64`; libm beyond, and for non-finite `u`).
pub fn sin_cos(u: f64) -> (f64, f64) {
    // π/2 in two parts (Cody–Waite): the high part has 33 significant bits, so its product with
    // a quarter-turn count below 2²⁰ is exact and the reduction loses nothing to rounding.
    const HALF_PI_HIGH: f64 = 1.570_796_326_734_125_6;
    const HALF_PI_LOW: f64 = 6.077_100_506_506_192e-11;
    if u.abs() > 64.0 || !u.is_finite() {
        return u.sin_cos();
    }
    let (k, r) = if u.abs() <= std::f64::consts::FRAC_PI_4 {
        (0, u)
    } else {
        let q = u * std::f64::consts::FRAC_2_PI;
        let k = if q >= 0.0 { (q + 0.5) as i32 } else { (q - 0.5) as i32 };
        (k, (u - f64::from(k) * HALF_PI_HIGH) - f64::from(k) * HALF_PI_LOW)
    };
    let r2 = r * r;
    // Taylor coefficients (−1)ᵏ/(2k+1)! and (−1)ᵏ/(2k)!, folded at compile time: a division in
    // the loop costs as much as the whole polynomial.
    const SIN: [f64; 8] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5_040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
        1.0 / 355_687_428_096_000.0,
    ];
    const COS: [f64; 8] = [
        -1.0 / 2.0,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
        -1.0 / 87_178_291_200.0,
        1.0 / 20_922_789_888_000.0,
    ];
    let horner = |c: &[f64; 8]| c.iter().rev().fold(0.0, |acc, k| k + r2 * acc);
    let sin = r + r * r2 * horner(&SIN);
    let cos = 1.0 + r2 * horner(&COS);
    match k & 3 {
        0 => (sin, cos),
        1 => (cos, -sin),
        2 => (-sin, -cos),
        _ => (-cos, sin),
    }
}

/// Turn rates below this deskew by the series of the translation (rad/s): dividing by them
/// would lose the little turn there is to rounding.
const MIN_TURN_RATE: f64 = 1e-6;

/// Angles a [`Rotor`] steps through before it evaluates one afresh.
const ROTOR_ANCHOR: u32 = 64;

/// Largest step a [`Rotor`] rotates through, radians (its series is exact to 1e-16 there).
const ROTOR_MAX_STEP: f64 = 1.0 / 64.0;

/// Sines and cosines of an angle that changes a little at a time (a scan's bearings, a deskew's
/// turn): each the previous one rotated by the step between the two angles, through a short
/// series, and evaluated afresh every [`ROTOR_ANCHOR`] angles or after a larger step, so that
/// rounding never accumulates beyond 1e-13.
#[derive(Debug, Clone, Copy)]
struct Rotor {
    angle: f64,
    sin: f64,
    cos: f64,
    steps: u32,
}

impl Default for Rotor {
    fn default() -> Self {
        Self { angle: 0.0, sin: 0.0, cos: 1.0, steps: ROTOR_ANCHOR }
    }
}

impl Rotor {
    fn sin_cos(&mut self, angle: f64) -> (f64, f64) {
        let step = angle - self.angle;
        if self.steps < ROTOR_ANCHOR && step.abs() <= ROTOR_MAX_STEP {
            let s2 = step * step;
            let sin_step = step * (1.0 + s2 * (-1.0 / 6.0 + s2 * (1.0 / 120.0)));
            let cos_step = 1.0 + s2 * (-0.5 + s2 * (1.0 / 24.0 - s2 * (1.0 / 720.0)));
            (self.sin, self.cos) =
                (self.sin * cos_step + self.cos * sin_step, self.cos * cos_step - self.sin * sin_step);
            self.steps += 1;
        } else {
            (self.sin, self.cos) = sin_cos(angle);
            self.steps = 0;
        }
        self.angle = angle;
        (self.sin, self.cos)
    }
}

/// `a_from_b · p_b`.
pub fn transform(a_from_b: &Pose2, p: [f64; 2]) -> [f64; 2] {
    transformer(a_from_b)(p)
}

/// `p_b ↦ a_from_b · p_b`, the rotation's sine and cosine taken once for every point it maps.
pub fn transformer(a_from_b: &Pose2) -> impl Fn([f64; 2]) -> [f64; 2] {
    let (s, c) = a_from_b.theta.sin_cos();
    let (x, y) = (a_from_b.x, a_from_b.y);
    move |p| [x + c * p[0] - s * p[1], y + s * p[0] + c * p[1]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sin_cos_matches_libm() {
        let mut worst = 0.0f64;
        for i in -200_000..=200_000 {
            // Quarter turns exactly, their neighbours, and a dense sweep out to ±70 rad.
            for u in [f64::from(i) * 3.5e-4, f64::from(i % 200) * std::f64::consts::FRAC_PI_4] {
                let (s, c) = sin_cos(u);
                let (ws, wc) = u.sin_cos();
                worst = worst.max((s - ws).abs()).max((c - wc).abs());
            }
        }
        assert!(worst < 2e-15, "worst error {worst:e}");
        for u in [f64::NAN, f64::INFINITY, 1e300] {
            let ((s, c), (ws, wc)) = (sin_cos(u), u.sin_cos());
            assert_eq!((s.to_bits(), c.to_bits()), (ws.to_bits(), wc.to_bits()), "{u}");
        }
    }

    #[test]
    fn a_rotor_follows_libm_through_small_steps_and_jumps() {
        let mut rotor = Rotor::default();
        let mut worst = 0.0f64;
        let mut angle = -3.0;
        for i in 0..20_000 {
            // Steps of a scan's size, backwards now and then, a wrap-around jump every 3,200.
            angle += if i % 3_200 == 0 {
                -6.0
            } else if i % 97 == 0 {
                -0.003
            } else {
                0.00196
            };
            let (s, c) = rotor.sin_cos(angle);
            worst = worst.max((s - angle.sin()).abs()).max((c - angle.cos()).abs());
        }
        assert!(worst < 1e-13, "worst error {worst:e}");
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
            let stamp_from_laser = swarm_robot::se2::compose(&swarm_robot::se2::twist_motion(&twist, p.t_s), &mount);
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
