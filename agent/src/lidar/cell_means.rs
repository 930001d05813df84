//! Cell means of a cloud: the mean of the points in each square cell, in the order the cells are
//! first met (a scan in bearing order stays in bearing order). Averaging the dense returns of a
//! cell divides their range noise by the square root of their number.
//!
//! [`CellMeans`] keeps a dense grid from call to call: over the box of a scan's cells each point
//! finds its cell by one index, where a hash map costs a probe and an insertion for every new
//! cell. The grid is left clean after every call (only the cells used are reset), so a call costs
//! nothing for the cells it does not touch. Clouds too wide for the grid are hashed.

use crate::lidar::voxel::{VoxelHashMap, VoxelKey};

/// Cells the dense grid may span (16 MB of indices); wider clouds are hashed.
const MAX_GRID_CELLS: i64 = 1 << 22;

/// An unused cell of the grid.
const EMPTY: u32 = u32::MAX;

/// Scratch space for cell means, reused from call to call.
#[derive(Debug, Default)]
pub struct CellMeans {
    /// The index in the output of each grid cell's mean, `EMPTY` for none.
    grid: Vec<u32>,
    /// The cell of each point of the cloud at hand.
    keys: Vec<VoxelKey>,
    /// The grid cells the call at hand used, to reset.
    used: Vec<usize>,
    /// The sum and count of each cell met, in the order met, of the call at hand.
    sums: Vec<([f64; 2], f64)>,
}

/// A copy keeps the room of the original's buffers (a copy of an odometry registers its next
/// scan as the original would, without growing them again); the scratch contents are not
/// copied, as no call reads them (the grid is always clean).
impl Clone for CellMeans {
    fn clone(&self) -> Self {
        Self {
            grid: self.grid.clone(),
            keys: Vec::with_capacity(self.keys.capacity()),
            used: Vec::with_capacity(self.used.capacity()),
            sums: Vec::with_capacity(self.sums.capacity()),
        }
    }
}

impl CellMeans {
    /// The mean of the points in each cell of `size` metres, with the number of points behind
    /// it, in the order the cells are first met.
    pub fn counted(&mut self, points: &[[f64; 2]], size: f64) -> Vec<([f64; 2], usize)> {
        self.each_mean(points, size, |mean, n| (mean, n))
    }

    /// The mean of the points in each cell of `size` metres, in the order the cells are first met.
    pub fn means(&mut self, points: &[[f64; 2]], size: f64) -> Vec<[f64; 2]> {
        self.each_mean(points, size, |mean, _| mean)
    }

    /// `out` of each cell's mean and number of points, in the order the cells are first met.
    fn each_mean<T>(&mut self, points: &[[f64; 2]], size: f64, out: impl Fn([f64; 2], usize) -> T) -> Vec<T> {
        let inverse = 1.0 / size;
        let mean = |&(sum, n): &([f64; 2], f64)| out([sum[0] / n, sum[1] / n], n as usize);
        if self.dense(points, inverse) {
            self.sums.iter().map(mean).collect()
        } else {
            hashed(points, inverse).iter().map(mean).collect()
        }
    }

    /// Sums and counts per cell over the dense grid (left clean), into `sums`; `false` when the
    /// points' cells span too wide a box.
    fn dense(&mut self, points: &[[f64; 2]], inverse: f64) -> bool {
        // The points' cells and the box around them.
        self.keys.clear();
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for p in points {
            let key = VoxelKey::of_inverse(*p, inverse);
            lo = (lo.0.min(key.0), lo.1.min(key.1));
            hi = (hi.0.max(key.0), hi.1.max(key.1));
            self.keys.push(key);
        }
        let (width, height) = (i64::from(hi.0) - i64::from(lo.0) + 1, i64::from(hi.1) - i64::from(lo.1) + 1);
        if points.is_empty() || width * height > MAX_GRID_CELLS || u32::try_from(points.len()).is_err() {
            return false;
        }
        let tiles = Tiles::new(width, height);
        let Ok(cells) = usize::try_from(tiles.cells()) else {
            return false;
        };
        if self.grid.len() < cells {
            self.grid.resize(cells, EMPTY);
        }
        let mut sums = std::mem::take(&mut self.sums);
        sums.clear();
        let mut used = std::mem::take(&mut self.used);
        used.clear();
        // Returns in bearing order come in runs within one cell: the run's cell sum is carried
        // along and stored when the run ends (the same additions in the same order), so only
        // the first point of a run looks its cell up.
        let mut run: Option<(VoxelKey, usize)> = None;
        let mut carried = ([0.0, 0.0], 0.0);
        for (key, p) in self.keys.iter().zip(points) {
            if run.is_none_or(|(k, _)| k != *key) {
                if let Some(sum) = run.and_then(|(_, at)| sums.get_mut(at)) {
                    *sum = carried;
                }
                // Inside the grid: the box holds every key.
                let slot = tiles.slot(i64::from(key.0) - i64::from(lo.0), i64::from(key.1) - i64::from(lo.1));
                let Some((slot, cell)) =
                    usize::try_from(slot).ok().and_then(|slot| self.grid.get_mut(slot).map(|c| (slot, c)))
                else {
                    run = None;
                    continue;
                };
                if *cell == EMPTY {
                    *cell = sums.len() as u32;
                    sums.push(([0.0, 0.0], 0.0));
                    used.push(slot);
                }
                let at = *cell as usize;
                carried = sums.get(at).copied().unwrap_or_default();
                run = Some((*key, at));
            }
            add(&mut carried, p);
        }
        if let Some(sum) = run.and_then(|(_, at)| sums.get_mut(at)) {
            *sum = carried;
        }
        for &slot in &used {
            self.grid[slot] = EMPTY;
        }
        self.used = used;
        self.sums = sums;
        true
    }
}

/// The grid's layout: square tiles of `TILE` × `TILE` cells, each tile one run of the grid, so
/// that the cells around a point (a wall seen along either axis) share cache lines.
#[derive(Debug, Clone, Copy)]
struct Tiles {
    /// Tiles per row.
    across: i64,
    /// Rows of tiles.
    down: i64,
}

/// Cells on a side of a tile (16 cells of 4 bytes: one cache line).
const TILE: i64 = 4;

impl Tiles {
    /// The tiles covering `width` × `height` cells.
    fn new(width: i64, height: i64) -> Self {
        Self { across: (width + TILE - 1) / TILE, down: (height + TILE - 1) / TILE }
    }

    /// Cells in all the tiles.
    fn cells(self) -> i64 {
        self.across * self.down * TILE * TILE
    }

    /// The grid position of the cell `(x, y)` cells from the box's corner.
    fn slot(self, x: i64, y: i64) -> i64 {
        (y.div_euclid(TILE) * self.across + x.div_euclid(TILE)) * (TILE * TILE)
            + y.rem_euclid(TILE) * TILE
            + x.rem_euclid(TILE)
    }
}

/// Sums and counts per cell through a hash map, for clouds too wide for the grid.
fn hashed(points: &[[f64; 2]], inverse: f64) -> Vec<([f64; 2], f64)> {
    let mut cells: VoxelHashMap<usize> = VoxelHashMap::default();
    let mut sums: Vec<([f64; 2], f64)> = Vec::new();
    for p in points {
        let index = *cells.entry(VoxelKey::of_inverse(*p, inverse)).or_insert_with(|| {
            sums.push(([0.0, 0.0], 0.0));
            sums.len() - 1
        });
        add(&mut sums[index], p);
    }
    sums
}

/// Adds `p` to a cell's sum and count.
fn add((sum, n): &mut ([f64; 2], f64), p: &[f64; 2]) {
    sum[0] += p[0];
    sum[1] += p[1];
    *n += 1.0;
}

/// [`CellMeans::means`] with scratch space of its own.
pub fn downsample_mean(points: &[[f64; 2]], size: f64) -> Vec<[f64; 2]> {
    CellMeans::default().means(points, size)
}

/// [`CellMeans::counted`] with scratch space of its own.
pub fn downsample_mean_counted(points: &[[f64; 2]], size: f64) -> Vec<([f64; 2], usize)> {
    CellMeans::default().counted(points, size)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_average_each_cell_in_first_seen_order() {
        let points = [[0.11, 0.0], [0.01, 0.01], [0.03, 0.03], [0.13, 0.02]];
        let means = downsample_mean(&points, 0.1);
        assert_eq!(means.len(), 2);
        assert!((means[0][0] - 0.12).abs() < 1e-12 && (means[0][1] - 0.01).abs() < 1e-12);
        assert!((means[1][0] - 0.02).abs() < 1e-12 && (means[1][1] - 0.02).abs() < 1e-12);
    }

    #[test]
    fn the_grid_and_the_hash_give_the_same_means_and_the_grid_stays_clean() {
        let mut x = 0.377_f64;
        let mut next = || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        let mut scratch = CellMeans::default();
        for round in 0..20 {
            // Clouds of different extents and offsets, negative coordinates included.
            let scale = 0.5 + f64::from(round) * 0.3;
            let points: Vec<[f64; 2]> = (0..500).map(|_| [(next() - 0.6) * scale, (next() - 0.3) * scale]).collect();
            for size in [0.02, 0.03, 0.1] {
                let dense = scratch.counted(&points, size);
                let hash: Vec<([f64; 2], usize)> =
                    hashed(&points, 1.0 / size).into_iter().map(|(s, n)| ([s[0] / n, s[1] / n], n as usize)).collect();
                assert_eq!(dense, hash, "round {round}, cells of {size} m");
                assert!(scratch.grid.iter().all(|&g| g == EMPTY), "every cell reset");
            }
        }
    }

    #[test]
    fn runs_of_points_in_one_cell_sum_as_the_hash_does_to_the_bit() {
        // A scan-like polyline: long runs within a cell, cells left and met again later.
        let points: Vec<[f64; 2]> = (0..2000)
            .map(|k| {
                let a = f64::from(k) * 0.0057;
                let r = 0.8 + 0.3 * (3.0 * a).sin();
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let mut scratch = CellMeans::default();
        for size in [0.02, 0.03, 0.5] {
            let dense = scratch.counted(&points, size);
            let hash: Vec<([f64; 2], usize)> =
                hashed(&points, 1.0 / size).into_iter().map(|(s, n)| ([s[0] / n, s[1] / n], n as usize)).collect();
            assert_eq!(dense, hash, "cells of {size} m");
            assert!(dense.iter().any(|(_, n)| *n > 3), "runs of several points per cell");
        }
    }

    #[test]
    fn clouds_too_wide_are_hashed_and_a_nan_falls_in_cell_zero() {
        let mut scratch = CellMeans::default();
        let wide = [[0.0, 0.0], [1.0e5, 1.0e5], [0.01, 0.0]];
        let means = scratch.counted(&wide, 0.05);
        assert_eq!(means.len(), 2);
        assert_eq!(means[0], ([0.005, 0.0], 2));
        assert!(scratch.grid.is_empty(), "no grid of 4e12 cells");
        // A NaN coordinate falls in cell 0 (as the cast makes it), whichever way it is binned.
        let with_nan = [[0.0, 0.0], [f64::NAN, 1.0], [0.01, 0.0]];
        assert_eq!(scratch.counted(&with_nan, 0.05).len(), 2);
        assert!(scratch.counted(&[], 0.05).is_empty());
    }
}
