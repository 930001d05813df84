//! CARMEN laser logs: writing `ROBOTLASER1` lines (which carry the start angle, field of view
//! and resolution a 360° scan needs) and reading them back, with the classic 180° `FLASER`
//! lines of the public datasets.
//!
//! `ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy
//! remission_mode num_readings r1 … rn num_remissions [remissions] laser_x laser_y laser_theta
//! robot_x robot_y robot_theta tv rv forward_safety side_safety turn_axis timestamp hostname
//! logger_timestamp`
//!
//! `FLASER n r1 … rn x y theta odom_x odom_y odom_theta timestamp hostname logger_timestamp`
//! (readings from −90° to +90°, right to left).

use swarm_protocols::Pose2;

/// CARMEN's laser type for a simulated laser.
pub const SIMULATED_LASER_TYPE: u32 = 3;

/// One laser record of a CARMEN log.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserRecord {
    /// Bearing of the first reading, radians (counter-clockwise from the laser's x axis).
    pub start_angle_rad: f64,
    /// Angle between readings, radians.
    pub resolution_rad: f64,
    /// Field of view, radians.
    pub field_of_view_rad: f64,
    /// Largest range; readings at or beyond it mean no return.
    pub max_range_m: f64,
    /// Ranges in bearing order.
    pub ranges_m: Vec<f64>,
    /// The laser's pose in the log's frame (`FLASER`: the first pose triple).
    pub laser_pose: Pose2,
    /// The robot's pose in the log's frame (`FLASER`: the odometry triple).
    pub robot_pose: Pose2,
    /// Forward speed and turn rate (`ROBOTLASER1` only; zero otherwise).
    pub tv_m_s: f64,
    /// Turn rate, rad/s.
    pub rv_rad_s: f64,
    /// The record's timestamp, seconds.
    pub timestamp_s: f64,
}

impl LaserRecord {
    /// Bearing of reading `i`.
    pub fn bearing(&self, i: usize) -> f64 {
        self.start_angle_rad + i as f64 * self.resolution_rad
    }

    /// Whether reading `i` is a return.
    pub fn is_return(&self, i: usize) -> bool {
        self.ranges_m.get(i).is_some_and(|&r| r > 0.0 && r < self.max_range_m)
    }

    /// The `ROBOTLASER1` line for this record (no remissions), without a newline.
    pub fn to_robotlaser1(&self, accuracy_m: f64, hostname: &str) -> String {
        use std::fmt::Write;
        let mut line = format!(
            "ROBOTLASER1 {SIMULATED_LASER_TYPE} {:.6} {:.6} {:.9} {:.3} {:.3} 0 {}",
            self.start_angle_rad,
            self.field_of_view_rad,
            self.resolution_rad,
            self.max_range_m,
            accuracy_m,
            self.ranges_m.len()
        );
        line.reserve(self.ranges_m.len() * 8);
        for &r in &self.ranges_m {
            line.push(' ');
            push_fixed4(&mut line, r);
        }
        let (l, p) = (&self.laser_pose, &self.robot_pose);
        let _ = write!(
            line,
            " 0 {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} {:.6} 0 0 0 {:.6} {hostname} {:.6}",
            l.x, l.y, l.theta, p.x, p.y, p.theta, self.tv_m_s, self.rv_rad_s, self.timestamp_s, self.timestamp_s
        );
        line
    }
}

/// Appends `value` with four decimals, exactly as `format!("{value:.4}")` writes it.
///
/// The general formatter is the log writer's main cost. Scaled by 10⁴, a value whose fraction
/// is not within 10⁻⁶ of one half rounds the same whether the product is exact or rounded (its
/// rounding error is far smaller there), so the digits come from the integer; anything else
/// (a possible tie, a negative, a non-finite or a huge value) goes to the general formatter.
fn push_fixed4(line: &mut String, value: f64) {
    use std::fmt::Write;
    let scaled = value * 1e4;
    if value.is_sign_positive() && scaled < 1e9 && (scaled - scaled.floor() - 0.5).abs() > 1e-6 {
        let n = scaled.round() as u64;
        let _ = write!(line, "{}.{:04}", n / 10_000, n % 10_000);
    } else {
        let _ = write!(line, "{value:.4}");
    }
}

/// Why a log line could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CarmenError {
    /// The line ended early.
    #[error("line {line}: {kind} ends before its {field}")]
    Truncated {
        /// 1-based line number.
        line: usize,
        /// The record kind.
        kind: &'static str,
        /// The field it lacks.
        field: &'static str,
    },
    /// A field is not a finite number.
    #[error("line {line}: {kind} field {field} is not a finite number: {value:?}")]
    BadNumber {
        /// 1-based line number.
        line: usize,
        /// The record kind.
        kind: &'static str,
        /// The field.
        field: &'static str,
        /// What was there.
        value: String,
    },
    /// A count larger than any laser has.
    #[error("line {line}: {kind} claims {count} readings (at most {MAX_READINGS})")]
    TooMany {
        /// 1-based line number.
        line: usize,
        /// The record kind.
        kind: &'static str,
        /// The count.
        count: usize,
    },
}

/// Most readings a record may claim.
pub const MAX_READINGS: usize = 100_000;

struct Fields<'a> {
    words: std::str::SplitWhitespace<'a>,
    line: usize,
    kind: &'static str,
}

impl Fields<'_> {
    fn word(&mut self, field: &'static str) -> Result<&str, CarmenError> {
        self.words.next().ok_or(CarmenError::Truncated { line: self.line, kind: self.kind, field })
    }

    fn number(&mut self, field: &'static str) -> Result<f64, CarmenError> {
        let (line, kind) = (self.line, self.kind);
        let word = self.word(field)?;
        match word.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(CarmenError::BadNumber { line, kind, field, value: word.to_owned() }),
        }
    }

    fn count(&mut self, field: &'static str) -> Result<usize, CarmenError> {
        let value = self.number(field)?;
        if value < 0.0 || value.fract() != 0.0 {
            return Err(CarmenError::BadNumber { line: self.line, kind: self.kind, field, value: value.to_string() });
        }
        let count = value as usize;
        if count > MAX_READINGS {
            return Err(CarmenError::TooMany { line: self.line, kind: self.kind, count });
        }
        Ok(count)
    }

    fn pose(&mut self, field: &'static str) -> Result<Pose2, CarmenError> {
        Ok(Pose2::new(self.number(field)?, self.number(field)?, self.number(field)?))
    }

    fn ranges(&mut self, n: usize) -> Result<Vec<f64>, CarmenError> {
        (0..n).map(|_| self.number("ranges")).collect()
    }
}

/// Reads one log line: `Ok(Some)` for a laser record, `Ok(None)` for anything else (comments,
/// `PARAM`, `ODOM`, …), an error for a malformed laser record.
pub fn parse_line(text: &str, line: usize) -> Result<Option<LaserRecord>, CarmenError> {
    let mut words = text.split_whitespace();
    let kind: &'static str = match words.next() {
        Some("ROBOTLASER1") => "ROBOTLASER1",
        Some("FLASER") => "FLASER",
        _ => return Ok(None),
    };
    let mut f = Fields { words, line, kind };
    if kind == "FLASER" {
        let n = f.count("num_readings")?;
        let ranges_m = f.ranges(n)?;
        let laser_pose = f.pose("pose")?;
        let robot_pose = f.pose("odometry")?;
        let timestamp_s = f.number("timestamp")?;
        let resolution_rad = if n > 0 { std::f64::consts::PI / n as f64 } else { 0.0 };
        return Ok(Some(LaserRecord {
            start_angle_rad: -std::f64::consts::FRAC_PI_2,
            resolution_rad,
            field_of_view_rad: std::f64::consts::PI,
            // The datasets' lasers report "no return" near 81.9 m.
            max_range_m: 81.0,
            ranges_m,
            laser_pose,
            robot_pose,
            tv_m_s: 0.0,
            rv_rad_s: 0.0,
            timestamp_s,
        }));
    }
    let _laser_type = f.number("laser_type")?;
    let start_angle_rad = f.number("start_angle")?;
    let field_of_view_rad = f.number("field_of_view")?;
    let resolution_rad = f.number("angular_resolution")?;
    let max_range_m = f.number("maximum_range")?;
    let _accuracy = f.number("accuracy")?;
    let _remission_mode = f.number("remission_mode")?;
    let n = f.count("num_readings")?;
    let ranges_m = f.ranges(n)?;
    let remissions = f.count("num_remissions")?;
    for _ in 0..remissions {
        f.number("remissions")?;
    }
    let laser_pose = f.pose("laser_pose")?;
    let robot_pose = f.pose("robot_pose")?;
    let tv_m_s = f.number("laser_tv")?;
    let rv_rad_s = f.number("laser_rv")?;
    for field in ["forward_safety_dist", "side_safety_dist", "turn_axis"] {
        f.number(field)?;
    }
    let timestamp_s = f.number("timestamp")?;
    Ok(Some(LaserRecord {
        start_angle_rad,
        resolution_rad,
        field_of_view_rad,
        max_range_m,
        ranges_m,
        laser_pose,
        robot_pose,
        tv_m_s,
        rv_rad_s,
        timestamp_s,
    }))
}

/// Every laser record of a log's text, in order.
pub fn parse_log(text: &str) -> Result<Vec<LaserRecord>, CarmenError> {
    text.lines().enumerate().filter_map(|(i, l)| parse_line(l, i + 1).transpose()).collect()
}

/// One `ODOM x y theta tv rv accel timestamp hostname logger_timestamp` line: the robot's raw
/// wheel odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdomRecord {
    /// The odometry pose.
    pub pose: Pose2,
    /// The line's timestamp, seconds.
    pub timestamp_s: f64,
}

/// Reads one `ODOM` line: `Ok(None)` for any other kind of line.
pub fn parse_odom_line(text: &str, line: usize) -> Result<Option<OdomRecord>, CarmenError> {
    let mut words = text.split_whitespace();
    if words.next() != Some("ODOM") {
        return Ok(None);
    }
    let mut f = Fields { words, line, kind: "ODOM" };
    let pose = f.pose("pose")?;
    for field in ["tv", "rv", "accel"] {
        f.number(field)?;
    }
    let timestamp_s = f.number("timestamp")?;
    Ok(Some(OdomRecord { pose, timestamp_s }))
}

/// A laser or odometry line of a log.
#[derive(Debug, Clone, PartialEq)]
pub enum LogEntry {
    /// `FLASER` or `ROBOTLASER1`.
    Laser(LaserRecord),
    /// `ODOM`.
    Odom(OdomRecord),
}

/// The laser and odometry lines of a log's text, in file order (the order the logger saw them,
/// which is the order to trust where timestamps go backwards).
pub fn parse_entries(text: &str) -> Result<Vec<LogEntry>, CarmenError> {
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if let Some(laser) = parse_line(l, i + 1)? {
            out.push(LogEntry::Laser(laser));
        } else if let Some(odom) = parse_odom_line(l, i + 1)? {
            out.push(LogEntry::Odom(odom));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn four_decimals_match_the_general_formatter() {
        let mut edges = vec![
            0.0,
            -0.0,
            0.03125,
            0.00005,
            0.99995,
            1.00005,
            39.99995,
            40.0,
            12.3456,
            1e5 - 0.00005,
            99_999.999_95,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            -1.25,
            5e-324,
        ];
        // Exact ties at four decimals: odd multiples of 1/20000 that are dyadic.
        edges.extend((0..64).map(|k| f64::from(2 * k + 1) * 0.03125));
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut random = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            state
        };
        let mut values = edges;
        for _ in 0..200_000 {
            // Millimetre-quantised f32 ranges as the simulator makes them, uniform values to 10⁵
            // and arbitrary bit patterns below 2.
            let mm = (random() % 40_000) as f32 * 0.001;
            values.push(f64::from(mm));
            values.push((random() >> 11) as f64 * (1e5 / 9_007_199_254_740_992.0));
            values.push(f64::from_bits(random() >> 2));
        }
        for v in values {
            let mut fast = String::new();
            push_fixed4(&mut fast, v);
            assert_eq!(fast, format!("{v:.4}"), "{v:e}");
        }
    }

    fn record() -> LaserRecord {
        LaserRecord {
            start_angle_rad: -std::f64::consts::PI,
            resolution_rad: std::f64::consts::TAU / 4.0,
            field_of_view_rad: std::f64::consts::TAU,
            max_range_m: 40.0,
            ranges_m: vec![1.0, 2.5, 40.0, 0.25],
            laser_pose: Pose2::new(0.1, 0.2, 0.3),
            robot_pose: Pose2::new(0.05, 0.2, 0.3),
            tv_m_s: 0.1,
            rv_rad_s: -0.2,
            timestamp_s: 12.5,
        }
    }

    #[test]
    fn a_written_record_reads_back() {
        let line = record().to_robotlaser1(0.01, "swarm-sim");
        let back = parse_line(&line, 1).expect("valid").expect("a laser record");
        assert_eq!(back.ranges_m, record().ranges_m);
        assert_eq!(back.laser_pose, record().laser_pose);
        assert_eq!(back.timestamp_s, 12.5);
        assert!(!back.is_return(2) && back.is_return(3));
        assert!((back.bearing(2)).abs() < 1e-6);
    }

    #[test]
    fn an_flaser_line_of_the_datasets_reads() {
        let ranges = vec!["1.5"; 180].join(" ");
        let line = format!("FLASER 180 {ranges} 1.0 2.0 0.5 1.1 2.1 0.6 32.9068 pippo 32.9068");
        let r = parse_line(&line, 7).expect("valid").expect("laser");
        assert_eq!(r.ranges_m.len(), 180);
        assert_eq!(r.laser_pose, Pose2::new(1.0, 2.0, 0.5));
        assert_eq!(r.robot_pose, Pose2::new(1.1, 2.1, 0.6));
        assert!((r.bearing(90)).abs() < 1e-12);
    }

    #[test]
    fn malformed_records_say_where() {
        assert_eq!(
            parse_line("FLASER 3 1.0 2.0", 4),
            Err(CarmenError::Truncated { line: 4, kind: "FLASER", field: "ranges" })
        );
        assert!(matches!(parse_line("FLASER 2 1.0 nan", 5), Err(CarmenError::BadNumber { line: 5, .. })));
        assert!(matches!(parse_line("FLASER 1e9", 6), Err(CarmenError::TooMany { .. })));
        assert!(matches!(parse_line("FLASER -2", 6), Err(CarmenError::BadNumber { .. })));
        assert_eq!(parse_line("ODOM 0 0 0 0 0 0 0.1 pippo 0.1", 1), Ok(None));
        assert_eq!(parse_line("# comment", 1), Ok(None));
    }

    #[test]
    fn odom_lines_are_read_in_file_order_with_the_laser_lines() {
        let text =
            "PARAM x 1 nohost 0\nODOM 1 2 0.5 0 0 0 3.25 host 3.25\nFLASER 2 1.0 2.0 0 0 0 0 0 0 4.0 h 4.0\nODOM 0 0\n";
        let err = parse_entries(text).expect_err("a truncated ODOM line is an error");
        assert!(err.to_string().contains("line 4"), "{err}");
        let entries = parse_entries(&text.replace("ODOM 0 0\n", "")).expect("reads");
        assert_eq!(entries.len(), 2);
        assert_eq!(entries[0], LogEntry::Odom(OdomRecord { pose: Pose2::new(1.0, 2.0, 0.5), timestamp_s: 3.25 }));
        assert!(matches!(&entries[1], LogEntry::Laser(l) if l.ranges_m == vec![1.0, 2.0]));
    }
}
