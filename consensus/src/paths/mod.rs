//! Collision-free paths for robot discs through the arena: the arena and the planner's
//! settings, with the search grid of the free space ([`grid`]: A* shortened by line of sight,
//! floods that price many goals at once), the departure schedule of a formation
//! ([`schedule`]) and the check that sweeps every disc along its path against the arena and
//! every other disc in time ([`check`]).

pub mod check;
pub mod grid;
pub mod schedule;

pub use check::{check_paths, Collision};
pub use grid::{plan_path, FreeGrid, GridCosts};
pub use schedule::{plan_formation, plan_formation_in};

/// Something robots must not touch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// An upright cylinder (the object, a post, a parked robot).
    Circle {
        /// Centre, metres.
        centre: [f64; 2],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An axis-aligned box.
    Rect {
        /// Lower corner, metres.
        min: [f64; 2],
        /// Upper corner, metres.
        max: [f64; 2],
    },
    /// A thin wall from `a` to `b` (an edge of any polygon: an L-shaped wall is its edges).
    Segment {
        /// One end, metres.
        a: [f64; 2],
        /// The other end, metres.
        b: [f64; 2],
    },
}

impl Obstacle {
    /// Distance from `p` to the obstacle's surface (negative inside).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        match *self {
            Obstacle::Circle { centre, radius_m } => norm(p[0] - centre[0], p[1] - centre[1]) - radius_m,
            Obstacle::Rect { min, max } => {
                let dx = (min[0] - p[0]).max(p[0] - max[0]);
                let dy = (min[1] - p[1]).max(p[1] - max[1]);
                if dx <= 0.0 && dy <= 0.0 {
                    dx.max(dy)
                } else {
                    norm(dx.max(0.0), dy.max(0.0))
                }
            }
            Obstacle::Segment { a, b } => {
                let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
                let length2 = ux * ux + uy * uy;
                let t = if length2 > 0.0 {
                    (((p[0] - a[0]) * ux + (p[1] - a[1]) * uy) / length2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                norm(p[0] - a[0] - t * ux, p[1] - a[1] - t * uy)
            }
        }
    }
}

/// The length of (x, y). Arena distances are metres, far from overflow, so the plain square root
/// serves (libm's `hypot` guards against overflow at several times the cost; the planner's grid
/// takes millions of these).
fn norm(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

/// The arena: its walls (an axis-aligned rectangle) and what stands in it.
#[derive(Debug, Clone, PartialEq)]
pub struct ArenaMap {
    /// (min x, min y, max x, max y) of the inner faces of the walls, metres.
    pub bounds: [f64; 4],
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
}

impl ArenaMap {
    /// Distance from `p` to the nearest wall or obstacle (negative inside one or outside the
    /// walls).
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        let [x0, y0, x1, y1] = self.bounds;
        let walls = (p[0] - x0).min(x1 - p[0]).min(p[1] - y0).min(y1 - p[1]);
        self.obstacles.iter().map(|o| o.distance(p)).fold(walls, f64::min)
    }
}

/// Planner parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerConfig {
    /// Grid cell, metres.
    pub resolution_m: f64,
    /// Clearance kept on top of the robot's radius while planning, metres.
    pub margin_m: f64,
    /// Cruise speed used to time the paths, m/s.
    pub speed_m_s: f64,
    /// Departure delays are tried in steps of this, seconds.
    pub delay_step_s: f64,
    /// Longest delay tried, seconds.
    pub max_delay_s: f64,
    /// Gap kept between two robot discs, on top of touching, metres.
    pub separation_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            resolution_m: 0.02,
            margin_m: 0.03,
            speed_m_s: 0.2,
            delay_step_s: 0.25,
            max_delay_s: 60.0,
            separation_m: 0.03,
        }
    }
}

/// Why planning failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A start or goal lies where the robot's disc does not fit.
    #[error("robot {robot}: its {which} ({x:.3}, {y:.3}) leaves only {clearance:.3} m for a {radius:.3} m disc")]
    Blocked {
        /// Index of the robot.
        robot: usize,
        /// `start` or `goal`.
        which: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// Clearance there, metres.
        clearance: f64,
        /// The disc's radius, metres.
        radius: f64,
    },
    /// No path exists between a start and its goal.
    #[error("robot {0}: no path to its goal")]
    NoPath(usize),
    /// No departure time within the limit avoids the other robots.
    #[error("robot {0}: no departure within the delay limit avoids the others")]
    NoSchedule(usize),
    /// Starts and goals differ in number.
    #[error("{starts} starts for {goals} goals")]
    Mismatch {
        /// Starts given.
        starts: usize,
        /// Goals given.
        goals: usize,
    },
}

/// A path with its timing: the robot leaves its start at `depart_s` and moves along the
/// waypoints at `speed_m_s`, then stays at the last one.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedPath {
    /// Waypoints, start first, goal last.
    pub waypoints: Vec<[f64; 2]>,
    /// Departure, seconds after the plan starts.
    pub depart_s: f64,
    /// Speed along the path, m/s.
    pub speed_m_s: f64,
}

impl TimedPath {
    /// Length, metres.
    pub fn length_m(&self) -> f64 {
        self.waypoints.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
    }

    /// When it reaches its goal, seconds.
    pub fn arrival_s(&self) -> f64 {
        self.depart_s + self.length_m() / self.speed_m_s
    }

    /// Where the robot is at `t_s`.
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        let mut left = ((t_s - self.depart_s) * self.speed_m_s).max(0.0);
        for w in self.waypoints.windows(2) {
            let length = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            if left <= length && length > 0.0 {
                let f = left / length;
                return [w[0][0] + f * (w[1][0] - w[0][0]), w[0][1] + f * (w[1][1] - w[0][1])];
            }
            left -= length;
        }
        self.waypoints.last().copied().unwrap_or([f64::NAN, f64::NAN])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pen() -> ArenaMap {
        ArenaMap {
            bounds: [-1.05, -0.7, 1.05, 0.7],
            obstacles: vec![Obstacle::Circle { centre: [0.0, 0.0], radius_m: 0.2 }],
        }
    }

    #[test]
    fn a_path_goes_around_an_obstacle_in_the_way() {
        let map = pen();
        let config = PlannerConfig::default();
        let path = plan_path(&map, 0.1, [-0.8, 0.0], [0.8, 0.0], &[], &config).expect("a way around");
        let timed = TimedPath { waypoints: path.clone(), depart_s: 0.0, speed_m_s: 0.2 };
        assert!(check_paths(&map, 0.1, std::slice::from_ref(&timed), 0.01).is_ok());
        // Around a 0.2 m obstacle with a 0.1 m robot: longer than the straight 1.6 m, not much.
        assert!(timed.length_m() > 1.6 && timed.length_m() < 2.0, "{} m: {path:?}", timed.length_m());
        assert!(path.len() <= 6, "line of sight keeps few waypoints: {path:?}");
    }

    #[test]
    fn robots_whose_ways_cross_are_spaced_in_time() {
        let map = ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] };
        // Two robots crossing in the middle at the same speed.
        let starts = [[-0.7, -0.4], [-0.7, 0.4]];
        let goals = [[0.7, 0.4], [0.7, -0.4]];
        let paths = plan_formation(&map, 0.1, &starts, &goals, &PlannerConfig::default()).expect("plans");
        check_paths(&map, 0.1, &paths, 0.005).expect("collision-free");
        let together = TimedPath { depart_s: 0.0, ..paths[1].clone() };
        let unscheduled = [TimedPath { depart_s: 0.0, ..paths[0].clone() }, together];
        assert!(check_paths(&map, 0.1, &unscheduled, 0.005).is_err(), "leaving together they would collide");
    }

    #[test]
    fn two_robots_swapping_places_are_refused_not_crashed() {
        // Each goal is where the other waits: prioritised planning has no answer.
        let map = ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] };
        let err = plan_formation(
            &map,
            0.1,
            &[[-0.7, 0.0], [0.7, 0.0]],
            &[[0.7, 0.0], [-0.7, 0.0]],
            &PlannerConfig::default(),
        );
        assert!(matches!(err, Err(PlanError::NoSchedule(_))), "{err:?}");
    }

    #[test]
    fn a_blocked_goal_is_refused() {
        let map = pen();
        let err = plan_formation(&map, 0.1, &[[-0.8, 0.0]], &[[0.05, 0.0]], &PlannerConfig::default())
            .expect_err("inside the obstacle");
        assert!(matches!(err, PlanError::Blocked { which: "goal", .. }), "{err}");
    }
}
