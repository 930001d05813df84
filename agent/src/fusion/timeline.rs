//! The fusion front end: a short history of motion segments and measurements in time order,
//! with the filter's state after each, so that a measurement that arrives late (ground truth
//! from the overhead camera, a scan published when its revolution ends) is applied at its
//! capture time and the later motion replayed on top of it.

use std::collections::VecDeque;

use nalgebra::{Matrix3, Vector3};
use swarm_protocols::{Pose2, Stamp};

use crate::fusion::ekf::{Ekf, Estimate, ProcessNoise, SlipJacobian, SLIP_WHEELS};
use crate::fusion::gate::{check_measurement, chi_square_quantile, Rejection, Rejections};
use crate::lidar::LidarStep;
use swarm_robot::kinematics::BodyTwist;
use swarm_robot::odometry::OdometryStep;

/// How wheel odometry enters the filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WheelModel {
    /// The wheels' twist drives the prediction (the velocity state is replaced by it).
    Input,
    /// Constant-velocity prediction, the wheels' twist a measurement of the velocity with the
    /// slip variance added: LiDAR updates then correct the velocity too, so the pose carried
    /// between scans inherits less of the wheels' slip.
    Velocity,
}

/// Tuning of the fusion.
#[derive(Debug, Clone, PartialEq)]
pub struct FusionConfig {
    /// How far back a late measurement may reach, seconds.
    pub history_s: f64,
    /// Probability of the chi-square gate (0.95, 0.99 or 0.999).
    pub gate_probability: f64,
    /// Noise the models leave out.
    pub process: ProcessNoise,
    /// Where the robot stands when the filter starts, with its covariance; `None` waits for
    /// the first ground truth.
    pub initial_pose: Option<(Pose2, Matrix3<f64>)>,
    /// Factor on the LiDAR measurement covariance. With the odometry's own factor of 4 the
    /// claimed spread sits near the measured one; chosen with the anchor walk and the wheel slip
    /// floor so that 30 s camera gaps have a NEES inside its 95 % bounds (docs/ACCURACY.md).
    pub lidar_covariance_scale: f64,
    /// Variances added to every LiDAR measurement (x m², y m², θ rad²).
    pub lidar_covariance_floor: [f64; 3],
    /// How the wheels enter.
    pub wheel_model: WheelModel,
    /// Under [`WheelModel::Velocity`], variances added to the wheels' twist for slip
    /// ((m/s)², (m/s)², (rad/s)²).
    pub wheel_slip_variance: [f64; 3],
    /// Ground truths refused by the gate in a row, with none accepted between, after which the
    /// filter is founded again on the latest (0: never). The estimate has then left what the
    /// camera sees while its own covariance claims otherwise (motion lost while the agent was
    /// held up, a robot carried away), and the gate alone would refuse the camera for good.
    /// 15 is half a second of the camera's 30 Hz.
    pub refound_after_gated_fixes: u32,
    /// LiDAR scans refused by the gate in a row after which the next one is taken with a prior
    /// variance widened (by fourfold steps) until it passes (0: never): the pose's, or the
    /// anchor's when a camera fix lies in the history. The LiDAR registers against its own map,
    /// so without the camera a run of disagreements means the wheels slipped beyond what they
    /// claim, and refusing the LiDAR then would leave the estimate on the wheels for good; with
    /// the camera holding the pose, the LiDAR's frame is what moved.
    pub widen_after_gated_scans: u32,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            history_s: 1.0,
            gate_probability: 0.999,
            process: ProcessNoise::default(),
            initial_pose: None,
            lidar_covariance_scale: 2.0,
            lidar_covariance_floor: [1e-6, 1e-6, 1e-6],
            wheel_model: WheelModel::Input,
            wheel_slip_variance: [4e-4, 4e-4, 2e-2],
            refound_after_gated_fixes: 15,
            widen_after_gated_scans: 3,
        }
    }
}

/// Counts of inputs the filter used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct Accepted {
    /// Wheel odometry steps.
    pub wheel: u64,
    /// LiDAR updates.
    pub lidar: u64,
    /// Ground-truth updates.
    pub ground_truth: u64,
    /// LiDAR scans taken with the pose's or the anchor's prior widened after a run of gated ones.
    pub lidar_widened: u64,
    /// Times the filter was founded again on a ground truth after a run of gated ones.
    pub refounded: u64,
}

#[derive(Debug, Clone, PartialEq)]
enum Event {
    /// The wheels' twist over `start..end`; `standing` when the wheels say the robot stands
    /// (the pose then takes no random walk: what the walk stands for, unseen motion, does not
    /// happen to a base whose wheels hold still).
    /// `slip` maps each wheel's slip state into the twist.
    Motion { start: Stamp, end: Stamp, twist: BodyTwist, covariance: Matrix3<f64>, slip: SlipJacobian, standing: bool },
    /// A LiDAR pose in the LiDAR's own frame (the first one anchors that frame), and what to
    /// widen before it is applied (after a run of refused scans).
    Lidar { stamp: Stamp, z: Pose2, covariance: Matrix3<f64>, widen: Widen },
    /// An absolute pose.
    Truth { stamp: Stamp, z: Pose2, covariance: Matrix3<f64> },
}

/// What a LiDAR scan that follows a run of refused ones widens before it is applied, and by
/// what factor on its variances.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Widen {
    /// Nothing: a scan as any other.
    Nothing,
    /// The pose's prior: without the camera, the wheels carried the pose off.
    Pose(f64),
    /// The anchor: with the camera holding the pose, the LiDAR's frame is what moved.
    Anchor(f64),
}

impl Event {
    fn key(&self) -> Stamp {
        match self {
            Event::Motion { end, .. } => *end,
            Event::Lidar { stamp, .. } | Event::Truth { stamp, .. } => *stamp,
        }
    }
}

/// EKF fusion of one robot.
#[derive(Debug, Clone)]
pub struct Fusion {
    config: FusionConfig,
    gate: f64,
    base: Option<Ekf>,
    events: VecDeque<Event>,
    states: VecDeque<Ekf>,
    rejections: Rejections,
    accepted: Accepted,
    /// Ground truths gated in a row.
    gated_fixes: u32,
    /// LiDAR scans gated in a row.
    gated_scans: u32,
    /// Whether the filter started at the configured initial pose and has taken only motion
    /// since: an input older than its start then moves the start back.
    at_initial_pose: bool,
}

impl Fusion {
    /// A filter; it starts at `config.initial_pose`, or at the first ground truth without one.
    pub fn new(config: FusionConfig) -> Self {
        let gate = chi_square_quantile(3, config.gate_probability);
        Self {
            config,
            gate,
            base: None,
            events: VecDeque::new(),
            states: VecDeque::new(),
            rejections: Rejections::default(),
            accepted: Accepted::default(),
            gated_fixes: 0,
            gated_scans: 0,
            at_initial_pose: false,
        }
    }

    /// Refusals so far, by reason.
    pub fn rejections(&self) -> &Rejections {
        &self.rejections
    }

    /// Inputs used so far.
    pub fn accepted(&self) -> &Accepted {
        &self.accepted
    }

    /// Whether the filter has a pose.
    pub fn is_initialised(&self) -> bool {
        self.base.is_some()
    }

    /// The latest state.
    pub fn state(&self) -> Option<&Ekf> {
        self.states.back().or(self.base.as_ref())
    }

    /// The estimate at the latest input.
    pub fn estimate(&self) -> Option<Estimate> {
        self.state().map(Ekf::estimate)
    }

    /// The estimate right after the input stamped `stamp`, while it is in the history (the
    /// filter's view of that moment given everything received since).
    pub fn estimate_after_input(&self, stamp: Stamp) -> Option<Estimate> {
        let i = self.events.iter().rposition(|e| e.key() == stamp)?;
        self.states.get(i).map(Ekf::estimate)
    }

    /// The estimate carried forward to `stamp` at constant velocity (for publishing between
    /// inputs); the latest estimate when `stamp` is not later.
    pub fn estimate_at(&self, stamp: Stamp) -> Option<Estimate> {
        let mut state = self.state()?.clone();
        if stamp > state.stamp {
            state.predict_constant_velocity(stamp.seconds_since(state.stamp), &self.config.process);
            state.stamp = stamp;
        }
        Some(state.estimate())
    }

    /// One wheel odometry step.
    pub fn wheel(&mut self, step: &OdometryStep) -> Result<(), Rejection> {
        let z = Vector3::new(step.twist.vx_m_s, step.twist.vy_m_s, step.twist.omega_rad_s);
        let covariance = check_measurement(&z, &step.twist_covariance).inspect_err(|r| self.rejections.count(*r))?;
        if step.stamp <= step.previous_stamp {
            self.rejections.count(Rejection::OutOfOrder);
            return Err(Rejection::OutOfOrder);
        }
        let last_motion_end = self.events.iter().rev().find_map(|e| match e {
            Event::Motion { end, .. } => Some(*end),
            _ => None,
        });
        if last_motion_end.is_some_and(|end| step.previous_stamp < end) {
            self.rejections.count(Rejection::OutOfOrder);
            return Err(Rejection::OutOfOrder);
        }
        self.initialise_at(step.previous_stamp)?;
        let event = Event::Motion {
            start: step.previous_stamp,
            end: step.stamp,
            twist: step.twist,
            covariance,
            slip: slip_jacobian(&step.twist_per_wheel_fraction),
            standing: step.standing,
        };
        self.insert(event)?;
        self.accepted.wheel += 1;
        Ok(())
    }

    /// One LiDAR odometry step.
    pub fn lidar(&mut self, step: &LidarStep) -> Result<(), Rejection> {
        let floor = Matrix3::from_diagonal(&Vector3::from(self.config.lidar_covariance_floor));
        let covariance = step.covariance * self.config.lidar_covariance_scale + floor;
        let z = swarm_robot::se2::to_vector(&step.pose);
        let covariance = check_measurement(&z, &covariance).inspect_err(|r| self.rejections.count(*r))?;
        self.initialise_at(step.stamp)?;
        let event = |widen| Event::Lidar { stamp: step.stamp, z: step.pose, covariance, widen };
        let mut result = self.try_insert(event(Widen::Nothing));
        if let Err(Rejection::Gated) = result {
            self.gated_scans += 1;
            let limit = self.config.widen_after_gated_scans;
            if limit > 0 && self.gated_scans >= limit {
                // Widen what must have moved (not the scan's covariance, which would let the
                // estimate follow the scan only in part and leave it lagging) until the scan
                // fits: with a ground truth taken within the history the camera holds the
                // pose, so the LiDAR's frame moved; without, the wheels carried the pose off.
                let held = self.truth_by(step.stamp);
                let mut factor = 1.0;
                for _ in 0..8 {
                    factor *= 4.0;
                    let widen = if held { Widen::Anchor(factor) } else { Widen::Pose(factor) };
                    if self.try_insert(event(widen)).is_ok() {
                        self.accepted.lidar_widened += 1;
                        result = Ok(());
                        break;
                    }
                }
            }
        }
        if result.is_ok() {
            self.gated_scans = 0;
        }
        result.inspect_err(|r| self.rejections.count(*r))
    }

    /// One absolute pose (`map_from_base`, overhead ground truth) captured at `stamp`, gated,
    /// never re-founding: the caller decides when to start again ([`Fusion::refound`]).
    pub fn ground_truth_gated(
        &mut self,
        stamp: Stamp,
        pose: &Pose2,
        covariance: &Matrix3<f64>,
    ) -> Result<(), Rejection> {
        let z = swarm_robot::se2::to_vector(pose);
        let covariance = check_measurement(&z, covariance).inspect_err(|r| self.rejections.count(*r))?;
        if self.base.is_none() && self.config.initial_pose.is_none() {
            self.found(stamp, pose, &covariance);
            self.accepted.ground_truth += 1;
            return Ok(());
        }
        self.initialise_at(stamp)?;
        self.insert(Event::Truth { stamp, z: *pose, covariance })
    }

    /// Starts the filter again from a fix the caller judged right (counted as a re-founding).
    pub fn refound(&mut self, stamp: Stamp, pose: &Pose2, covariance: &Matrix3<f64>) -> Result<(), Rejection> {
        let z = swarm_robot::se2::to_vector(pose);
        let covariance = check_measurement(&z, covariance).inspect_err(|r| self.rejections.count(*r))?;
        self.found(stamp, pose, &covariance);
        self.accepted.refounded += 1;
        Ok(())
    }

    /// One absolute pose (`map_from_base`, overhead ground truth) captured at `stamp`; after
    /// `refound_after_gated_fixes` refused in a row, the filter starts again from it.
    pub fn ground_truth(&mut self, stamp: Stamp, pose: &Pose2, covariance: &Matrix3<f64>) -> Result<(), Rejection> {
        match self.ground_truth_gated(stamp, pose, covariance) {
            Err(Rejection::Gated) => {
                self.gated_fixes += 1;
                let limit = self.config.refound_after_gated_fixes;
                if limit == 0 || self.gated_fixes < limit {
                    return Err(Rejection::Gated);
                }
                // The camera has disagreed for long enough: start again from it. The LiDAR
                // anchors anew at its next scan; inputs older than the fix are refused as too old.
                self.refound(stamp, pose, covariance)
            }
            Err(other) => Err(other),
            Ok(()) => {
                self.gated_fixes = 0;
                Ok(())
            }
        }
    }

    /// Starts the filter at `pose` captured at `stamp`, with no history behind it.
    fn found(&mut self, stamp: Stamp, pose: &Pose2, covariance: &Matrix3<f64>) {
        self.base = Some(Ekf::new(stamp, pose, covariance).with_slip(&self.config.process));
        self.events.clear();
        self.states.clear();
        self.gated_fixes = 0;
        self.at_initial_pose = false;
    }

    fn initialise_at(&mut self, stamp: Stamp) -> Result<(), Rejection> {
        if self.base.is_some() {
            return Ok(());
        }
        match &self.config.initial_pose {
            Some((pose, covariance)) => {
                self.base = Some(Ekf::standing(stamp, pose, covariance).with_slip(&self.config.process));
                self.at_initial_pose = true;
                Ok(())
            }
            None => {
                self.rejections.count(Rejection::Uninitialised);
                Err(Rejection::Uninitialised)
            }
        }
    }

    /// Places an event in time order, applies it (gated, for measurements) to the state at its
    /// time, and replays the later events. A refused event changes nothing and is counted.
    fn insert(&mut self, event: Event) -> Result<(), Rejection> {
        self.try_insert(event).inspect_err(|r| self.rejections.count(*r))
    }

    /// [`Fusion::insert`] without counting a refusal.
    fn try_insert(&mut self, event: Event) -> Result<(), Rejection> {
        let key = event.key();
        self.start_back_at(key);
        let Some(base) = &self.base else {
            return Err(Rejection::Uninitialised);
        };
        if key < base.stamp {
            return Err(Rejection::TooOld);
        }
        let at = self.events.partition_point(|e| e.key() <= key);
        let mut state = if at == 0 { base.clone() } else { self.states[at - 1].clone() };
        let next_motion = self.events.get(at).cloned();
        let updated = self.apply(&mut state, &event, next_motion.as_ref(), true)?;
        if updated {
            match event {
                Event::Lidar { .. } => self.accepted.lidar += 1,
                Event::Truth { .. } => self.accepted.ground_truth += 1,
                Event::Motion { .. } => {}
            }
        }
        self.commit(at, event, state);
        Ok(())
    }

    /// Moves the start at the configured initial pose back to `stamp` when the filter has
    /// taken only motion since it started (within the history) and `stamp` is earlier: the
    /// initial pose is where the robot stood before any input, and a measurement captured
    /// before the first wheel step arrives after it (a scan is sent when its revolution ends,
    /// the wheels' first step once their tracks have started).
    fn start_back_at(&mut self, stamp: Stamp) {
        let Some(base) = &self.base else { return };
        let only_motion = self.events.iter().all(|e| matches!(e, Event::Motion { .. }));
        let within = self.events.back().is_none_or(|e| e.key().seconds_since(stamp) <= self.config.history_s);
        if !(self.at_initial_pose && only_motion && within && stamp < base.stamp) {
            return;
        }
        let Some((pose, covariance)) = &self.config.initial_pose else { return };
        self.base = Some(Ekf::standing(stamp, pose, covariance).with_slip(&self.config.process));
        self.replay_from(0);
    }

    /// Stores an applied event and its state at `at`, replays the events after it, and trims
    /// the history.
    fn commit(&mut self, at: usize, event: Event, state: Ekf) {
        if !matches!(event, Event::Motion { .. }) {
            self.at_initial_pose = false;
        }
        self.events.insert(at, event);
        self.states.insert(at, state);
        self.replay_from(at + 1);
        let latest = self.events.back().map(Event::key).unwrap_or_default();
        let horizon = latest.as_nanos().saturating_sub((self.config.history_s * 1e9) as u64);
        while self.events.len() > 1 && self.events.front().is_some_and(|e| e.key().as_nanos() < horizon) {
            self.events.pop_front();
            self.base = self.states.pop_front();
            self.at_initial_pose = false;
        }
    }

    /// Re-applies the events from `from` on, each to the state before it (the base for the
    /// first), without gating: they were accepted before.
    fn replay_from(&mut self, from: usize) {
        for i in from..self.events.len() {
            let Some(mut state) = (if i == 0 { self.base.clone() } else { self.states.get(i - 1).cloned() }) else {
                return;
            };
            let following = self.events.get(i + 1).cloned();
            let event = self.events[i].clone();
            let _ = self.apply(&mut state, &event, following.as_ref(), false);
            self.states[i] = state;
        }
    }

    /// Whether a ground truth taken at or before `stamp` lies within the history: the camera
    /// then holds the pose, and with it the LiDAR's anchor.
    fn truth_by(&self, stamp: Stamp) -> bool {
        self.events.iter().any(|e| matches!(e, Event::Truth { stamp: at, .. } if *at <= stamp))
    }

    /// Applies one event to `state`; `next` is the event after it, whose motion (if it covers
    /// the event's time) carries the state there.
    /// Returns whether a measurement update was made.
    fn apply(&self, state: &mut Ekf, event: &Event, next: Option<&Event>, gated: bool) -> Result<bool, Rejection> {
        let gate = if gated { self.gate } else { f64::INFINITY };
        let q = &self.config.process;
        match event {
            Event::Motion { start, end, twist, covariance, slip, standing } => match self.config.wheel_model {
                WheelModel::Input => {
                    if state.stamp < *start {
                        state.predict_constant_velocity(start.seconds_since(state.stamp), q);
                        state.stamp = *start;
                    }
                    if state.stamp < *end {
                        let full = end.seconds_since(*start);
                        let part = end.seconds_since(state.stamp);
                        let f = (part / full).clamp(1e-9, 1.0);
                        state.predict_with_twist(twist, &(covariance / f), slip, part, &q.during(*standing));
                        state.stamp = *end;
                    }
                    Ok(false)
                }
                WheelModel::Velocity => {
                    if state.stamp < *end {
                        state.predict_constant_velocity(end.seconds_since(state.stamp), q);
                        state.stamp = *end;
                    }
                    let slip = Matrix3::from_diagonal(&Vector3::from(self.config.wheel_slip_variance));
                    state.update_velocity_valid(twist, &(covariance + slip), self.truth_by(*end))?;
                    Ok(false)
                }
            },
            Event::Lidar { stamp, z, covariance, widen } => {
                let mut moved = state.clone();
                advance(&mut moved, *stamp, next, self.config.wheel_model, q);
                let updated = moved.anchored;
                if updated {
                    match widen {
                        Widen::Nothing => {}
                        Widen::Pose(factor) => moved.widen_pose(*factor),
                        Widen::Anchor(factor) => moved.widen_anchor(*factor),
                    }
                    moved.update_lidar_valid(z, covariance, gate, self.truth_by(*stamp))?;
                } else {
                    moved.anchor(z);
                }
                *state = moved;
                Ok(updated)
            }
            Event::Truth { stamp, z, covariance } => {
                let mut moved = state.clone();
                advance(&mut moved, *stamp, next, self.config.wheel_model, q);
                moved.update_pose_valid(z, covariance, gate)?;
                *state = moved;
                Ok(true)
            }
        }
    }
}

/// The slip Jacobian of a wheel step's per-wheel columns (the first [`SLIP_WHEELS`] wheels).
fn slip_jacobian(per_wheel: &[Vector3<f64>]) -> SlipJacobian {
    let mut j = SlipJacobian::zeros();
    for (i, column) in per_wheel.iter().take(SLIP_WHEELS).enumerate() {
        if column.iter().all(|v| v.is_finite()) {
            j.set_column(i, column);
        }
    }
    j
}

/// Carries `state` forward to `stamp`: along the next motion segment when it covers the gap,
/// else at constant velocity.
fn advance(state: &mut Ekf, stamp: Stamp, next: Option<&Event>, model: WheelModel, q: &ProcessNoise) {
    if stamp <= state.stamp {
        return;
    }
    match next {
        Some(Event::Motion { start, end, twist, covariance, slip, standing })
            if model == WheelModel::Input && *start <= state.stamp && stamp <= *end =>
        {
            let full = end.seconds_since(*start);
            let part = stamp.seconds_since(state.stamp);
            let f = (part / full).clamp(1e-9, 1.0);
            state.predict_with_twist(twist, &(covariance / f), slip, part, &q.during(*standing));
        }
        _ => state.predict_constant_velocity(stamp.seconds_since(state.stamp), q),
    }
    state.stamp = stamp;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(k: u64, vx: f64) -> OdometryStep {
        OdometryStep {
            previous_stamp: Stamp(k * 20_000_000),
            stamp: Stamp((k + 1) * 20_000_000),
            pose: Pose2::default(),
            covariance: Matrix3::zeros(),
            twist: BodyTwist { vx_m_s: vx, vy_m_s: 0.0, omega_rad_s: 0.0 },
            twist_covariance: Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4)),
            wheel_speeds_rad_s: vec![],
            twist_per_wheel_fraction: Vec::new(),
            slip_statistic: 0.0,
            bridging: false,
            standing: false,
        }
    }

    fn started() -> Fusion {
        Fusion::new(FusionConfig {
            initial_pose: Some((Pose2::default(), Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4)))),
            ..FusionConfig::default()
        })
    }

    #[test]
    fn a_late_measurement_lands_where_it_was_captured() {
        let truth = Pose2::new(0.1 * 0.3 + 0.004, -0.003, 0.002);
        let r = Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-5));
        // In order: the fix captured at 100 ms is applied right after the step ending there.
        let mut in_order = started();
        for k in 0..5 {
            in_order.wheel(&step(k, 0.3)).expect("step");
        }
        in_order.ground_truth(Stamp(100_000_000), &truth, &r).expect("fix");
        for k in 5..10 {
            in_order.wheel(&step(k, 0.3)).expect("step");
        }
        // Late: the same fix arrives 100 ms after its capture.
        let mut late = started();
        for k in 0..10 {
            late.wheel(&step(k, 0.3)).expect("step");
        }
        late.ground_truth(Stamp(100_000_000), &truth, &r).expect("late fix");
        let (a, b) = (in_order.estimate().expect("a"), late.estimate().expect("b"));
        assert!((a.pose.x - b.pose.x).abs() < 1e-12 && (a.pose.y - b.pose.y).abs() < 1e-12, "{a:?} {b:?}");
        assert!((a.covariance - b.covariance).abs().max() < 1e-15);
        assert_eq!(late.accepted().ground_truth, 1);
        // A fix captured mid-step splits the step: 90 ms lies inside 80..100 ms.
        late.ground_truth(Stamp(90_000_000), &truth, &r).expect("mid-step fix");
        assert_eq!(late.accepted().ground_truth, 2);
    }

    #[test]
    fn a_robot_whose_wheels_stand_takes_no_pose_walk() {
        // Ten seconds at rest with wheels that say nothing of the variance (zero twist
        // covariance): the pose walk is all that grows the pose's variance, 1e-6 m²/s and
        // 1e-6 rad²/s, unless the wheels say the robot stands.
        let still =
            |k: u64, standing: bool| OdometryStep { twist_covariance: Matrix3::zeros(), standing, ..step(k, 0.0) };
        let grown = |standing: bool| {
            let mut f = started();
            for k in 0..500 {
                f.wheel(&still(k, standing)).expect("step");
            }
            let p = f.estimate().expect("estimate").covariance;
            (p[(0, 0)] - 1e-4, p[(2, 2)] - 1e-4)
        };
        let (moving_xy, moving_heading) = grown(false);
        assert!(
            (moving_xy - 1e-5).abs() < 1e-7 && (moving_heading - 1e-5).abs() < 1e-7,
            "{moving_xy} {moving_heading}"
        );
        let (standing_xy, standing_heading) = grown(true);
        assert!(standing_xy.abs() < 1e-12 && standing_heading.abs() < 1e-12, "{standing_xy} {standing_heading}");
    }

    #[test]
    fn refused_inputs_are_counted_and_change_nothing() {
        let mut f = started();
        for k in 0..100 {
            f.wheel(&step(k, 0.3)).expect("step");
        }
        let before = f.estimate();
        let r = Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-5));
        assert_eq!(f.ground_truth(Stamp(0), &Pose2::default(), &r), Err(Rejection::TooOld));
        assert_eq!(f.ground_truth(Stamp(1_990_000_000), &Pose2::new(9.0, 9.0, 0.0), &r), Err(Rejection::Gated));
        let mut skew = r;
        skew[(0, 1)] = 1e-3;
        assert_eq!(f.ground_truth(Stamp(1_990_000_000), &Pose2::default(), &skew), Err(Rejection::NotSymmetric));
        assert_eq!(f.wheel(&step(50, 0.3)), Err(Rejection::OutOfOrder));
        assert_eq!(f.estimate(), before);
        let counts = f.rejections();
        assert_eq!((counts.too_old, counts.gated, counts.not_symmetric, counts.out_of_order), (1, 1, 1, 1));
    }

    #[test]
    fn a_camera_that_disagrees_for_long_enough_founds_the_filter_again() {
        let mut f = started();
        for k in 0..50 {
            f.wheel(&step(k, 0.0)).expect("step");
        }
        let r = Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-5));
        let elsewhere = Pose2::new(0.2, -0.05, 0.3);
        let limit = FusionConfig::default().refound_after_gated_fixes;
        let before = f.estimate();
        for k in 1..limit {
            let stamp = Stamp(1_000_000_000 - 20_000_000 * u64::from(limit - k));
            assert_eq!(f.ground_truth(stamp, &elsewhere, &r), Err(Rejection::Gated), "fix {k}");
        }
        assert_eq!(f.estimate(), before, "fewer gated fixes than the limit change nothing");
        // One accepted fix in between starts the count again.
        f.ground_truth(Stamp(990_000_000), &Pose2::default(), &r).expect("agrees");
        for k in 0..limit - 1 {
            assert_eq!(f.ground_truth(Stamp(992_000_000 + u64::from(k)), &elsewhere, &r), Err(Rejection::Gated));
        }
        f.ground_truth(Stamp(1_000_000_000), &elsewhere, &r).expect("the limit's fix founds the filter again");
        let e = f.estimate().expect("estimate");
        assert!(
            (e.pose.x - 0.2).abs() < 1e-12 && (e.pose.y + 0.05).abs() < 1e-12 && (e.pose.theta - 0.3).abs() < 1e-12
        );
        assert_eq!(e.covariance[(0, 0)], r[(0, 0)]);
        assert_eq!(f.accepted().refounded, 1);
        // From there it fuses as before: the wheels carry it on.
        f.wheel(&step(50, 0.3)).expect("a step after the new start");
        assert!(f.estimate().expect("estimate").pose.x > 0.2);
    }

    #[test]
    fn without_an_initial_pose_the_first_fix_starts_the_filter() {
        let mut f = Fusion::new(FusionConfig::default());
        assert_eq!(f.wheel(&step(0, 0.3)), Err(Rejection::Uninitialised));
        let r = Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-5));
        f.ground_truth(Stamp(20_000_000), &Pose2::new(1.0, 2.0, 0.5), &r).expect("founds the filter");
        f.wheel(&step(1, 0.3)).expect("step");
        let e = f.estimate().expect("estimate");
        assert!((e.pose.x - (1.0 + 0.006 * 0.5f64.cos())).abs() < 1e-9, "{e:?}");
    }

    fn scan(stamp: Stamp, x: f64) -> LidarStep {
        LidarStep {
            stamp,
            pose: Pose2::new(x, 0.0, 0.0),
            covariance: Matrix3::from_diagonal(&Vector3::new(1e-7, 1e-7, 1e-7)),
            motion: Pose2::default(),
            keyframe_id: 0,
            starts_keyframe: None,
            points: 500,
            correspondences: 450,
            iterations: 3,
            max_correspondence_m: 0.05,
            degenerate_directions: 0,
            residual_rms_m: 0.01,
            converged: true,
            held_out: false,
        }
    }

    /// A robot standing still by its wheels for 16 scans, the LiDAR's pose 20 mm along x from
    /// the twelfth on, and the camera seeing it still at every scan when `camera` gives its
    /// covariance: the filter and what it said to each scan.
    fn lidar_jumps_while_still(camera: Option<Matrix3<f64>>) -> (Fusion, Vec<Result<(), Rejection>>) {
        let mut f = started();
        let (mut k, mut results) = (0, Vec::new());
        for j in 0..16u64 {
            for _ in 0..5 {
                f.wheel(&step(k, 0.0)).expect("step");
                k += 1;
            }
            let stamp = Stamp(k * 20_000_000);
            if let Some(r) = &camera {
                f.ground_truth(stamp, &Pose2::default(), r).expect("the camera agrees with the wheels");
            }
            let x = if j < 11 { 0.0 } else { 0.02 };
            results.push(f.lidar(&scan(stamp, x)));
        }
        (f, results)
    }

    #[test]
    fn a_founding_scan_older_than_the_first_wheel_step_still_founds_the_anchor() {
        // The wheels' first step (120-180 ms) arrives before the scan that began at 100 ms and
        // ended at 200 ms: the filter's start at the initial pose moves back to the scan.
        let mut f = started();
        let first = OdometryStep { previous_stamp: Stamp(120_000_000), stamp: Stamp(180_000_000), ..step(0, 0.0) };
        f.wheel(&first).expect("first step");
        f.lidar(&scan(Stamp(100_000_000), 0.0)).expect("the founding scan is not too old");
        assert!(f.state().expect("state").anchored);
        assert_eq!(f.rejections().too_old, 0);
        // Once a measurement is in, the start stays: an older input is too old.
        f.lidar(&scan(Stamp(200_000_000), 0.0)).expect("a registered scan");
        assert_eq!(f.lidar(&scan(Stamp(50_000_000), 0.0)), Err(Rejection::TooOld));
    }

    #[test]
    fn a_robot_standing_at_its_start_pose_is_not_moved_by_the_first_registration() {
        // The wheels say it stands from 20 ms on; the scan registered at 100 ms against the map
        // the founding scan at 0 made says 2 mm along x (that map's own error). Only the 20 ms
        // before the wheels' first step are unobserved, and a robot at its start pose stands.
        let mut f = started();
        f.lidar(&scan(Stamp(0), 0.0)).expect("founding scan");
        let first = OdometryStep { previous_stamp: Stamp(20_000_000), stamp: Stamp(100_000_000), ..step(0, 0.0) };
        f.wheel(&first).expect("first step");
        f.lidar(&scan(Stamp(100_000_000), 0.002)).expect("first registration");
        let x = f.estimate().expect("estimate").pose.x;
        assert!(x.abs() < 0.8e-3, "moved {x} m");
    }

    #[test]
    fn after_a_run_of_refused_scans_the_pose_moves_onto_the_lidar_not_part_way() {
        // The robot is pushed 20 mm while its wheels say it stood still.
        let (f, results) = lidar_jumps_while_still(None);
        assert!(results[..11].iter().all(Result::is_ok), "{results:?}");
        assert_eq!(results[11..13], [Err(Rejection::Gated), Err(Rejection::Gated)]);
        assert_eq!(results[13..], [Ok(()), Ok(()), Ok(())], "the third refusal's scan is taken widened, then all");
        assert_eq!((f.accepted().lidar_widened, f.rejections().gated), (1, 2));
        // Inflating the scan's covariance instead would have moved the pose a fraction of the way
        // (the gain of a prior of 0.4 mm against a scan inflated past 5 mm), and the next scans
        // would have been refused again.
        let after = f.estimate_after_input(Stamp(14 * 5 * 20_000_000)).expect("estimate");
        assert!((after.pose.x - 0.02).abs() < 1e-3, "{:?}", after.pose);
    }

    #[test]
    fn with_the_camera_holding_the_pose_a_lidar_that_jumps_moves_its_anchor_not_the_pose() {
        // The LiDAR's frame jumps 20 mm (its map slipped) while the camera sees the robot still.
        let (f, results) = lidar_jumps_while_still(Some(Matrix3::from_diagonal(&Vector3::new(4e-6, 4e-6, 1e-5))));
        assert_eq!(results[11..13], [Err(Rejection::Gated), Err(Rejection::Gated)], "{results:?}");
        assert_eq!(results[13..], [Ok(()), Ok(()), Ok(())]);
        assert_eq!(f.accepted().lidar_widened, 1);
        let e = f.estimate().expect("estimate");
        assert!(e.pose.x.abs() < 2e-3, "the pose stays with the camera: {:?}", e.pose);
    }
}
