//! How long the master's formation plan takes in the cluttered world (sim/worlds/cluttered.toml,
//! 5 × 3.5 m, three boxes, the L-shaped wall as six edges, two posts): three robots from their
//! start poses to a ring around the target, every ring rotation tried. The master plans inside
//! its agent's loop, so every input waits for the plan: a plan long against the election's
//! leases (hundreds of milliseconds) stalls the agents (see docs/PERFORMANCE.md). Also one
//! search path across the floor, as a searching robot plans it.

use criterion::{criterion_group, criterion_main, Criterion};
use swarm_consensus::formation::{plan, FormationConfig};
use swarm_consensus::paths::{ArenaMap, FreeGrid, Obstacle, PlannerConfig};

/// The cluttered world as `swarm-sim demo` writes it into the agents' task config.
fn cluttered() -> ArenaMap {
    let rect = |x0, y0, x1, y1| Obstacle::Rect { min: [x0, y0], max: [x1, y1] };
    let mut obstacles = vec![rect(-1.6, 0.6, -1.1, 1.1), rect(0.4, -1.5, 1.8, -1.2), rect(-0.2, -0.3, 0.1, 0.0)];
    obstacles.push(Obstacle::Circle { centre: [2.0, -0.5], radius_m: 0.15 });
    obstacles.push(Obstacle::Circle { centre: [-2.0, -1.2], radius_m: 0.05 });
    let corners = [[1.0, 0.3], [1.2, 0.3], [1.2, 1.3], [2.0, 1.3], [2.0, 1.5], [1.0, 1.5], [1.0, 0.3]];
    obstacles.extend(corners.windows(2).map(|w| Obstacle::Segment { a: w[0], b: w[1] }));
    ArenaMap { bounds: [-2.5, -1.75, 2.5, 1.75], obstacles }
}

fn formation_plan(c: &mut Criterion) {
    let map = cluttered();
    let starts = [[-2.0, 0.0], [0.0, -0.9], [1.6, 0.6]];
    let (formation, planner) = (FormationConfig::default(), PlannerConfig::default());
    c.bench_function("cluttered world: formation plan, 3 robots, 24 ring rotations", |b| {
        b.iter(|| plan(&map, [-0.5, 1.0], 0.08, &starts, &formation, &planner).expect("a plan"))
    });
    c.bench_function("cluttered world: one path across the floor (grid and search)", |b| {
        b.iter(|| {
            let grid = FreeGrid::new(&map, 0.1, &[], &planner);
            grid.path([1.6, 0.6], [-2.0, -0.6]).expect("a path")
        })
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = formation_plan
}
criterion_main!(benches);
