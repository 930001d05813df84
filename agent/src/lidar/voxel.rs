//! Voxel hashing of the plane: downsampling a cloud to one point per cell, and the local map,
//! a hash of cells each holding a bounded number of points, trimmed around the robot.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A cell of the grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct VoxelKey(pub i32, pub i32);

impl VoxelKey {
    /// The cell holding `p` for cells of `size` metres.
    pub fn of(p: [f64; 2], size: f64) -> Self {
        Self::of_inverse(p, 1.0 / size)
    }

    /// The cell holding `p` for cells of `1 / inverse_size` metres (a multiplication where
    /// [`Self::of`] would divide, in the loops that bin every return).
    pub fn of_inverse(p: [f64; 2], inverse_size: f64) -> Self {
        Self(floor_i32(p[0] * inverse_size), floor_i32(p[1] * inverse_size))
    }
}

/// `v.floor() as i32` without the libm call (the baseline x86-64 target has no rounding
/// instruction): truncate, then step down for negative non-integers. NaN gives 0 and values
/// beyond the range saturate, as the cast does.
fn floor_i32(v: f64) -> i32 {
    let truncated = v as i32;
    if f64::from(truncated) > v {
        truncated.saturating_sub(1)
    } else {
        truncated
    }
}

/// `v.ceil() as i32`, by the same cast as [`floor_i32`]: NaN gives 0, values beyond the range
/// saturate.
fn ceil_i32(v: f64) -> i32 {
    let truncated = v as i32;
    if f64::from(truncated) < v {
        truncated.saturating_add(1)
    } else {
        truncated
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
/// The cells live in a hash map; after every change they are also laid out for search in a
/// dense grid over their bounding box ([`GridIndex`]), where a cell is a range of one flat array.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    voxel_m: f64,
    max_points_per_voxel: usize,
    inverse_voxel: f64,
    cells: VoxelHashMap<Cell>,
    index: Option<GridIndex>,
    /// Whether a point with a non-finite coordinate was ever added (trim then visits every
    /// cell: such a point is in no box).
    non_finite: bool,
    /// The count the points added now are seen at (the odometry counts keyframes), once
    /// [`Self::set_epoch`] has been called: until then no cell's epoch is kept up to date.
    epoch: Option<u64>,
    /// The keyframe the points added now belong to (a cell is born at one).
    keyframe: u64,
    /// Keyframes after its birth over which a cell takes new points; `None`: always, while
    /// it has room.
    open_keyframes: Option<u64>,
}

/// One cell: its points' positions, their normals and their weights, side by side (the search
/// reads only the positions).
#[derive(Debug, Clone, Default)]
struct Cell {
    xy: Vec<[f64; 2]>,
    normals: Vec<Option<[f64; 2]>>,
    weights: Vec<f64>,
    /// The epoch a point last fell in the cell (taken or not).
    seen: u64,
    /// The keyframe of its first point.
    born: u64,
}

impl Cell {
    /// Empty, born at `keyframe`, with room for `capacity` points.
    fn with_capacity(capacity: usize, keyframe: u64) -> Self {
        Self {
            xy: Vec::with_capacity(capacity),
            normals: Vec::with_capacity(capacity),
            weights: Vec::with_capacity(capacity),
            seen: 0,
            born: keyframe,
        }
    }

    /// Points held.
    fn len(&self) -> usize {
        self.xy.len()
    }

    /// Point `i`.
    fn point(&self, i: usize) -> Option<MapPoint> {
        Some(MapPoint { xy: *self.xy.get(i)?, normal: *self.normals.get(i)? })
    }

    /// Puts a point in place of point `i`.
    fn set(&mut self, i: usize, xy: [f64; 2], normal: Option<[f64; 2]>, weight: f64) {
        if i < self.len() {
            self.xy[i] = xy;
            self.normals[i] = normal;
            self.weights[i] = weight;
        }
    }
}

/// How much heavier a point must be to take a full cell's lightest point's place.
const REPLACE_RATIO: f64 = 1.15;

/// Grids larger than this many cells are not built; the search then hashes every cell (a map
/// trimmed to 12 m at 5 cm cells spans 230,000).
const MAX_GRID_CELLS: i64 = 1 << 24;

/// The map's points in cell order over a dense grid: cell `c` holds the positions
/// `xy[starts[c]..starts[c + 1]]` and the normals at the same places (positions and normals
/// apart, so that the search reads 16 bytes a point).
#[derive(Debug, Default, PartialEq)]
struct GridIndex {
    min: (i64, i64),
    width: i64,
    height: i64,
    starts: Vec<u32>,
    xy: Vec<[f64; 2]>,
    normals: Vec<Option<[f64; 2]>>,
    weights: Vec<f64>,
}

/// A copy keeps the room of the original's buffers, so that building the next index from it
/// grows them no sooner than the original would.
impl Clone for GridIndex {
    fn clone(&self) -> Self {
        Self {
            min: self.min,
            width: self.width,
            height: self.height,
            starts: with_room_of(&self.starts),
            xy: with_room_of(&self.xy),
            normals: with_room_of(&self.normals),
            weights: with_room_of(&self.weights),
        }
    }
}

/// A copy of `v` with the same capacity.
fn with_room_of<T: Clone>(v: &Vec<T>) -> Vec<T> {
    let mut copy = Vec::with_capacity(v.capacity());
    copy.extend_from_slice(v);
    copy
}

impl GridIndex {
    /// The index of `cells`, or `None` when there are none or their bounding box is too large;
    /// the buffers of `old`, the index it replaces, are reused.
    fn build(cells: &VoxelHashMap<Cell>, old: Option<Self>) -> Option<Self> {
        let mut keys = cells.keys();
        let first = keys.next()?;
        let (mut lo, mut hi) = ((i64::from(first.0), i64::from(first.1)), (i64::from(first.0), i64::from(first.1)));
        for k in keys {
            lo = (lo.0.min(i64::from(k.0)), lo.1.min(i64::from(k.1)));
            hi = (hi.0.max(i64::from(k.0)), hi.1.max(i64::from(k.1)));
        }
        let (width, height) = (hi.0 - lo.0 + 1, hi.1 - lo.1 + 1);
        let total: usize = cells.values().map(Cell::len).sum();
        if width.saturating_mul(height) > MAX_GRID_CELLS || u32::try_from(total).is_err() {
            return None;
        }
        let slots = usize::try_from(width * height).ok()?;
        let old = old.unwrap_or_default();
        let mut index = Self {
            min: lo,
            width,
            height,
            starts: reused(old.starts, slots + 1, 0),
            xy: reused(old.xy, total, [0.0; 2]),
            normals: reused(old.normals, total, None),
            weights: reused(old.weights, total, 0.0),
        };
        // Counting sort: sizes, prefix sums, then each cell copied to its range.
        for (key, cell) in cells {
            let slot = index.slot(*key)?;
            index.starts[slot + 1] = cell.len() as u32;
        }
        for i in 0..slots {
            index.starts[i + 1] += index.starts[i];
        }
        for (key, cell) in cells {
            let from = index.starts[index.slot(*key)?] as usize;
            index.xy[from..from + cell.len()].copy_from_slice(&cell.xy);
            index.normals[from..from + cell.len()].copy_from_slice(&cell.normals);
            index.weights[from..from + cell.len()].copy_from_slice(&cell.weights);
        }
        Some(index)
    }

    /// The position of cell `key` in the grid, if it lies inside.
    fn slot(&self, key: VoxelKey) -> Option<usize> {
        let (cx, cy) = (i64::from(key.0) - self.min.0, i64::from(key.1) - self.min.1);
        if cx < 0 || cy < 0 || cx >= self.width || cy >= self.height {
            return None;
        }
        usize::try_from(cy * self.width + cx).ok()
    }

    /// The range of cell `key`'s points in the flat arrays (empty outside the grid).
    #[inline]
    fn range(&self, key: VoxelKey) -> std::ops::Range<usize> {
        match self.slot(key) {
            Some(slot) => self.starts[slot] as usize..self.starts[slot + 1] as usize,
            None => 0..0,
        }
    }

    /// Where cell `key`'s points start in the flat arrays, and their positions (none outside
    /// the grid).
    #[inline]
    fn positions(&self, key: VoxelKey) -> (usize, &[[f64; 2]]) {
        let range = self.range(key);
        (range.start, self.xy.get(range).unwrap_or_default())
    }

    /// Point `at` of the flat arrays.
    fn point(&self, at: usize) -> Option<MapPoint> {
        Some(MapPoint { xy: *self.xy.get(at)?, normal: *self.normals.get(at)? })
    }

    /// Writes point `i` of cell `key` in place, as a rebuild would lay it out.
    fn replace(&mut self, key: VoxelKey, i: usize, xy: [f64; 2], normal: Option<[f64; 2]>, weight: f64) {
        let range = self.range(key);
        if let (Some(at), true) = (range.start.checked_add(i), i < range.len()) {
            self.xy[at] = xy;
            self.normals[at] = normal;
            self.weights[at] = weight;
        }
    }

    /// Whether every point lies within `radius_m` of `center`, judged from the grid's box
    /// widened by a cell on each side (a point lies in its cell up to rounding); `false` when
    /// the box reaches the ends of the key range, where keys saturate.
    fn within(&self, center: [f64; 2], radius_m: f64, size: f64) -> bool {
        let ends = [self.min.0, self.min.1, self.min.0 + self.width - 1, self.min.1 + self.height - 1];
        if ends.iter().any(|&k| k <= i64::from(i32::MIN) || k >= i64::from(i32::MAX)) {
            return false;
        }
        let far = |lo: i64, hi: i64, c: f64| {
            let (lo, hi) = ((lo - 1) as f64 * size, (hi + 2) as f64 * size);
            (c - lo).abs().max((hi - c).abs())
        };
        let (dx, dy) = (far(ends[0], ends[2], center[0]), far(ends[1], ends[3], center[1]));
        dx * dx + dy * dy <= radius_m * radius_m
    }
}

/// `buffer` emptied and filled with `len` copies of `value`, keeping its allocation when it is
/// large enough; else a new one with a quarter to spare, without copying the old contents.
fn reused<T: Clone>(mut buffer: Vec<T>, len: usize, value: T) -> Vec<T> {
    buffer.clear();
    if buffer.capacity() < len {
        buffer = Vec::with_capacity(len + len / 4);
    }
    buffer.resize(len, value);
    buffer
}

impl VoxelMap {
    /// An empty map.
    pub fn new(voxel_m: f64, max_points_per_voxel: usize) -> Self {
        Self {
            voxel_m,
            max_points_per_voxel: max_points_per_voxel.max(1),
            inverse_voxel: 1.0 / voxel_m,
            cells: VoxelHashMap::default(),
            index: None,
            non_finite: false,
            epoch: None,
            keyframe: 0,
            open_keyframes: None,
        }
    }

    /// Closes each cell `keyframes` keyframes after its first point: a closed cell takes no
    /// more points, and, like a full one, only trades its lightest point for a much heavier
    /// one. A surface's cells fill while the robot passes it; a cell still short of points
    /// after that holds what few returns land there (a grazing wall's edge, mixed returns at
    /// a depth edge), and the single returns that keep landing in it from other places, each
    /// carrying its own viewpoint's bias, would grow a halo around the surfaces that pulls
    /// the registration between the map's versions of them.
    pub fn close_cells_after(&mut self, keyframes: u64) {
        self.open_keyframes = Some(keyframes);
    }

    /// Sets the keyframe the points added from now on belong to (the clock of
    /// [`Self::close_cells_after`]).
    pub fn set_keyframe(&mut self, keyframe: u64) {
        self.keyframe = keyframe;
    }

    /// Sets the epoch the points added from now on are seen at (a cell remembers the last epoch
    /// a point fell in it, for [`Self::forget_before`]). A map whose epoch is never set keeps
    /// none (each point falling in a full cell would cost a lookup of the cell).
    pub fn set_epoch(&mut self, epoch: u64) {
        self.epoch = Some(epoch);
    }

    /// Drops the cells no point has fallen in since `epoch`: a place not seen for a while,
    /// whose points were placed by a pose estimate that has drifted since, is forgotten rather
    /// than met again out of place after a loop.
    pub fn forget_before(&mut self, epoch: u64) {
        let before = self.cells.len();
        self.cells.retain(|_, cell| cell.seen >= epoch);
        if self.cells.len() != before {
            self.index = GridIndex::build(&self.cells, self.index.take());
        }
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
        self.cells.values().map(Cell::len).sum()
    }

    /// Adds points of weight 1, each to its cell unless the cell is full (the first points seen
    /// stay: a map revisited keeps its oldest, best-anchored points).
    pub fn add(&mut self, points: impl IntoIterator<Item = MapPoint>) {
        self.add_weighted(points.into_iter().map(|p| (p, 1.0)));
    }

    /// Adds points with a weight each (how many returns a mean stands for): a full cell trades
    /// its lightest point for a new one at least `REPLACE_RATIO` times heavier. A wall first
    /// seen from afar, as a few noisy returns per mean, is thus redrawn from near, where a mean
    /// averages many; measured in the default arena, this halves the heading RPE.
    pub fn add_weighted(&mut self, points: impl IntoIterator<Item = (MapPoint, f64)>) {
        self.add_weighted_with(points.into_iter().map(|(p, weight)| (p.xy, weight, p.normal)), |normal| normal);
    }

    /// [`Self::add_weighted`] for points whose normals cost more than the rest: each comes as
    /// its position, weight and whatever `normal` needs to make its normal, which is asked only
    /// of the points the map takes (most of a keyframe's fall into full cells and are dropped).
    pub fn add_weighted_with<T>(
        &mut self,
        points: impl IntoIterator<Item = ([f64; 2], f64, T)>,
        mut normal: impl FnMut(T) -> Option<[f64; 2]>,
    ) {
        // A full cell is judged on the index's copy of its weights (compact, where the cells
        // are spread over the heap), and the index and the cell both take a point that replaces
        // one. A full cell takes no more points, so its place in the index stays right while
        // other cells grow. A point added to a cell (or a new cell) moves the layout: the index
        // is then built again at the end.
        let mut relayout = false;
        for (xy, weight, source) in points {
            let key = VoxelKey::of_inverse(xy, self.inverse_voxel);
            self.non_finite |= !(xy[0].is_finite() && xy[1].is_finite());
            if let Some(index) = self.index.as_mut() {
                let range = index.range(key);
                if range.len() >= self.max_points_per_voxel {
                    let lighter = index.weights.get(range).and_then(lightest);
                    let replaced = lighter.filter(|&(_, w)| weight >= REPLACE_RATIO * w);
                    // The cell itself is looked up only when it changes or its epoch is kept.
                    if replaced.is_some() || self.epoch.is_some() {
                        if let Some(cell) = self.cells.get_mut(&key) {
                            cell.seen = self.epoch.unwrap_or(0);
                            if let Some((i, _)) = replaced {
                                let n = normal(source);
                                index.replace(key, i, xy, n, weight);
                                cell.set(i, xy, n, weight);
                            }
                        }
                    }
                    continue;
                }
            }
            let (capacity, keyframe) = (self.max_points_per_voxel, self.keyframe);
            let cell = self.cells.entry(key).or_insert_with(|| Cell::with_capacity(capacity, keyframe));
            cell.seen = self.epoch.unwrap_or(0);
            let closed = self.open_keyframes.is_some_and(|open| keyframe >= cell.born.saturating_add(open));
            if cell.len() < self.max_points_per_voxel && !closed {
                cell.xy.push(xy);
                cell.normals.push(normal(source));
                cell.weights.push(weight);
                relayout = true;
            } else if let Some((i, w)) = lightest(&cell.weights) {
                // A cell filled by this call (the index is built again), a closed one, or a
                // map without an index. The index's copy of a closed cell is kept in step
                // (a cell not in it, or grown since, has no such point there to change).
                if weight >= REPLACE_RATIO * w {
                    let n = normal(source);
                    cell.set(i, xy, n, weight);
                    if let Some(index) = self.index.as_mut() {
                        index.replace(key, i, xy, n, weight);
                    }
                }
            }
        }
        if relayout {
            self.index = GridIndex::build(&self.cells, self.index.take());
        }
    }

    /// Drops the cells whose first point is farther than `radius_m` from `center`.
    pub fn trim(&mut self, center: [f64; 2], radius_m: f64) {
        // A map whose grid lies within the radius keeps every cell, without visiting them.
        if !self.non_finite && self.index.as_ref().is_some_and(|index| index.within(center, radius_m, self.voxel_m)) {
            return;
        }
        let r2 = radius_m * radius_m;
        let before = self.cells.len();
        self.cells.retain(|_, cell| cell.xy.first().is_some_and(|p| distance2(*p, center) <= r2));
        if self.cells.len() != before {
            self.index = GridIndex::build(&self.cells, self.index.take());
        }
    }

    /// The map point nearest `query` within `max_distance_m` (searching the cells that can
    /// hold one), with its squared distance.
    pub fn nearest(&self, query: [f64; 2], max_distance_m: f64) -> Option<(MapPoint, f64)> {
        match &self.index {
            Some(index) => {
                let (d2, (start, i)) = self.search(query, max_distance_m, |key| index.positions(key))?;
                Some((index.point(start + i)?, d2))
            }
            None => {
                let (d2, (key, i)) = self
                    .search(query, max_distance_m, |key| (key, self.cells.get(&key).map_or(&[][..], |c| &c.xy[..])))?;
                Some((self.cells.get(&key)?.point(i)?, d2))
            }
        }
    }

    /// The squared distance to the map point nearest `query` within `max_distance_m`, and
    /// where it is: the handle `cell` gave its cell's positions with, and its place among them.
    fn search<'a, H: Copy>(
        &'a self,
        query: [f64; 2],
        max_distance_m: f64,
        cell: impl Fn(VoxelKey) -> (H, &'a [[f64; 2]]),
    ) -> Option<(f64, (H, usize))> {
        let size = self.voxel_m;
        let reach = ceil_i32(max_distance_m / size).max(1);
        let home = VoxelKey::of_inverse(query, self.inverse_voxel);
        // Offsets of the query inside its cell, for the distance to each neighbouring cell.
        let fx = query[0] - f64::from(home.0) * size;
        let fy = query[1] - f64::from(home.1) * size;
        // Distance along one axis from the query to the cell `d` cells away (0 for its own).
        let gap = |d: i32, f: f64| -> f64 { (f64::from(d) * size - f).max(f - f64::from(d + 1) * size).max(0.0) };
        // Every cell of ring k lies at least (k − 1) cells and the query's distance to the
        // nearest border of its own cell away: once that exceeds the best distance found, the
        // rings left cannot hold a nearer point.
        let border = fx.min(size - fx).min(fy).min(size - fy).max(0.0);
        // The best so far: its squared distance, and its cell's handle and its place there.
        let mut found: (f64, Option<(H, usize)>) = (max_distance_m * max_distance_m, None);
        let scan = |dx: i32, dy: i32, found: &mut (f64, Option<(H, usize)>)| {
            let (handle, positions) = cell(VoxelKey(home.0.saturating_add(dx), home.1.saturating_add(dy)));
            for (i, p) in positions.iter().enumerate() {
                let d2 = distance2(*p, query);
                if d2 < found.0 {
                    *found = (d2, Some((handle, i)));
                }
            }
        };
        // A cell of a farther ring, unless its gap alone exceeds the best distance.
        let visit = |dx: i32, dy: i32, found: &mut (f64, Option<(H, usize)>)| {
            let (gx, gy) = (gap(dx, fx), gap(dy, fy));
            if gx * gx + gy * gy < found.0 {
                scan(dx, dy, found);
            }
        };
        // Nearest cells first, so that the bound prunes the rest: the query's own cell, its
        // eight neighbours by their squared gaps, then the farther rings.
        scan(0, 0, &mut found);
        let (gx, gy) = ([fx * fx, 0.0, (size - fx) * (size - fx)], [fy * fy, 0.0, (size - fy) * (size - fy)]);
        for (dx, gx2) in (-1..=1).zip(gx) {
            for (dy, gy2) in (-1..=1).zip(gy) {
                if (dx, dy) != (0, 0) && gx2 + gy2 < found.0 {
                    scan(dx, dy, &mut found);
                }
            }
        }
        for ring in 2..=reach {
            let closest = f64::from(ring - 1) * size + border;
            if closest * closest >= found.0 {
                break;
            }
            // The ring's rows, then its columns without the corners.
            for d in -ring..=ring {
                visit(d, -ring, &mut found);
                visit(d, ring, &mut found);
            }
            for d in 1 - ring..ring {
                visit(-ring, d, &mut found);
                visit(ring, d, &mut found);
            }
        }
        Some((found.0, found.1?))
    }

    /// Every point held (any order).
    pub fn points(&self) -> impl Iterator<Item = MapPoint> + '_ {
        self.cells.values().flat_map(|c| c.xy.iter().zip(&c.normals).map(|(&xy, &normal)| MapPoint { xy, normal }))
    }
}

/// The place and weight of the lightest of `weights` (the first of equals).
fn lightest(weights: &[f64]) -> Option<(usize, f64)> {
    weights.iter().copied().enumerate().min_by(|a, b| a.1.total_cmp(&b.1))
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
    fn cells_not_seen_since_an_epoch_are_forgotten_and_a_full_cell_seen_again_stays() {
        let mut map = VoxelMap::new(0.1, 2);
        map.add([point(0.01, 0.01), point(0.02, 0.02), point(1.01, 0.01)]);
        map.set_epoch(5);
        // The first cell is full: the point is not taken, yet the cell has been seen.
        map.add([point(0.03, 0.03), point(2.01, 0.01)]);
        map.forget_before(5);
        let mut kept: Vec<[f64; 2]> = map.points().map(|p| p.xy).collect();
        kept.sort_by(|a, b| a[0].total_cmp(&b[0]));
        assert_eq!(kept, vec![[0.01, 0.01], [0.02, 0.02], [2.01, 0.01]]);
        assert!(map.nearest([1.0, 0.0], 0.2).is_none(), "the search forgets it too");
    }

    #[test]
    fn a_cell_closes_its_keyframes_after_its_first_point_and_then_only_trades_for_heavier() {
        let mut map = VoxelMap::new(0.1, 4);
        map.close_cells_after(2);
        map.add([point(0.01, 0.0)]);
        map.set_keyframe(1);
        map.add([point(0.02, 0.0)]);
        map.set_keyframe(2);
        // Closed: a light point is refused, a new cell beside it is born open.
        map.add_weighted([(point(0.03, 0.0), 1.0), (point(0.51, 0.0), 1.0)]);
        assert_eq!(map.len(), 3);
        map.add([point(0.52, 0.0)]);
        assert_eq!(map.len(), 4, "the new cell is open for its own keyframes");
        // A much heavier point takes a closed cell's lightest point's place, and the search
        // finds it there.
        map.add_weighted([(point(0.04, 0.0), 3.0)]);
        assert_eq!(map.len(), 4);
        let (found, _) = map.nearest([0.04, 0.0], 0.005).expect("the heavier point is in the index");
        assert_eq!(found.xy, [0.04, 0.0]);
        let mut first: Vec<f64> = map.points().filter(|p| p.xy[0] < 0.1).map(|p| p.xy[0]).collect();
        first.sort_by(f64::total_cmp);
        assert_eq!(first.len(), 2);
        assert!(first.contains(&0.04) && (first.contains(&0.01) || first.contains(&0.02)), "{first:?}");
        // Without closing, the same cell keeps filling.
        let mut open = VoxelMap::new(0.1, 4);
        open.add([point(0.01, 0.0)]);
        open.set_keyframe(5);
        open.add([point(0.03, 0.0)]);
        assert_eq!(open.len(), 2);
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
        let held: Vec<MapPoint> = map.points().collect();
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
    fn a_full_cell_trades_its_lightest_point_for_a_much_heavier_one() {
        let mut map = VoxelMap::new(0.1, 2);
        map.add_weighted([(point(0.01, 0.0), 2.0), (point(0.02, 0.0), 5.0)]);
        map.add_weighted([(point(0.03, 0.0), 2.1)]);
        let held = |map: &VoxelMap| {
            let mut xs: Vec<f64> = map.points().map(|p| p.xy[0]).collect();
            xs.sort_by(f64::total_cmp);
            xs
        };
        assert_eq!(held(&map), vec![0.01, 0.02], "2.1 is not heavier enough than 2");
        map.add_weighted([(point(0.04, 0.0), 3.0)]);
        assert_eq!(held(&map), vec![0.02, 0.04], "3 replaces the lightest (2)");
        assert_eq!(map.nearest([0.011, 0.0], 0.05).map(|(p, _)| p.xy), Some([0.02, 0.0]), "the index follows");
        map.trim([5.0, 0.0], 1.0);
        assert!(map.is_empty());
    }

    #[test]
    fn the_index_updated_in_place_equals_one_built_afresh() {
        let mut map = VoxelMap::new(0.05, 3);
        let mut x = 0.321_f64;
        let mut next = || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        for round in 0..300 {
            // Mostly heavier points into a saturated patch (replacements only), now and then
            // a point into a new or unfilled cell (a new layout).
            let spread = if round % 7 == 0 { 0.6 } else { 0.2 };
            let batch: Vec<([f64; 2], f64, usize)> =
                (0..12).map(|i| ([next() * spread, next() * spread], 1.0 + next() * f64::from(round), i)).collect();
            map.add_weighted_with(batch, |i| (i % 3 != 0).then_some([0.0, 1.0]));
            let afresh = GridIndex::build(&map.cells, None);
            assert_eq!(map.index, afresh, "round {round}");
        }
    }

    #[test]
    fn a_normal_is_made_only_for_the_points_the_map_takes() {
        let mut map = VoxelMap::new(0.1, 2);
        let mut asked = Vec::new();
        let points = [([0.01, 0.0], 2.0, 0), ([0.02, 0.0], 2.0, 1), ([0.03, 0.0], 2.0, 2), ([0.04, 0.0], 9.0, 3)];
        map.add_weighted_with(points, |i| {
            asked.push(i);
            Some([0.0, 1.0])
        });
        // The third finds its cell full and not much lighter; the fourth replaces a point.
        assert_eq!(asked, vec![0, 1, 3]);
        assert_eq!(map.len(), 2);
        assert!(map.points().all(|p| p.normal == Some([0.0, 1.0])));
    }

    #[test]
    fn fast_floor_and_ceil_match_the_library() {
        for v in [0.0, -0.0, 0.5, -0.5, 1.0, -1.0, -1.5, 2.999, -2.999, 1e12, -1e12, f64::NAN, f64::INFINITY] {
            assert_eq!(floor_i32(v), v.floor() as i32, "{v}");
            assert_eq!(ceil_i32(v), v.ceil() as i32, "{v}");
        }
    }

    #[test]
    fn a_map_too_wide_for_the_grid_still_searches_by_hash() {
        let mut map = VoxelMap::new(0.05, 4);
        map.add([point(0.0, 0.0), point(1.0e6, 1.0e6), point(0.02, 0.0)]);
        assert!(map.index.is_none(), "a bounding box of 2e7 x 2e7 cells is not laid out");
        let (p, _) = map.nearest([0.019, 0.001], 0.05).expect("found through the hash map");
        assert_eq!(p.xy, [0.02, 0.0]);
        map.trim([0.0, 0.0], 1.0);
        assert!(map.index.is_some(), "once trimmed the grid is back");
        assert_eq!(map.nearest([0.019, 0.001], 0.05).map(|(p, _)| p.xy), Some([0.02, 0.0]));
        assert!(map.nearest([1.0e6, 1.0e6], 0.05).is_none());
    }

    #[test]
    fn trim_skips_only_maps_it_would_keep_whole() {
        let mut x = 0.611_f64;
        let mut next = || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        let sorted = |map: &VoxelMap| {
            let mut xy: Vec<[f64; 2]> = map.points().map(|p| p.xy).collect();
            xy.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
            xy
        };
        let mut skipped = 0;
        for round in 0..200 {
            let mut map = VoxelMap::new(0.05, 3);
            let extent = 0.5 + f64::from(round % 10);
            map.add((0..80).map(|_| point((next() - 0.5) * extent, (next() - 0.5) * extent)));
            let center = [(next() - 0.5) * extent, (next() - 0.5) * extent];
            let radius = next() * extent * 1.2;
            // The same map trimmed by visiting every cell.
            let mut visited = map.clone();
            visited.non_finite = true;
            skipped += usize::from(map.index.as_ref().is_some_and(|i| i.within(center, radius, 0.05)));
            map.trim(center, radius);
            visited.trim(center, radius);
            assert_eq!(sorted(&map), sorted(&visited), "round {round}");
            assert_eq!(map.index, GridIndex::build(&map.cells, None), "round {round}");
        }
        assert!(skipped > 20 && skipped < 180, "both paths taken: {skipped} of 200 skipped");
        // A point with a non-finite coordinate lies in no box: trim visits the cells and drops it.
        let mut map = VoxelMap::new(0.05, 3);
        map.add([point(0.0, 0.0), point(f64::NAN, 0.5)]);
        map.trim([0.0, 0.0], 1.0);
        assert_eq!(map.len(), 1);
    }

    #[test]
    fn trim_drops_far_cells() {
        let mut map = VoxelMap::new(0.1, 4);
        map.add([point(0.0, 0.0), point(5.0, 0.0)]);
        map.trim([0.0, 0.0], 1.0);
        assert_eq!(map.len(), 1);
    }
}
