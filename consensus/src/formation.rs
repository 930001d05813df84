//! The formation around the object: N slots evenly spaced on a circle at a standoff from it
//! (an equilateral triangle for three), each robot facing the object, and the assignment of
//! robots to slots that minimises the total travel (the Hungarian method: optimal for any N).

/// A slot: where a robot stands and the heading it holds (towards the object).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Heading, radians.
    pub theta: f64,
}

/// `n` slots around `object` with the robots' centres `ring_radius_m` from its centre, the
/// first at angle `phase`.
pub fn slots(object: [f64; 2], ring_radius_m: f64, n: usize, phase: f64) -> Vec<Slot> {
    (0..n)
        .map(|k| {
            let angle = phase + std::f64::consts::TAU * k as f64 / n as f64;
            let (s, c) = angle.sin_cos();
            let theta = swarm_protocols::wrap_angle(angle + std::f64::consts::PI);
            Slot { x: object[0] + ring_radius_m * c, y: object[1] + ring_radius_m * s, theta }
        })
        .collect()
}

/// The assignment minimising the summed cost: `cost[i][j]` for robot `i` in slot `j` (square,
/// finite). Returns the slot of each robot. O(n³) Hungarian method with row and column
/// potentials.
pub fn assign(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    if n == 0 {
        return Vec::new();
    }
    // 1-based arrays as in the classic formulation; column 0 is the virtual start.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; n + 1];
    let mut owner = vec![0usize; n + 1]; // owner[j]: the row matched to column j
    let mut way = vec![0usize; n + 1];
    for row in 1..=n {
        owner[0] = row;
        let mut column = 0usize;
        let mut min_to = vec![f64::INFINITY; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[column] = true;
            let current_row = owner[column];
            let mut delta = f64::INFINITY;
            let mut next = 0usize;
            for j in 1..=n {
                if used[j] {
                    continue;
                }
                let reduced = cost[current_row - 1][j - 1] - u[current_row] - v[j];
                if reduced < min_to[j] {
                    min_to[j] = reduced;
                    way[j] = column;
                }
                if min_to[j] < delta {
                    delta = min_to[j];
                    next = j;
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[owner[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_to[j] -= delta;
                }
            }
            column = next;
            if owner[column] == 0 {
                break;
            }
        }
        // Augment along the alternating path.
        loop {
            let previous = way[column];
            owner[column] = owner[previous];
            column = previous;
            if column == 0 {
                break;
            }
        }
    }
    let mut slot_of = vec![0usize; n];
    for j in 1..=n {
        if owner[j] > 0 {
            slot_of[owner[j] - 1] = j - 1;
        }
    }
    slot_of
}

/// The summed cost of an assignment.
pub fn total_cost(cost: &[Vec<f64>], slot_of: &[usize]) -> f64 {
    slot_of.iter().enumerate().map(|(i, &j)| cost[i][j]).sum()
}

/// The best assignment by trying every permutation (for checking; n ≤ 8 is 40,320 tries).
pub fn assign_brute_force(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    let mut perm: Vec<usize> = (0..n).collect();
    let mut best = perm.clone();
    let mut best_cost = total_cost(cost, &perm);
    // Heap's algorithm.
    let mut c = vec![0usize; n];
    let mut i = 0;
    while i < n {
        if c[i] < i {
            if i % 2 == 0 {
                perm.swap(0, i);
            } else {
                perm.swap(c[i], i);
            }
            let total = total_cost(cost, &perm);
            if total < best_cost {
                best_cost = total;
                best = perm.clone();
            }
            c[i] += 1;
            i = 0;
        } else {
            c[i] = 0;
            i += 1;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_slots_make_an_equilateral_triangle_facing_the_object() {
        let s = slots([0.45, 0.2], 0.3, 3, 0.0);
        let d = |a: &Slot, b: &Slot| (a.x - b.x).hypot(a.y - b.y);
        let side = 0.3 * 3f64.sqrt();
        assert!(
            (d(&s[0], &s[1]) - side).abs() < 1e-12
                && (d(&s[1], &s[2]) - side).abs() < 1e-12
                && (d(&s[2], &s[0]) - side).abs() < 1e-12
        );
        for slot in &s {
            let towards = (0.2 - slot.y).atan2(0.45 - slot.x);
            assert!((towards - slot.theta).sin().abs() < 1e-12 && (towards - slot.theta).cos() > 0.0);
        }
    }

    #[test]
    fn the_hungarian_method_matches_brute_force() {
        // A seeded linear congruential stream: random costs, n from 1 to 8.
        let mut state = 12345u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for trial in 0..300 {
            let n = 1 + trial % 8;
            let cost: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| (next() * 10.0).floor() / 2.0).collect()).collect();
            let fast = assign(&cost);
            let mut seen = fast.clone();
            seen.sort_unstable();
            assert_eq!(seen, (0..n).collect::<Vec<_>>(), "a permutation");
            let slow = assign_brute_force(&cost);
            assert!((total_cost(&cost, &fast) - total_cost(&cost, &slow)).abs() < 1e-9, "trial {trial}: {cost:?}");
        }
    }
}

/// A planned formation: the slots, which robot takes which, and the timed paths.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationPlan {
    /// The slots.
    pub slots: Vec<Slot>,
    /// The slot of each robot (by the robots' order).
    pub slot_of: Vec<usize>,
    /// Each robot's timed path (by the robots' order).
    pub paths: Vec<crate::paths::TimedPath>,
    /// The travel matrix the assignment minimised: length of the shortest grid way of robot i
    /// to slot j (8-connected, before the line-of-sight shortening), metres.
    pub travel_m: Vec<Vec<f64>>,
}

/// What the formation needs to know.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationConfig {
    /// Gap between the object's surface and a robot's, metres.
    pub standoff_m: f64,
    /// Robot radius, metres.
    pub robot_radius_m: f64,
    /// Rotations of the ring tried over one slot spacing.
    pub phases: usize,
}

impl Default for FormationConfig {
    fn default() -> Self {
        FormationConfig { standoff_m: 0.05, robot_radius_m: 0.1, phases: 24 }
    }
}

/// Plans the formation of the robots at `starts` around the object: for each rotation of the
/// ring, the assignment of least total travel (lengths of the shortest ways through the arena's
/// grid, one flood per robot); the rotation of
/// least travel whose paths can be timed collision-free wins. The object is an obstacle.
pub fn plan(
    map: &crate::paths::ArenaMap,
    object: [f64; 2],
    object_radius_m: f64,
    starts: &[[f64; 2]],
    config: &FormationConfig,
    planner: &crate::paths::PlannerConfig,
) -> Result<FormationPlan, crate::paths::PlanError> {
    use crate::paths::{plan_formation_in, FreeGrid, Obstacle, PlanError};
    let n = starts.len();
    let mut map = map.clone();
    map.obstacles.push(Obstacle::Circle { centre: object, radius_m: object_radius_m });
    let r = config.robot_radius_m;
    let ring = object_radius_m + config.standoff_m + r;
    // One grid for every robot-to-slot path of every rotation.
    let grid = FreeGrid::new(&map, r, &[], planner);
    // One flood per robot prices its way to every slot of every rotation.
    let floods: Vec<_> = starts.iter().map(|s| grid.costs_from(*s)).collect();
    // (total travel, slots, assignment, travel matrix) per feasible ring rotation.
    type Candidate = (f64, Vec<Slot>, Vec<usize>, Vec<Vec<f64>>);
    let mut candidates: Vec<Candidate> = Vec::new();
    for k in 0..config.phases.max(1) {
        let phase = std::f64::consts::TAU / n.max(1) as f64 * k as f64 / config.phases.max(1) as f64;
        let candidate = slots(object, ring, n, phase);
        if candidate.iter().any(|s| map.clearance([s.x, s.y]) < r + planner.margin_m) {
            continue;
        }
        let mut travel = vec![vec![f64::INFINITY; n]; n];
        for (i, flood) in floods.iter().enumerate() {
            for (j, slot) in candidate.iter().enumerate() {
                travel[i][j] = flood.to([slot.x, slot.y]);
            }
        }
        // Unreachable pairs get a cost that no reachable assignment can beat.
        let finite_max = travel.iter().flatten().filter(|c| c.is_finite()).fold(0.0f64, |a, &c| a.max(c));
        let bounded: Vec<Vec<f64>> = travel
            .iter()
            .map(|row| row.iter().map(|&c| if c.is_finite() { c } else { 1e3 + n as f64 * finite_max }).collect())
            .collect();
        let slot_of = assign(&bounded);
        let total = total_cost(&bounded, &slot_of);
        if slot_of.iter().enumerate().all(|(i, &j)| travel[i][j].is_finite()) {
            candidates.push((total, candidate, slot_of, bounded));
        }
    }
    // The least travel first; a ring rotation whose paths cannot be scheduled (a slot where
    // another robot still waits) gives way to the next.
    candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut last_error = PlanError::NoPath(0);
    for (_, slots, slot_of, travel_m) in candidates {
        let goals: Vec<[f64; 2]> = slot_of.iter().map(|&j| [slots[j].x, slots[j].y]).collect();
        match plan_formation_in(&grid, starts, &goals) {
            Ok(paths) => return Ok(FormationPlan { slots, slot_of, paths, travel_m }),
            Err(e) => last_error = e,
        }
    }
    Err(last_error)
}
