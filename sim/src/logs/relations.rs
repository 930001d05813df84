//! Relative-motion ground truth in the format of Kümmerle et al. 2009 ("On measuring the
//! accuracy of SLAM algorithms"): one line per pair of scans, `t1 t2 x y z roll pitch yaw`, the
//! motion from the robot's pose at `t1` to its pose at `t2`, expressed in the frame at `t1`
//! (metres, radians). Planar runs have z, roll and pitch zero.

use swarm_protocols::Pose2;

/// The true motion between two times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relation {
    /// First time, seconds.
    pub t1_s: f64,
    /// Second time, seconds.
    pub t2_s: f64,
    /// `pose(t1)⁻¹ ∘ pose(t2)`.
    pub t1_from_t2: Pose2,
}

impl Relation {
    /// The line for this relation, without a newline.
    pub fn to_line(&self) -> String {
        let m = &self.t1_from_t2;
        format!("{:.6} {:.6} {:.9} {:.9} 0 0 0 {:.9}", self.t1_s, self.t2_s, m.x, m.y, m.theta)
    }
}

/// Why a relations line could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RelationsError {
    /// Not eight finite numbers.
    #[error("line {line}: expected `t1 t2 x y z roll pitch yaw` (8 finite numbers), got {text:?}")]
    Malformed {
        /// 1-based line number.
        line: usize,
        /// The line.
        text: String,
    },
}

/// Reads a relations file's text (blank lines and `#` comments skipped).
pub fn parse_relations(text: &str) -> Result<Vec<Relation>, RelationsError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let trimmed = line.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let malformed = || RelationsError::Malformed { line: i + 1, text: line.to_owned() };
        let values: Vec<f64> = trimmed
            .split_whitespace()
            .map(|w| w.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(malformed)?;
        if values.len() != 8 {
            return Err(malformed());
        }
        out.push(Relation {
            t1_s: values[0],
            t2_s: values[1],
            t1_from_t2: Pose2::new(values[2], values[3], values[7]),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_written_relation_reads_back() {
        let r = Relation { t1_s: 1.5, t2_s: 11.5, t1_from_t2: Pose2::new(0.25, -0.125, 0.5) };
        assert_eq!(parse_relations(&format!("# header\n{}\n\n", r.to_line())), Ok(vec![r]));
    }

    #[test]
    fn malformed_lines_are_named() {
        assert!(matches!(parse_relations("1 2 3"), Err(RelationsError::Malformed { line: 1, .. })));
        assert!(matches!(parse_relations("1 2 3 4 5 6 7 x"), Err(RelationsError::Malformed { .. })));
        assert!(matches!(parse_relations("\n1 2 3 4 5 6 7 inf"), Err(RelationsError::Malformed { line: 2, .. })));
    }
}
