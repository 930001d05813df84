//! The AX-12W in wheel mode as a wheel encoder. Its present position (0..=1023 over 0..300°) is
//! absolute within a turn but says nothing valid in the 300–360° blind zone, where the servo
//! reports unreliable values. A constant-acceleration Kalman filter (angle, speed,
//! acceleration) unwraps the readings into an accumulated angle, gates out readings that
//! disagree with the prediction, bridges the blind zone on the speed (the present-speed
//! register's while it reads, which stays valid in the zone) with a variance that grows while it
//! does, and re-acquires from readings that agree with each other and with the speed register
//! if it ever loses track.

use swarm_protocols::{Stamp, WheelReading};

use crate::ax12w::{
    position_angle_rad, word_value, AX12_POSITION_MAX, AX12_SPEED_WORD_MAX, MAGNITUDE_MASK, RANGE_DEG, SPEED_UNIT_RAD_S,
};
use crate::se2::wrap_angle;

/// Tuning of the unwrapper.
#[derive(Debug, Clone, PartialEq)]
pub struct Ax12Config {
    /// Standard deviation of a valid position reading, radians (quantisation is 0.29°).
    pub position_sigma_rad: f64,
    /// Readings within this of 0° or 300° are not trusted (the edges of the blind zone).
    pub edge_guard_rad: f64,
    /// How fast the wheel's acceleration may change, as the standard deviation of its jerk in
    /// rad/s³ (the process noise of the constant-acceleration filter, which lets it dead-reckon
    /// across the blind zone while the wheel speeds up or slows down).
    pub jerk_sigma_rad_s3: f64,
    /// Present-speed unit in rad/s per register unit.
    pub speed_unit_rad_s: f64,
    /// Standard deviation of the present-speed register, rad/s.
    pub speed_sigma_rad_s: f64,
    /// Speed readings at or above this magnitude are saturated and ignored.
    pub speed_saturation_raw: u16,
    /// Use the present-speed register at all.
    pub use_present_speed: bool,
    /// Innovation gate in standard deviations.
    pub gate_sigmas: f64,
    /// The gate is never narrower than this, radians.
    pub min_gate_rad: f64,
    /// Nor wider than this: a reading further from the prediction is never taken on its own.
    pub max_gate_rad: f64,
    /// Near or leaving the blind zone, a reading is taken only once this many consecutive
    /// in-gate readings agree, when the wheel moves less than `fast_step_rad` per reading
    /// (a slow wheel spends many readings in the zone: more garbage to guard against)…
    pub confirm_near_zone_slow: usize,
    /// …and this many when it moves more (few readings fall in the zone, and waiting costs
    /// dead reckoning while the wheel may be accelerating).
    pub confirm_near_zone_fast: usize,
    /// The step per reading above which a wheel counts as fast, radians.
    pub fast_step_rad: f64,
    /// Re-acquire after this many consecutive valid-window readings that fit a constant speed.
    pub reacquire_after: usize,
    /// Fastest plausible wheel speed, rad/s: readings implying more are not a wheel turning.
    pub max_speed_rad_s: f64,
    /// Largest plausible wheel acceleration, rad/s², allowed for when re-acquiring.
    pub max_accel_rad_s2: f64,
    /// Dead reckoning keeps the estimated acceleration this long, then holds the speed: speed
    /// changes are brief, and an acceleration error grows with the square of time.
    pub accel_horizon_s: f64,
    /// A bridge that lasts this long beyond the time the blind zone takes to cross means the
    /// track is lost: re-acquisition then takes consistent readings however far they are from
    /// the prediction, seconds.
    pub lost_after_s: f64,
    /// Readings far from the prediction re-acquire the track on the speed register's word
    /// only if they span at least this much turning, radians.
    pub vouch_span_rad: f64,
}

/// Where the blind zone starts (the end of the valid range, 300°), radians.
const ZONE_START_RAD: f64 = RANGE_DEG * (std::f64::consts::PI / 180.0);

/// Rejected readings kept for re-acquisition (enough to span `vouch_span_rad` at high rates).
const REJECTED_KEPT: usize = 16;

impl Default for Ax12Config {
    fn default() -> Self {
        Self {
            position_sigma_rad: 0.3f64.to_radians(),
            edge_guard_rad: 3.0f64.to_radians(),
            jerk_sigma_rad_s3: 100.0,
            speed_unit_rad_s: SPEED_UNIT_RAD_S,
            speed_sigma_rad_s: 0.1,
            speed_saturation_raw: 1000,
            use_present_speed: true,
            gate_sigmas: 4.0,
            min_gate_rad: 6.0f64.to_radians(),
            max_gate_rad: 12.0f64.to_radians(),
            confirm_near_zone_slow: 3,
            confirm_near_zone_fast: 2,
            fast_step_rad: 5.0f64.to_radians(),
            reacquire_after: 4,
            max_speed_rad_s: 5.0 * std::f64::consts::TAU,
            max_accel_rad_s2: 60.0,
            accel_horizon_s: 0.15,
            lost_after_s: 1.0,
            vouch_span_rad: 30f64.to_radians(),
        }
    }
}

/// The wheel's state after a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelAngle {
    /// Accumulated angle since the first valid reading's turn, radians, counter-clockwise
    /// positive (the servo's own sense).
    pub angle_rad: f64,
    /// Angular speed, rad/s.
    pub speed_rad_s: f64,
    /// Variance of the angle, rad².
    pub angle_variance_rad2: f64,
    /// Variance of the speed, (rad/s)².
    pub speed_variance: f64,
    /// True while the angle rests on the speed estimate (blind zone or rejected readings).
    pub bridging: bool,
}

/// What the unwrapper did with a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReadingOutcome {
    /// No valid reading yet; nothing to report.
    Waiting,
    /// The first valid reading started the track.
    Started(WheelAngle),
    /// The reading was used.
    Accepted(WheelAngle),
    /// The reading was not trusted (blind zone, edge, or inconsistent); the angle is bridged.
    Bridged(WheelAngle),
    /// Rejected readings agreed with each other: the track was restarted from them.
    Reacquired(WheelAngle),
    /// The reading is older than the previous one, or out of the register's range: ignored.
    Ignored,
}

/// Counters of what happened to readings, for logs and health reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Ax12Counters {
    /// Readings used.
    pub accepted: u64,
    /// Readings bridged over (blind zone, edges, gated out).
    pub bridged: u64,
    /// Times the track was re-acquired.
    pub reacquired: u64,
    /// Readings ignored (out of order, out of range).
    pub ignored: u64,
}

#[derive(Debug, Clone, Copy)]
struct Track {
    angle: f64,
    speed: f64,
    accel: f64,
    p: [[f64; 3]; 3],
    /// How long the current bridge has lasted.
    bridged_s: f64,
    stamp: Stamp,
    bridging: bool,
    /// While bridging: the unwrapped angle where the blind zone ends in the direction of travel;
    /// the wheel cannot be past it without a valid reading saying so.
    zone_limit: Option<f64>,
    /// The last trusted state before the current bridge: stamp, angle, speed.
    bridge_start: (Stamp, f64, f64),
}

/// What the present-speed register said with a reading.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Register {
    /// A speed, rad/s.
    Speed(f64),
    /// Saturated: at least this fast, in this direction, rad/s.
    AtLeast(f64),
    /// Not used, or out of range.
    Silent,
}

/// A valid-window reading the filter did not take, kept for re-acquisition.
#[derive(Debug, Clone, Copy)]
struct Rejected {
    stamp: Stamp,
    angle: f64,
    register: Register,
}

/// Turns AX-12W readings into an accumulated wheel angle. One per wheel.
#[derive(Debug, Clone)]
pub struct Ax12Unwrapper {
    config: Ax12Config,
    track: Option<Track>,
    /// Recent valid-window readings not taken (for re-acquisition), with the present-speed
    /// register's reading when it has one.
    rejected: Vec<Rejected>,
    /// While bridging or near the zone: in-gate readings waiting for confirmation, each with
    /// whether the wheel may still have been inside the zone when it was taken.
    pending: Vec<(Stamp, f64, bool)>,
    /// The readings that started the track, each with its stamp and its angle in the track's
    /// unwrapped sense (the last one is where the track began).
    start_run: Vec<(Stamp, f64)>,
    counters: Ax12Counters,
}

impl Ax12Unwrapper {
    /// An unwrapper with this tuning.
    pub fn new(config: Ax12Config) -> Self {
        Self {
            config,
            track: None,
            rejected: Vec::new(),
            pending: Vec::new(),
            start_run: Vec::new(),
            counters: Ax12Counters::default(),
        }
    }

    /// The wheel's angle at the reading stamped `stamp`, when that reading was one of those that
    /// started the track: the track starts only once several readings agree, and the angles
    /// before it are known as well as the one it starts from. Its variance is the track's
    /// present one plus twice a reading's, so that an increment from it to the track carries
    /// the variance of two independent readings.
    pub fn angle_at_start(&self, stamp: Stamp) -> Option<WheelAngle> {
        let track = self.track?;
        let &(_, angle) = self.start_run.iter().find(|(at, _)| *at == stamp)?;
        let mut report = track.report();
        report.angle_rad = angle;
        report.angle_variance_rad2 += 2.0 * self.config.position_sigma_rad.powi(2);
        report.bridging = false;
        Some(report)
    }

    /// What happened to the readings so far.
    pub fn counters(&self) -> Ax12Counters {
        self.counters
    }

    /// The current state, if tracking.
    pub fn state(&self) -> Option<WheelAngle> {
        self.track.map(|t| t.report())
    }

    fn in_valid_window(&self, angle: f64) -> bool {
        angle >= self.config.edge_guard_rad && angle <= ZONE_START_RAD - self.config.edge_guard_rad
    }

    /// What the present-speed register says: a speed, a saturated lower bound, or nothing.
    fn register(&self, raw: u16) -> Register {
        if !self.config.use_present_speed || raw > AX12_SPEED_WORD_MAX {
            return Register::Silent;
        }
        if raw & MAGNITUDE_MASK < self.config.speed_saturation_raw {
            return Register::Speed(f64::from(word_value(raw)) * self.config.speed_unit_rad_s);
        }
        let floor = f64::from(self.config.speed_saturation_raw) * self.config.speed_unit_rad_s;
        Register::AtLeast(if word_value(raw) < 0 { -floor } else { floor })
    }

    /// Keeps a valid-window reading the filter did not take, at most `keep` of them.
    fn remember(&mut self, rejected: Rejected, keep: usize) {
        self.rejected.push(rejected);
        if self.rejected.len() > keep {
            self.rejected.remove(0);
        }
    }

    /// No track yet: start one once consecutive readings agree with each other and with the
    /// speed register (a wheel that starts in the blind zone reads garbage).
    fn start(&mut self, reading: &WheelReading, measured: f64, register: Register) -> ReadingOutcome {
        if !self.in_valid_window(measured) {
            self.rejected.clear();
            return ReadingOutcome::Waiting;
        }
        if self.rejected.last().is_some_and(|r| r.stamp >= reading.stamp) {
            self.counters.ignored += 1;
            return ReadingOutcome::Ignored;
        }
        let needed = self.config.reacquire_after.max(3);
        self.remember(Rejected { stamp: reading.stamp, angle: measured, register }, needed);
        let fitted = match self.rejected.len() >= needed {
            true => self.steps_fit(&self.rejected, None),
            false => None,
        };
        let Some(steps) = fitted else {
            return ReadingOutcome::Waiting;
        };
        // The run's angles, unwrapped back from this reading's by the fitted steps.
        let mut angle = measured;
        self.start_run = vec![(reading.stamp, angle)];
        for (r, &(_, step)) in self.rejected.iter().rev().skip(1).zip(steps.iter().rev()) {
            angle -= step;
            self.start_run.push((r.stamp, angle));
        }
        self.start_run.reverse();
        self.rejected.clear();
        let (speed, speed_variance) = match (register, steps.last()) {
            (Register::Speed(speed), _) => (speed, self.config.speed_sigma_rad_s.powi(2)),
            (_, Some(&(dt, step))) => (step / dt, (2.0 * self.config.position_sigma_rad / dt).powi(2)),
            _ => (0.0, 100.0),
        };
        let track = Track::fresh(
            measured,
            speed,
            self.config.position_sigma_rad.powi(2),
            speed_variance,
            self.config.max_accel_rad_s2,
            reading.stamp,
        );
        self.track = Some(track);
        self.counters.accepted += 1;
        ReadingOutcome::Started(track.report())
    }

    /// The wheel's speed as the present-speed register gives it in `reading`, rad/s: valid in
    /// the blind zone too, `None` when the register is not used, out of range or saturated.
    pub fn register_speed_rad_s(&self, reading: &WheelReading) -> Option<f64> {
        match self.register(reading.speed_raw) {
            Register::Speed(v) => Some(v),
            Register::AtLeast(_) | Register::Silent => None,
        }
    }

    /// The standard deviation of the present-speed register, rad/s.
    pub fn register_sigma_rad_s(&self) -> f64 {
        self.config.speed_sigma_rad_s
    }

    /// Takes one reading.
    pub fn step(&mut self, reading: &WheelReading) -> ReadingOutcome {
        if reading.position_raw > AX12_POSITION_MAX || reading.speed_raw > AX12_SPEED_WORD_MAX {
            self.counters.ignored += 1;
            return ReadingOutcome::Ignored;
        }
        let measured = position_angle_rad(reading.position_raw);
        let valid_window = self.in_valid_window(measured);
        let register = self.register(reading.speed_raw);
        let Some(mut track) = self.track else {
            return self.start(reading, measured, register);
        };
        if reading.stamp <= track.stamp {
            self.counters.ignored += 1;
            return ReadingOutcome::Ignored;
        }
        let dt = reading.stamp.seconds_since(track.stamp);
        let before = track;
        if track.bridging {
            track.bridged_s += dt;
            // Dead-reckon on the acceleration only while it is clearly there (a wheel speeding
            // up or slowing down) and only briefly; noise in it would grow with time squared.
            let significant = track.accel.abs() > 3.0 * track.p[2][2].sqrt();
            if track.bridged_s > self.config.accel_horizon_s || !significant {
                track.accel = 0.0;
            }
        }
        track.predict(dt, self.config.jerk_sigma_rad_s3, self.config.max_accel_rad_s2);
        track.stamp = reading.stamp;

        let predicted_wrapped = track.angle.rem_euclid(std::f64::consts::TAU);
        let innovation = wrap_angle(measured - predicted_wrapped);
        let gate = (self.config.gate_sigmas * (track.p[0][0] + self.config.position_sigma_rad.powi(2)).sqrt())
            .clamp(self.config.min_gate_rad, self.config.max_gate_rad);
        // A prediction well inside the blind zone means any reading now is garbage (or the
        // prediction is wrong, which re-acquisition mends): take none.
        let zone_margin = self.config.edge_guard_rad + 3.0 * track.p[0][0].sqrt();
        let deep_in_zone =
            predicted_wrapped > ZONE_START_RAD + zone_margin && predicted_wrapped < std::f64::consts::TAU - zone_margin;
        let in_gate = valid_window && innovation.abs() <= gate && !deep_in_zone;

        // Near the blind zone (or bridging it) a reading may be garbage that happens to fall
        // near the prediction; there, take readings only when the next ones agree.
        // (Whether *this* reading may be garbage depends on where the wheel may be now: the
        // prediction and its uncertainty.)
        let margin = zone_margin + self.config.min_gate_rad;
        let near_zone = predicted_wrapped > ZONE_START_RAD - margin || predicted_wrapped < margin;
        if in_gate && (track.bridging || near_zone) {
            // A reading where the wheel may still be inside the zone is one garbage could make.
            let maybe_in_zone = predicted_wrapped > ZONE_START_RAD - zone_margin || predicted_wrapped < zone_margin;
            self.pending.push((reading.stamp, measured, maybe_in_zone));
            let risky = self.pending.iter().any(|&(_, _, maybe)| maybe);
            let needed = if track.speed.abs() * dt > self.config.fast_step_rad && !risky {
                self.config.confirm_near_zone_fast
            } else {
                self.config.confirm_near_zone_slow
            };
            if self.pending.len() >= needed && self.pending_agrees(&track) {
                self.pending.clear();
                return self.accept(track, innovation, register);
            }
        } else if in_gate {
            return self.accept(track, innovation, register);
        } else {
            self.pending.clear();
        }

        // Not taken: bridge on the prediction, never past the end of the blind zone.
        if !track.bridging {
            track.bridging = true;
            track.zone_limit = zone_limit(before.angle, before.speed);
            track.bridge_start = (before.stamp, before.angle, before.speed);
        }
        // The present-speed register stays valid where the position is not: it keeps the speed,
        // and so the dead reckoning, honest across the zone. Saturated, it still says the wheel
        // turns at least that fast.
        match register {
            Register::Speed(speed) => track.update(speed - track.speed, 1, self.config.speed_sigma_rad_s.powi(2)),
            Register::AtLeast(floor) if track.speed * floor.signum() < floor.abs() => {
                track.update(floor - track.speed, 1, self.config.speed_sigma_rad_s.powi(2));
            }
            Register::AtLeast(_) | Register::Silent => {}
        }
        // (Not while in-gate readings past the zone's end await confirmation: they say the
        // wheel has probably left it; nor while the speed register speaks, so that a wheel
        // that stops in the zone is predicted to stop and a fast one to go on.)
        let register_speaks = register != Register::Silent;
        if let (Some(limit), true, false) = (track.zone_limit, self.pending.is_empty(), register_speaks) {
            let past = if track.speed >= 0.0 { track.angle > limit } else { track.angle < limit };
            if past {
                // Hold at the zone's end; keep the speed, which says where the wheel will
                // reappear once it leaves the zone.
                track.angle = limit;
                track.p[0][0] = track.p[0][0].max(self.config.min_gate_rad.powi(2));
            }
        }
        self.counters.bridged += 1;
        if valid_window {
            let keep = self.config.reacquire_after.max(REJECTED_KEPT);
            self.remember(Rejected { stamp: reading.stamp, angle: measured, register }, keep);
            if let Some(restarted) = self.try_reacquire(&track) {
                self.rejected.clear();
                self.pending.clear();
                self.start_run.clear();
                self.counters.reacquired += 1;
                self.track = Some(restarted);
                return ReadingOutcome::Reacquired(restarted.report());
            }
        } else {
            self.rejected.clear();
        }
        self.track = Some(track);
        ReadingOutcome::Bridged(track.report())
    }

    fn accept(&mut self, mut track: Track, innovation: f64, register: Register) -> ReadingOutcome {
        track.update(innovation, 0, self.config.position_sigma_rad.powi(2));
        if let Register::Speed(speed) = register {
            let speed_innovation = speed - track.speed;
            track.update(speed_innovation, 1, self.config.speed_sigma_rad_s.powi(2));
        }
        track.bridging = false;
        track.bridged_s = 0.0;
        track.zone_limit = None;
        self.rejected.clear();
        self.counters.accepted += 1;
        self.track = Some(track);
        ReadingOutcome::Accepted(track.report())
    }

    /// Whether the pending readings step like a wheel at the track's speed would.
    fn pending_agrees(&self, track: &Track) -> bool {
        let speed = track.speed;
        let speed_sigma = track.p[1][1].sqrt();
        // Two readings' noise, the quantisation, and what the speed may change over a step.
        let tolerance = 4.0 * std::f64::consts::SQRT_2 * self.config.position_sigma_rad + 0.5f64.to_radians();
        self.pending.windows(2).all(|w| {
            let dt = w[1].0.seconds_since(w[0].0);
            let step = wrap_angle(w[1].1 - w[0].1);
            let allowance = tolerance
                + (4.0 * speed_sigma).min(0.1 * speed.abs()) * dt
                + 0.5 * self.config.max_accel_rad_s2 * dt * dt;
            dt > 0.0 && (step - speed * dt).abs() <= allowance
        })
    }

    /// Rejected valid-window readings that fit a constant speed are the truth the filter lost:
    /// restart from the last one, on the turn nearest the prediction.
    fn try_reacquire(&self, track: &Track) -> Option<Track> {
        let n = self.rejected.len();
        // A fast wheel spends few readings in the zone (little garbage to fool us) and strays
        // quickly: try three readings that step the way the filter thought it was going (judged
        // by the filter's speed: garbage readings jump far, so their steps say nothing)…
        if n >= 3 {
            let interval = self.rejected[n - 1].stamp.seconds_since(self.rejected[n - 2].stamp);
            if track.speed.abs() * interval > self.config.fast_step_rad {
                if let Some(found) = self.fit(track, &self.rejected[n - 3..], Some(track.speed)) {
                    return Some(found);
                }
            }
        }
        // …and otherwise the configured number of readings that fit any plausible speed (the
        // filter's own speed may be what went wrong).
        let needed = self.config.reacquire_after.max(3);
        if n < needed {
            return None;
        }
        if let Some(found) = self.fit(track, &self.rejected[n - needed..], None) {
            return Some(found);
        }
        // Far from the prediction, a window must span enough turning that garbage is unlikely
        // to fake it: the shortest recent one that does.
        let from = (0..=n - needed).rev().find(|&from| {
            self.rejected[from..].windows(2).map(|w| wrap_angle(w[1].angle - w[0].angle).abs()).sum::<f64>()
                >= self.config.vouch_span_rad
        })?;
        if from == n - needed {
            return None; // already tried
        }
        self.fit(track, &self.rejected[from..], None)
    }

    /// How far consecutive steps of a constant-speed wheel may differ, from position noise.
    fn step_tolerance(&self) -> f64 {
        4.0 * self.config.position_sigma_rad + 1.0f64.to_radians()
    }

    /// The steps between `window`'s readings, if they fit a constant, plausible speed (close to
    /// `expected_speed` when given) that agrees with the speed register.
    fn steps_fit(&self, window: &[Rejected], expected_speed: Option<f64>) -> Option<Vec<(f64, f64)>> {
        let steps: Vec<(f64, f64)> = window
            .windows(2)
            .map(|w| (w[1].stamp.seconds_since(w[0].stamp), wrap_angle(w[1].angle - w[0].angle)))
            .collect();
        if steps.iter().any(|&(dt, step)| dt <= 0.0 || (step / dt).abs() > self.config.max_speed_rad_s) {
            return None;
        }
        // The present-speed register keeps reading while the position is garbage: readings
        // that fit a constant speed by chance (a slow wheel spends many readings in the blind
        // zone) rarely fit the speed the servo reports too.
        // Judged over the whole window: a single step's speed is mostly quantisation noise when
        // readings come fast.
        let span_s: f64 = steps.iter().map(|&(dt, _)| dt).sum();
        let mean_speed = steps.iter().map(|&(_, step)| step).sum::<f64>() / span_s.max(1e-9);
        // Compared with the register's mean over the same readings, so that acceleration within
        // the window cancels out; what is left is the two noises.
        let registers: Vec<f64> =
            window.iter().filter_map(|r| if let Register::Speed(v) = r.register { Some(v) } else { None }).collect();
        let position_noise = 4.0 * std::f64::consts::SQRT_2 * self.config.position_sigma_rad / span_s.max(1e-9);
        let speed_ok = if registers.len() == window.len() {
            let register_mean = registers.iter().sum::<f64>() / registers.len() as f64;
            let allowance = 4.0 * self.config.speed_sigma_rad_s / (registers.len() as f64).sqrt() + position_noise;
            (mean_speed - register_mean).abs() <= allowance
        } else {
            window.iter().all(|r| match r.register {
                Register::Speed(v) => {
                    (mean_speed - v).abs()
                        <= 4.0 * self.config.speed_sigma_rad_s + position_noise + self.config.max_accel_rad_s2 * span_s
                }
                Register::AtLeast(floor) => mean_speed * floor.signum() >= 0.9 * floor.abs(),
                Register::Silent => true,
            })
        };
        if !speed_ok {
            return None;
        }
        if let Some(speed) = expected_speed {
            if !steps.iter().all(|&(dt, step)| (0.5..=1.5).contains(&(step / (speed * dt)))) {
                return None;
            }
        }
        let tolerance = self.step_tolerance();
        let consistent = steps.windows(2).all(|pair| {
            let ((dt0, step0), (dt1, step1)) = (pair[0], pair[1]);
            let accel_allowance = self.config.max_accel_rad_s2 * dt1 * 0.5 * (dt0 + dt1);
            (step1 - step0 * dt1 / dt0).abs() <= tolerance + accel_allowance
        });
        consistent.then_some(steps)
    }

    /// A restarted track from `window` if its readings fit a constant, plausible speed (close to
    /// `expected_speed` when given): on the turn nearest the current prediction, or, far from
    /// it, on the turn a plausible average speed since the bridge began points to.
    fn fit(&self, track: &Track, window: &[Rejected], expected_speed: Option<f64>) -> Option<Track> {
        let steps = self.steps_fit(window, expected_speed)?;
        let tolerance = self.step_tolerance();
        let last = window.last()?;
        let &(dt, step) = steps.last()?;
        let fitted_speed = step / dt;
        let predicted_wrapped = track.angle.rem_euclid(std::f64::consts::TAU);
        let innovation = wrap_angle(last.angle - predicted_wrapped);
        let gate = (self.config.gate_sigmas * (track.p[0][0] + self.config.position_sigma_rad.powi(2)).sqrt())
            .max(self.config.max_gate_rad);
        let angle = if innovation.abs() <= gate {
            // Close to the prediction: on its turn.
            track.angle + innovation
        } else {
            // Far from the prediction, readings are more likely garbage that happens to line up
            // than a lost track: where the speed register reads, it keeps the prediction honest.
            // Unless the register saturated, so that the prediction may have lagged a wheel
            // that sped up in the zone, and it vouched for every reading's speed; or the bridge
            // has lasted longer than crossing the blind zone can explain.
            let turned: f64 = steps.iter().map(|&(_, step)| step.abs()).sum();
            let vouched = expected_speed.is_none()
                && turned >= self.config.vouch_span_rad
                && window.iter().all(|r| r.register != Register::Silent)
                && window.iter().any(|r| matches!(r.register, Register::AtLeast(_)));
            let zone_width = std::f64::consts::TAU - ZONE_START_RAD + 2.0 * self.config.edge_guard_rad;
            let crossing_s = (zone_width / track.speed.abs().max(1e-3)).min(self.config.lost_after_s);
            if !vouched && track.bridged_s < crossing_s + self.config.lost_after_s {
                return None;
            }
            // The prediction is wrong, so its turn says little: take the turn on which the
            // wheel's average speed since the last trusted reading lies between its speed then
            // and the fitted speed now.
            let (since, from_angle, from_speed) = track.bridge_start;
            let elapsed = last.stamp.seconds_since(since);
            let base = track.angle + innovation;
            let (low, high) = (from_speed.min(fitted_speed), from_speed.max(fitted_speed));
            let mismatch = |k: f64| {
                let average = (base + k * std::f64::consts::TAU - from_angle) / elapsed.max(1e-6);
                (low - average).max(average - high).max(0.0)
            };
            let turns = (-8..=8).map(f64::from);
            let best = turns.min_by(|&a, &b| mismatch(a).total_cmp(&mismatch(b))).unwrap_or(0.0);
            // If no turn gives a plausible average speed, the readings are not the wheel.
            if mismatch(best) > 0.25 * low.abs().max(high.abs()) + 1.0 {
                return None;
            }
            base + best * std::f64::consts::TAU
        };
        Some(Track::fresh(
            angle,
            fitted_speed,
            self.config.position_sigma_rad.powi(2) * 4.0,
            (2.0 * tolerance / dt).powi(2),
            self.config.max_accel_rad_s2,
            last.stamp,
        ))
    }
}

/// The unwrapped angle at which the blind zone ends, travelling from `angle` at `speed`, if
/// `angle` is inside the zone (or about to enter it).
fn zone_limit(angle: f64, speed: f64) -> Option<f64> {
    let wrapped = angle.rem_euclid(std::f64::consts::TAU);
    let zone_start = ZONE_START_RAD;
    let turn_start = angle - wrapped;
    if speed >= 0.0 {
        // Forward: the zone is [300°, 360°) of this turn, or ahead if we are just before it.
        if wrapped >= zone_start - 0.5 {
            Some(turn_start + std::f64::consts::TAU)
        } else {
            None
        }
    } else if wrapped >= zone_start || wrapped <= 0.5 {
        // Backward: the zone ends at 300° of the turn we are in (or the previous one).
        let base = if wrapped <= 0.5 { turn_start - std::f64::consts::TAU } else { turn_start };
        Some(base + zone_start)
    } else {
        None
    }
}

impl Track {
    /// A track at `angle` and `speed` with these variances, not bridging, at `stamp`.
    fn fresh(angle: f64, speed: f64, angle_variance: f64, speed_variance: f64, max_accel: f64, stamp: Stamp) -> Self {
        Track {
            angle,
            speed,
            accel: 0.0,
            bridged_s: 0.0,
            p: [[angle_variance, 0.0, 0.0], [0.0, speed_variance, 0.0], [0.0, 0.0, (max_accel / 3.0).powi(2)]],
            stamp,
            bridging: false,
            zone_limit: None,
            bridge_start: (stamp, angle, speed),
        }
    }

    /// Constant-acceleration prediction over `dt` with white-jerk process noise; the
    /// acceleration is kept within what a wheel can do.
    fn predict(&mut self, dt: f64, jerk_sigma: f64, max_accel: f64) {
        self.angle += self.speed * dt + 0.5 * self.accel * dt * dt;
        self.speed += self.accel * dt;
        self.accel = self.accel.clamp(-max_accel, max_accel);
        let f = [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]];
        let q = jerk_sigma * jerk_sigma;
        let (d2, d3, d4, d5) = (dt * dt, dt.powi(3), dt.powi(4), dt.powi(5));
        let noise = [
            [q * d5 / 20.0, q * d4 / 8.0, q * d3 / 6.0],
            [q * d4 / 8.0, q * d3 / 3.0, q * d2 / 2.0],
            [q * d3 / 6.0, q * d2 / 2.0, q * dt],
        ];
        let mut fp = [[0.0; 3]; 3];
        for (i, row) in fp.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = (0..3).map(|k| f[i][k] * self.p[k][j]).sum();
            }
        }
        for i in 0..3 {
            for j in 0..3 {
                self.p[i][j] = (0..3).map(|k| fp[i][k] * f[j][k]).sum::<f64>() + noise[i][j];
            }
        }
    }

    /// Scalar update of state component `index` (0 angle, 1 speed) with `innovation` and
    /// measurement variance.
    fn update(&mut self, innovation: f64, index: usize, variance: f64) {
        let s = self.p[index][index] + variance;
        let k = [self.p[0][index] / s, self.p[1][index] / s, self.p[2][index] / s];
        self.angle += k[0] * innovation;
        self.speed += k[1] * innovation;
        self.accel += k[2] * innovation;
        let p = self.p;
        for (i, row) in self.p.iter_mut().enumerate() {
            for (j, cell) in row.iter_mut().enumerate() {
                *cell = p[i][j] - k[i] * p[index][j];
            }
        }
        for i in 0..3 {
            for j in (i + 1)..3 {
                let mean = 0.5 * (self.p[i][j] + self.p[j][i]);
                self.p[i][j] = mean;
                self.p[j][i] = mean;
            }
        }
    }

    fn report(&self) -> WheelAngle {
        WheelAngle {
            angle_rad: self.angle,
            speed_rad_s: self.speed,
            angle_variance_rad2: self.p[0][0],
            speed_variance: self.p[1][1],
            bridging: self.bridging,
        }
    }
}
