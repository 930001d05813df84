//! Planar rigid motions: composition and inversion of poses, angle wrapping, and the exact
//! integration of a constant body twist over a time step with its Jacobians.

use nalgebra::{Matrix3, Vector3};
use swarm_protocols::Pose2;

use crate::kinematics::BodyTwist;

/// `angle` wrapped to (−π, π] (the protocol crate's, shared by every crate).
pub use swarm_protocols::wrap_angle;

/// `a_from_b ∘ b_from_c = a_from_c`.
pub fn compose(a_from_b: &Pose2, b_from_c: &Pose2) -> Pose2 {
    let (s, c) = a_from_b.theta.sin_cos();
    Pose2::new(
        a_from_b.x + c * b_from_c.x - s * b_from_c.y,
        a_from_b.y + s * b_from_c.x + c * b_from_c.y,
        wrap_angle(a_from_b.theta + b_from_c.theta),
    )
}

/// `b_from_a` from `a_from_b`.
pub fn inverse(a_from_b: &Pose2) -> Pose2 {
    let (s, c) = a_from_b.theta.sin_cos();
    Pose2::new(-c * a_from_b.x - s * a_from_b.y, s * a_from_b.x - c * a_from_b.y, wrap_angle(-a_from_b.theta))
}

/// Below this |ω·dt| (rad) the closed forms switch to their Taylor series, which are exact to
/// double precision there and do not divide by a tiny angle.
const SMALL_ANGLE_RAD: f64 = 1e-4;

/// sin(u)/u and (1 − cos u)/u, and their derivatives in u.
fn shape(u: f64) -> (f64, f64, f64, f64) {
    if u.abs() < SMALL_ANGLE_RAD {
        let u2 = u * u;
        let s = 1.0 - u2 / 6.0 + u2 * u2 / 120.0;
        let c = u / 2.0 - u * u2 / 24.0;
        let ds = -u / 3.0 + u * u2 / 30.0;
        let dc = 0.5 - u2 / 8.0;
        (s, c, ds, dc)
    } else {
        let (sin, cos) = u.sin_cos();
        let s = sin / u;
        let c = (1.0 - cos) / u;
        let ds = (u * cos - sin) / (u * u);
        let dc = (u * sin - (1.0 - cos)) / (u * u);
        (s, c, ds, dc)
    }
}

/// The motion `start_from_end` of a body that holds `twist` (in its own frame) for `dt_s`
/// seconds: the exponential map of SE(2), exact for any turn rate (not Euler).
pub fn twist_motion(twist: &BodyTwist, dt_s: f64) -> Pose2 {
    let u = twist.omega_rad_s * dt_s;
    let (s, c, _, _) = shape(u);
    Pose2::new(dt_s * (s * twist.vx_m_s - c * twist.vy_m_s), dt_s * (c * twist.vx_m_s + s * twist.vy_m_s), u)
}

/// A pose and the Jacobians of one integration step.
#[derive(Debug, Clone, Copy)]
pub struct Step {
    /// `map_from_body` after the step.
    pub pose: Pose2,
    /// ∂pose′/∂pose.
    pub wrt_pose: Matrix3<f64>,
    /// ∂pose′/∂(vx, vy, ω).
    pub wrt_twist: Matrix3<f64>,
}

/// Integrates `map_from_body` over `dt_s` under a constant body `twist`, exactly, with the
/// Jacobians that propagate a covariance: `P′ = F P Fᵀ + G Q Gᵀ`.
pub fn integrate(map_from_body: &Pose2, twist: &BodyTwist, dt_s: f64) -> Step {
    let motion = twist_motion(twist, dt_s);
    let pose = compose(map_from_body, &motion);
    let (sin, cos) = map_from_body.theta.sin_cos();
    let mut wrt_pose = Matrix3::identity();
    wrt_pose[(0, 2)] = -sin * motion.x - cos * motion.y;
    wrt_pose[(1, 2)] = cos * motion.x - sin * motion.y;

    let u = twist.omega_rad_s * dt_s;
    let (s, c, ds, dc) = shape(u);
    let (vx, vy) = (twist.vx_m_s, twist.vy_m_s);
    // Body-frame displacement (dx, dy) = dt·(s·vx − c·vy, c·vx + s·vy); ∂/∂ω = dt·∂/∂u.
    let body = Matrix3::new(
        dt_s * s,
        -dt_s * c,
        dt_s * dt_s * (ds * vx - dc * vy),
        dt_s * c,
        dt_s * s,
        dt_s * dt_s * (dc * vx + ds * vy),
        0.0,
        0.0,
        dt_s,
    );
    let rotation = Matrix3::new(cos, -sin, 0.0, sin, cos, 0.0, 0.0, 0.0, 1.0);
    Step { pose, wrt_pose, wrt_twist: rotation * body }
}

/// The pose covariance after `step`, from the one before and the twist covariance (wheel noise
/// through `Drive::twist_covariance`): `P′ = F P Fᵀ + G Q Gᵀ`, symmetrised.
pub fn propagate_covariance(before: &Matrix3<f64>, step: &Step, twist_covariance: &Matrix3<f64>) -> Matrix3<f64> {
    let after = step.wrt_pose * before * step.wrt_pose.transpose()
        + step.wrt_twist * twist_covariance * step.wrt_twist.transpose();
    (after + after.transpose()) * 0.5
}

/// The pose a fraction `f` of the way from `a` to `b`: linear in position, the shortest way round
/// in heading (not the SE(2) geodesic; for poses a physics step or a sample apart).
pub fn interpolate(a: &Pose2, b: &Pose2, f: f64) -> Pose2 {
    let dtheta = wrap_angle(b.theta - a.theta);
    Pose2::new(a.x + f * (b.x - a.x), a.y + f * (b.y - a.y), wrap_angle(a.theta + f * dtheta))
}

/// A pose as a vector (x, y, θ).
pub fn to_vector(pose: &Pose2) -> Vector3<f64> {
    Vector3::new(pose.x, pose.y, pose.theta)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Pose2, b: &Pose2, tol: f64) -> bool {
        (a.x - b.x).abs() < tol && (a.y - b.y).abs() < tol && wrap_angle(a.theta - b.theta).abs() < tol
    }

    #[test]
    fn full_turn_on_the_spot_comes_back() {
        let twist = BodyTwist::new(0.0, 0.0, std::f64::consts::TAU);
        let step = integrate(&Pose2::new(1.0, 2.0, 0.3), &twist, 1.0);
        assert!(close(&step.pose, &Pose2::new(1.0, 2.0, 0.3), 1e-12), "{:?}", step.pose);
    }

    #[test]
    fn arc_ends_on_the_circle() {
        // v = 1 m/s, ω = 1 rad/s: a circle of radius 1 about (0, 1); after π/2 s, at (1, 1).
        let step = integrate(&Pose2::default(), &BodyTwist::new(1.0, 0.0, 1.0), std::f64::consts::FRAC_PI_2);
        assert!(close(&step.pose, &Pose2::new(1.0, 1.0, std::f64::consts::FRAC_PI_2), 1e-12), "{:?}", step.pose);
    }

    #[test]
    fn many_small_steps_equal_one_big_step() {
        let twist = BodyTwist::new(0.3, -0.2, 0.9);
        let one = integrate(&Pose2::new(0.1, 0.2, 0.3), &twist, 2.0).pose;
        let mut many = Pose2::new(0.1, 0.2, 0.3);
        for _ in 0..1000 {
            many = integrate(&many, &twist, 0.002).pose;
        }
        assert!(close(&one, &many, 1e-10), "{one:?} vs {many:?}");
    }

    #[test]
    fn inverse_undoes_compose() {
        let a = Pose2::new(0.4, -1.2, 2.5);
        let b = Pose2::new(-0.3, 0.7, -1.9);
        assert!(close(&compose(&inverse(&a), &compose(&a, &b)), &b, 1e-12));
    }

    #[test]
    fn jacobians_match_finite_differences() {
        for (twist, dt) in [
            (BodyTwist::new(0.3, -0.2, 0.9), 0.1),
            (BodyTwist::new(0.5, 0.1, 1e-7), 0.05),
            (BodyTwist::new(-0.2, 0.4, -3.0), 0.4),
        ] {
            let pose = Pose2::new(0.5, -0.4, 2.0);
            let step = integrate(&pose, &twist, dt);
            let h = 1e-6;
            for j in 0..3 {
                let mut p = to_vector(&pose);
                p[j] += h;
                let moved = integrate(&Pose2::new(p[0], p[1], p[2]), &twist, dt).pose;
                let numeric = (to_vector(&moved) - to_vector(&step.pose)) / h;
                for i in 0..3 {
                    assert!((numeric[i] - step.wrt_pose[(i, j)]).abs() < 1e-5, "F[{i}][{j}]");
                }
                let mut t = [twist.vx_m_s, twist.vy_m_s, twist.omega_rad_s];
                t[j] += h;
                let moved = integrate(&pose, &BodyTwist::new(t[0], t[1], t[2]), dt).pose;
                let numeric = (to_vector(&moved) - to_vector(&step.pose)) / h;
                for i in 0..3 {
                    assert!((numeric[i] - step.wrt_twist[(i, j)]).abs() < 1e-5, "G[{i}][{j}]: {}", numeric[i]);
                }
            }
        }
    }

    #[test]
    fn wheel_noise_propagates_like_monte_carlo() {
        use crate::kinematics::Drive;
        let drive = Drive::omni4_x(0.03, 0.12).expect("valid");
        let sigma = 0.5; // rad/s per wheel
        let wheels = drive.inverse(&BodyTwist::new(0.3, 0.1, 0.8));
        let (dt, steps) = (0.02, 50);
        // Linearised propagation.
        let q = drive.twist_covariance(sigma);
        let (mut pose, mut cov) = (Pose2::default(), Matrix3::zeros());
        let nominal = drive.forward(&wheels).expect("4").twist;
        for _ in 0..steps {
            let step = integrate(&pose, &nominal, dt);
            cov = propagate_covariance(&cov, &step, &q);
            pose = step.pose;
        }
        // Monte Carlo with independent Gaussian wheel noise at every step.
        let mut state = 0x2545_f491_u64;
        let mut gauss = || {
            let mut uniform = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (u1, u2) = (uniform(), uniform());
            (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        let runs = 2000;
        let mut finals = Vec::with_capacity(runs);
        for _ in 0..runs {
            let mut p = Pose2::default();
            for _ in 0..steps {
                let noisy: Vec<f64> = wheels.iter().map(|w| w + sigma * gauss()).collect();
                p = integrate(&p, &drive.forward(&noisy).expect("4").twist, dt).pose;
            }
            finals.push(to_vector(&p));
        }
        let mean = finals.iter().fold(Vector3::zeros(), |a, v| a + v) / runs as f64;
        let sample =
            finals.iter().fold(Matrix3::zeros(), |a, v| a + (v - mean) * (v - mean).transpose()) / (runs as f64 - 1.0);
        for i in 0..3 {
            let ratio = sample[(i, i)] / cov[(i, i)];
            assert!(
                (0.85..1.15).contains(&ratio),
                "variance {i}: sample {} vs propagated {}",
                sample[(i, i)],
                cov[(i, i)]
            );
        }
    }

    #[test]
    fn wrap_angle_lands_in_half_open_interval() {
        assert_eq!(wrap_angle(std::f64::consts::PI), std::f64::consts::PI);
        assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-15);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-15);
    }
}
