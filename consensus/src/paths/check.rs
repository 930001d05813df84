//! The independent check of a plan: every disc swept along its timed path against the arena
//! and against every other disc in time.

use super::{ArenaMap, TimedPath};

/// A collision found by [`check_paths`].
#[derive(Debug, Clone, PartialEq)]
pub enum Collision {
    /// A robot's disc touches a wall or an obstacle.
    Static {
        /// The robot.
        robot: usize,
        /// When, seconds.
        t_s: f64,
        /// Its clearance then, metres.
        clearance_m: f64,
    },
    /// Two discs overlap.
    Robots {
        /// One robot.
        a: usize,
        /// The other.
        b: usize,
        /// When, seconds.
        t_s: f64,
        /// Their centres' distance then, metres.
        distance_m: f64,
    },
}

/// Sweeps every robot's disc along its timed path (every `dt_s`, and along each path every
/// 5 mm) against the arena and against every other disc.
pub fn check_paths(map: &ArenaMap, radius: f64, paths: &[TimedPath], dt_s: f64) -> Result<(), Collision> {
    for (robot, path) in paths.iter().enumerate() {
        let length = path.length_m();
        let n = (length / 0.005).ceil().max(1.0) as usize;
        for k in 0..=n {
            let t = path.depart_s + length * k as f64 / n as f64 / path.speed_m_s;
            let clearance = map.clearance(path.position_at(t));
            if clearance < radius {
                return Err(Collision::Static { robot, t_s: t, clearance_m: clearance });
            }
        }
    }
    let end = paths.iter().map(TimedPath::arrival_s).fold(0.0, f64::max) + dt_s;
    let steps = (end / dt_s).ceil() as usize;
    for k in 0..=steps {
        let t = k as f64 * dt_s;
        for a in 0..paths.len() {
            for b in a + 1..paths.len() {
                let (p, q) = (paths[a].position_at(t), paths[b].position_at(t));
                let distance = (p[0] - q[0]).hypot(p[1] - q[1]);
                if distance < 2.0 * radius {
                    return Err(Collision::Robots { a, b, t_s: t, distance_m: distance });
                }
            }
        }
    }
    Ok(())
}
