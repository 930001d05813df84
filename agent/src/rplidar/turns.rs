//! Measurements grouped into revolutions: each turn becomes one scan in REP-103 with a time
//! per point, stamped from when its bytes arrived, the link's latency taken off. A turn ends at
//! the next start flag, or, when the capsule that carried the flag was lost, once its bearings
//! have swept a whole revolution (two turns merged into one would be stamped as one).

use swarm_protocols::{MessageCounter, RobotId, Scan, ScanPoint, ScanPoints, Stamp};

use swarm_robot::rplidar::{rep103_angle_rad, Measurement};

/// How arrival times become measurement times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TurnConfig {
    /// Arrival of a capsule's bytes minus the end of its measurement, nanoseconds (USB and
    /// driver latency; calibrate on the robot).
    pub latency_ns: u64,
    /// The turn period assumed before one is measured, nanoseconds (600 rpm: 100 ms).
    pub nominal_period_ns: u64,
    /// Fewer points than this make no scan (a turn cut short by a gap).
    pub min_points: usize,
    /// Samples per capsule (40 dense, 32 express): a capsule's samples come out one capsule
    /// late, which the stamps take off.
    pub capsule_samples: usize,
}

impl Default for TurnConfig {
    fn default() -> Self {
        Self { latency_ns: 2_000_000, nominal_period_ns: 100_000_000, min_points: 100, capsule_samples: 40 }
    }
}

/// One revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Turn {
    /// When its first point was measured.
    pub stamp: Stamp,
    /// The points in measurement order, REP-103, offsets from `stamp`.
    pub points: Vec<ScanPoint>,
    /// The period the times were spread over, nanoseconds.
    pub period_ns: u64,
}

impl Turn {
    /// The turn as robot `robot`'s next scan message: returns outside
    /// `[range_min_m, range_max_m]` become "no return" (range 0).
    pub fn into_scan(self, robot: RobotId, counter: &mut MessageCounter, range_min_m: f64, range_max_m: f64) -> Scan {
        let mut points = self.points;
        for p in &mut points {
            let r = f64::from(p.range_m);
            if !(r >= range_min_m && r <= range_max_m) {
                p.range_m = 0.0;
            }
        }
        Scan {
            robot_id: robot,
            incarnation: counter.incarnation(),
            message_id: counter.next_id(),
            stamp: self.stamp,
            range_min_m,
            range_max_m,
            points: ScanPoints(points),
        }
    }
}

/// What the assembler threw away.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct TurnStats {
    /// Turns made into scans.
    pub turns: u64,
    /// Turns with fewer than `min_points` points.
    pub short_turns: u64,
    /// Points before the first start flag (a turn joined midway).
    pub leading_points: u64,
    /// Turns begun without a start flag, after a whole revolution (the flag's capsule was lost).
    pub unflagged_starts: u64,
}

/// Bearings a turn sweeps, degrees (less a rounding margin): the next measurement begins a turn.
const FULL_TURN_DEG: f64 = 360.0 - 1e-6;

/// The bearing's change from `from_deg` to `to_deg`, degrees in [−180, 180): the device turns
/// clockwise, and the compensated angles of express capsules may step back a little.
fn bearing_step_deg(from_deg: f64, to_deg: f64) -> f64 {
    (to_deg - from_deg + 180.0).rem_euclid(360.0) - 180.0
}

/// Groups measurements into turns.
#[derive(Debug)]
pub struct TurnAssembler {
    config: TurnConfig,
    current: Vec<Measurement>,
    /// Arrival of the current turn's first measurement.
    started_at: Option<u64>,
    /// Bearings swept since the current turn's first measurement, degrees.
    swept_deg: f64,
    /// The last measurement's bearing, degrees.
    last_angle_deg: Option<f64>,
    period_ns: f64,
    stats: TurnStats,
}

impl TurnAssembler {
    /// An assembler that has seen nothing.
    pub fn new(config: TurnConfig) -> Self {
        Self {
            period_ns: config.nominal_period_ns as f64,
            config,
            current: Vec::new(),
            started_at: None,
            swept_deg: 0.0,
            last_angle_deg: None,
            stats: TurnStats::default(),
        }
    }

    /// What was thrown away so far.
    pub fn stats(&self) -> TurnStats {
        self.stats
    }

    /// The turn period measured so far, nanoseconds.
    pub fn period_ns(&self) -> f64 {
        self.period_ns
    }

    /// Takes the measurements completed by bytes that arrived at `arrival_ns`; returns the turns
    /// they close.
    pub fn push(&mut self, measurements: &[Measurement], arrival_ns: u64) -> Vec<Turn> {
        let mut out = Vec::new();
        for m in measurements {
            let step = self.last_angle_deg.map_or(0.0, |last| bearing_step_deg(last, m.angle_deg));
            self.last_angle_deg = Some(m.angle_deg);
            self.swept_deg += step;
            let unflagged = !m.start && self.started_at.is_some() && self.swept_deg >= FULL_TURN_DEG;
            if unflagged {
                self.stats.unflagged_starts += 1;
            }
            if m.start || unflagged {
                self.swept_deg = 0.0;
                if let Some(turn) = self.close() {
                    out.push(turn);
                }
                if let Some(previous) = self.started_at {
                    let measured = arrival_ns.saturating_sub(previous) as f64;
                    // A turn missed in between, or bursts of the link: keep the estimate.
                    if measured > 0.5 * self.period_ns && measured < 1.5 * self.period_ns {
                        self.period_ns += 0.2 * (measured - self.period_ns);
                    }
                }
                self.started_at = Some(arrival_ns);
            }
            if self.started_at.is_none() {
                self.stats.leading_points += 1;
                continue;
            }
            self.current.push(*m);
        }
        out
    }

    /// The current turn as a scan (it ended).
    fn close(&mut self) -> Option<Turn> {
        let started_at = self.started_at?;
        let measurements = std::mem::take(&mut self.current);
        let n = measurements.len();
        if n < self.config.min_points {
            self.stats.short_turns += 1;
            return None;
        }
        // A capsule's measurements arrive once the next capsule has: its first point was
        // measured two capsule times before the bytes that released it arrived.
        let capsule_ns = self.period_ns * self.config.capsule_samples as f64 / n as f64;
        let measured_at = started_at.saturating_sub(self.config.latency_ns + (2.0 * capsule_ns) as u64);
        let step = self.period_ns / n as f64;
        let points = measurements
            .iter()
            .enumerate()
            .map(|(i, m)| ScanPoint {
                angle_rad: rep103_angle_rad(m.angle_deg) as f32,
                range_m: (m.distance_mm / 1000.0) as f32,
                offset_ns: (step * i as f64) as u32,
                intensity: m.quality,
            })
            .collect();
        self.stats.turns += 1;
        Some(Turn { stamp: Stamp(measured_at), points, period_ns: self.period_ns as u64 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turn(n: usize, start_deg: f64) -> Vec<Measurement> {
        (0..n)
            .map(|i| Measurement {
                angle_deg: (start_deg + 360.0 * i as f64 / n as f64) % 360.0,
                distance_mm: 1000.0 + i as f64,
                quality: 0,
                start: i == 0,
            })
            .collect()
    }

    #[test]
    fn turns_are_cut_at_start_flags_with_times_and_rep103_angles() {
        let config =
            TurnConfig { latency_ns: 1_000_000, nominal_period_ns: 100_000_000, min_points: 10, capsule_samples: 40 };
        let mut a = TurnAssembler::new(config);
        // Half a turn before the first start flag: dropped.
        let half: Vec<Measurement> = turn(400, 180.0).into_iter().map(|m| Measurement { start: false, ..m }).collect();
        assert!(a.push(&half, 50_000_000).is_empty());
        assert_eq!(a.stats().leading_points, 400);
        assert!(a.push(&turn(800, 0.0), 100_000_000).is_empty(), "a turn closes at the next start");
        let out = a.push(&turn(800, 0.0), 200_000_000);
        assert_eq!(out.len(), 1);
        let t = &out[0];
        assert_eq!(t.points.len(), 800);
        // Two capsule times (2 × 40/800 of 100 ms) and the latency before the arrival.
        assert_eq!(t.stamp, Stamp(100_000_000 - 1_000_000 - 10_000_000));
        assert_eq!(t.points[0].offset_ns, 0);
        assert!((t.points[799].offset_ns as f64 - 100e6 * 799.0 / 800.0).abs() < 1e3);
        // Device 90° clockwise is REP-103 −90°.
        assert!((t.points[200].angle_rad + std::f32::consts::FRAC_PI_2).abs() < 1e-5);
        assert!((t.points[3].range_m - 1.003).abs() < 1e-6);
        // A short turn is no scan.
        assert!(a.push(&turn(5, 0.0), 300_000_000).len() == 1);
        assert!(a.push(&turn(5, 0.0), 400_000_000).is_empty());
        assert_eq!(a.stats().short_turns, 1);
    }

    #[test]
    fn a_turn_whose_start_flag_was_lost_ends_after_a_whole_revolution() {
        let mut a = TurnAssembler::new(TurnConfig { min_points: 10, ..TurnConfig::default() });
        assert!(a.push(&turn(800, 0.0), 0).is_empty());
        // The next turn's first capsule, which carries the start flag, is lost.
        let unflagged: Vec<Measurement> = turn(800, 0.0).into_iter().skip(40).collect();
        let out = a.push(&unflagged, 100_000_000);
        assert_eq!(out.iter().map(|t| t.points.len()).collect::<Vec<_>>(), vec![800]);
        // Compensated angles that step back a little, as express capsules' do, end no turn.
        let jittered: Vec<Measurement> = turn(800, 0.0)
            .into_iter()
            .enumerate()
            .map(|(i, m)| Measurement { angle_deg: (m.angle_deg - 0.2 * (i % 2) as f64).rem_euclid(360.0), ..m })
            .collect();
        let out = a.push(&jittered, 200_000_000);
        assert_eq!(out.iter().map(|t| t.points.len()).collect::<Vec<_>>(), vec![760]);
        let out = a.push(&turn(800, 0.0), 300_000_000);
        assert_eq!(out.iter().map(|t| t.points.len()).collect::<Vec<_>>(), vec![800]);
        assert_eq!(a.stats().unflagged_starts, 1);
    }

    #[test]
    fn the_period_follows_the_motor() {
        let mut a = TurnAssembler::new(TurnConfig { min_points: 1, ..TurnConfig::default() });
        for k in 0..40u64 {
            a.push(&turn(100, 0.0), k * 110_000_000);
        }
        assert!((a.period_ns() - 110e6).abs() < 1e5, "{}", a.period_ns());
    }

    #[test]
    fn a_turn_becomes_a_scan_with_returns_out_of_range_dropped() {
        let point = |r: f32| ScanPoint { angle_rad: 0.0, range_m: r, offset_ns: 0, intensity: 0 };
        let turn = Turn { stamp: Stamp(9), points: vec![point(0.01), point(1.0), point(50.0)], period_ns: 1 };
        let mut counter = MessageCounter::new(4);
        let scan = turn.into_scan(RobotId(2), &mut counter, 0.05, 40.0);
        let ranges: Vec<f32> = scan.points.0.iter().map(|p| p.range_m).collect();
        assert_eq!(ranges, vec![0.0, 1.0, 0.0]);
        assert_eq!((scan.robot_id, scan.incarnation, scan.stamp), (RobotId(2), 4, Stamp(9)));
    }
}
