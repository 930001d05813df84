//! The per-robot plausibility gate: a marker pose that implies a jump no robot can make (faster
//! than its top speed, or a turn faster than its top rate) is dropped and counted. A robot that
//! was really carried elsewhere is accepted again once the new place has held steady.

use swarm_protocols::{Pose2, Stamp};

use crate::planar::wrap_angle;

/// Limits of one robot's motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GateConfig {
    /// Top speed, m/s.
    pub max_speed_m_s: f64,
    /// Top turn rate, rad/s.
    pub max_turn_rad_s: f64,
    /// Slack for measurement noise: metres and radians allowed on top of the motion.
    pub slack_m: f64,
    /// Slack in radians.
    pub slack_rad: f64,
    /// A refused place that holds steady this long (seconds) is taken as the new truth.
    pub reacquire_after_s: f64,
}

impl Default for GateConfig {
    fn default() -> Self {
        GateConfig { max_speed_m_s: 1.0, max_turn_rad_s: 6.0, slack_m: 0.02, slack_rad: 0.1, reacquire_after_s: 1.0 }
    }
}

/// What the gate decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Plausible: publish it.
    Accept,
    /// The first pose of this robot, or the new place after a carry: publish it.
    Reacquire,
    /// An impossible jump: drop it.
    Jump,
}

/// One robot's gate.
#[derive(Debug, Clone)]
pub struct Gate {
    config: GateConfig,
    last: Option<(Stamp, Pose2)>,
    /// First and latest refused pose of a run of refusals that agree with each other.
    refused_run: Option<(Stamp, Stamp, Pose2)>,
}

impl Gate {
    /// A gate that has seen nothing.
    pub fn new(config: GateConfig) -> Self {
        Gate { config, last: None, refused_run: None }
    }

    /// Judges a pose measured at `stamp`.
    pub fn check(&mut self, stamp: Stamp, pose: &Pose2) -> Verdict {
        let Some((last_stamp, last_pose)) = self.last else {
            self.last = Some((stamp, *pose));
            return Verdict::Reacquire;
        };
        let dt = stamp.seconds_since(last_stamp).abs();
        if self.plausible(&last_pose, pose, dt) {
            self.last = Some((stamp.max(last_stamp), *pose));
            self.refused_run = None;
            return Verdict::Accept;
        }
        // Refused: does it continue a steady run of refusals?
        let run = match self.refused_run {
            Some((first, latest, place)) if self.plausible(&place, pose, stamp.seconds_since(latest).abs()) => {
                (first, stamp, *pose)
            }
            _ => (stamp, stamp, *pose),
        };
        if run.1.seconds_since(run.0) >= self.config.reacquire_after_s {
            self.last = Some((stamp, *pose));
            self.refused_run = None;
            return Verdict::Reacquire;
        }
        self.refused_run = Some(run);
        Verdict::Jump
    }

    fn plausible(&self, from: &Pose2, to: &Pose2, dt: f64) -> bool {
        let distance = ((to.x - from.x).powi(2) + (to.y - from.y).powi(2)).sqrt();
        let turn = wrap_angle(to.theta - from.theta).abs();
        // An infinite limit allows anything, even over no time (∞ · 0 would be NaN).
        let reach = |limit: f64| if limit.is_infinite() { f64::INFINITY } else { limit * dt };
        distance <= reach(self.config.max_speed_m_s) + self.config.slack_m
            && turn <= reach(self.config.max_turn_rad_s) + self.config.slack_rad
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_motion_passes_and_a_jump_is_dropped() {
        let mut gate = Gate::new(GateConfig::default());
        assert_eq!(gate.check(Stamp(0), &Pose2::new(0.0, 0.0, 0.0)), Verdict::Reacquire);
        assert_eq!(gate.check(Stamp::from_millis(33), &Pose2::new(0.02, 0.0, 0.05)), Verdict::Accept);
        assert_eq!(gate.check(Stamp::from_millis(66), &Pose2::new(0.5, 0.0, 0.05)), Verdict::Jump);
        assert_eq!(
            gate.check(Stamp::from_millis(66), &Pose2::new(0.04, 0.0, 2.0)),
            Verdict::Jump,
            "a half-turn in 33 ms"
        );
        assert_eq!(gate.check(Stamp::from_millis(100), &Pose2::new(0.06, 0.0, 0.1)), Verdict::Accept);
    }

    #[test]
    fn a_carried_robot_is_reacquired_once_its_new_place_holds() {
        let mut gate = Gate::new(GateConfig::default());
        gate.check(Stamp(0), &Pose2::new(0.0, 0.0, 0.0));
        let moved = Pose2::new(1.5, 0.5, 1.0);
        let mut verdicts = Vec::new();
        for i in 1..=40 {
            verdicts.push(gate.check(Stamp::from_millis(i * 33), &moved));
        }
        let first_accept = verdicts.iter().position(|v| *v == Verdict::Reacquire).expect("reacquired");
        assert!(verdicts[..first_accept].iter().all(|v| *v == Verdict::Jump));
        // 1 s of steady refusals at 30 frames/s.
        assert!((29..=32).contains(&first_accept), "{first_accept}");
        assert_eq!(verdicts[first_accept + 1], Verdict::Accept);
    }

    #[test]
    fn infinite_limits_accept_everything() {
        let mut gate = Gate::new(GateConfig {
            max_speed_m_s: f64::INFINITY,
            max_turn_rad_s: f64::INFINITY,
            ..GateConfig::default()
        });
        gate.check(Stamp(5), &Pose2::new(0.0, 0.0, 0.0));
        assert_eq!(gate.check(Stamp(5), &Pose2::new(3.0, 1.0, 3.0)), Verdict::Accept, "same stamp, far away");
    }

    #[test]
    fn flickering_outliers_never_reacquire() {
        let mut gate = Gate::new(GateConfig::default());
        gate.check(Stamp(0), &Pose2::new(0.0, 0.0, 0.0));
        // The robot stands still and is seen every frame; between its frames, a reflection
        // shows up at alternating far places.
        for i in 1..=90 {
            assert_eq!(gate.check(Stamp::from_millis(i * 33), &Pose2::new(0.0, 0.0, 0.0)), Verdict::Accept);
            let outlier = Pose2::new(if i % 2 == 0 { 1.0 } else { -1.0 }, 0.0, 0.0);
            assert_eq!(gate.check(Stamp::from_millis(i * 33 + 1), &outlier), Verdict::Jump);
        }
    }
}
