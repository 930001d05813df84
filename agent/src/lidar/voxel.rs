//! Voxel hashing of the plane: downsampling a cloud to one point per cell, and the local map,
//! a hash of cells each holding a bounded number of points, trimmed around the robot.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use crate::lidar::normals::fit_normal;

/// A cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VoxelKey(pub i32, pub i32);

impl VoxelKey {
    /// The cell holding `p` for cells of `size` metres.
    pub fn of(p: [f64; 2], size: f64) -> Self {
        Self((p[0] / size).floor() as i32, (p[1] / size).floor() as i32)
    }
}

/// A multiplicative hasher for cell keys (std's SipHash costs more than the search it serves).
#[derive(Debug, Default, Clone, Copy)]
pub struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_i32(&mut self, i: i32) {
        self.write_u64(u64::from(i as u32));
    }

    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

/// Hash maps keyed by cells.
pub type VoxelHashMap<V> = HashMap<VoxelKey, V, BuildHasherDefault<KeyHasher>>;

/// Indices of the first point met in each cell of `size` metres, in input order.
pub fn downsample(points: &[[f64; 2]], size: f64) -> Vec<usize> {
    let mut seen: VoxelHashMap<()> = VoxelHashMap::with_capacity_and_hasher(points.len(), Default::default());
    let mut kept = Vec::new();
    for (i, p) in points.iter().enumerate() {
        if seen.insert(VoxelKey::of(*p, size), ()).is_none() {
            kept.push(i);
        }
    }
    kept
}

/// The mean of the points in each cell of `size` metres, in the order the cells are first met
/// (a scan in bearing order stays in bearing order). Averaging the dense returns of a cell
/// divides their range noise by the square root of their number.
pub fn downsample_mean(points: &[[f64; 2]], size: f64) -> Vec<[f64; 2]> {
    let mut cells: VoxelHashMap<usize> = VoxelHashMap::with_capacity_and_hasher(points.len(), Default::default());
    let mut sums: Vec<([f64; 2], f64)> = Vec::new();
    for p in points {
        let index = *cells.entry(VoxelKey::of(*p, size)).or_insert_with(|| {
            sums.push(([0.0, 0.0], 0.0));
            sums.len() - 1
        });
        let (sum, n) = &mut sums[index];
        sum[0] += p[0];
        sum[1] += p[1];
        *n += 1.0;
    }
    sums.into_iter().map(|(sum, n)| [sum[0] / n, sum[1] / n]).collect()
}

/// A point of the map, with the unit normal of the surface it was seen on when the scan showed
/// a line there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapPoint {
    /// Position in the odometry frame.
    pub xy: [f64; 2],
    /// Unit normal, if the surface looked like a line.
    pub normal: Option<[f64; 2]>,
}

/// The local map: cells of `voxel_m` metres with at most `max_points_per_voxel` points each.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    voxel_m: f64,
    max_points_per_voxel: usize,
    cells: VoxelHashMap<Cell>,
    surfels: bool,
}

/// One cell: its points, and their summary (the surfel).
#[derive(Debug, Clone, Default)]
struct Cell {
    points: Vec<MapPoint>,
    surfel: Option<MapPoint>,
}

impl Cell {
    /// The mean of the cell's points.
    fn mean(&self) -> Option<[f64; 2]> {
        let n = self.points.len() as f64;
        (n > 0.0).then(|| {
            let (sx, sy) = self.points.iter().fold((0.0, 0.0), |(x, y), p| (x + p.xy[0], y + p.xy[1]));
            [sx / n, sy / n]
        })
    }
}

/// The normal of the line through `points`, when there are at least 4 of them spread along a
/// line (the small spread under 10 % of the large one).
fn line_normal(points: &[[f64; 2]]) -> Option<[f64; 2]> {
    if points.len() < 4 {
        return None;
    }
    fit_normal(points, 0.1)
}

impl VoxelMap {
    /// An empty map.
    pub fn new(voxel_m: f64, max_points_per_voxel: usize) -> Self {
        Self {
            voxel_m,
            max_points_per_voxel: max_points_per_voxel.max(1),
            cells: VoxelHashMap::default(),
            surfels: true,
        }
    }

    /// A map that keeps cell summaries ([`Self::nearest_surfel`]) only when `surfels` is set
    /// (they cost a line fit per touched cell at every insertion).
    pub fn with_surfels(mut self, surfels: bool) -> Self {
        self.surfels = surfels;
        self
    }

    /// Cell size, metres.
    pub fn voxel_m(&self) -> f64 {
        self.voxel_m
    }

    /// Whether the map holds no point.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Number of points held.
    pub fn len(&self) -> usize {
        self.cells.values().map(|c| c.points.len()).sum()
    }

    /// Adds points, each to its cell unless the cell is full (the first points seen stay: a map
    /// revisited keeps its oldest, best-anchored points).
    pub fn add(&mut self, points: impl IntoIterator<Item = MapPoint>) {
        let mut touched = Vec::new();
        for point in points {
            let key = VoxelKey::of(point.xy, self.voxel_m);
            let cell = self.cells.entry(key).or_default();
            if cell.points.len() < self.max_points_per_voxel {
                cell.points.push(point);
                touched.push(key);
            }
        }
        if !self.surfels {
            return;
        }
        // A cell's summary depends on its neighbours' points: refresh the block around each
        // touched cell.
        let mut refresh: Vec<VoxelKey> = touched
            .iter()
            .flat_map(|k| (-1..=1).flat_map(move |dx| (-1..=1).map(move |dy| VoxelKey(k.0 + dx, k.1 + dy))))
            .collect();
        refresh.sort_unstable_by_key(|k| (k.0, k.1));
        refresh.dedup();
        for key in refresh {
            let surfel = self.summarize(key);
            if let Some(cell) = self.cells.get_mut(&key) {
                cell.surfel = surfel;
            }
        }
    }

    /// A cell's summary: the mean of its points, with the normal of the line through the points
    /// of its block of 3 × 3 cells that lie within one cell of that mean.
    fn summarize(&self, key: VoxelKey) -> Option<MapPoint> {
        let mean = self.cells.get(&key)?.mean()?;
        let r2 = self.voxel_m * self.voxel_m;
        let mut near = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                if let Some(cell) = self.cells.get(&VoxelKey(key.0 + dx, key.1 + dy)) {
                    near.extend(cell.points.iter().map(|p| p.xy).filter(|xy| distance2(*xy, mean) <= r2));
                }
            }
        }
        Some(MapPoint { xy: mean, normal: line_normal(&near) })
    }

    /// Drops the cells whose first point is farther than `radius_m` from `center`.
    pub fn trim(&mut self, center: [f64; 2], radius_m: f64) {
        let r2 = radius_m * radius_m;
        self.cells.retain(|_, cell| cell.points.first().is_some_and(|p| distance2(p.xy, center) <= r2));
    }

    /// The map point nearest `query` within `max_distance_m` (searching the cells that can
    /// hold one), with its squared distance.
    pub fn nearest(&self, query: [f64; 2], max_distance_m: f64) -> Option<(MapPoint, f64)> {
        self.search(query, max_distance_m, |cell| &cell.points)
    }

    /// The cell summary (mean, and normal where the cell is one surface) nearest `query` within
    /// `max_distance_m`: one candidate per cell, so a tenth of the work of [`Self::nearest`].
    pub fn nearest_surfel(&self, query: [f64; 2], max_distance_m: f64) -> Option<(MapPoint, f64)> {
        self.search(query, max_distance_m, |cell| cell.surfel.as_slice())
    }

    fn search<'a>(
        &'a self,
        query: [f64; 2],
        max_distance_m: f64,
        candidates: impl Fn(&'a Cell) -> &'a [MapPoint],
    ) -> Option<(MapPoint, f64)> {
        let size = self.voxel_m;
        let reach = (max_distance_m / size).ceil().max(1.0) as i32;
        let home = VoxelKey::of(query, size);
        // Offsets of the query inside its cell, for the distance to each neighbouring cell.
        let fx = query[0] - f64::from(home.0) * size;
        let fy = query[1] - f64::from(home.1) * size;
        let gap = |d: i32, f: f64| -> f64 {
            match d.signum() {
                1 => f64::from(d) * size - f,
                -1 => f - f64::from(d + 1) * size,
                _ => 0.0,
            }
        };
        let mut best: Option<(MapPoint, f64)> = None;
        let mut best_d2 = max_distance_m * max_distance_m;
        // Nearest cells first, so that the bound prunes the rest.
        for ring in 0..=reach {
            for dx in -ring..=ring {
                for dy in -ring..=ring {
                    if dx.abs() != ring && dy.abs() != ring {
                        continue;
                    }
                    let (gx, gy) = (gap(dx, fx), gap(dy, fy));
                    if gx * gx + gy * gy >= best_d2 {
                        continue;
                    }
                    let Some(cell) = self.cells.get(&VoxelKey(home.0 + dx, home.1 + dy)) else {
                        continue;
                    };
                    for p in candidates(cell) {
                        let d2 = distance2(p.xy, query);
                        if d2 < best_d2 {
                            best_d2 = d2;
                            best = Some((*p, d2));
                        }
                    }
                }
            }
        }
        best
    }

    /// Every point held (any order).
    pub fn points(&self) -> impl Iterator<Item = &MapPoint> {
        self.cells.values().flat_map(|c| c.points.iter())
    }
}

/// Squared Euclidean distance.
pub fn distance2(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    dx * dx + dy * dy
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: f64, y: f64) -> MapPoint {
        MapPoint { xy: [x, y], normal: None }
    }

    #[test]
    fn downsample_keeps_one_point_per_cell() {
        let points = [[0.01, 0.01], [0.02, 0.03], [0.11, 0.0], [-0.01, 0.0]];
        assert_eq!(downsample(&points, 0.1), vec![0, 2, 3]);
    }

    #[test]
    fn mean_downsampling_averages_each_cell_in_first_seen_order() {
        let points = [[0.11, 0.0], [0.01, 0.01], [0.03, 0.03], [0.13, 0.02]];
        let means = downsample_mean(&points, 0.1);
        assert_eq!(means.len(), 2);
        assert!((means[0][0] - 0.12).abs() < 1e-12 && (means[0][1] - 0.01).abs() < 1e-12);
        assert!((means[1][0] - 0.02).abs() < 1e-12 && (means[1][1] - 0.02).abs() < 1e-12);
    }

    #[test]
    fn cells_hold_at_most_their_bound_and_keep_the_first() {
        let mut map = VoxelMap::new(0.1, 2);
        map.add([point(0.01, 0.0), point(0.02, 0.0), point(0.03, 0.0)]);
        assert_eq!(map.len(), 2);
        assert!(map.points().all(|p| p.xy[0] < 0.025));
    }

    #[test]
    fn nearest_looks_across_cell_borders_and_respects_the_limit() {
        let mut map = VoxelMap::new(0.1, 4);
        map.add([point(0.101, 0.0), point(0.5, 0.5)]);
        let (p, d2) = map.nearest([0.099, 0.0], 0.05).expect("a neighbour across the border");
        assert_eq!(p.xy, [0.101, 0.0]);
        assert!((d2 - 4e-6).abs() < 1e-12);
        assert!(map.nearest([0.3, 0.3], 0.05).is_none());
        // A limit wider than a cell searches wider.
        assert!(map.nearest([0.3, 0.3], 0.3).is_some());
    }

    #[test]
    fn nearest_agrees_with_brute_force() {
        let mut map = VoxelMap::new(0.05, 4);
        let mut x = 0.123_f64;
        let points: Vec<MapPoint> = (0..400)
            .map(|_| {
                x = (x * 9301.0 + 0.49297).fract();
                let y = (x * 7.77).fract();
                point(x * 0.6 - 0.3, y * 0.6 - 0.3)
            })
            .collect();
        map.add(points);
        let held: Vec<MapPoint> = map.points().copied().collect();
        for i in 0..200 {
            let q = [(i as f64 * 0.0137).sin() * 0.35, (i as f64 * 0.0291).cos() * 0.35];
            for limit in [0.03, 0.05, 0.12] {
                let brute = held
                    .iter()
                    .map(|p| distance2(p.xy, q))
                    .filter(|&d2| d2 < limit * limit)
                    .fold(None, |b: Option<f64>, d2| Some(b.map_or(d2, |b| b.min(d2))));
                let found = map.nearest(q, limit).map(|(_, d2)| d2);
                assert_eq!(found, brute, "query {q:?} limit {limit}");
            }
        }
    }

    #[test]
    fn trim_drops_far_cells() {
        let mut map = VoxelMap::new(0.1, 4);
        map.add([point(0.0, 0.0), point(5.0, 0.0)]);
        map.trim([0.0, 0.0], 1.0);
        assert_eq!(map.len(), 1);
    }
}
