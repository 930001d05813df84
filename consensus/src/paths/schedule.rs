//! The departure schedule of a formation: one geometric path per robot, then a departure time
//! for each so that no two discs come closer than the separation on the way.

use super::grid::FreeGrid;
use super::{ArenaMap, Obstacle, PlanError, PlannerConfig, TimedPath};

/// Paths for every robot from its start to its goal, each departing when its whole way is clear
/// of the robots planned before it (which wait at their starts until they leave and stay at
/// their goals once there). Robots with the longest paths go first.
pub fn plan_formation(
    map: &ArenaMap,
    radius: f64,
    starts: &[[f64; 2]],
    goals: &[[f64; 2]],
    config: &PlannerConfig,
) -> Result<Vec<TimedPath>, PlanError> {
    plan_formation_in(&FreeGrid::new(map, radius, &[], config), starts, goals)
}

/// [`plan_formation`] on a grid already made for the arena and the robots' radius.
pub fn plan_formation_in(
    grid: &FreeGrid,
    starts: &[[f64; 2]],
    goals: &[[f64; 2]],
) -> Result<Vec<TimedPath>, PlanError> {
    let (map, radius, config) = (grid.map, grid.radius, grid.config);
    if starts.len() != goals.len() {
        return Err(PlanError::Mismatch { starts: starts.len(), goals: goals.len() });
    }
    for (robot, (s, g)) in starts.iter().zip(goals).enumerate() {
        for (which, p) in [("start", s), ("goal", g)] {
            let clearance = map.clearance(*p);
            if clearance < radius {
                return Err(PlanError::Blocked { robot, which, x: p[0], y: p[1], clearance, radius });
            }
        }
    }
    let n = starts.len();
    // Other robots as discs grown by the separation, so that a path clear of them keeps the
    // distance the schedule demands.
    let disc = |p: [f64; 2]| Obstacle::Circle { centre: p, radius_m: radius + config.separation_m };
    // Geometric paths: around the other robots' starts and goals.
    let mut geometric = Vec::with_capacity(n);
    for i in 0..n {
        let others: Vec<Obstacle> =
            (0..n).filter(|&j| j != i).flat_map(|j| [disc(starts[j]), disc(goals[j])]).collect();
        let path = grid
            .with_discs(&others)
            .path(starts[i], goals[i])
            .or_else(|| grid.path(starts[i], goals[i]))
            .ok_or(PlanError::NoPath(i))?;
        geometric.push(path);
    }
    let mut order: Vec<usize> = (0..n).collect();
    let length = |p: &Vec<[f64; 2]>| p.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum::<f64>();
    order.sort_by(|&a, &b| length(&geometric[b]).total_cmp(&length(&geometric[a])));
    // Longest first; if that order deadlocks (a goal where a later robot still waits), the
    // other rotations of it.
    let mut last_error = PlanError::NoSchedule(order.first().copied().unwrap_or(0));
    for rotation in 0..n.max(1) {
        let mut rotated = order.clone();
        rotated.rotate_left(rotation);
        match schedule(&geometric, starts, &rotated, radius, config) {
            Ok(paths) => return Ok(paths),
            Err(e) => last_error = e,
        }
    }
    Err(last_error)
}

/// Departure times for the geometric paths, robots taken in `order`.
fn schedule(
    geometric: &[Vec<[f64; 2]>],
    starts: &[[f64; 2]],
    order: &[usize],
    radius: f64,
    config: &PlannerConfig,
) -> Result<Vec<TimedPath>, PlanError> {
    let n = geometric.len();
    let mut timed: Vec<Option<TimedPath>> = vec![None; n];
    let min_distance = 2.0 * radius + config.separation_m;
    for &i in order {
        let mut delay = 0.0;
        loop {
            let candidate = TimedPath { waypoints: geometric[i].clone(), depart_s: delay, speed_m_s: config.speed_m_s };
            let planned: Vec<&TimedPath> = timed.iter().flatten().collect();
            // Robots not yet planned wait at their starts for now: keep clear of them too.
            let waiting: Vec<[f64; 2]> = (0..n).filter(|&j| j != i && timed[j].is_none()).map(|j| starts[j]).collect();
            if conflict_free(&candidate, &planned, &waiting, min_distance) {
                timed[i] = Some(candidate);
                break;
            }
            delay += config.delay_step_s;
            if delay > config.max_delay_s {
                return Err(PlanError::NoSchedule(i));
            }
        }
    }
    Ok(timed.into_iter().flatten().collect())
}

/// Whether `candidate` keeps `min_distance` from every planned path at every instant and from
/// every waiting robot while it waits.
fn conflict_free(candidate: &TimedPath, planned: &[&TimedPath], waiting: &[[f64; 2]], min_distance: f64) -> bool {
    let end = planned.iter().map(|p| p.arrival_s()).fold(candidate.arrival_s(), f64::max) + 0.1;
    let dt = 0.01;
    let steps = (end / dt).ceil() as usize;
    (0..=steps).all(|k| {
        let t = k as f64 * dt;
        let p = candidate.position_at(t);
        planned.iter().all(|o| {
            let q = o.position_at(t);
            (p[0] - q[0]).hypot(p[1] - q[1]) >= min_distance
        }) && waiting.iter().all(|q| (p[0] - q[0]).hypot(p[1] - q[1]) >= min_distance)
    })
}
