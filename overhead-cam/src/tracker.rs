//! Where to look in the next frame: a search window around each robot's predicted marker (its
//! last image position moved on at its image velocity), a full-frame search every so often and
//! whenever a robot is lost. Full-frame detection of a 1280×720 frame costs more than a 30 Hz
//! frame period on one core here; windows cost a few percent of it.

use std::collections::HashMap;

use nalgebra::Vector2;
use swarm_protocols::Stamp;

use crate::image::Window;

/// Tracking parameters (the `[tracking]` table of the config).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// A full-frame search at least every this many frames (finds robots that entered).
    pub full_search_every: u32,
    /// While a robot is missing, a full-frame search every this many frames.
    pub lost_search_every: u32,
    /// Pixels added around the marker's predicted extent.
    pub margin_px: f64,
    /// Frames a marker may go unseen in its window before its track is dropped.
    pub max_misses: u32,
    /// A full search is spread over this many consecutive frames, one tile of the frame each
    /// (1: the whole frame in one go), so that no frame costs more than a frame period.
    pub full_search_tiles: u32,
    /// Overlap of neighbouring tiles, pixels: at least a marker's extent in the image.
    pub tile_overlap_px: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            full_search_every: 30,
            lost_search_every: 5,
            margin_px: 24.0,
            max_misses: 2,
            full_search_tiles: 4,
            tile_overlap_px: 64,
        }
    }
}

/// What to search in one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum SearchPlan {
    /// The whole frame.
    Full,
    /// Only these windows (possibly none: nothing is tracked and no full search is due).
    Windows(Vec<Window>),
    /// The windows and one tile of a full search spread over several frames.
    Sweep {
        /// Windows, the tile merged in.
        windows: Vec<Window>,
        /// Which tile (0-based) of how many.
        tile: u32,
    },
}

impl SearchPlan {
    /// The windows to search; empty for the whole frame.
    pub fn windows(&self) -> &[Window] {
        match self {
            SearchPlan::Full => &[],
            SearchPlan::Windows(w) | SearchPlan::Sweep { windows: w, .. } => w,
        }
    }

    /// Nothing to search at all.
    pub fn is_idle(&self) -> bool {
        matches!(self, SearchPlan::Windows(w) if w.is_empty())
    }
}

#[derive(Debug, Clone, Copy)]
struct Track {
    centre_px: Vector2<f64>,
    velocity_px_s: Vector2<f64>,
    half_extent_px: f64,
    stamp: Stamp,
    misses: u32,
}

/// Tracks the markers of the robots a camera should see.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    expected: Vec<u32>,
    tracks: HashMap<u32, Track>,
    frames_since_full: u32,
    /// The next tile of a sweep in progress.
    sweep: Option<u32>,
    width: usize,
    height: usize,
}

impl Tracker {
    /// A tracker for the markers `expected` in `width`×`height` frames.
    pub fn new(config: TrackerConfig, expected: &[u32], width: usize, height: usize) -> Self {
        Tracker {
            config,
            expected: expected.to_vec(),
            tracks: HashMap::new(),
            frames_since_full: u32::MAX,
            sweep: None,
            width,
            height,
        }
    }

    /// Markers tracked now.
    pub fn tracked(&self) -> usize {
        self.tracks.len()
    }

    /// The search for a frame captured at `stamp`.
    pub fn plan(&self, stamp: Stamp) -> SearchPlan {
        let lost = self.expected.iter().any(|id| !self.tracks.contains_key(id));
        let due = self.frames_since_full >= self.config.full_search_every.saturating_sub(1)
            || (lost && self.frames_since_full >= self.config.lost_search_every.saturating_sub(1));
        let tiles = self.config.full_search_tiles.max(1);
        let tile = match self.sweep {
            Some(next) => Some(next),
            None if due => Some(0),
            None => None,
        };
        if tiles == 1 && tile.is_some() {
            return SearchPlan::Full;
        }
        let mut windows: Vec<Window> = Vec::new();
        for track in self.tracks.values() {
            let dt = stamp.seconds_since(track.stamp).clamp(0.0, 1.0);
            let predicted = track.centre_px + track.velocity_px_s * dt;
            // Room for the prediction to be off by half the motion since the last sighting.
            let half = track.half_extent_px + self.config.margin_px + 0.5 * track.velocity_px_s.norm() * dt;
            if let Some(window) = Window::around(predicted.x, predicted.y, half, self.width, self.height) {
                windows.push(window);
            }
        }
        match tile {
            Some(tile) => {
                windows.push(self.tile(tile, tiles));
                SearchPlan::Sweep { windows: merge_overlapping(windows), tile }
            }
            None => SearchPlan::Windows(merge_overlapping(windows)),
        }
    }

    /// Tile `index` of a `tiles`-tile grid over the frame, with the configured overlap.
    fn tile(&self, index: u32, tiles: u32) -> Window {
        let (w, h) = (self.width as f64, self.height as f64);
        // Columns: the divisor of `tiles` nearest to square tiles.
        let ideal = (f64::from(tiles) * w / h.max(1.0)).sqrt();
        let cols = (1..=tiles)
            .filter(|c| tiles % c == 0)
            .min_by(|a, b| (f64::from(*a) - ideal).abs().total_cmp(&(f64::from(*b) - ideal).abs()))
            .unwrap_or(1);
        let rows = tiles / cols;
        let (col, row) = (index % cols, (index / cols).min(rows - 1));
        let overlap = self.config.tile_overlap_px as f64 / 2.0;
        let span = |i: u32, n: u32, size: f64| {
            let lo = (f64::from(i) * size / f64::from(n) - overlap).max(0.0).floor();
            let hi = (f64::from(i + 1) * size / f64::from(n) + overlap).min(size).ceil();
            (lo as usize, (hi - lo) as usize)
        };
        let (x, width) = span(col, cols, w);
        let (y, height) = span(row, rows, h);
        Window { x, y, width, height }
    }

    /// What the frame's search found: marker id and its corners in pixels.
    pub fn update(&mut self, stamp: Stamp, plan: &SearchPlan, found: &[(u32, [Vector2<f64>; 4])]) {
        let tiles = self.config.full_search_tiles.max(1);
        self.frames_since_full = match plan {
            SearchPlan::Full => 0,
            SearchPlan::Sweep { tile, .. } if tile + 1 >= tiles => {
                self.sweep = None;
                0
            }
            SearchPlan::Sweep { tile, .. } => {
                self.sweep = Some(tile + 1);
                self.frames_since_full.saturating_add(1)
            }
            SearchPlan::Windows(_) => self.frames_since_full.saturating_add(1),
        };
        for track in self.tracks.values_mut() {
            track.misses += 1;
        }
        for (id, corners) in found {
            let centre = corners.iter().sum::<Vector2<f64>>() / 4.0;
            let half_extent = corners.iter().map(|c| (c - centre).amax()).fold(0.0, f64::max);
            let track = self.tracks.entry(*id).or_insert(Track {
                centre_px: centre,
                velocity_px_s: Vector2::zeros(),
                half_extent_px: half_extent,
                stamp,
                misses: 0,
            });
            let dt = stamp.seconds_since(track.stamp);
            if dt > 1e-4 {
                let measured = (centre - track.centre_px) / dt;
                track.velocity_px_s =
                    if track.misses <= 1 { 0.5 * track.velocity_px_s + 0.5 * measured } else { measured };
            }
            track.centre_px = centre;
            track.half_extent_px = half_extent;
            track.stamp = stamp;
            track.misses = 0;
        }
        let max_misses = self.config.max_misses;
        self.tracks.retain(|_, t| t.misses <= max_misses);
    }
}

/// Windows that overlap become their bounding box, so no marker is detected twice.
fn merge_overlapping(mut windows: Vec<Window>) -> Vec<Window> {
    let overlaps = |a: &Window, b: &Window| {
        a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height
    };
    let mut merged = true;
    while merged {
        merged = false;
        'outer: for i in 0..windows.len() {
            for j in i + 1..windows.len() {
                if overlaps(&windows[i], &windows[j]) {
                    let (a, b) = (windows[i], windows[j]);
                    let x = a.x.min(b.x);
                    let y = a.y.min(b.y);
                    let union = Window {
                        x,
                        y,
                        width: (a.x + a.width).max(b.x + b.width) - x,
                        height: (a.y + a.height).max(b.y + b.height) - y,
                    };
                    windows[i] = union;
                    windows.swap_remove(j);
                    merged = true;
                    break 'outer;
                }
            }
        }
    }
    windows
}

#[cfg(test)]
mod tests {
    use super::*;

    const FRAME_NS: u64 = 33_333_333;

    fn square(cx: f64, cy: f64) -> [Vector2<f64>; 4] {
        [
            Vector2::new(cx - 16.0, cy - 16.0),
            Vector2::new(cx + 16.0, cy - 16.0),
            Vector2::new(cx + 16.0, cy + 16.0),
            Vector2::new(cx - 16.0, cy + 16.0),
        ]
    }

    fn whole_frame() -> TrackerConfig {
        TrackerConfig { full_search_tiles: 1, ..TrackerConfig::default() }
    }

    #[test]
    fn windows_follow_a_moving_marker_between_full_searches() {
        let mut tracker = Tracker::new(whole_frame(), &[1], 1280, 720);
        assert_eq!(tracker.plan(Stamp(0)), SearchPlan::Full, "nothing tracked yet");
        let mut fulls = 0;
        for frame in 0..90u64 {
            let stamp = Stamp(frame * FRAME_NS);
            let plan = tracker.plan(stamp);
            let cx = 300.0 + 6.0 * frame as f64; // 180 px/s
            if let SearchPlan::Windows(windows) = &plan {
                assert_eq!(windows.len(), 1);
                let w = windows[0];
                assert!(
                    (w.x as f64) < cx - 16.0 && ((w.x + w.width) as f64) > cx + 16.0,
                    "frame {frame}: marker at {cx} outside {w:?}"
                );
                assert!(w.area() < 120 * 120, "window too large: {w:?}");
            } else {
                fulls += 1;
            }
            tracker.update(stamp, &plan, &[(1, square(cx, 200.0))]);
        }
        assert_eq!(fulls, 3, "one full search per 30 frames");
    }

    #[test]
    fn a_lost_marker_brings_full_searches_back() {
        let mut tracker = Tracker::new(whole_frame(), &[1, 2], 1280, 720);
        let plan = tracker.plan(Stamp(0));
        tracker.update(Stamp(0), &plan, &[(1, square(100.0, 100.0))]);
        let mut plans = Vec::new();
        for frame in 1..=10 {
            let plan = tracker.plan(Stamp(frame * FRAME_NS));
            tracker.update(Stamp(frame * FRAME_NS), &plan, &[(1, square(100.0, 100.0))]);
            plans.push(plan == SearchPlan::Full);
        }
        // Robot 2 is missing: a full search every 5 frames.
        assert_eq!(plans.iter().filter(|&&f| f).count(), 2, "{plans:?}");
    }

    #[test]
    fn an_unseen_track_is_dropped() {
        let mut tracker = Tracker::new(TrackerConfig::default(), &[1], 1280, 720);
        let plan = tracker.plan(Stamp(0));
        tracker.update(Stamp(0), &plan, &[(1, square(100.0, 100.0))]);
        for frame in 1..=3 {
            let plan = tracker.plan(Stamp(frame * FRAME_NS));
            tracker.update(Stamp(frame * FRAME_NS), &plan, &[]);
        }
        assert_eq!(tracker.tracked(), 0);
    }

    #[test]
    fn a_sweep_covers_the_frame_in_overlapping_tiles_over_consecutive_frames() {
        let config = TrackerConfig::default();
        let mut tracker = Tracker::new(config, &[1], 1280, 720);
        let mut tiles = Vec::new();
        for frame in 0..4 {
            let plan = tracker.plan(Stamp(frame * FRAME_NS));
            match &plan {
                SearchPlan::Sweep { windows, tile } => {
                    assert_eq!(*tile, frame as u32);
                    tiles.push(windows[0]);
                }
                other => panic!("frame {frame}: {other:?}"),
            }
            tracker.update(Stamp(frame * FRAME_NS), &plan, &[]);
        }
        assert!(tracker.plan(Stamp(4 * FRAME_NS)).is_idle(), "the sweep is over and nothing is tracked");
        // Every pixel in some tile, and every 64-px square wholly inside one.
        for v in (0..720).step_by(8) {
            for u in (0..1280).step_by(8) {
                let inside =
                    |w: &Window, x: usize, y: usize| x >= w.x && x < w.x + w.width && y >= w.y && y < w.y + w.height;
                assert!(tiles.iter().any(|t| inside(t, u, v)), "({u}, {v}) in no tile: {tiles:?}");
                let (u1, v1) = ((u + 63).min(1279), (v + 63).min(719));
                assert!(
                    tiles.iter().any(|t| inside(t, u, v) && inside(t, u1, v1)),
                    "a marker at ({u}, {v}) is split: {tiles:?}"
                );
            }
        }
        let largest = tiles.iter().map(Window::area).max().expect("tiles");
        assert!(largest < 1280 * 720 / 3, "tile of {largest} px");
    }

    #[test]
    fn overlapping_windows_merge() {
        let a = Window { x: 0, y: 0, width: 50, height: 50 };
        let b = Window { x: 40, y: 40, width: 50, height: 50 };
        let c = Window { x: 500, y: 500, width: 10, height: 10 };
        let merged = merge_overlapping(vec![a, b, c]);
        assert_eq!(merged.len(), 2);
        assert!(merged.contains(&Window { x: 0, y: 0, width: 90, height: 90 }));
    }
}
