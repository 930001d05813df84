//! The default arena's figure eight on `datasheet` without the camera, on the seed whose map
//! once grew a halo: the stray single returns that kept landing in the cells a pass had left
//! short of points made the LiDAR's heading hop between two levels half a degree apart, and the
//! fused heading drifted 1.1°/10 m. With cells closed a few keyframes after their first point the
//! run holds the heading RPE the campaign measured (docs/ACCURACY.md), and with them left open
//! it does not.

mod common;

use swarm_eval::replay::replay_configured;
use swarm_protocols::RobotId;
use swarm_sim::metrics::relative_error;
use swarm_sim::script::Trajectory;
use swarm_sim::world::World;

#[test]
fn closed_map_cells_hold_the_figure_eights_heading() {
    let world = World::default_arena().expect("valid");
    let out = common::record_in("figure-eight-seed-5", world, "<default arena>", 180.0, Trajectory::FigureEight, 5);
    let rpe = |open: Option<u64>| {
        let run = replay_configured(
            &out,
            RobotId(1),
            None,
            1,
            None,
            &|config| config.lidar.cell_open_keyframes = open,
            &mut |_, _| {},
        )
        .expect("replays");
        relative_error(&run.fixed_lag, &run.truth, 10.0, 0.05).expect("windows")
    };
    let closed = rpe(Some(10));
    let open = rpe(None);
    eprintln!(
        "RPE without the camera: cells closed {:.3} % {:.2}°/10 m, left open {:.3} % {:.2}°/10 m",
        closed.mean_pct, closed.mean_deg_per_10m, open.mean_pct, open.mean_deg_per_10m
    );
    // Measured 0.038 % and 0.43°/10 m closed, 0.098 % and 1.13°/10 m open.
    assert!(closed.mean_deg_per_10m < 0.65 && closed.mean_pct < 0.07, "{closed:?}");
    assert!(open.mean_deg_per_10m > 1.8 * closed.mean_deg_per_10m, "{open:?} against {closed:?}");
}
