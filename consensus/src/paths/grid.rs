//! The search grid of the arena's free space for a disc: walls and obstacles grown by the
//! robot's radius and a margin, A* between two points shortened by line of sight, and a flood
//! that prices the ways from one start to many goals at once.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use super::{ArenaMap, Obstacle, PlannerConfig};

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
    pub(super) map: &'a ArenaMap,
    pub(super) radius: f64,
    discs: Vec<Obstacle>,
    pub(super) config: &'a PlannerConfig,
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
