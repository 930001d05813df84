//! Path following for a holonomic robot (seed 002): a velocity in the `map` frame towards the
//! path's next waypoint, shaped by speed and acceleration limits and by the distance left to
//! stop, turned into the body frame; the heading is steered to the final waypoint's. The output
//! is a body twist; the agent turns it into wheel commands. The follower stops when the pose's
//! covariance is too large to trust.

use swarm_protocols::wrap_angle;

/// A body-frame twist.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Forward, m/s.
    pub vx_m_s: f64,
    /// Left, m/s.
    pub vy_m_s: f64,
    /// Counter-clockwise, rad/s.
    pub omega_rad_s: f64,
}

/// Follower limits and tolerances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowerConfig {
    /// Top speed, m/s.
    pub max_speed_m_s: f64,
    /// Top acceleration, m/s².
    pub max_accel_m_s2: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rad_s: f64,
    /// Top angular acceleration, rad/s².
    pub max_turn_accel_rad_s2: f64,
    /// Proportional gain on the position error near the goal, 1/s.
    pub position_gain: f64,
    /// Proportional gain on the heading error, 1/s.
    pub heading_gain: f64,
    /// An intermediate waypoint counts as passed within this distance, metres.
    pub pass_radius_m: f64,
    /// Arrived when within this distance of the goal, metres...
    pub arrival_m: f64,
    /// ...and this close to its heading, radians.
    pub arrival_rad: f64,
    /// Stop when the position's standard deviation (largest axis) exceeds this, metres.
    pub max_position_sigma_m: f64,
}

impl Default for FollowerConfig {
    fn default() -> Self {
        FollowerConfig {
            max_speed_m_s: 0.25,
            max_accel_m_s2: 0.5,
            max_turn_rad_s: 1.5,
            max_turn_accel_rad_s2: 3.0,
            position_gain: 2.0,
            heading_gain: 2.5,
            pass_radius_m: 0.05,
            arrival_m: 0.005,
            arrival_rad: 0.3f64.to_radians(),
            max_position_sigma_m: 0.05,
        }
    }
}

/// Where the follower is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FollowStatus {
    /// Waiting for the departure time.
    Waiting,
    /// On the way: the share of the path's length done, and the distance left (metres).
    Moving {
        /// 0 at the start, 1 at the goal.
        progress: f64,
        /// Metres left along the path.
        remaining_m: f64,
    },
    /// At the goal within the tolerances.
    Arrived,
    /// Stopped: the pose is too uncertain to drive on.
    Untrusted,
}

/// Follows one path: waypoints `[x, y]`, the heading to end with, and when to leave.
#[derive(Debug, Clone)]
pub struct PathFollower {
    config: FollowerConfig,
    waypoints: Vec<[f64; 2]>,
    goal_heading: f64,
    depart_s: f64,
    next: usize,
    velocity: [f64; 2],
    omega: f64,
    length_m: f64,
}

impl PathFollower {
    /// A follower for `waypoints` (start first) ending at `goal_heading`, leaving at `depart_s`.
    pub fn new(config: FollowerConfig, waypoints: Vec<[f64; 2]>, goal_heading: f64, depart_s: f64) -> Self {
        let length_m = waypoints.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        PathFollower {
            config,
            next: 1.min(waypoints.len().saturating_sub(1)),
            waypoints,
            goal_heading,
            depart_s,
            velocity: [0.0; 2],
            omega: 0.0,
            length_m,
        }
    }

    /// Metres left along the path from `p`.
    fn remaining(&self, p: [f64; 2]) -> f64 {
        let Some(target) = self.waypoints.get(self.next) else { return 0.0 };
        let mut left = (target[0] - p[0]).hypot(target[1] - p[1]);
        for w in self.waypoints[self.next..].windows(2) {
            left += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        }
        left
    }

    /// The twist for the pose `[x, y, θ]` at time `t_s` (same clock as the departure), with the
    /// pose's covariance (row-major 3×3) and the time since the last step.
    pub fn step(&mut self, pose: [f64; 3], covariance: &[[f64; 3]; 3], t_s: f64, dt_s: f64) -> (Twist, FollowStatus) {
        let c = &self.config;
        let sigma = covariance[0][0].max(covariance[1][1]).max(0.0).sqrt();
        if !sigma.is_finite() || sigma > c.max_position_sigma_m || pose.iter().any(|v| !v.is_finite()) {
            self.velocity = [0.0; 2];
            self.omega = 0.0;
            return (Twist::default(), FollowStatus::Untrusted);
        }
        if t_s < self.depart_s || self.waypoints.is_empty() {
            return (Twist::default(), FollowStatus::Waiting);
        }
        let p = [pose[0], pose[1]];
        let last = self.waypoints.len() - 1;
        // Pass intermediate waypoints.
        while self.next < last {
            let w = self.waypoints[self.next];
            if (w[0] - p[0]).hypot(w[1] - p[1]) > c.pass_radius_m {
                break;
            }
            self.next += 1;
        }
        let goal = self.waypoints[last];
        let goal_error = (goal[0] - p[0]).hypot(goal[1] - p[1]);
        let heading_error = wrap_angle(self.goal_heading - pose[2]);
        if goal_error <= c.arrival_m && heading_error.abs() <= c.arrival_rad {
            self.velocity = [0.0; 2];
            self.omega = 0.0;
            return (Twist::default(), FollowStatus::Arrived);
        }
        let remaining = self.remaining(p);
        let target = self.waypoints[self.next];
        let (dx, dy) = (target[0] - p[0], target[1] - p[1]);
        let distance = dx.hypot(dy).max(1e-9);
        // Speed: the top speed, what still lets it stop at the goal, and a proportional
        // approach at the very end.
        let speed = c.max_speed_m_s.min((2.0 * c.max_accel_m_s2 * remaining).sqrt()).min(c.position_gain * remaining);
        let wanted = [dx / distance * speed, dy / distance * speed];
        let dv_max = c.max_accel_m_s2 * dt_s.max(0.0);
        let (ex, ey) = (wanted[0] - self.velocity[0], wanted[1] - self.velocity[1]);
        let change = ex.hypot(ey);
        let scale = if change > dv_max && change > 0.0 { dv_max / change } else { 1.0 };
        self.velocity = [self.velocity[0] + ex * scale, self.velocity[1] + ey * scale];
        let omega_wanted = (c.heading_gain * heading_error).clamp(-c.max_turn_rad_s, c.max_turn_rad_s);
        let dw_max = c.max_turn_accel_rad_s2 * dt_s.max(0.0);
        self.omega += (omega_wanted - self.omega).clamp(-dw_max, dw_max);
        // World velocity into the body frame.
        let (s, co) = pose[2].sin_cos();
        let twist = Twist {
            vx_m_s: co * self.velocity[0] + s * self.velocity[1],
            vy_m_s: -s * self.velocity[0] + co * self.velocity[1],
            omega_rad_s: self.omega,
        };
        let progress = if self.length_m > 0.0 { (1.0 - remaining / self.length_m).clamp(0.0, 1.0) } else { 1.0 };
        (twist, FollowStatus::Moving { progress, remaining_m: remaining })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SURE: [[f64; 3]; 3] = [[1e-6, 0.0, 0.0], [0.0, 1e-6, 0.0], [0.0, 0.0, 1e-6]];

    /// Integrates the twist exactly enough for a test (small steps).
    fn drive(follower: &mut PathFollower, mut pose: [f64; 3], seconds: f64) -> ([f64; 3], FollowStatus, f64, f64) {
        let dt = 0.01;
        let (mut top_speed, mut top_accel, mut last_v) = (0.0f64, 0.0f64, [0.0f64; 2]);
        let mut status = FollowStatus::Waiting;
        for k in 0..(seconds / dt) as usize {
            let (twist, s) = follower.step(pose, &SURE, k as f64 * dt, dt);
            status = s;
            let (sn, c) = pose[2].sin_cos();
            let v = [c * twist.vx_m_s - sn * twist.vy_m_s, sn * twist.vx_m_s + c * twist.vy_m_s];
            top_speed = top_speed.max(v[0].hypot(v[1]));
            // (Arriving stops at once, from below a centimetre per second.)
            if matches!(status, FollowStatus::Moving { .. }) {
                top_accel = top_accel.max((v[0] - last_v[0]).hypot(v[1] - last_v[1]) / dt);
            }
            last_v = v;
            pose = [pose[0] + v[0] * dt, pose[1] + v[1] * dt, pose[2] + twist.omega_rad_s * dt];
        }
        (pose, status, top_speed, top_accel)
    }

    #[test]
    fn it_arrives_within_tolerance_and_respects_the_limits() {
        let config = FollowerConfig::default();
        let mut follower = PathFollower::new(config, vec![[0.0, 0.0], [0.5, 0.3], [0.8, -0.2]], 1.2, 0.0);
        let (pose, status, top_speed, top_accel) = drive(&mut follower, [0.0, 0.0, -0.5], 20.0);
        assert_eq!(status, FollowStatus::Arrived);
        assert!((pose[0] - 0.8).hypot(pose[1] + 0.2) <= config.arrival_m + 1e-3, "{pose:?}");
        assert!(wrap_angle(pose[2] - 1.2).abs() <= config.arrival_rad + 1e-3);
        assert!(top_speed <= config.max_speed_m_s + 1e-9, "{top_speed}");
        assert!(top_accel <= config.max_accel_m_s2 * 1.01 + 1e-6, "{top_accel}");
    }

    #[test]
    fn it_waits_for_its_departure_and_stops_on_an_uncertain_pose() {
        let mut follower = PathFollower::new(FollowerConfig::default(), vec![[0.0, 0.0], [1.0, 0.0]], 0.0, 2.0);
        assert_eq!(follower.step([0.0, 0.0, 0.0], &SURE, 1.0, 0.01).1, FollowStatus::Waiting);
        let vague = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.01]];
        let (twist, status) = follower.step([0.0, 0.0, 0.0], &vague, 3.0, 0.01);
        assert_eq!((twist, status), (Twist::default(), FollowStatus::Untrusted));
        let (_, status) = follower.step([0.0, 0.0, 0.0], &SURE, 3.0, 0.01);
        assert!(matches!(status, FollowStatus::Moving { .. }));
    }
}
