//! When the filter may start again from the overhead camera. It may after a run of fixes the
//! filter refused, if all of them:
//!
//! - come from one source (one camera id and one incarnation), not a contested one;
//! - agree with each other: the same offset from the filter's estimate, within a tolerance;
//! - were not contradicted by another source whose fixes the filter accepted meanwhile.
//!
//! What breaks a rule is an alarm: two sources at once (from `source_watch`), or conflicting
//! sources. A steady offset (the run agreed with itself) is an alarm too, raised when the filter
//! re-founds on it: a forged camera shifted by a constant looks exactly like this, and so does
//! a filter that lost its place. Sans-IO.

use nalgebra::Vector3;
use swarm_protocols::wrap_angle;

/// One fix's source: camera id and incarnation.
pub type FixSource = (u32, u64);

/// The guard's tolerances.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixGuardConfig {
    /// Fixes refused in a row, agreeing with each other, before the filter starts again.
    pub refound_after: u32,
    /// How far one fix's offset may be from the run's first, metres.
    pub agree_m: f64,
    /// And in heading, radians.
    pub agree_rad: f64,
}

impl Default for FixGuardConfig {
    fn default() -> Self {
        // The camera's fixes scatter by about a millimetre (docs/ACCURACY.md); a filter's
        // estimate moves less than a centimetre between fixes. Twice that leaves room for a
        // robot in motion and stays well under the offsets that matter.
        FixGuardConfig { refound_after: 15, agree_m: 0.02, agree_rad: 0.035 }
    }
}

/// What to do after a refused fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Keep the filter; the run goes on (or started again).
    Wait,
    /// Start again from this fix: the run agreed with itself, from one source.
    Refound {
        /// The run's mean offset, fix minus estimate: x, y in metres, heading in radians.
        offset: [f64; 3],
    },
    /// Another source agreed with the filter during the run: the run's source is the liar.
    Conflict {
        /// The run's source.
        refused: FixSource,
        /// The source the filter accepted.
        accepted: FixSource,
    },
}

/// The run of refused fixes.
#[derive(Debug, Clone)]
pub struct FixGuard {
    config: FixGuardConfig,
    source: Option<FixSource>,
    offsets: Vec<Vector3<f64>>,
    /// A source whose fix the filter accepted while the run lasted.
    accepted_other: Option<FixSource>,
}

impl FixGuard {
    /// A guard with `config`.
    pub fn new(config: FixGuardConfig) -> Self {
        FixGuard { config, source: None, offsets: Vec::new(), accepted_other: None }
    }

    /// The filter accepted a fix from `source`. Returns a conflict the first time another
    /// camera agrees with the filter during a run (the alarm, once per run).
    pub fn accepted(&mut self, source: FixSource) -> Option<Decision> {
        match self.source {
            // Another camera agrees with the filter while this run's disagrees.
            Some(run) if run.0 != source.0 && !self.offsets.is_empty() => {
                let first = self.accepted_other.is_none();
                self.accepted_other = Some(source);
                first.then_some(Decision::Conflict { refused: run, accepted: source })
            }
            // The run's own camera agrees again (or restarted and agrees): the run is over.
            _ => {
                self.clear();
                None
            }
        }
    }

    /// The filter refused a fix from `source` whose offset from the estimate at its time is
    /// `offset` (x, y, heading). `contested`: its source is contested (never re-found on it).
    pub fn refused(&mut self, source: FixSource, offset: [f64; 3], contested: bool) -> Decision {
        let offset = Vector3::from(offset);
        if contested {
            self.clear();
            return Decision::Wait;
        }
        if self.source != Some(source) {
            self.clear();
            self.source = Some(source);
        }
        if let Some(first) = self.offsets.first() {
            let apart = (offset.x - first.x).hypot(offset.y - first.y);
            if apart > self.config.agree_m || wrap_angle(offset.z - first.z).abs() > self.config.agree_rad {
                // This one disagrees with the run: a new run starts from it.
                self.offsets.clear();
                self.accepted_other = None;
            }
        }
        self.offsets.push(offset);
        if let Some(accepted) = self.accepted_other {
            return Decision::Conflict { refused: source, accepted };
        }
        if self.config.refound_after == 0 || (self.offsets.len() as u32) < self.config.refound_after {
            return Decision::Wait;
        }
        let n = self.offsets.len() as f64;
        let mean = self.offsets.iter().fold(Vector3::zeros(), |sum, o| sum + o) / n;
        self.clear();
        Decision::Refound { offset: [mean.x, mean.y, mean.z] }
    }

    fn clear(&mut self) {
        self.source = None;
        self.offsets.clear();
        self.accepted_other = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAMERA: FixSource = (0, 7);
    const FORGER: FixSource = (0, 9);

    fn guard() -> FixGuard {
        FixGuard::new(FixGuardConfig { refound_after: 5, ..FixGuardConfig::default() })
    }

    #[test]
    fn a_steady_offset_from_one_source_refounds_after_the_run() {
        let mut g = guard();
        for i in 0..4 {
            assert_eq!(g.refused(CAMERA, [0.2 + 0.001 * f64::from(i), -0.1, 0.01], false), Decision::Wait);
        }
        let Decision::Refound { offset } = g.refused(CAMERA, [0.2, -0.1, 0.01], false) else { panic!("a re-found") };
        assert!((offset[0] - 0.2012).abs() < 1e-9 && (offset[1] + 0.1).abs() < 1e-12, "{offset:?}");
        // The run starts over after it.
        assert_eq!(g.refused(CAMERA, [0.2, -0.1, 0.0], false), Decision::Wait);
    }

    #[test]
    fn fixes_that_scatter_never_refound() {
        let mut g = guard();
        for i in 0..50 {
            let x = if i % 2 == 0 { 0.1 } else { -0.1 };
            assert_eq!(g.refused(CAMERA, [x, 0.0, 0.0], false), Decision::Wait, "fix {i}");
        }
    }

    #[test]
    fn a_contested_source_never_refounds() {
        let mut g = guard();
        for _ in 0..50 {
            assert_eq!(g.refused(FORGER, [0.1, 0.0, 0.0], true), Decision::Wait);
        }
    }

    #[test]
    fn another_camera_the_filter_agrees_with_turns_the_run_into_one_conflict() {
        let mut g = guard();
        let other_camera: FixSource = (1, 3);
        assert_eq!(g.refused(other_camera, [0.1, 0.0, 0.0], false), Decision::Wait);
        assert_eq!(g.accepted(CAMERA), Some(Decision::Conflict { refused: other_camera, accepted: CAMERA }));
        for _ in 0..20 {
            assert_eq!(
                g.refused(other_camera, [0.1, 0.0, 0.0], false),
                Decision::Conflict { refused: other_camera, accepted: CAMERA }
            );
            assert_eq!(g.accepted(CAMERA), None, "one alarm per run");
        }
        // A camera that restarted and agrees again ends its own run, with no alarm.
        let mut g = guard();
        assert_eq!(g.refused(CAMERA, [0.1, 0.0, 0.0], false), Decision::Wait);
        assert_eq!(g.accepted(FORGER), None);
        for _ in 0..4 {
            assert_eq!(g.refused(CAMERA, [0.1, 0.0, 0.0], false), Decision::Wait);
        }
        // The same source accepted again ends the run.
        let mut g = guard();
        assert_eq!(g.refused(CAMERA, [0.1, 0.0, 0.0], false), Decision::Wait);
        assert_eq!(g.accepted(CAMERA), None);
        for _ in 0..4 {
            assert_eq!(g.refused(CAMERA, [0.1, 0.0, 0.0], false), Decision::Wait);
        }
    }

    #[test]
    fn a_run_that_mixes_sources_starts_again() {
        let mut g = guard();
        for i in 0..20 {
            let source = if i % 2 == 0 { CAMERA } else { FORGER };
            assert_eq!(g.refused(source, [0.1, 0.0, 0.0], false), Decision::Wait);
        }
    }
}
