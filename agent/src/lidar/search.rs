//! Correlative heading search: when the motion prior's heading is far off (a fast turn, wheels
//! that slipped), ICP starting from it stops in the wrong place, because points a few metres
//! away are then farther from their wall than any correspondence distance. The headings around
//! the guess are scored by how many scan points find a map point near them, and the best few
//! are returned as starts for ICP.

use swarm_protocols::Pose2;

use crate::lidar::voxel::VoxelMap;
use swarm_robot::se2::wrap_angle;

/// The extent and fineness of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingSearch {
    /// Headings up to this far either side of the guess are tried, radians.
    pub span_rad: f64,
    /// Apart by this, radians.
    pub step_rad: f64,
    /// A point scores when a map point lies this near, metres.
    pub reach_m: f64,
    /// Starts returned, best first.
    pub starts: usize,
}

/// The headings around `guess` (position kept) that the most `source` points (base frame) find a
/// map point within `reach_m` of, best first, each with its score; candidates closer than three
/// steps to a better one are left out, so the starts are distinct.
pub fn best_headings(
    source: &[[f64; 2]],
    map: &VoxelMap,
    guess: &Pose2,
    search: &HeadingSearch,
) -> Vec<(Pose2, usize)> {
    if !(search.step_rad > 0.0 && search.span_rad >= 0.0) || source.is_empty() {
        return Vec::new();
    }
    let steps = (search.span_rad / search.step_rad).floor() as i64;
    let mut scored: Vec<(i64, usize)> = (-steps..=steps)
        .map(|k| {
            let theta = guess.theta + k as f64 * search.step_rad;
            let (s, c) = theta.sin_cos();
            let hits = source
                .iter()
                .filter(|p| {
                    let w = [guess.x + c * p[0] - s * p[1], guess.y + s * p[0] + c * p[1]];
                    map.nearest(w, search.reach_m).is_some()
                })
                .count();
            (k, hits)
        })
        .collect();
    // Most hits first; of equals, the one nearer the guess.
    scored.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.abs().cmp(&b.0.abs())));
    let mut chosen: Vec<(i64, usize)> = Vec::new();
    for (k, hits) in scored {
        if chosen.len() >= search.starts {
            break;
        }
        if chosen.iter().all(|(c, _)| (c - k).abs() >= 3) {
            chosen.push((k, hits));
        }
    }
    chosen
        .into_iter()
        .map(|(k, hits)| (Pose2::new(guess.x, guess.y, wrap_angle(guess.theta + k as f64 * search.step_rad)), hits))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lidar::voxel::MapPoint;

    /// An L of walls with a post, seen from the origin.
    fn walls() -> Vec<[f64; 2]> {
        let mut points = Vec::new();
        for i in 0..=200 {
            let f = i as f64 / 200.0;
            points.push([4.0, -3.0 + 6.0 * f]);
            points.push([-2.0 + 6.0 * f, 3.0]);
        }
        points.extend((0..20).map(|i| [1.0 + 0.01 * i as f64, -1.5]));
        points
    }

    #[test]
    fn a_guess_twenty_degrees_off_finds_the_true_heading_first() {
        let mut map = VoxelMap::new(0.1, 20);
        map.add(walls().into_iter().map(|xy| MapPoint { xy, normal: None }));
        // The robot turned 20 degrees; the scan is the walls seen from there.
        let turn = 20f64.to_radians();
        let (s, c) = (-turn).sin_cos();
        let source: Vec<[f64; 2]> = walls().iter().map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]]).collect();
        let search =
            HeadingSearch { span_rad: 30f64.to_radians(), step_rad: 1f64.to_radians(), reach_m: 0.1, starts: 3 };
        let found = best_headings(&source, &map, &Pose2::default(), &search);
        assert_eq!(found.len(), 3);
        // Every point finds a wall within the reach a degree either side of the truth (a degree
        // moves a point 4 m away by 7 cm): the best is one of those, the others score less.
        assert!((found[0].0.theta - turn).abs() < 1.1f64.to_radians(), "{found:?}");
        assert_eq!(found[0].1, source.len(), "{found:?}");
        assert!(found[1].1 < found[0].1, "{found:?}");
        // Distinct starts: at least three steps apart.
        assert!(found.windows(2).all(|w| (w[0].0.theta - w[1].0.theta).abs() >= 2.9f64.to_radians()));
    }

    #[test]
    fn no_span_or_no_points_gives_the_guess_or_nothing() {
        let mut map = VoxelMap::new(0.1, 20);
        map.add(walls().into_iter().map(|xy| MapPoint { xy, normal: None }));
        let search = HeadingSearch { span_rad: 0.0, step_rad: 0.01, reach_m: 0.1, starts: 3 };
        let found = best_headings(&walls(), &map, &Pose2::new(0.0, 0.0, 0.5), &search);
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].0.theta, 0.5);
        assert!(best_headings(&[], &map, &Pose2::default(), &search).is_empty());
        let bad = HeadingSearch { step_rad: 0.0, ..search };
        assert!(best_headings(&walls(), &map, &Pose2::default(), &bad).is_empty());
    }
}
