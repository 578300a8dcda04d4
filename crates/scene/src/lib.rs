//! # parallax-scene — the scenario description
//!
//! Owns the scene file format (TOML): what a scenario contains (ground, obstacles and their
//! motion, robot, stereo rig, detector / controller parameters, duration, seed), its
//! defaults, and its validation with `file:line:col` errors.
//!
//! Must not: simulate, render or detect anything, or depend on any other stage. Every later
//! stage reads a [`Scene`]; none of them reads TOML.
//!
//! Coordinates: world frame is right-handed, Z up, ground plane `z = 0`; the robot starts at
//! `robot.start` facing +X. Units are SI (metres, seconds, kilograms) unless a name says
//! otherwise (`_deg`, `_px`, `_hz`).

use serde::{Deserialize, Serialize};
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// A whole scenario, as read from a scene file, with every default filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name used in recordings and reports.
    #[serde(default = "default_name")]
    pub name: String,
    /// Seed of every random choice of the run (procedural textures today).
    #[serde(default)]
    pub seed: u64,
    /// Simulated time after which the run ends if nothing else ended it (s).
    #[serde(default = "default_duration")]
    pub duration_s: f64,
    #[serde(default)]
    pub physics: Physics,
    #[serde(default)]
    pub ground: Ground,
    #[serde(default)]
    pub light: Light,
    #[serde(default)]
    pub robot: Robot,
    #[serde(default)]
    pub rig: Rig,
    #[serde(default)]
    pub detector: Detector,
    #[serde(default)]
    pub controller: Controller,
    /// Static and moving obstacles; `[[obstacle]]` tables in the file.
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<Obstacle>,
}

fn default_name() -> String {
    "unnamed".into()
}
fn default_duration() -> f64 {
    5.0
}

/// Fixed-step physics settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Physics {
    /// Physics steps per simulated second. The camera rate must divide it.
    pub rate_hz: u32,
    /// Gravity magnitude (m/s²).
    pub gravity: f64,
}
impl Default for Physics {
    fn default() -> Self {
        Self { rate_hz: 200, gravity: 9.81 }
    }
}

/// The drivable ground plane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ground {
    pub material: Material,
    /// Tyre–ground friction coefficient is the robot's; this is the ground's own (obstacles).
    pub friction: f64,
}
impl Default for Ground {
    fn default() -> Self {
        Self {
            material: Material { color: [0.45, 0.42, 0.38], texture: Texture::Noise, scale: 0.08, contrast: 0.6 },
            friction: 1.0,
        }
    }
}

/// Scene lighting: one directional sun plus ambient light (Lambert shading).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Light {
    /// Direction the sunlight comes from, in the ground plane, from +X toward +Y (degrees).
    pub sun_azimuth_deg: f64,
    /// Sun height above the horizon (degrees).
    pub sun_elevation_deg: f64,
    /// Light reaching surfaces that face away from the sun, in `[0, 1]`.
    pub ambient: f64,
    /// Extra light on a surface facing the sun.
    pub sun: f64,
}
impl Default for Light {
    fn default() -> Self {
        Self { sun_azimuth_deg: 35.6, sun_elevation_deg: 64.2, ambient: 0.35, sun: 0.65 }
    }
}

impl Light {
    /// Unit vector toward the sun, world frame.
    pub fn sun_direction(&self) -> [f64; 3] {
        let (az, el) = (self.sun_azimuth_deg.to_radians(), self.sun_elevation_deg.to_radians());
        [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
    }
}

/// The robot: a box-shaped rigid body driven by physics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Robot {
    /// Start position `[x, y]` of the robot's centre on the ground (m). It faces +X.
    pub start: [f64; 2],
    /// Cruise speed (m/s).
    pub speed: f64,
    /// Body size `[length, width, height]` (m).
    pub size: [f64; 3],
    /// Mass (kg).
    pub mass: f64,
    /// Tyre–ground friction coefficient while braking (wheels locked, sliding). It bounds
    /// the deceleration at `brake_friction · g`.
    pub brake_friction: f64,
}
impl Default for Robot {
    fn default() -> Self {
        Self { start: [0.0, 0.0], speed: 10.0, size: [0.6, 0.4, 0.3], mass: 20.0, brake_friction: 0.8 }
    }
}

/// The stereo rig: two parallel, identical pinhole cameras, rigidly mounted on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Rig {
    /// Distance between the two optical centres (m). Left camera at `+baseline/2` (robot +Y).
    pub baseline: f64,
    /// Focal length in pixels (both axes).
    pub focal_px: f64,
    pub width: u32,
    pub height: u32,
    /// Frames per simulated second; must divide `physics.rate_hz`.
    pub rate_hz: u32,
    /// Height of the optical centres above the ground (m).
    pub mount_height: f64,
    /// Forward offset of the optical centres from the robot's centre (m).
    pub mount_forward: f64,
    /// Downward pitch of the rig (degrees; positive looks down).
    pub pitch_deg: f64,
}
impl Default for Rig {
    fn default() -> Self {
        Self {
            baseline: 0.12,
            focal_px: 554.0,
            width: 640,
            height: 480,
            rate_hz: 20,
            mount_height: 0.35,
            mount_forward: 0.3,
            pitch_deg: 0.0,
        }
    }
}

/// Which pixels the 4 extreme keypoints sit on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointMode {
    /// The paper's: the hull's extreme points, on the object's border.
    Paper,
    /// Extreme points moved toward the centroid until the matching window lies inside the object.
    Inset,
}

/// How the 5 keypoint depths become one object depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DepthAggregate {
    /// The paper's: mean of the valid keypoint depths.
    Mean,
    /// Median of the valid keypoint depths (robust to one corrupted point).
    Median,
}

/// The paper's object-level detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Detector {
    /// An object is an obstacle iff its depth is within this distance (m). Paper: 2.5.
    pub threshold_m: f64,
    /// Block-matching window side (pixels, odd).
    pub window: u32,
    /// Largest disparity searched (pixels).
    pub max_disparity: u32,
    /// A match is ambiguous when best cost > `uniqueness` × the best cost away from it.
    pub uniqueness: f64,
    /// Minimum mean absolute deviation of the left window's grey levels (texture test).
    pub min_texture: f64,
    pub keypoints: KeypointMode,
    pub aggregate: DepthAggregate,
    /// Segments smaller than this (pixels) are ignored.
    pub min_area_px: u32,
}
impl Default for Detector {
    fn default() -> Self {
        Self {
            threshold_m: 2.5,
            window: 11,
            max_disparity: 128,
            uniqueness: 0.9,
            min_texture: 2.0,
            keypoints: KeypointMode::Paper,
            aggregate: DepthAggregate::Mean,
            min_area_px: 30,
        }
    }
}

/// The braking controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Controller {
    /// Time from a frame's capture until a decision on it reaches the brakes (s). Paper: 0.25.
    pub latency_s: f64,
    /// Extra half-width added to each side of the robot's width to form the path corridor (m).
    pub corridor_margin: f64,
}
impl Default for Controller {
    fn default() -> Self {
        Self { latency_s: 0.25, corridor_margin: 0.15 }
    }
}

/// Procedural surface texture of a material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Texture {
    /// Flat colour: block matching has nothing to lock on (on purpose).
    None,
    /// Multi-octave value noise.
    Noise,
    /// Checkerboard.
    Checker,
}

/// Surface appearance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Material {
    /// Base colour, linear RGB in `[0, 1]`.
    pub color: [f64; 3],
    pub texture: Texture,
    /// Feature size of the texture (m).
    pub scale: f64,
    /// Texture contrast in `[0, 1]`.
    pub contrast: f64,
}
impl Default for Material {
    fn default() -> Self {
        Self { color: [0.7, 0.3, 0.2], texture: Texture::Noise, scale: 0.05, contrast: 0.7 }
    }
}

/// Kind of an obstacle's geometry (`shape = "box"` in the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ShapeKind {
    /// Box of `size = [x, y, z]`.
    Box,
    /// Like a box (`size`), but of the semantic class "wall".
    Wall,
    /// Upright cylinder of `radius` and `height`.
    Cylinder,
    /// Sphere of `radius`.
    Sphere,
}

/// Geometry of an obstacle, resolved from its `shape` and size fields.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Shape {
    Box { size: [f64; 3] },
    Wall { size: [f64; 3] },
    Cylinder { radius: f64, height: f64 },
    Sphere { radius: f64 },
}

impl Shape {
    /// Height of the shape's bounding box (m).
    pub fn height(&self) -> f64 {
        match *self {
            Shape::Box { size } | Shape::Wall { size } => size[2],
            Shape::Cylinder { height, .. } => height,
            Shape::Sphere { radius } => 2.0 * radius,
        }
    }
    /// Half extents of the shape's axis-aligned bounding box before yaw (m).
    pub fn half_extents(&self) -> [f64; 3] {
        match *self {
            Shape::Box { size } | Shape::Wall { size } => [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
            Shape::Cylinder { radius, height } => [radius, radius, height / 2.0],
            Shape::Sphere { radius } => [radius; 3],
        }
    }
}

/// How an obstacle moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub enum Motion {
    /// Constant velocity `[vx, vy]` (m/s) from the start of the run.
    Velocity { velocity: [f64; 2] },
    /// Piecewise-linear path through `[t, x, y]` points (s, m, m), held before the first
    /// and after the last.
    Waypoints { waypoints: Vec<[f64; 3]> },
}

/// One obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Name shown in recordings and collision reports.
    #[serde(default)]
    pub name: Option<String>,
    pub shape: ShapeKind,
    /// Box and wall size `[x, y, z]` (m), before `yaw_deg`.
    #[serde(default)]
    pub size: Option<[f64; 3]>,
    /// Cylinder and sphere radius (m).
    #[serde(default)]
    pub radius: Option<f64>,
    /// Cylinder height (m).
    #[serde(default)]
    pub height: Option<f64>,
    /// Ground point `[x, y]` under the obstacle's centre (m).
    pub at: [f64; 2],
    /// Height of the obstacle's bottom above the ground (m).
    #[serde(default)]
    pub elevation: f64,
    /// Rotation about Z (degrees).
    #[serde(default)]
    pub yaw_deg: f64,
    #[serde(default)]
    pub material: Material,
    #[serde(default)]
    pub motion: Option<Motion>,
}

impl Obstacle {
    /// The resolved geometry. Valid for any obstacle of a validated [`Scene`].
    pub fn geometry(&self) -> Shape {
        let size = self.size.unwrap_or([1.0; 3]);
        let radius = self.radius.unwrap_or(0.5);
        match self.shape {
            ShapeKind::Box => Shape::Box { size },
            ShapeKind::Wall => Shape::Wall { size },
            ShapeKind::Cylinder => Shape::Cylinder { radius, height: self.height.unwrap_or(1.0) },
            ShapeKind::Sphere => Shape::Sphere { radius },
        }
    }

    /// Position of the obstacle's ground point at time `t` (s).
    pub fn position_at(&self, t: f64) -> [f64; 2] {
        match &self.motion {
            None => self.at,
            Some(Motion::Velocity { velocity }) => [self.at[0] + velocity[0] * t, self.at[1] + velocity[1] * t],
            Some(Motion::Waypoints { waypoints }) => {
                let first = waypoints[0];
                if t <= first[0] {
                    return [first[1], first[2]];
                }
                for w in waypoints.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if t <= b[0] {
                        let s = if b[0] > a[0] { (t - a[0]) / (b[0] - a[0]) } else { 1.0 };
                        return [a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2])];
                    }
                }
                let last = waypoints[waypoints.len() - 1];
                [last[1], last[2]]
            }
        }
    }

    /// True when the obstacle moves (a kinematic body), false when static.
    pub fn is_moving(&self) -> bool {
        self.motion.is_some()
    }
}

/// Semantic classes shared by the renderer, the segmenters and the detector.
/// `0` is "nothing" (sky).
pub mod class {
    pub const NONE: u8 = 0;
    pub const GROUND: u8 = 1;
    pub const WALL: u8 = 2;
    pub const BOX: u8 = 3;
    pub const CYLINDER: u8 = 4;
    pub const SPHERE: u8 = 5;
    /// Names indexed by class id.
    pub const NAMES: [&str; 6] = ["none", "ground", "wall", "box", "cylinder", "sphere"];
    /// Classes the robot may drive on: never obstacles.
    pub fn is_drivable(class: u8) -> bool {
        class == GROUND
    }
}

impl Shape {
    /// Semantic class id of this shape (see [`class`]).
    pub fn class(&self) -> u8 {
        match self {
            Shape::Box { .. } => class::BOX,
            Shape::Wall { .. } => class::WALL,
            Shape::Cylinder { .. } => class::CYLINDER,
            Shape::Sphere { .. } => class::SPHERE,
        }
    }
}

/// A scene file that could not be used. `Display` gives `file:line:col: message`.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    pub file: PathBuf,
    /// 1-based line and column, when the problem has a place in the file.
    pub line_col: Option<(usize, usize)>,
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line_col {
            Some((l, c)) => write!(f, "{}:{}:{}: {}", self.file.display(), l, c, self.message),
            None => write!(f, "{}: {}", self.file.display(), self.message),
        }
    }
}
impl std::error::Error for SceneError {}

/// One step of a path to a value in the scene file (`obstacle[2].size`).
#[derive(Debug, Clone, PartialEq)]
enum Seg {
    Key(&'static str),
    Index(usize),
}

struct Invalid {
    path: Vec<Seg>,
    message: String,
}

impl Scene {
    /// Reads and validates a scene file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Scene, SceneError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| SceneError {
            file: path.to_owned(),
            line_col: None,
            message: format!("cannot read scene file: {e}"),
        })?;
        Scene::from_str_named(&text, path)
    }

    /// Parses and validates scene text; `file` is only used in error messages.
    pub fn from_str_named(text: &str, file: &Path) -> Result<Scene, SceneError> {
        let err_at = |span: Option<Range<usize>>, message: String| SceneError {
            file: file.to_owned(),
            line_col: span.map(|s| line_col(text, s.start)),
            message,
        };
        let scene: Scene = toml::from_str(text).map_err(|e| err_at(e.span(), e.message().trim().to_owned()))?;
        if let Err(inv) = scene.validate() {
            let span = span_of(text, &inv.path);
            let name = path_name(&inv.path);
            return Err(err_at(span, format!("{name}: {}", inv.message)));
        }
        Ok(scene)
    }

    /// Number of physics steps per camera frame.
    pub fn steps_per_frame(&self) -> u32 {
        self.physics.rate_hz / self.rig.rate_hz
    }

    /// Display name of obstacle `index` (its `name`, or `"<shape>#<index>"`).
    pub fn obstacle_name(&self, index: usize) -> String {
        let o = &self.obstacles[index];
        o.name.clone().unwrap_or_else(|| format!("{}#{index}", class::NAMES[o.geometry().class() as usize]))
    }

    fn validate(&self) -> Result<(), Invalid> {
        use Seg::{Index, Key};
        let bad = |path: Vec<Seg>, message: &str| Err(Invalid { path, message: message.to_owned() });
        let positive = |path: Vec<Seg>, v: f64| {
            if v.is_finite() && v > 0.0 { Ok(()) } else { bad(path, "must be a finite number > 0") }
        };
        let finite = |path: Vec<Seg>, v: f64| {
            if v.is_finite() { Ok(()) } else { bad(path, "must be a finite number") }
        };

        positive(vec![Key("duration_s")], self.duration_s)?;
        positive(vec![Key("physics"), Key("gravity")], self.physics.gravity)?;
        if self.physics.rate_hz == 0 {
            return bad(vec![Key("physics"), Key("rate_hz")], "must be > 0");
        }
        let r = &self.robot;
        finite(vec![Key("robot"), Key("speed")], r.speed)?;
        if r.speed < 0.0 {
            return bad(vec![Key("robot"), Key("speed")], "must be >= 0 (the robot drives forward, +X)");
        }
        for (i, v) in r.size.iter().enumerate() {
            positive(vec![Key("robot"), Key("size"), Index(i)], *v)?;
        }
        for (i, v) in r.start.iter().enumerate() {
            finite(vec![Key("robot"), Key("start"), Index(i)], *v)?;
        }
        positive(vec![Key("robot"), Key("mass")], r.mass)?;
        positive(vec![Key("robot"), Key("brake_friction")], r.brake_friction)?;

        let g = &self.rig;
        positive(vec![Key("rig"), Key("baseline")], g.baseline)?;
        positive(vec![Key("rig"), Key("focal_px")], g.focal_px)?;
        finite(vec![Key("rig"), Key("pitch_deg")], g.pitch_deg)?;
        finite(vec![Key("rig"), Key("mount_forward")], g.mount_forward)?;
        positive(vec![Key("rig"), Key("mount_height")], g.mount_height)?;
        if !(16..=4096).contains(&g.width) {
            return bad(vec![Key("rig"), Key("width")], "must be between 16 and 4096 pixels");
        }
        if !(16..=4096).contains(&g.height) {
            return bad(vec![Key("rig"), Key("height")], "must be between 16 and 4096 pixels");
        }
        if g.rate_hz == 0 || self.physics.rate_hz % g.rate_hz != 0 {
            return bad(
                vec![Key("rig"), Key("rate_hz")],
                &format!("must divide physics.rate_hz ({}) so frames fall on physics steps", self.physics.rate_hz),
            );
        }

        let d = &self.detector;
        positive(vec![Key("detector"), Key("threshold_m")], d.threshold_m)?;
        if d.window < 3 || d.window % 2 == 0 || d.window > 63 {
            return bad(vec![Key("detector"), Key("window")], "must be an odd number between 3 and 63");
        }
        if d.max_disparity < 2 || d.max_disparity > 1024 {
            return bad(vec![Key("detector"), Key("max_disparity")], "must be between 2 and 1024");
        }
        if !(d.uniqueness > 0.0 && d.uniqueness <= 1.0) {
            return bad(vec![Key("detector"), Key("uniqueness")], "must be in (0, 1]");
        }
        if !(d.min_texture.is_finite() && d.min_texture >= 0.0) {
            return bad(vec![Key("detector"), Key("min_texture")], "must be a finite number >= 0");
        }
        let c = &self.controller;
        if !(c.latency_s.is_finite() && c.latency_s >= 0.0) {
            return bad(vec![Key("controller"), Key("latency_s")], "must be a finite number >= 0");
        }
        if !(c.corridor_margin.is_finite() && c.corridor_margin >= 0.0) {
            return bad(vec![Key("controller"), Key("corridor_margin")], "must be a finite number >= 0");
        }
        check_material(&self.ground.material, vec![Key("ground"), Key("material")])?;
        let l = &self.light;
        finite(vec![Key("light"), Key("sun_azimuth_deg")], l.sun_azimuth_deg)?;
        if !(-90.0..=90.0).contains(&l.sun_elevation_deg) {
            return bad(vec![Key("light"), Key("sun_elevation_deg")], "must be between -90 and 90 degrees");
        }
        if !(0.0..=1.0).contains(&l.ambient) {
            return bad(vec![Key("light"), Key("ambient")], "must be in [0, 1]");
        }
        if !(0.0..=2.0).contains(&l.sun) {
            return bad(vec![Key("light"), Key("sun")], "must be in [0, 2]");
        }

        for (i, o) in self.obstacles.iter().enumerate() {
            let at = |k: &'static str| vec![Key("obstacle"), Index(i), Key(k)];
            let needs = |field: &'static str, present: bool, wanted: bool| -> Result<(), Invalid> {
                let kind = format!("{:?}", o.shape).to_lowercase();
                match (present, wanted) {
                    (false, true) => Err(Invalid {
                        path: vec![Key("obstacle"), Index(i)],
                        message: format!("shape \"{kind}\" needs `{field}`"),
                    }),
                    (true, false) => {
                        Err(Invalid { path: at(field), message: format!("shape \"{kind}\" has no `{field}`") })
                    }
                    _ => Ok(()),
                }
            };
            let boxy = matches!(o.shape, ShapeKind::Box | ShapeKind::Wall);
            needs("size", o.size.is_some(), boxy)?;
            needs("radius", o.radius.is_some(), !boxy)?;
            needs("height", o.height.is_some(), o.shape == ShapeKind::Cylinder)?;
            if let Some(size) = o.size {
                for (j, v) in size.iter().enumerate() {
                    let mut p = at("size");
                    p.push(Index(j));
                    positive(p, *v)?;
                }
            }
            if let Some(r) = o.radius {
                positive(at("radius"), r)?;
            }
            if let Some(h) = o.height {
                positive(at("height"), h)?;
            }
            for (j, v) in o.at.iter().enumerate() {
                let mut p = at("at");
                p.push(Index(j));
                finite(p, *v)?;
            }
            finite(at("yaw_deg"), o.yaw_deg)?;
            if !(o.elevation.is_finite() && o.elevation >= 0.0) {
                return bad(at("elevation"), "must be a finite number >= 0 (obstacles sit on or above the ground)");
            }
            check_material(&o.material, at("material"))?;
            match &o.motion {
                Some(Motion::Waypoints { waypoints }) => {
                    let mut p = at("motion");
                    p.push(Key("waypoints"));
                    if waypoints.is_empty() {
                        return bad(p, "needs at least one [t, x, y] point");
                    }
                    if waypoints.iter().flatten().any(|v| !v.is_finite()) {
                        return bad(p, "must hold finite numbers");
                    }
                    if waypoints.windows(2).any(|w| w[1][0] < w[0][0]) {
                        return bad(p, "times must not decrease");
                    }
                }
                Some(Motion::Velocity { velocity }) => {
                    if velocity.iter().any(|v| !v.is_finite()) {
                        let mut p = at("motion");
                        p.push(Key("velocity"));
                        return bad(p, "must hold finite numbers");
                    }
                }
                None => {}
            }
            if self.robot_overlaps(o) {
                return bad(at("at"), "the robot starts inside this obstacle; move the obstacle or robot.start");
            }
        }
        Ok(())
    }

    /// Conservative overlap test (bounding circles in the ground plane, heights) between the
    /// robot's start pose and an obstacle's start pose.
    fn robot_overlaps(&self, o: &Obstacle) -> bool {
        let r = &self.robot;
        let he = o.geometry().half_extents();
        if o.elevation >= r.size[2] {
            return false;
        }
        // Obstacle footprint as its yawed box; robot as its axis-aligned box.
        let p = o.position_at(0.0);
        let (s, c) = o.yaw_deg.to_radians().sin_cos();
        let ex = (he[0] * c).abs() + (he[1] * s).abs();
        let ey = (he[0] * s).abs() + (he[1] * c).abs();
        (p[0] - r.start[0]).abs() < ex + r.size[0] / 2.0 && (p[1] - r.start[1]).abs() < ey + r.size[1] / 2.0
    }
}

fn check_material(m: &Material, path: Vec<Seg>) -> Result<(), Invalid> {
    let with = |k: &'static str| {
        let mut p = path.clone();
        p.push(Seg::Key(k));
        p
    };
    if m.color.iter().any(|c| !(0.0..=1.0).contains(c)) {
        return Err(Invalid { path: with("color"), message: "components must be in [0, 1]".into() });
    }
    if !(m.scale.is_finite() && m.scale > 0.0) {
        return Err(Invalid { path: with("scale"), message: "must be a finite number > 0".into() });
    }
    if !(0.0..=1.0).contains(&m.contrast) {
        return Err(Invalid { path: with("contrast"), message: "must be in [0, 1]".into() });
    }
    Ok(())
}

fn path_name(path: &[Seg]) -> String {
    let mut s = String::new();
    for seg in path {
        match seg {
            Seg::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

/// Byte span of the value at `path`, or of the deepest ancestor present in the file.
fn span_of(text: &str, path: &[Seg]) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let mut best = None;
    let mut cur: Option<&toml::Spanned<toml::de::DeValue>> = None;
    for seg in path {
        let next = match (seg, cur) {
            (Seg::Key(k), None) => root.get_ref().get(*k),
            (Seg::Index(_), None) => None,
            (Seg::Key(k), Some(v)) => v.get_ref().get(*k),
            (Seg::Index(i), Some(v)) => v.get_ref().get(*i),
        };
        match next {
            Some(v) => {
                best = Some(v.span());
                cur = Some(v);
            }
            None => break,
        }
    }
    best
}

fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scene, String> {
        Scene::from_str_named(text, Path::new("s.toml")).map_err(|e| e.to_string())
    }

    #[test]
    fn empty_scene_gets_defaults() {
        let s = parse("").unwrap();
        assert_eq!(s.robot.speed, 10.0);
        assert_eq!(s.detector.threshold_m, 2.5);
        assert_eq!(s.controller.latency_s, 0.25);
        assert_eq!(s.steps_per_frame(), 10);
    }

    #[test]
    fn obstacles_parse_with_shape_tag() {
        let s = parse(
            "[[obstacle]]\nshape = \"box\"\nsize = [1, 2, 3]\nat = [5, 0]\n\n[[obstacle]]\nshape = \"cylinder\"\nradius = 0.1\nheight = 2\nat = [3, 1]\nmotion = { velocity = [0, -1] }\n",
        )
        .unwrap();
        assert_eq!(s.obstacles.len(), 2);
        assert_eq!(s.obstacles[0].geometry(), Shape::Box { size: [1.0, 2.0, 3.0] });
        assert_eq!(s.obstacles[1].position_at(2.0), [3.0, -1.0]);
    }

    #[test]
    fn waypoints_interpolate_and_hold() {
        let s = parse("[[obstacle]]\nshape = \"sphere\"\nradius = 0.3\nat = [5, 0]\nmotion = { waypoints = [[1, 5, 2], [3, 5, -2]] }\n").unwrap();
        let o = &s.obstacles[0];
        assert_eq!(o.position_at(0.0), [5.0, 2.0]);
        assert_eq!(o.position_at(2.0), [5.0, 0.0]);
        assert_eq!(o.position_at(9.0), [5.0, -2.0]);
    }

    #[test]
    fn syntax_error_has_line_and_column() {
        let e = parse("seed = 1\nduration_s = = 3\n").unwrap_err();
        assert!(e.starts_with("s.toml:2:"), "{e}");
    }

    #[test]
    fn unknown_key_is_rejected_with_place() {
        let e = parse("[robot]\nsped = 3\n").unwrap_err();
        assert!(e.starts_with("s.toml:2:1: unknown field `sped`"), "{e}");
    }

    #[test]
    fn semantic_error_points_at_value() {
        let e = parse("[[obstacle]]\nshape = \"box\"\nsize = [1, -2, 3]\nat = [5, 0]\n").unwrap_err();
        assert_eq!(e, "s.toml:3:12: obstacle[0].size[1]: must be a finite number > 0");
    }

    #[test]
    fn rate_mismatch_is_reported() {
        let e = parse("[rig]\nrate_hz = 30\n").unwrap_err();
        assert_eq!(e, "s.toml:2:11: rig.rate_hz: must divide physics.rate_hz (200) so frames fall on physics steps");
    }

    #[test]
    fn robot_inside_obstacle_is_reported() {
        let e = parse("[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [0.2, 0]\n").unwrap_err();
        assert!(e.starts_with("s.toml:4:6: obstacle[0].at: the robot starts inside"), "{e}");
    }

    #[test]
    fn shape_fields_are_checked() {
        let e = parse("[[obstacle]]\nshape = \"cylinder\"\nradius = 1\nat = [5, 0]\n").unwrap_err();
        assert_eq!(e, "s.toml:1:1: obstacle[0]: shape \"cylinder\" needs `height`");
        let e = parse("[[obstacle]]\nshape = \"sphere\"\nradius = 1\nsize = [1, 1, 1]\nat = [5, 0]\n").unwrap_err();
        assert_eq!(e, "s.toml:4:8: obstacle[0].size: shape \"sphere\" has no `size`");
    }

    #[test]
    fn missing_file_is_one_line() {
        let e = Scene::from_file("/nonexistent/x.toml").unwrap_err().to_string();
        assert!(e.starts_with("/nonexistent/x.toml: cannot read scene file"), "{e}");
        assert!(!e.contains('\n'));
    }
}
