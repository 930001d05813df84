//! The world file (TOML): the arena's walls, obstacles, cylinders and robots with their start
//! poses and markers. The `map` frame has its origin at the arena's centre, x along its width.

use std::path::Path;

use serde::Deserialize;
use swarm_protocols::{Point2, Pose2, RobotId};

use crate::geometry::{Circle, Scene, Segment};

/// The default arena of seed 003 (2.1 m × 1.4 m, three robots, one target cylinder).
pub const DEFAULT_WORLD_TOML: &str = include_str!("../worlds/default.toml");

/// What is wrong with a world file.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The file could not be read.
    #[error("cannot read world file {path}: {source}")]
    Read {
        /// The path.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML does not parse or lacks a key.
    #[error("world file {path}: {detail}")]
    Parse {
        /// The path (or `<default>`).
        path: String,
        /// What the TOML parser said, with the line.
        detail: String,
    },
    /// A value breaks a rule of the world.
    #[error("world file {path}: {detail}")]
    Invalid {
        /// The path (or `<default>`).
        path: String,
        /// What is wrong.
        detail: String,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldFile {
    name: String,
    arena: ArenaFile,
    #[serde(default)]
    obstacles: Vec<ObstacleFile>,
    #[serde(default)]
    cylinders: Vec<CylinderFile>,
    #[serde(default)]
    robots: Vec<RobotFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ArenaFile {
    width_m: f64,
    height_m: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObstacleFile {
    name: String,
    polygon: Vec<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CylinderFile {
    name: String,
    center: [f64; 2],
    radius_m: f64,
    #[serde(default)]
    target: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    id: u32,
    marker_id: u32,
    start: [f64; 3],
    #[serde(default = "default_robot_radius")]
    radius_m: f64,
    #[serde(default = "default_marker_height")]
    marker_height_m: f64,
}

fn default_robot_radius() -> f64 {
    0.1
}

fn default_marker_height() -> f64 {
    0.15
}

/// A polygonal obstacle.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Its name.
    pub name: String,
    /// Corners in order.
    pub polygon: Vec<Point2>,
}

/// A cylinder standing in the arena.
#[derive(Debug, Clone, PartialEq)]
pub struct Cylinder {
    /// Its name.
    pub name: String,
    /// Its footprint.
    pub circle: Circle,
    /// Whether it is the object the swarm must surround.
    pub target: bool,
}

/// A robot and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSpec {
    /// Its id.
    pub id: RobotId,
    /// The id of the marker on its top.
    pub marker_id: u32,
    /// `map_from_base` at the start.
    pub start: Pose2,
    /// Radius of its round body.
    pub radius_m: f64,
    /// Height of its marker above the floor.
    pub marker_height_m: f64,
}

/// A loaded, validated world.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// Its name.
    pub name: String,
    /// Arena width (x) in metres.
    pub width_m: f64,
    /// Arena height (y) in metres.
    pub height_m: f64,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Cylinders.
    pub cylinders: Vec<Cylinder>,
    /// Robots.
    pub robots: Vec<RobotSpec>,
}

fn finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}

impl World {
    /// The default arena.
    pub fn default_arena() -> Result<Self, WorldError> {
        Self::from_toml(DEFAULT_WORLD_TOML, "<default>")
    }

    /// Loads a world file.
    pub fn load(path: &Path) -> Result<Self, WorldError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| WorldError::Read { path: path.display().to_string(), source })?;
        Self::from_toml(&text, &path.display().to_string())
    }

    /// Parses and validates world TOML; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &str) -> Result<Self, WorldError> {
        let file: WorldFile = toml::from_str(text)
            .map_err(|err| WorldError::Parse { path: origin.to_owned(), detail: err.to_string() })?;
        let invalid = |detail: String| WorldError::Invalid { path: origin.to_owned(), detail };
        let ArenaFile { width_m, height_m } = file.arena;
        if !(finite(&[width_m, height_m]) && width_m > 0.0 && height_m > 0.0) {
            return Err(invalid(format!("arena must be positive, got {width_m} m × {height_m} m")));
        }
        let inside = |x: f64, y: f64| x.abs() < width_m / 2.0 && y.abs() < height_m / 2.0;
        let mut obstacles = Vec::new();
        for o in file.obstacles {
            if o.polygon.len() < 3 || !o.polygon.iter().all(|p| finite(p)) {
                return Err(invalid(format!("obstacle {:?} needs at least 3 finite corners", o.name)));
            }
            obstacles
                .push(Obstacle { name: o.name, polygon: o.polygon.iter().map(|p| Point2::new(p[0], p[1])).collect() });
        }
        let mut cylinders = Vec::new();
        for c in file.cylinders {
            if !(finite(&c.center) && c.radius_m.is_finite() && c.radius_m > 0.0 && inside(c.center[0], c.center[1])) {
                return Err(invalid(format!(
                    "cylinder {:?} must have a positive radius and stand inside the arena",
                    c.name
                )));
            }
            cylinders.push(Cylinder {
                name: c.name,
                circle: Circle { center: Point2::new(c.center[0], c.center[1]), radius_m: c.radius_m },
                target: c.target,
            });
        }
        let mut robots: Vec<RobotSpec> = Vec::new();
        for r in file.robots {
            if robots.iter().any(|other| other.id.0 == r.id) {
                return Err(invalid(format!("robot id {} appears twice", r.id)));
            }
            if robots.iter().any(|other| other.marker_id == r.marker_id) {
                return Err(invalid(format!("marker id {} is on two robots", r.marker_id)));
            }
            if !(finite(&r.start) && inside(r.start[0], r.start[1]) && r.radius_m > 0.0 && r.marker_height_m >= 0.0) {
                return Err(invalid(format!("robot {} must start inside the arena with a positive radius", r.id)));
            }
            robots.push(RobotSpec {
                id: RobotId(r.id),
                marker_id: r.marker_id,
                start: Pose2::new(r.start[0], r.start[1], r.start[2]),
                radius_m: r.radius_m,
                marker_height_m: r.marker_height_m,
            });
        }
        Ok(World { name: file.name, width_m, height_m, obstacles, cylinders, robots })
    }

    /// Every straight edge a ray can hit: the four walls and each obstacle's edges.
    pub fn segments(&self) -> Vec<Segment> {
        let (w, h) = (self.width_m / 2.0, self.height_m / 2.0);
        let corners = [Point2::new(-w, -h), Point2::new(w, -h), Point2::new(w, h), Point2::new(-w, h)];
        let mut out: Vec<Segment> = (0..4).map(|i| Segment { a: corners[i], b: corners[(i + 1) % 4] }).collect();
        for obstacle in &self.obstacles {
            let n = obstacle.polygon.len();
            out.extend((0..n).map(|i| Segment { a: obstacle.polygon[i], b: obstacle.polygon[(i + 1) % n] }));
        }
        out
    }

    /// The static things of the world: walls, obstacle edges and cylinders.
    pub fn scene(&self) -> Scene {
        Scene { segments: self.segments(), circles: self.cylinders.iter().map(|c| c.circle).collect() }
    }

    /// The robot with this id.
    pub fn robot(&self, id: RobotId) -> Option<&RobotSpec> {
        self.robots.iter().find(|r| r.id == id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_arena_is_seed_003s() {
        let world = World::default_arena().expect("the shipped world is valid");
        assert_eq!((world.width_m, world.height_m), (2.1, 1.4));
        assert_eq!(world.robots.len(), 3);
        assert_eq!(world.cylinders.iter().filter(|c| c.target).count(), 1);
        assert_eq!(world.segments().len(), 4 + world.obstacles.iter().map(|o| o.polygon.len()).sum::<usize>());
    }

    #[test]
    fn cluttered_world_loads() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/cluttered.toml");
        let world = World::load(&path).expect("the shipped world is valid");
        assert!(world.obstacles.len() >= 4 && world.robots.len() >= 3);
    }

    #[test]
    fn a_missing_key_is_named() {
        let err = World::from_toml("name = \"x\"\n[arena]\nwidth_m = 2.0\n", "test.toml").unwrap_err();
        assert!(err.to_string().contains("height_m"), "{err}");
    }

    #[test]
    fn an_unknown_key_is_refused() {
        let err =
            World::from_toml("name = \"x\"\n[arena]\nwidth_m = 2.0\nheight_m = 1.0\ncolour = 3\n", "t").unwrap_err();
        assert!(err.to_string().contains("colour"), "{err}");
    }

    #[test]
    fn a_robot_outside_the_arena_is_refused() {
        let text = "name = \"x\"\n[arena]\nwidth_m = 2.0\nheight_m = 1.0\n[[robots]]\nid = 1\nmarker_id = 1\nstart = [5.0, 0.0, 0.0]\n";
        assert!(matches!(World::from_toml(text, "t"), Err(WorldError::Invalid { .. })));
    }

    #[test]
    fn duplicate_robot_ids_are_refused() {
        let robot = "[[robots]]\nid = 1\nmarker_id = {m}\nstart = [0.0, 0.0, 0.0]\n";
        let text = format!(
            "name = \"x\"\n[arena]\nwidth_m = 2.0\nheight_m = 1.0\n{}{}",
            robot.replace("{m}", "1"),
            robot.replace("{m}", "2")
        );
        let err = World::from_toml(&text, "t").unwrap_err();
        assert!(err.to_string().contains("twice"), "{err}");
    }
}
