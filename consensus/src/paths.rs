//! Collision-free paths for robot discs through the arena: A* on a grid of the free space
//! (walls and obstacles grown by the robot's radius and a margin; a flood of it prices the ways
//! to many goals at once), shortened by line-of-sight,
//! then a departure time per robot so that no two discs ever overlap on the way, and the check
//! that sweeps every disc along its path and against every other disc in time.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Something robots must not touch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Obstacle {
    /// An upright cylinder (the object, a post, a parked robot).
    Circle {
        /// Centre, metres.
        centre: [f64; 2],
        /// Radius, metres.
        radius_m: f64,
    },
    /// An axis-aligned box.
    Rect {
        /// Lower corner, metres.
        min: [f64; 2],
        /// Upper corner, metres.
        max: [f64; 2],
    },
    /// A thin wall from `a` to `b` (an edge of any polygon: an L-shaped wall is its edges).
    Segment {
        /// One end, metres.
        a: [f64; 2],
        /// The other end, metres.
        b: [f64; 2],
    },
}

impl Obstacle {
    /// Distance from `p` to the obstacle's surface (negative inside).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        match *self {
            Obstacle::Circle { centre, radius_m } => norm(p[0] - centre[0], p[1] - centre[1]) - radius_m,
            Obstacle::Rect { min, max } => {
                let dx = (min[0] - p[0]).max(p[0] - max[0]);
                let dy = (min[1] - p[1]).max(p[1] - max[1]);
                if dx <= 0.0 && dy <= 0.0 {
                    dx.max(dy)
                } else {
                    norm(dx.max(0.0), dy.max(0.0))
                }
            }
            Obstacle::Segment { a, b } => {
                let (ux, uy) = (b[0] - a[0], b[1] - a[1]);
                let length2 = ux * ux + uy * uy;
                let t = if length2 > 0.0 {
                    (((p[0] - a[0]) * ux + (p[1] - a[1]) * uy) / length2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                norm(p[0] - a[0] - t * ux, p[1] - a[1] - t * uy)
            }
        }
    }
}

/// The length of (x, y). Arena distances are metres, far from overflow, so the plain square root
/// serves (libm's `hypot` guards against overflow at several times the cost; the planner's grid
/// takes millions of these).
fn norm(x: f64, y: f64) -> f64 {
    (x * x + y * y).sqrt()
}

/// The arena: its walls (an axis-aligned rectangle) and what stands in it.
#[derive(Debug, Clone, PartialEq)]
pub struct ArenaMap {
    /// (min x, min y, max x, max y) of the inner faces of the walls, metres.
    pub bounds: [f64; 4],
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
}

impl ArenaMap {
    /// Distance from `p` to the nearest wall or obstacle (negative inside one or outside the
    /// walls).
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        let [x0, y0, x1, y1] = self.bounds;
        let walls = (p[0] - x0).min(x1 - p[0]).min(p[1] - y0).min(y1 - p[1]);
        self.obstacles.iter().map(|o| o.distance(p)).fold(walls, f64::min)
    }
}

/// Planner parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannerConfig {
    /// Grid cell, metres.
    pub resolution_m: f64,
    /// Clearance kept on top of the robot's radius while planning, metres.
    pub margin_m: f64,
    /// Cruise speed used to time the paths, m/s.
    pub speed_m_s: f64,
    /// Departure delays are tried in steps of this, seconds.
    pub delay_step_s: f64,
    /// Longest delay tried, seconds.
    pub max_delay_s: f64,
    /// Gap kept between two robot discs, on top of touching, metres.
    pub separation_m: f64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            resolution_m: 0.02,
            margin_m: 0.03,
            speed_m_s: 0.2,
            delay_step_s: 0.25,
            max_delay_s: 60.0,
            separation_m: 0.03,
        }
    }
}

/// Why planning failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// A start or goal lies where the robot's disc does not fit.
    #[error("robot {robot}: its {which} ({x:.3}, {y:.3}) leaves only {clearance:.3} m for a {radius:.3} m disc")]
    Blocked {
        /// Index of the robot.
        robot: usize,
        /// `start` or `goal`.
        which: &'static str,
        /// x, metres.
        x: f64,
        /// y, metres.
        y: f64,
        /// Clearance there, metres.
        clearance: f64,
        /// The disc's radius, metres.
        radius: f64,
    },
    /// No path exists between a start and its goal.
    #[error("robot {0}: no path to its goal")]
    NoPath(usize),
    /// No departure time within the limit avoids the other robots.
    #[error("robot {0}: no departure within the delay limit avoids the others")]
    NoSchedule(usize),
    /// Starts and goals differ in number.
    #[error("{starts} starts for {goals} goals")]
    Mismatch {
        /// Starts given.
        starts: usize,
        /// Goals given.
        goals: usize,
    },
}

/// A path with its timing: the robot leaves its start at `depart_s` and moves along the
/// waypoints at `speed_m_s`, then stays at the last one.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedPath {
    /// Waypoints, start first, goal last.
    pub waypoints: Vec<[f64; 2]>,
    /// Departure, seconds after the plan starts.
    pub depart_s: f64,
    /// Speed along the path, m/s.
    pub speed_m_s: f64,
}

impl TimedPath {
    /// Length, metres.
    pub fn length_m(&self) -> f64 {
        self.waypoints.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
    }

    /// When it reaches its goal, seconds.
    pub fn arrival_s(&self) -> f64 {
        self.depart_s + self.length_m() / self.speed_m_s
    }

    /// Where the robot is at `t_s`.
    pub fn position_at(&self, t_s: f64) -> [f64; 2] {
        let mut left = ((t_s - self.depart_s) * self.speed_m_s).max(0.0);
        for w in self.waypoints.windows(2) {
            let length = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
            if left <= length && length > 0.0 {
                let f = left / length;
                return [w[0][0] + f * (w[1][0] - w[0][0]), w[0][1] + f * (w[1][1] - w[0][1])];
            }
            left -= length;
        }
        self.waypoints.last().copied().unwrap_or([f64::NAN, f64::NAN])
    }
}

/// An open cell of the search: `f` the cost so far plus the heuristic, `g` the cost so far.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Open {
    f: f64,
    g: f64,
    cell: usize,
}

impl Eq for Open {}

impl Ord for Open {
    /// The least `f` first; among equals the deepest (largest `g`), which reaches the goal
    /// without widening the front.
    fn cmp(&self, other: &Self) -> Ordering {
        other.f.total_cmp(&self.f).then_with(|| self.g.total_cmp(&other.g)).then_with(|| other.cell.cmp(&self.cell))
    }
}

impl PartialOrd for Open {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The free cells of the arena's grid for a disc of one radius: computed once, searched for
/// many paths (the formation planner asks for every robot and slot of every ring rotation).
pub struct FreeGrid<'a> {
    map: &'a ArenaMap,
    radius: f64,
    discs: Vec<Obstacle>,
    config: &'a PlannerConfig,
    origin: [f64; 2],
    cell_m: f64,
    width: usize,
    height: usize,
    /// Clearance at each cell's centre: to the arena's walls and obstacles and to `discs`.
    clearance: Vec<f64>,
    free: Vec<bool>,
}

impl<'a> FreeGrid<'a> {
    /// The grid of `map` where a disc of `radius` keeps `config.margin_m` from every wall,
    /// obstacle and disc of `discs`.
    pub fn new(map: &'a ArenaMap, radius: f64, discs: &[Obstacle], config: &'a PlannerConfig) -> Self {
        let [x0, y0, x1, y1] = map.bounds;
        let r = config.resolution_m;
        let (width, height) = (((x1 - x0) / r).ceil().max(1.0) as usize, ((y1 - y0) / r).ceil().max(1.0) as usize);
        let needed = radius + config.margin_m;
        let mut grid = FreeGrid {
            map,
            radius,
            discs: discs.to_vec(),
            config,
            origin: [x0, y0],
            cell_m: r,
            width,
            height,
            clearance: Vec::new(),
            free: Vec::new(),
        };
        grid.clearance = (0..width * height).map(|c| grid.exact_clearance(grid.centre(c))).collect();
        grid.free = grid.clearance.iter().map(|&c| c >= needed).collect();
        grid
    }

    /// This grid with `discs` added (robots parked on the way): the clearances already known
    /// are kept, only the discs' distances are taken.
    pub fn with_discs(&self, discs: &[Obstacle]) -> FreeGrid<'a> {
        let needed = self.radius + self.config.margin_m;
        let clearance: Vec<f64> = (0..self.clearance.len())
            .map(|c| {
                let p = self.centre(c);
                discs.iter().map(|d| d.distance(p)).fold(self.clearance[c], f64::min)
            })
            .collect();
        let free = clearance.iter().map(|&c| c >= needed).collect();
        let mut all = self.discs.clone();
        all.extend_from_slice(discs);
        FreeGrid { discs: all, clearance, free, ..*self }
    }

    /// Distance from `p` to the nearest wall, obstacle or disc.
    fn exact_clearance(&self, p: [f64; 2]) -> f64 {
        self.discs.iter().map(|d| d.distance(p)).fold(self.map.clearance(p), f64::min)
    }

    /// Whether `p` has `needed` clearance. Clearance changes by at most the distance moved, so
    /// the nearest cell's value decides unless `p` lies too close to the limit; only then is the
    /// exact distance computed. The answer is the exact one either way.
    fn clear_at(&self, p: [f64; 2], needed: f64) -> bool {
        let c = self.cell_of(p);
        let centre = self.centre(c);
        let (dx, dy) = (p[0] - centre[0], p[1] - centre[1]);
        let moved = (dx * dx + dy * dy).sqrt();
        let known = self.clearance[c];
        if known - moved >= needed {
            return true;
        }
        if known + moved < needed {
            return false;
        }
        self.exact_clearance(p) >= needed
    }

    /// Whether the disc fits along the segment a → b with `needed` clearance, sampled every
    /// `step`.
    fn segment_clear(&self, a: [f64; 2], b: [f64; 2], needed: f64, step: f64) -> bool {
        let length = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (length / step).ceil().max(1.0) as usize;
        (0..=n).all(|k| {
            let f = k as f64 / n as f64;
            self.clear_at([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], needed)
        })
    }

    fn centre(&self, c: usize) -> [f64; 2] {
        let r = self.cell_m;
        [self.origin[0] + ((c % self.width) as f64 + 0.5) * r, self.origin[1] + ((c / self.width) as f64 + 0.5) * r]
    }

    fn cell_of(&self, p: [f64; 2]) -> usize {
        let r = self.cell_m;
        let cx = (((p[0] - self.origin[0]) / r).floor().max(0.0) as usize).min(self.width - 1);
        let cy = (((p[1] - self.origin[1]) / r).floor().max(0.0) as usize).min(self.height - 1);
        cy * self.width + cx
    }

    /// The grid's costs of the shortest ways from the cell of `from` (entered even when blocked:
    /// the robot is there). Toward `to` it searches A*-wise and stops there; with `to` `None` it
    /// floods the floor, and a blocked cell gets the cost of the step into it (a goal the robot
    /// is sent to) but is not crossed. Returns the costs and each reached cell's predecessor.
    fn search(&self, from: usize, to: Option<usize>) -> (Vec<f64>, Vec<usize>) {
        let (w, h, r) = (self.width, self.height, self.cell_m);
        let free = &self.free;
        // The octile distance: the exact cost of the 8-connected grid without obstacles, so the
        // search keeps to the corridor of the shortest way instead of flooding the floor.
        let goal = to.map(|t| ((t % w) as f64, (t / w) as f64));
        let heuristic = |c: usize| match goal {
            Some((gx, gy)) => {
                let (dx, dy) = (((c % w) as f64 - gx).abs(), ((c / w) as f64 - gy).abs());
                r * (dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy))
            }
            None => 0.0,
        };
        let mut cost = vec![f64::INFINITY; w * h];
        let mut came = vec![usize::MAX; w * h];
        let mut open = BinaryHeap::new();
        cost[from] = 0.0;
        open.push(Open { f: heuristic(from), g: 0.0, cell: from });
        while let Some(Open { cell, g, .. }) = open.pop() {
            if Some(cell) == to {
                break;
            }
            if g > cost[cell] || (!free[cell] && cell != from) {
                // A stale entry (reached more cheaply since), or a blocked goal: not crossed.
                continue;
            }
            let (cx, cy) = ((cell % w) as isize, (cell / w) as isize);
            for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let (nx, ny) = (cx + dx, cy + dy);
                if nx < 0 || ny < 0 || nx >= w as isize || ny >= h as isize {
                    continue;
                }
                let next = ny as usize * w + nx as usize;
                // A blocked cell is entered only as a goal: the robot is sent there.
                if !free[next] && to.is_some_and(|t| t != next) {
                    continue;
                }
                // Diagonal steps must not cut a blocked corner.
                if dx != 0 && dy != 0 && (!free[cy as usize * w + nx as usize] || !free[ny as usize * w + cx as usize])
                {
                    continue;
                }
                let step = if dx != 0 && dy != 0 { r * std::f64::consts::SQRT_2 } else { r };
                let candidate = cost[cell] + step;
                if candidate < cost[next] {
                    cost[next] = candidate;
                    came[next] = cell;
                    open.push(Open { f: candidate + heuristic(next), g: candidate, cell: next });
                }
            }
        }
        (cost, came)
    }

    /// The grid cost of the shortest way from `start` to every point: one flood, then
    /// [`GridCosts::to`] for as many goals as wanted (the formation planner's travel matrix).
    pub fn costs_from(&self, start: [f64; 2]) -> GridCosts<'_> {
        let (cost, _) = self.search(self.cell_of(start), None);
        GridCosts { grid: self, cost }
    }

    /// A shortest path from `start` to `goal` over the free cells, shortened by line of sight,
    /// as waypoints.
    pub fn path(&self, start: [f64; 2], goal: [f64; 2]) -> Option<Vec<[f64; 2]>> {
        let (radius, config, r) = (self.radius, self.config, self.cell_m);
        let (from, to) = (self.cell_of(start), self.cell_of(goal));
        let (cost, came) = self.search(from, Some(to));
        if !cost[to].is_finite() {
            return None;
        }
        let mut cells = vec![to];
        while let Some(&last) = cells.last() {
            if last == from {
                break;
            }
            cells.push(came[last]);
        }
        cells.reverse();
        let mut raw: Vec<[f64; 2]> = vec![start];
        raw.extend(cells.iter().skip(1).take(cells.len().saturating_sub(2)).map(|&c| self.centre(c)));
        raw.push(goal);
        // Line of sight: from each kept point jump to the farthest one visible.
        let sweep = radius + config.margin_m / 2.0;
        let mut path = vec![start];
        let mut i = 0;
        while i + 1 < raw.len() {
            let mut j = raw.len() - 1;
            while j > i + 1 && !self.segment_clear(raw[i], raw[j], sweep, r / 2.0) {
                j -= 1;
            }
            path.push(raw[j]);
            i = j;
        }
        Some(path)
    }
}

/// The grid costs of the shortest ways from one start ([`FreeGrid::costs_from`]).
pub struct GridCosts<'g> {
    grid: &'g FreeGrid<'g>,
    cost: Vec<f64>,
}

impl GridCosts<'_> {
    /// The grid cost of the shortest way to `goal`, metres (infinite where none leads).
    pub fn to(&self, goal: [f64; 2]) -> f64 {
        self.cost[self.grid.cell_of(goal)]
    }
}

/// A shortest path for a disc of `radius` from `start` to `goal` that also keeps clear of
/// `discs` (robots parked on the way), as waypoints.
pub fn plan_path(
    map: &ArenaMap,
    radius: f64,
    start: [f64; 2],
    goal: [f64; 2],
    discs: &[Obstacle],
    config: &PlannerConfig,
) -> Option<Vec<[f64; 2]>> {
    FreeGrid::new(map, radius, discs, config).path(start, goal)
}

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

/// A collision found by [`check_paths`].
#[derive(Debug, Clone, PartialEq)]
pub enum Collision {
    /// A robot's disc touches a wall or an obstacle.
    Static {
        /// The robot.
        robot: usize,
        /// When, seconds.
        t_s: f64,
        /// Its clearance then, metres.
        clearance_m: f64,
    },
    /// Two discs overlap.
    Robots {
        /// One robot.
        a: usize,
        /// The other.
        b: usize,
        /// When, seconds.
        t_s: f64,
        /// Their centres' distance then, metres.
        distance_m: f64,
    },
}

/// Sweeps every robot's disc along its timed path (every `dt_s`, and along each path every
/// 5 mm) against the arena and against every other disc.
pub fn check_paths(map: &ArenaMap, radius: f64, paths: &[TimedPath], dt_s: f64) -> Result<(), Collision> {
    for (robot, path) in paths.iter().enumerate() {
        let length = path.length_m();
        let n = (length / 0.005).ceil().max(1.0) as usize;
        for k in 0..=n {
            let t = path.depart_s + length * k as f64 / n as f64 / path.speed_m_s;
            let clearance = map.clearance(path.position_at(t));
            if clearance < radius {
                return Err(Collision::Static { robot, t_s: t, clearance_m: clearance });
            }
        }
    }
    let end = paths.iter().map(TimedPath::arrival_s).fold(0.0, f64::max) + dt_s;
    let steps = (end / dt_s).ceil() as usize;
    for k in 0..=steps {
        let t = k as f64 * dt_s;
        for a in 0..paths.len() {
            for b in a + 1..paths.len() {
                let (p, q) = (paths[a].position_at(t), paths[b].position_at(t));
                let distance = (p[0] - q[0]).hypot(p[1] - q[1]);
                if distance < 2.0 * radius {
                    return Err(Collision::Robots { a, b, t_s: t, distance_m: distance });
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pen() -> ArenaMap {
        ArenaMap {
            bounds: [-1.05, -0.7, 1.05, 0.7],
            obstacles: vec![Obstacle::Circle { centre: [0.0, 0.0], radius_m: 0.2 }],
        }
    }

    #[test]
    fn a_path_goes_around_an_obstacle_in_the_way() {
        let map = pen();
        let config = PlannerConfig::default();
        let path = plan_path(&map, 0.1, [-0.8, 0.0], [0.8, 0.0], &[], &config).expect("a way around");
        let timed = TimedPath { waypoints: path.clone(), depart_s: 0.0, speed_m_s: 0.2 };
        assert!(check_paths(&map, 0.1, std::slice::from_ref(&timed), 0.01).is_ok());
        // Around a 0.2 m obstacle with a 0.1 m robot: longer than the straight 1.6 m, not much.
        assert!(timed.length_m() > 1.6 && timed.length_m() < 2.0, "{} m: {path:?}", timed.length_m());
        assert!(path.len() <= 6, "line of sight keeps few waypoints: {path:?}");
    }

    #[test]
    fn robots_whose_ways_cross_are_spaced_in_time() {
        let map = ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] };
        // Two robots crossing in the middle at the same speed.
        let starts = [[-0.7, -0.4], [-0.7, 0.4]];
        let goals = [[0.7, 0.4], [0.7, -0.4]];
        let paths = plan_formation(&map, 0.1, &starts, &goals, &PlannerConfig::default()).expect("plans");
        check_paths(&map, 0.1, &paths, 0.005).expect("collision-free");
        let together = TimedPath { depart_s: 0.0, ..paths[1].clone() };
        let unscheduled = [TimedPath { depart_s: 0.0, ..paths[0].clone() }, together];
        assert!(check_paths(&map, 0.1, &unscheduled, 0.005).is_err(), "leaving together they would collide");
    }

    #[test]
    fn two_robots_swapping_places_are_refused_not_crashed() {
        // Each goal is where the other waits: prioritised planning has no answer.
        let map = ArenaMap { bounds: [-1.05, -0.7, 1.05, 0.7], obstacles: vec![] };
        let err = plan_formation(
            &map,
            0.1,
            &[[-0.7, 0.0], [0.7, 0.0]],
            &[[0.7, 0.0], [-0.7, 0.0]],
            &PlannerConfig::default(),
        );
        assert!(matches!(err, Err(PlanError::NoSchedule(_))), "{err:?}");
    }

    #[test]
    fn a_blocked_goal_is_refused() {
        let map = pen();
        let err = plan_formation(&map, 0.1, &[[-0.8, 0.0]], &[[0.05, 0.0]], &PlannerConfig::default())
            .expect_err("inside the obstacle");
        assert!(matches!(err, PlanError::Blocked { which: "goal", .. }), "{err}");
    }
}
