//! How much faster than real time the simulator runs: one sim second of the default arena (three
//! robots, each with a 3,200-point LiDAR at 10 Hz, wheel readings at 50 Hz, physics at 1 kHz),
//! the robots driving figure eights through the wheel speed loop. Real time is 1 s per
//! iteration; the speed-up is 1 s divided by the time reported. The cluttered world (four robots,
//! 22 wall and obstacle edges, three cylinders) shows how the cost grows with the scene.

use criterion::{criterion_group, criterion_main, Criterion};
use swarm_protocols::Stamp;
use swarm_sim::engine::{Sim, SimConfig};
use swarm_sim::script::{ScriptConfig, ScriptedDriver, Trajectory};
use swarm_sim::world::World;

fn one_sim_second_of(c: &mut Criterion, name: &str, world: World) {
    let config = SimConfig::default();
    let mut driver =
        ScriptedDriver::new(&world, Trajectory::FigureEight, ScriptConfig::default(), &config).expect("valid world");
    let mut sim = Sim::new(world, config).expect("valid config");
    let mut out = Vec::new();
    c.bench_function(name, |b| {
        b.iter(|| {
            out.clear();
            let until = Stamp(sim.now().0 + 1_000_000_000);
            driver.run(&mut sim, until, &mut out).expect("commands apply");
            out.len()
        })
    });
}

fn one_sim_second(c: &mut Criterion) {
    let default = World::default_arena().expect("the default arena is valid");
    one_sim_second_of(c, "default arena, 3 robots with LiDAR: 1 s of sim time", default);
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/cluttered.toml");
    let cluttered = World::load(&path).expect("the cluttered world is valid");
    one_sim_second_of(c, "cluttered world, 4 robots with LiDAR: 1 s of sim time", cluttered);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = one_sim_second
}
criterion_main!(benches);
