//! # parallax-scene — the scenario description
//!
//! Owns the scene file format (TOML): what a scenario contains (ground, obstacles and their
//! motion, robot, stereo rig, sensor effects, detector / controller parameters, duration,
//! seed, expectations), its defaults, `include` and random distributions (sampled from the
//! scene's seed at load time, see [`load`]), and its validation with `file:line:col` errors
//! (`check`), and writing a loaded scene back as a file ([`write`]). The JSON Schema of the
//! format is derived from these types ([`schema`]).
//!
//! Must not: simulate, render or detect anything, or depend on any other stage. Every later
//! stage reads a [`Scene`]; none of them reads TOML.
//!
//! Coordinates: world frame is right-handed, Z up, ground plane `z = 0` (raised where the
//! scene's [`terrain`] says; [`Ground::height`]); the robot starts at
//! `robot.start` facing along its route (+X without one). Units are SI (metres, seconds, kilograms) unless a name says
//! otherwise (`_deg`, `_px`, `_hz`).

pub mod animation;
pub mod assets;
mod check;
pub mod load;
pub mod map;
pub mod route;
pub mod stl;
pub mod surface;
pub mod terrain;
pub mod write;

pub use load::SceneError;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A whole scenario, as read from a scene file, with every default filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Scene files this one builds on, relative to this file. Their tables are merged under
    /// this file's (this file wins key by key) and their obstacles come before this file's.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub include: Vec<String>,
    /// Short name used in recordings and reports.
    #[serde(default = "default_name")]
    pub name: String,
    /// Seed of every random choice: distributions in the file, textures, sensor noise, frame drops.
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
    pub rig: RigSettings,
    #[serde(default)]
    pub sensor: Sensor,
    #[serde(default)]
    pub detector: DetectorSettings,
    #[serde(default)]
    pub controller: ControllerSettings,
    #[serde(default)]
    pub record: RecordSettings,
    /// Static and moving obstacles; `[[obstacle]]` tables in the file.
    #[serde(default, rename = "obstacle")]
    pub obstacles: Vec<Obstacle>,
    /// What a run of this scene must show; scenes with `[expect]` form the regression suite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expect: Option<Expect>,
}

fn default_name() -> String {
    "unnamed".into()
}
fn default_duration() -> f64 {
    5.0
}

/// Fixed-step physics settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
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
impl Physics {
    /// The length of one physics step (s).
    pub fn step_s(&self) -> f64 {
        1.0 / self.rate_hz as f64
    }
}

/// The drivable ground: the plane `z = 0`, raised where `terrain` says.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Ground {
    pub material: Material,
    /// Tyre–ground friction coefficient is the robot's; this is the ground's own (obstacles).
    pub friction: f64,
    /// Ramps and bumps on the ground ([`terrain`]); the robot pitches and rolls over them,
    /// obstacles stand on them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terrain: Option<terrain::Terrain>,
}
impl Ground {
    /// The ground's height at `(x, y)` (m): 0 without terrain.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.terrain.as_ref().map_or(0.0, |t| t.height(x, y))
    }
}
impl Default for Ground {
    fn default() -> Self {
        Self {
            material: Material { color: [0.45, 0.42, 0.38], texture: Texture::Noise, scale: 0.08, contrast: 0.6 },
            friction: 1.0,
            terrain: None,
        }
    }
}

/// Scene lighting: one directional sun plus ambient light (Lambert shading), optionally
/// casting shadows, under a sky.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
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
    /// The sunlight's colour (linear RGB, each in `[0, 1]`): `sun` is its intensity.
    pub sun_color: [f64; 3],
    /// Whether the sun casts shadows (shadow mapping): a surface the sun cannot see keeps
    /// only the ambient light, on the ground and on objects alike, up to
    /// `shadow_distance_m` from the cameras. Off: every surface facing the sun is lit.
    pub shadows: bool,
    /// How far from the cameras shadows are drawn (m); beyond, surfaces are lit as without
    /// shadows. The shadow map's 1024 × 1024 texels cover the cameras' view out to this
    /// distance: 30 m gives texels of ~4 cm (shorter: sharper shadows of thinner things).
    pub shadow_distance_m: f64,
    /// The sky's colour at the horizon (linear RGB, each in `[0, 1]`).
    pub sky_horizon: [f64; 3],
    /// The sky's colour straight up; with `sky_horizon` different, the sky is a gradient
    /// between them by the view ray's elevation.
    pub sky_zenith: [f64; 3],
}
impl Default for Light {
    fn default() -> Self {
        Self {
            sun_azimuth_deg: 35.6,
            sun_elevation_deg: 64.2,
            ambient: 0.35,
            sun: 0.65,
            sun_color: [1.0; 3],
            shadows: false,
            shadow_distance_m: 30.0,
            sky_horizon: Light::SKY,
            sky_zenith: Light::SKY,
        }
    }
}

impl Light {
    /// The sky's colour when none is given: a flat pale blue.
    pub const SKY: [f64; 3] = [0.55, 0.7, 0.9];

    /// Unit vector toward the sun, world frame.
    pub fn sun_direction(&self) -> [f64; 3] {
        let (az, el) = (self.sun_azimuth_deg.to_radians(), self.sun_elevation_deg.to_radians());
        [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
    }
}

/// The robot: a box-shaped rigid body driven by physics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Robot {
    /// Start position `[x, y]` of the robot's centre on the ground (m). It faces along its
    /// route: +X without one.
    pub start: [f64; 2],
    /// The route the robot steers along: `[x, y]` points (m) after `start`, joined by
    /// straight legs and continued straight beyond the last [default: none, +X].
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub route: Vec<[f64; 2]>,
    /// Pure-pursuit look-ahead along the route (m).
    pub lookahead_m: f64,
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
        Self {
            start: [0.0, 0.0],
            route: vec![],
            lookahead_m: 3.0,
            speed: 10.0,
            size: [0.6, 0.4, 0.3],
            mass: 20.0,
            brake_friction: 0.8,
        }
    }
}

/// The stereo rig: two parallel, identical pinhole cameras, rigidly mounted on the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RigSettings {
    /// Distance between the two optical centres (m). Left camera at `+baseline/2` (robot +Y).
    pub baseline: f64,
    /// Focal length in pixels (both axes) [default: 554, a 60° horizontal field at 640 px].
    /// Give this or `fov_deg`, not both.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub focal_px: Option<f64>,
    /// Horizontal field of view (degrees), instead of `focal_px`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fov_deg: Option<f64>,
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
impl Default for RigSettings {
    fn default() -> Self {
        Self {
            baseline: 0.12,
            focal_px: None,
            fov_deg: None,
            width: 640,
            height: 480,
            rate_hz: 20,
            mount_height: 0.35,
            mount_forward: 0.3,
            pitch_deg: 0.0,
        }
    }
}

impl RigSettings {
    /// The time between camera frames (s).
    pub fn frame_period_s(&self) -> f64 {
        1.0 / self.rate_hz as f64
    }

    /// The focal length in pixels: `focal_px`, else from `fov_deg`, else 554.
    pub fn focal(&self) -> f64 {
        match (self.focal_px, self.fov_deg) {
            (Some(f), _) => f,
            (None, Some(fov)) => self.width as f64 / 2.0 / (fov.to_radians() / 2.0).tan(),
            (None, None) => 554.0,
        }
    }
}

/// What the cameras get wrong: image noise, exposure, calibration error, dropped frames.
/// The renderer images the world through the *true* (erroneous) rig; the detector keeps
/// using the nominal calibration of `[rig]`, as a real robot would.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Sensor {
    /// Standard deviation of Gaussian noise added to every pixel (grey levels, 0–255 scale).
    pub noise_sd: f64,
    /// Exposure gain applied to the images (1 = nominal; 0.3 = dark, 2 = overexposed).
    pub exposure: f64,
    /// True baseline minus the calibrated one (m).
    pub baseline_error_m: f64,
    /// Relative error of the calibrated focal length: true = nominal × (1 + error).
    pub focal_error: f64,
    /// Vertical offset of the right image against the left (pixels; positive = down), from
    /// a small pitch of the right camera that rectification did not remove.
    pub vertical_misalignment_px: f64,
    /// Probability that a frame never reaches the detector (0 ≤ p < 1).
    pub frame_drop_rate: f64,
    /// The lens's distortion coefficients, OpenCV's order and conventions: `[k1, k2, p1, p2]`
    /// or `[k1, k2, p1, p2, k3]` (Brown–Conrady), `[k1, k2, k3, k4]` (fisheye). Empty: none.
    pub distortion: Vec<f64>,
    /// Which lens model `distortion` is in.
    pub distortion_model: DistortionModel,
    /// The coefficients the calibration believes, when they differ from the lens's (the
    /// detector rectifies with these); absent: the lens's own.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibrated_distortion: Option<Vec<f64>>,
    /// The right camera's rotation against the left, as a rotation vector in the left
    /// camera's optical frame (OpenCV's Rodrigues form, in degrees): a rig that is not quite
    /// parallel. The calibration knows it, and the detector's rectification removes it.
    pub eye_rotation_deg: [f64; 3],
    /// Rolling shutter: the time the sensor takes to read a frame out (s); row `r` of `h` is
    /// captured at `t + r·readout_s/h`. 0: a global shutter.
    pub readout_s: f64,
    /// Exposure time (s): each image integrates the motion during it (GT at mid-exposure).
    /// 0: an instant.
    pub shutter_s: f64,
    /// The right camera fires this long after the left (s).
    pub eye_skew_s: f64,
}
impl Default for Sensor {
    fn default() -> Self {
        Self {
            noise_sd: 0.0,
            exposure: 1.0,
            baseline_error_m: 0.0,
            focal_error: 0.0,
            vertical_misalignment_px: 0.0,
            frame_drop_rate: 0.0,
            distortion: Vec::new(),
            distortion_model: DistortionModel::BrownConrady,
            calibrated_distortion: None,
            eye_rotation_deg: [0.0; 3],
            readout_s: 0.0,
            shutter_s: 0.0,
            eye_skew_s: 0.0,
        }
    }
}

impl Sensor {
    /// Whether a frame is more than one instant: a rolling shutter, an exposure time or eye skew.
    pub fn spans_time(&self) -> bool {
        self.readout_s > 0.0 || self.shutter_s > 0.0 || self.eye_skew_s > 0.0
    }

    /// The real-camera effects in a few words (`"k1 -0.30 lens, calibrated as k1 0.00; 30 ms
    /// rolling shutter"`); empty for the ideal rig (pinholes, parallel, one instant).
    pub fn camera(&self) -> String {
        let coefficients = |c: &[f64]| {
            let names: &[&str] = match self.distortion_model {
                DistortionModel::BrownConrady => &["k1", "k2", "p1", "p2", "k3"],
                DistortionModel::Fisheye => &["k1", "k2", "k3", "k4"],
            };
            let set: Vec<String> =
                names.iter().zip(c).filter(|(_, v)| **v != 0.0).map(|(n, v)| format!("{n} {v:.2}")).collect();
            if set.is_empty() { "no distortion".to_owned() } else { set.join(" ") }
        };
        let mut parts = vec![];
        if self.distortion.iter().any(|&c| c != 0.0) {
            let model = if self.distortion_model == DistortionModel::Fisheye { "fisheye " } else { "" };
            let mut lens = format!("{model}{} lens", coefficients(&self.distortion));
            if let Some(c) = self.calibrated_distortion.as_ref().filter(|c| **c != self.distortion) {
                lens += &format!(", calibrated as {}", coefficients(c));
            }
            parts.push(lens);
        }
        if self.eye_rotation_deg.iter().any(|&r| r != 0.0) {
            let [x, y, z] = self.eye_rotation_deg;
            parts.push(format!("eyes rotated [{x}, {y}, {z}]°"));
        }
        for (v, what) in
            [(self.readout_s, "rolling shutter"), (self.shutter_s, "exposure"), (self.eye_skew_s, "eye skew")]
        {
            if v > 0.0 {
                parts.push(format!("{} ms {what}", v * 1e3));
            }
        }
        parts.join("; ")
    }
}

/// The lens models of OpenCV that `[sensor] distortion` may be given in.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DistortionModel {
    /// `cv::calibrateCamera`'s radial-tangential model (k1, k2, p1, p2, k3).
    #[default]
    BrownConrady,
    /// `cv::fisheye`'s Kannala–Brandt model (k1, k2, k3, k4 of the angle).
    Fisheye,
}

impl DistortionModel {
    /// The coefficient counts OpenCV takes for the model.
    pub fn counts(self) -> &'static [usize] {
        match self {
            DistortionModel::BrownConrady => &[4, 5],
            DistortionModel::Fisheye => &[4],
        }
    }
}

/// What a run must show. Every field is optional; a scene with any of them is a test.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// Whether the robot hits an obstacle.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub collided: Option<bool>,
    /// Whether the brakes engage at all (`false`: nothing in the path, e.g. objects beside it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub braked: Option<bool>,
    /// The robot is stopped no later than this time (s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped_within_s: Option<f64>,
    /// The smallest ground-truth clearance over the run is at least this (m).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_clearance_m: Option<f64>,
    /// The robot's largest deceleration is at most this (m/s²).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_deceleration: Option<f64>,
    /// If it collides, it does so at no more than this speed (m/s).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_impact_speed: Option<f64>,
    /// Pixel recall of the obstacle mask against the ground-truth mask, over the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_recall: Option<f64>,
    /// Pixel precision of the obstacle mask against the ground-truth mask, over the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_precision: Option<f64>,
    /// The robot comes to a standstill with a ground-truth clearance in `[lo, hi]` (m): it
    /// stops, and not absurdly early.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stop_clearance_m: Option<[f64; 2]>,
    /// Temporal requirements over the run's signals (`docs/rules.md`, [`stl`]), each with a
    /// robustness: `["always (clearance >= 0.3)", "always (path_clear -> not brake)"]`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub require: Vec<String>,
    /// A known limitation: the keys above say what *should* happen, this says why it does not
    /// yet. The scene reports XFAIL while a check fails, and XPASS — a failure of the suite,
    /// so that the fix is noticed and this key removed — once every check passes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub known_failure: Option<String>,
    /// Expectations that hold for one segmenter only (`[expect.segmenter.gt]`,
    /// `[expect.segmenter.learned]`): laid over the keys above, key by key.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub segmenter: std::collections::BTreeMap<SegmenterKind, Expect>,
}

/// Which kind of segmenter a run used, for expectations that differ between them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum SegmenterKind {
    /// The ground-truth oracle.
    Gt,
    /// A learned model (the shipped one or a user's ONNX file).
    Learned,
}

impl Expect {
    /// The expectations for a run with a `kind` segmenter: the per-segmenter table (if any)
    /// laid over the common keys.
    pub fn for_segmenter(&self, kind: SegmenterKind) -> Expect {
        let Some(o) = self.segmenter.get(&kind) else {
            return Expect { segmenter: Default::default(), ..self.clone() };
        };
        Expect {
            collided: o.collided.or(self.collided),
            braked: o.braked.or(self.braked),
            stopped_within_s: o.stopped_within_s.or(self.stopped_within_s),
            min_clearance_m: o.min_clearance_m.or(self.min_clearance_m),
            max_deceleration: o.max_deceleration.or(self.max_deceleration),
            max_impact_speed: o.max_impact_speed.or(self.max_impact_speed),
            min_recall: o.min_recall.or(self.min_recall),
            min_precision: o.min_precision.or(self.min_precision),
            stop_clearance_m: o.stop_clearance_m.or(self.stop_clearance_m),
            require: if o.require.is_empty() { self.require.clone() } else { o.require.clone() },
            known_failure: o.known_failure.clone().or_else(|| self.known_failure.clone()),
            segmenter: Default::default(),
        }
    }

    /// Whether it, or a segmenter's table in it, states temporal requirements: the run must
    /// keep its signals ([`stl::Trace`]).
    pub fn requires(&self) -> bool {
        !self.require.is_empty() || self.segmenter.values().any(Expect::requires)
    }

    /// True when the table states at least one thing to check about a run.
    pub fn has_checks(&self) -> bool {
        Expect { known_failure: None, segmenter: Default::default(), ..self.clone() } != Expect::default()
    }
}

/// The largest block-matching window side: SAD costs are 16-bit, and 15² · 255 = 57,375 fits
/// where 17² · 255 = 73,695 would wrap (and read a 2 m plane as 4.5 m).
pub const MAX_WINDOW: u32 = 15;

/// Whether `window` is a block-matching window side the matchers take: odd (it has a centre
/// pixel), 3 to [`MAX_WINDOW`]. The one rule the scene check, the matchers and the CLI apply.
pub fn valid_window(window: u32) -> bool {
    window % 2 == 1 && (3..=MAX_WINDOW).contains(&window)
}

/// What a window outside [`valid_window`] is told.
pub fn window_rule() -> String {
    format!("an odd number between 3 and {MAX_WINDOW} (the costs are 16-bit)")
}

/// Which pixels the 4 extreme keypoints sit on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointMode {
    /// The paper's: the hull's extreme points, on the object's border.
    Paper,
    /// Extreme points moved toward the centroid until the matching window lies inside the object.
    Inset,
}

/// How the 5 keypoint depths become one object depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum DepthAggregate {
    /// The paper's: mean of the valid keypoint depths.
    Mean,
    /// Median of the valid keypoint depths (robust to one corrupted point).
    Median,
}

/// What the detector makes of a keypoint or an object it could not measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Unmeasured {
    /// The paper's: a point without a valid disparity says nothing, and an object without
    /// one is free space.
    Free,
    /// Unknown is not free: a point whose best match is at the end of the search range is
    /// nearer than `f·B/(max_disparity + doffs)` and counts at that depth, and an object of
    /// at least `unmeasured_area` of the image with no depth at all is an obstacle of
    /// unknown depth (braked for when it lies in the path at the policy's reach).
    Obstacle,
}

/// The paper's object-level detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct DetectorSettings {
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
    /// Track objects across frames (filtered depth and closing rate, outlier gating), so
    /// that one bad frame cannot flip a decision. Off: the paper's per-frame rule.
    pub tracking: bool,
    /// Left–right consistency: match every keypoint back from the right image, and reject a
    /// disparity that does not come back within 1 px (`inconsistent`). Off: the paper's
    /// one-way matching.
    pub lr_check: bool,
    /// An oracle for diagnosis (`parallax explain`): every keypoint's depth is the true depth
    /// at its pixel (the renderer's), not block matching's; segmentation, keypoints,
    /// aggregation and the threshold as configured. Off: the paper's matching.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub oracle_depth: bool,
    /// `free` (the paper's) or `obstacle`: what an unmeasured point or object means.
    pub unmeasured: Unmeasured,
    /// Smallest share of the image an object without any depth must cover to count as an
    /// obstacle under `unmeasured = "obstacle"` (0 to 1).
    pub unmeasured_area: f64,
    /// Segmenter of runs of this scene unless the command line picks one: `learned` (the
    /// shipped model), `gt` (ground-truth oracle) or a path to a `.onnx` model.
    pub segmenter: String,
    /// What a learned model's semantic channels mean (unless the command line's `--classes`
    /// says): `parallax` (channel k is class k of `docs/classes.md`) or `coco` (COCO
    /// panoptic's 133 categories, mapped to these classes).
    pub classes: class::Classes,
    /// The classes the detector counts as obstacles (names as `docs/classes.md`), e.g.
    /// `["person", "car"]` [default: every class but none and ground]. The ground truth is
    /// not changed by it: an object of a class left out that lies in the path is still an
    /// obstacle there, which the scores show.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obstacle_classes: Option<Vec<ObstacleClass>>,
    /// An external detector in place of the paper's: program and arguments, started once per
    /// run and spoken to in `docs/protocol.md`'s protocol. Started only when the command line
    /// says `--allow-commands` (a scene file is data). Empty: the paper's detector.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
    /// The longest an external detector may take to answer one message, the handshake
    /// included (s); past it, the run ends with an error naming the frame.
    pub timeout_s: f64,
}
impl Default for DetectorSettings {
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
            tracking: false,
            lr_check: false,
            oracle_depth: false,
            unmeasured: Unmeasured::Free,
            unmeasured_area: 0.02,
            segmenter: "learned".into(),
            classes: Default::default(),
            obstacle_classes: None,
            command: vec![],
            timeout_s: 10.0,
        }
    }
}

/// When the controller brakes for an object in the path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum BrakePolicy {
    /// The paper's: the object's depth is within `detector.threshold_m`.
    Threshold,
    /// The object's depth is within `v·(latency + frame period) + v²/(2·decel) + margin_m`
    /// at the robot's current speed v.
    StoppingDistance,
}

/// The braking controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSettings {
    /// `threshold` (the paper's fixed distance) or `stopping-distance`.
    pub policy: BrakePolicy,
    /// Braking deceleration the stopping-distance policy counts on (m/s²)
    /// [default: robot.brake_friction × physics.gravity].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decel: Option<f64>,
    /// Extra distance the stopping-distance policy keeps (m).
    pub margin_m: f64,
    /// Time from a frame's capture until a decision on it reaches the brakes (s). Paper: 0.25.
    pub latency_s: f64,
    /// Extra half-width added to each side of the robot's width to form the path corridor (m).
    pub corridor_margin: f64,
    /// Once braking for an obstacle, keep braking until the robot has stopped or the path has
    /// been clear for this long (s), as emergency-braking systems do; 0 = the paper's
    /// per-frame rule (one frame without the obstacle releases the brakes).
    pub hold_s: f64,
    /// `fixed` (each decision reaches the brakes `latency_s` after its frame's capture: runs
    /// are deterministic) or `measured` (after the wall-clock time perception and control
    /// really took on the frame, recorded with each decision: a slow detector brakes late, as
    /// on a robot; runs are no longer reproducible). The stopping-distance policy still
    /// assumes `latency_s`.
    pub latency: LatencyMode,
    /// An external controller in place of the built-in policy: program and arguments, as for
    /// `detector.command` (started only with `--allow-commands`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
    /// The longest an external controller may take to answer one message (s).
    pub timeout_s: f64,
}

/// The recording.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecordSettings {
    /// `foxglove` (Foxglove's protobuf schemas and JSON: what Foxglove, Lichtblick and Rerun
    /// open, and what `parallax replay` reads) or `ros2` (a rosbag2 file: ros2msg schemas,
    /// CDR, REP-103/105 frames, for `ros2 bag play`); `--profile` overrides.
    pub profile: RecordProfile,
}

/// How the recording's messages are encoded.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum RecordProfile {
    #[default]
    Foxglove,
    Ros2,
}

/// When a decision reaches the brakes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum LatencyMode {
    /// `latency_s` after the frame's capture.
    Fixed,
    /// After the measured wall-clock time of the frame's perception and control.
    Measured,
}
impl Default for ControllerSettings {
    fn default() -> Self {
        Self {
            policy: BrakePolicy::Threshold,
            decel: None,
            margin_m: 0.5,
            latency_s: 0.25,
            corridor_margin: 0.15,
            hold_s: 0.0,
            latency: LatencyMode::Fixed,
            command: vec![],
            timeout_s: 10.0,
        }
    }
}

/// Procedural surface texture of a material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Texture {
    /// Flat colour: block matching has nothing to lock on (on purpose).
    None,
    /// Multi-octave value noise.
    Noise,
    /// Checkerboard.
    Checker,
    /// A camera calibration target: OpenCV's sample checkerboard of 10 × 7 squares (9 × 6
    /// inner corners) of `scale` metres, black on the material's colour, centred on the face
    /// across the object's own x axis, in a quiet zone of that colour (give the board at least
    /// 12 × 9 squares: `size = [thin, 12·scale, 9·scale]`). `contrast` does not apply.
    Target,
    /// Baked (a mipmapped, anisotropically filtered image, `scale` metres a tile; the colour
    /// tints it, `[0.5, 0.5, 0.5]` shows its own; `contrast` does not apply): asphalt.
    Asphalt,
    /// Baked: grass.
    Grass,
    /// Baked: gravel, pebbles about a twelfth of a tile across.
    Gravel,
    /// Baked: asphalt with a dashed white line along x every tile (60 % painted, 6 % of the
    /// tile wide): lane markings, e.g. `scale = 3.5` for 3.5 m lanes.
    Lane,
}

/// The calibration target's squares across and down ([`Texture::Target`]).
pub const TARGET_SQUARES: [u32; 2] = [10, 7];

/// Surface appearance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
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
    /// Upright capsule of `radius` and total `height` (≥ 2 radius), e.g. a pedestrian. Its
    /// semantic class is "cylinder".
    Capsule,
    /// Triangle mesh from the Wavefront OBJ file `mesh` (Z up, metres × `scale`), of the
    /// semantic class `class`.
    Mesh,
}

/// The semantic class an obstacle is rendered and segmented as ([`class::TABLE`]'s names,
/// but ground and none: an obstacle is neither).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ObstacleClass {
    Wall,
    Box,
    Cylinder,
    Sphere,
    Person,
    Car,
    Bicycle,
    TrafficCone,
    Pallet,
    Kerb,
    Bollard,
    Fence,
    Step,
    Obstacle,
}

impl ObstacleClass {
    /// Its id in [`class::TABLE`] (whose order, from `wall` on, this enum follows).
    pub fn id(self) -> u8 {
        self as u8 + class::WALL
    }
}

/// A mesh obstacle's triangles, loaded from its OBJ or glTF file when the scene is loaded.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    /// Vertices in the obstacle's own frame (m, scaled): Z up, centred on the bounding box.
    pub vertices: Vec<[f32; 3]>,
    pub triangles: Vec<[u32; 3]>,
    /// Per triangle, the file's own colour (linear RGB: a glTF material's base colour);
    /// empty when the file has none (OBJ), and the obstacle's `material.color` is used.
    pub colors: Vec<[f32; 3]>,
    /// Half extents of the bounding box (m), at rest.
    pub half_extents: [f64; 3],
    /// The file's animation, if it has one ([`animation`]): the vertices above are its rest pose.
    pub animation: Option<animation::Animation>,
}

impl TriMesh {
    /// The mesh in the pose of its animation at cycle time `t` (s); itself without one.
    pub fn posed(&self, t: f32) -> TriMesh {
        match &self.animation {
            None => self.clone(),
            Some(a) => TriMesh {
                vertices: a.pose(&self.vertices, t),
                triangles: self.triangles.clone(),
                colors: self.colors.clone(),
                half_extents: self.half_extents,
                animation: self.animation.clone(),
            },
        }
    }
}

/// What a mesh obstacle collides as.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum MeshCollider {
    /// Its own triangles (exact; for a static or kinematic obstacle, as every obstacle is).
    #[default]
    Trimesh,
    /// The convex hull of its vertices (a pallet's gaps, a fence's slats filled in).
    ConvexHull,
    /// Convex parts that follow its shape (V-HACD): concave outline, convex queries.
    ConvexDecomposition,
}

/// Geometry of an obstacle, resolved from its `shape` and size fields.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub enum Shape {
    Box { size: [f64; 3] },
    Wall { size: [f64; 3] },
    Cylinder { radius: f64, height: f64 },
    Sphere { radius: f64 },
    Capsule { radius: f64, height: f64 },
    Mesh { half_extents: [f64; 3] },
}

impl Shape {
    /// Height of the shape's bounding box (m).
    pub fn height(&self) -> f64 {
        match *self {
            Shape::Box { size } | Shape::Wall { size } => size[2],
            Shape::Cylinder { height, .. } | Shape::Capsule { height, .. } => height,
            Shape::Sphere { radius } => 2.0 * radius,
            Shape::Mesh { half_extents, .. } => 2.0 * half_extents[2],
        }
    }
    /// Half extents of the shape's axis-aligned bounding box before yaw (m).
    pub fn half_extents(&self) -> [f64; 3] {
        match *self {
            Shape::Box { size } | Shape::Wall { size } => [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0],
            Shape::Cylinder { radius, height } | Shape::Capsule { radius, height } => [radius, radius, height / 2.0],
            Shape::Sphere { radius } => [radius; 3],
            Shape::Mesh { half_extents, .. } => half_extents,
        }
    }
}

/// How an obstacle moves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged, deny_unknown_fields)]
pub enum Motion {
    /// Constant velocity `[vx, vy]` (m/s) from the start of the run.
    Velocity { velocity: [f64; 2] },
    /// Piecewise-linear path through `[t, x, y]` points (s, m, m), held before the first
    /// and after the last.
    Waypoints { waypoints: Vec<[f64; 3]> },
}

/// A condition on the run, checked at every physics step (ScenarioRunner's triggers): one
/// key, e.g. `{ robot_within_m = 8.0 }`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Trigger {
    /// Simulation time has reached this (s).
    TimeS(f64),
    /// The robot's front centre is within this horizontal distance of the obstacle's centre (m).
    RobotWithinM(f64),
    /// At its current speed the robot's front would reach the obstacle, along its heading,
    /// within this time (s): `(distance ahead) / speed < T`, for an obstacle ahead.
    TtcBelowS(f64),
}

/// The robot as a trigger sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotView {
    /// Centre of its front face on the ground (m).
    pub front: [f64; 2],
    /// Unit vector it drives along.
    pub heading: [f64; 2],
    /// Forward speed (m/s).
    pub speed: f64,
}

impl Trigger {
    /// Whether the condition holds at time `t` for a robot `robot` and an obstacle whose
    /// centre is at `obstacle`.
    pub fn holds(&self, t: f64, robot: &RobotView, obstacle: [f64; 2]) -> bool {
        let (dx, dy) = (obstacle[0] - robot.front[0], obstacle[1] - robot.front[1]);
        match *self {
            Trigger::TimeS(at) => t >= at - 1e-9,
            Trigger::RobotWithinM(d) => dx.hypot(dy) <= d,
            Trigger::TtcBelowS(ttc) => {
                let ahead = dx * robot.heading[0] + dy * robot.heading[1];
                ahead > 0.0 && robot.speed > 0.0 && ahead / robot.speed < ttc
            }
        }
    }

    /// The trigger's number, for validation.
    pub fn value(&self) -> f64 {
        match *self {
            Trigger::TimeS(v) | Trigger::RobotWithinM(v) | Trigger::TtcBelowS(v) => v,
        }
    }
}

/// When an obstacle's motion started and stopped (s), as far as the run has gone.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Schedule {
    pub started: Option<f64>,
    pub stopped: Option<f64>,
}

/// One obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Name shown in recordings and collision reports.
    #[serde(default)]
    pub name: Option<String>,
    pub shape: ShapeKind,
    /// Box and wall size `[x, y, z]` (m), before `yaw_deg`.
    #[serde(default)]
    pub size: Option<[f64; 3]>,
    /// Mesh file: glTF 2.0 (`.gltf`, `.glb`) or Wavefront OBJ, relative to the scene file
    /// that names it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mesh: Option<String>,
    /// Uniform scale of the mesh file's coordinates to metres [default: 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// What a mesh collides as: `trimesh` (its triangles), `convex-hull` or
    /// `convex-decomposition` [default: trimesh].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub collider: Option<MeshCollider>,
    /// Semantic class, by name (`"person"`, `"car"`, `"traffic-cone"`…: `docs/classes.md`)
    /// [default: the shape's — box, wall, cylinder (capsules too), sphere; box for a mesh].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<ObstacleClass>,
    /// The mesh's triangles (loaded with the scene; not part of the file format).
    #[serde(skip)]
    #[schemars(skip)]
    pub trimesh: Option<std::sync::Arc<TriMesh>>,
    /// Cylinder, capsule and sphere radius (m).
    #[serde(default)]
    pub radius: Option<f64>,
    /// Cylinder and capsule height (m).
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
    /// The motion starts when this first holds [default: at once]; its clock (a velocity's,
    /// the waypoints' times) runs from then, and until then the obstacle stands at the
    /// motion's start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Trigger>,
    /// Once started, the obstacle halts where it is when this first holds [default: never].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stop: Option<Trigger>,
}

impl Obstacle {
    /// The semantic class id it is rendered and segmented as: its `class`, else its shape's.
    pub fn class(&self) -> u8 {
        self.class.map_or_else(|| self.geometry().class(), ObstacleClass::id)
    }

    /// The resolved geometry. Valid for any obstacle of a validated [`Scene`].
    pub fn geometry(&self) -> Shape {
        let size = self.size.unwrap_or([1.0; 3]);
        let radius = self.radius.unwrap_or(0.5);
        match self.shape {
            ShapeKind::Box => Shape::Box { size },
            ShapeKind::Wall => Shape::Wall { size },
            ShapeKind::Cylinder => Shape::Cylinder { radius, height: self.height.unwrap_or(1.0) },
            ShapeKind::Sphere => Shape::Sphere { radius },
            ShapeKind::Capsule => Shape::Capsule { radius, height: self.height.unwrap_or(1.0) },
            ShapeKind::Mesh => Shape::Mesh { half_extents: self.trimesh.as_ref().map_or([0.5; 3], |m| m.half_extents) },
        }
    }

    /// Half extents of its footprint's axis-aligned bounding box on the ground, yaw
    /// included, `[along x, along y]` (m): a round shape's radius; a box's rotated rectangle.
    pub fn footprint_half_extents(&self) -> [f64; 2] {
        let he = self.geometry().half_extents();
        match self.geometry() {
            Shape::Sphere { .. } | Shape::Cylinder { .. } | Shape::Capsule { .. } => [he[0], he[1]],
            Shape::Box { .. } | Shape::Wall { .. } | Shape::Mesh { .. } => {
                let (s, c) = self.yaw_deg.to_radians().sin_cos();
                [c.abs() * he[0] + s.abs() * he[1], s.abs() * he[0] + c.abs() * he[1]]
            }
        }
    }

    /// The schedule at t = 0: a motion without a start trigger has started.
    pub fn initial_schedule(&self) -> Schedule {
        Schedule { started: (self.motion.is_some() && self.start.is_none()).then_some(0.0), stopped: None }
    }

    /// Where the obstacle's ground point starts (m).
    pub fn start_position(&self) -> [f64; 2] {
        self.motion_position(0.0)
    }

    /// Position of the obstacle's ground point at time `t` (s) under `schedule`: at the
    /// motion's start until it started, held from when it stopped.
    pub fn position_on(&self, schedule: Schedule, t: f64) -> [f64; 2] {
        match schedule.started {
            None => self.start_position(),
            Some(t0) => self.motion_position(schedule.stopped.map_or(t, |t1| t.min(t1)) - t0),
        }
    }

    /// `schedule` moved on to time `t`: a start or stop trigger that holds now for `robot`
    /// fires.
    pub fn advance_schedule(&self, mut schedule: Schedule, t: f64, robot: &RobotView) -> Schedule {
        let here = self.position_on(schedule, t);
        match (schedule.started, schedule.stopped) {
            (None, _) if self.motion.is_some() && self.start.is_none_or(|c| c.holds(t, robot, here)) => {
                schedule.started = Some(t);
            }
            (Some(_), None) if self.stop.is_some_and(|c| c.holds(t, robot, here)) => schedule.stopped = Some(t),
            _ => {}
        }
        schedule
    }

    /// Position of the obstacle's ground point `tau` seconds into its motion.
    fn motion_position(&self, tau: f64) -> [f64; 2] {
        match &self.motion {
            None => self.at,
            Some(Motion::Velocity { velocity }) => [self.at[0] + velocity[0] * tau, self.at[1] + velocity[1] * tau],
            Some(Motion::Waypoints { waypoints }) => {
                let first = waypoints[0];
                if tau <= first[0] {
                    return [first[1], first[2]];
                }
                for w in waypoints.windows(2) {
                    let (a, b) = (w[0], w[1]);
                    if tau <= b[0] {
                        let s = if b[0] > a[0] { (tau - a[0]) / (b[0] - a[0]) } else { 1.0 };
                        return [a[1] + s * (b[1] - a[1]), a[2] + s * (b[2] - a[2])];
                    }
                }
                let last = waypoints[waypoints.len() - 1];
                [last[1], last[2]]
            }
        }
    }

    /// How far its ground point has gone along its motion by time `t` under `schedule` (m).
    pub fn travelled(&self, schedule: Schedule, t: f64) -> f64 {
        let Some(t0) = schedule.started else { return 0.0 };
        let tau = schedule.stopped.map_or(t, |t1| t.min(t1)) - t0;
        match &self.motion {
            None => 0.0,
            Some(Motion::Velocity { velocity }) => velocity[0].hypot(velocity[1]) * tau.max(0.0),
            Some(Motion::Waypoints { waypoints }) => waypoints
                .windows(2)
                .map(|w| {
                    let (a, b) = (w[0], w[1]);
                    let covered = if b[0] > a[0] {
                        ((tau - a[0]) / (b[0] - a[0])).clamp(0.0, 1.0)
                    } else {
                        (tau >= b[0]) as u8 as f64
                    };
                    covered * (b[1] - a[1]).hypot(b[2] - a[2])
                })
                .sum(),
        }
    }

    /// Its mesh as it is drawn and collides at time `t` under `schedule`, when that is not
    /// its rest pose: an animated mesh ([`animation`]) of an obstacle that has moved, posed
    /// where its cycle has got to by the distance travelled (or the time moved).
    pub fn posed_mesh(&self, schedule: Schedule, t: f64) -> Option<std::sync::Arc<TriMesh>> {
        let mesh = self.trimesh.as_ref()?;
        let a = mesh.animation.as_ref()?;
        let t0 = schedule.started?;
        let moving = schedule.stopped.map_or(t, |t1| t.min(t1)) - t0;
        Some(std::sync::Arc::new(mesh.posed(a.cycle_time(self.travelled(schedule, t), moving))))
    }

    /// True when the obstacle moves (a kinematic body), false when static.
    pub fn is_moving(&self) -> bool {
        self.motion.is_some()
    }
}

/// Semantic classes shared by the renderer, the segmenters and the detector.
/// `0` is "nothing" (sky).
pub mod class {
    //! The semantic classes: named, numbered by their place in [`TABLE`] (the id the
    //! renderer writes and the learned model's channel order), each a thing (instances) or
    //! stuff, and aligned with COCO panoptic's category names where one exists ([`coco`]).

    use serde::{Deserialize, Serialize};

    pub const NONE: u8 = 0;
    pub const GROUND: u8 = 1;
    pub const WALL: u8 = 2;
    pub const BOX: u8 = 3;
    pub const CYLINDER: u8 = 4;
    pub const SPHERE: u8 = 5;
    pub const PERSON: u8 = 6;
    pub const CAR: u8 = 7;
    pub const BICYCLE: u8 = 8;
    pub const TRAFFIC_CONE: u8 = 9;
    pub const PALLET: u8 = 10;
    pub const KERB: u8 = 11;
    pub const BOLLARD: u8 = 12;
    pub const FENCE: u8 = 13;
    pub const STEP: u8 = 14;
    pub const OBSTACLE: u8 = 15;

    /// One semantic class.
    #[derive(Debug, Clone, Copy, PartialEq, Eq)]
    pub struct Class {
        /// As scenes, reports and datasets spell it.
        pub name: &'static str,
        /// Counted as instances (each object its own segment), not as one region.
        pub thing: bool,
        /// The robot may drive on it: never an obstacle.
        pub drivable: bool,
        /// The COCO panoptic category it is, where COCO has one.
        pub coco: Option<&'static str>,
    }

    const fn c(name: &'static str, thing: bool, coco: Option<&'static str>) -> Class {
        Class { name, thing, drivable: false, coco }
    }

    /// Every class, by id. The first six are the ones the shipped model knows.
    pub const TABLE: [Class; 16] = [
        c("none", false, Some("sky-other-merged")),
        Class { name: "ground", thing: false, drivable: true, coco: Some("road") },
        c("wall", false, Some("wall-other-merged")),
        c("box", true, None),
        c("cylinder", true, None),
        c("sphere", true, None),
        c("person", true, Some("person")),
        c("car", true, Some("car")),
        c("bicycle", true, Some("bicycle")),
        c("traffic-cone", true, None),
        c("pallet", true, None),
        c("kerb", true, None),
        c("bollard", true, None),
        c("fence", false, Some("fence-merged")),
        c("step", false, Some("stairs")),
        c("obstacle", true, None),
    ];

    /// How many classes there are.
    pub const COUNT: usize = TABLE.len();

    /// The name of class `id` (`"?"` for an id no class has).
    pub fn name(id: u8) -> &'static str {
        TABLE.get(id as usize).map_or("?", |c| c.name)
    }

    /// The class called `name`.
    pub fn by_name(name: &str) -> Option<u8> {
        TABLE.iter().position(|c| c.name == name).map(|i| i as u8)
    }

    /// Classes the robot may drive on: never obstacles.
    pub fn is_drivable(class: u8) -> bool {
        TABLE.get(class as usize).is_some_and(|c| c.drivable)
    }

    /// Classes whose objects are instances of their own.
    pub fn is_thing(class: u8) -> bool {
        TABLE.get(class as usize).is_some_and(|c| c.thing)
    }

    /// What a segmentation model's semantic channels mean: its class table.
    #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
    #[serde(rename_all = "kebab-case")]
    pub enum Classes {
        /// Channel k is class k of [`TABLE`] (the model may know only the first few, as the
        /// shipped one knows six).
        #[default]
        Parallax,
        /// COCO panoptic's 133 categories in their usual contiguous order (80 things, then 53
        /// stuff: Detectron2's Panoptic-DeepLab), mapped to these classes by [`coco::to_class`].
        Coco,
    }

    impl Classes {
        /// The number of semantic channels a model of this table may have.
        pub fn channels(self) -> std::ops::RangeInclusive<usize> {
            match self {
                Classes::Parallax => 2..=COUNT,
                Classes::Coco => coco::CATEGORIES.len()..=coco::CATEGORIES.len(),
            }
        }

        /// The class of semantic channel `channel` (of a model within [`Classes::channels`]).
        pub fn class_of(self, channel: usize) -> u8 {
            match self {
                Classes::Parallax => channel as u8,
                Classes::Coco => coco::to_class(channel),
            }
        }
    }

    impl std::str::FromStr for Classes {
        type Err = String;
        fn from_str(s: &str) -> Result<Classes, String> {
            match s {
                "parallax" => Ok(Classes::Parallax),
                "coco" => Ok(Classes::Coco),
                _ => Err(format!("unknown class table `{s}`: use parallax or coco")),
            }
        }
    }

    pub mod coco {
        //! COCO panoptic's categories (panopticapi's `panoptic_coco_categories.json`, in its
        //! order: the contiguous ids a COCO-trained Panoptic-DeepLab's semantic channels
        //! follow) and what each is here.

        use super::*;

        /// `(name, isthing)` per contiguous id.
        pub const CATEGORIES: [(&str, bool); 133] = [
            ("person", true),
            ("bicycle", true),
            ("car", true),
            ("motorcycle", true),
            ("airplane", true),
            ("bus", true),
            ("train", true),
            ("truck", true),
            ("boat", true),
            ("traffic light", true),
            ("fire hydrant", true),
            ("stop sign", true),
            ("parking meter", true),
            ("bench", true),
            ("bird", true),
            ("cat", true),
            ("dog", true),
            ("horse", true),
            ("sheep", true),
            ("cow", true),
            ("elephant", true),
            ("bear", true),
            ("zebra", true),
            ("giraffe", true),
            ("backpack", true),
            ("umbrella", true),
            ("handbag", true),
            ("tie", true),
            ("suitcase", true),
            ("frisbee", true),
            ("skis", true),
            ("snowboard", true),
            ("sports ball", true),
            ("kite", true),
            ("baseball bat", true),
            ("baseball glove", true),
            ("skateboard", true),
            ("surfboard", true),
            ("tennis racket", true),
            ("bottle", true),
            ("wine glass", true),
            ("cup", true),
            ("fork", true),
            ("knife", true),
            ("spoon", true),
            ("bowl", true),
            ("banana", true),
            ("apple", true),
            ("sandwich", true),
            ("orange", true),
            ("broccoli", true),
            ("carrot", true),
            ("hot dog", true),
            ("pizza", true),
            ("donut", true),
            ("cake", true),
            ("chair", true),
            ("couch", true),
            ("potted plant", true),
            ("bed", true),
            ("dining table", true),
            ("toilet", true),
            ("tv", true),
            ("laptop", true),
            ("mouse", true),
            ("remote", true),
            ("keyboard", true),
            ("cell phone", true),
            ("microwave", true),
            ("oven", true),
            ("toaster", true),
            ("sink", true),
            ("refrigerator", true),
            ("book", true),
            ("clock", true),
            ("vase", true),
            ("scissors", true),
            ("teddy bear", true),
            ("hair drier", true),
            ("toothbrush", true),
            ("banner", false),
            ("blanket", false),
            ("bridge", false),
            ("cardboard", false),
            ("counter", false),
            ("curtain", false),
            ("door-stuff", false),
            ("floor-wood", false),
            ("flower", false),
            ("fruit", false),
            ("gravel", false),
            ("house", false),
            ("light", false),
            ("mirror-stuff", false),
            ("net", false),
            ("pillow", false),
            ("platform", false),
            ("playingfield", false),
            ("railroad", false),
            ("river", false),
            ("road", false),
            ("roof", false),
            ("sand", false),
            ("sea", false),
            ("shelf", false),
            ("snow", false),
            ("stairs", false),
            ("tent", false),
            ("towel", false),
            ("wall-brick", false),
            ("wall-stone", false),
            ("wall-tile", false),
            ("wall-wood", false),
            ("water-other", false),
            ("window-blind", false),
            ("window-other", false),
            ("tree-merged", false),
            ("fence-merged", false),
            ("ceiling-merged", false),
            ("sky-other-merged", false),
            ("cabinet-merged", false),
            ("table-merged", false),
            ("floor-other-merged", false),
            ("pavement-merged", false),
            ("mountain-merged", false),
            ("grass-merged", false),
            ("dirt-merged", false),
            ("paper-merged", false),
            ("food-other-merged", false),
            ("building-other-merged", false),
            ("rock-merged", false),
            ("wall-other-merged", false),
            ("rug-merged", false),
        ];

        /// COCO stuff a wheeled robot drives on: ground here.
        pub const DRIVABLE: [&str; 12] = [
            "road",
            "pavement-merged",
            "playingfield",
            "gravel",
            "sand",
            "dirt-merged",
            "grass-merged",
            "floor-wood",
            "floor-other-merged",
            "rug-merged",
            "snow",
            "platform",
        ];

        /// The class of COCO category `id` (contiguous): the class COCO's name is aligned
        /// with ([`Class::coco`]); else ground for [`DRIVABLE`] stuff, `wall` for other stuff
        /// (every surface not driven on is in the way) and `obstacle` for other things.
        pub fn to_class(id: usize) -> u8 {
            let Some(&(name, thing)) = CATEGORIES.get(id) else { return NONE };
            if let Some(k) = TABLE.iter().position(|c| c.coco == Some(name)) {
                return k as u8;
            }
            match (thing, DRIVABLE.contains(&name)) {
                (true, _) => OBSTACLE,
                (false, true) => GROUND,
                (false, false) => WALL,
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        #[test]
        fn every_class_is_named_once_and_the_shipped_six_keep_their_ids() {
            for (id, c) in TABLE.iter().enumerate() {
                assert_eq!(by_name(c.name), Some(id as u8), "{}", c.name);
            }
            assert_eq!(
                TABLE[..6].iter().map(|c| c.name).collect::<Vec<_>>(),
                ["none", "ground", "wall", "box", "cylinder", "sphere"]
            );
            assert!(is_drivable(GROUND) && (0..COUNT as u8).filter(|&c| is_drivable(c)).count() == 1);
            assert!(is_thing(PERSON) && is_thing(KERB) && !is_thing(FENCE) && !is_thing(WALL) && !is_thing(NONE));
        }

        #[test]
        fn an_obstacle_class_is_the_table_entry_of_its_name() {
            use crate::ObstacleClass;
            let all = [
                "wall",
                "box",
                "cylinder",
                "sphere",
                "person",
                "car",
                "bicycle",
                "traffic-cone",
                "pallet",
                "kerb",
                "bollard",
                "fence",
                "step",
                "obstacle",
            ];
            for name in all {
                let parsed: ObstacleClass = serde_json::from_value(serde_json::json!(name)).unwrap();
                assert_eq!(parsed.id(), by_name(name).unwrap(), "{name}");
            }
            // Every class but none and ground can be an obstacle's.
            assert_eq!(all.len(), COUNT - 2);
        }

        #[test]
        fn coco_categories_map_to_the_classes_their_names_are() {
            assert_eq!(coco::CATEGORIES.len(), 133);
            assert_eq!(coco::CATEGORIES.iter().filter(|c| c.1).count(), 80, "80 things, then 53 stuff");
            assert!(coco::CATEGORIES[..80].iter().all(|c| c.1));
            let of = |name: &str| coco::to_class(coco::CATEGORIES.iter().position(|c| c.0 == name).expect(name));
            let want = [
                ("person", PERSON),
                ("bicycle", BICYCLE),
                ("car", CAR),
                ("dog", OBSTACLE),
                ("truck", OBSTACLE),
                ("road", GROUND),
                ("grass-merged", GROUND),
                ("pavement-merged", GROUND),
                ("gravel", GROUND),
                ("sky-other-merged", NONE),
                ("fence-merged", FENCE),
                ("stairs", STEP),
                ("wall-brick", WALL),
                ("wall-other-merged", WALL),
                ("tree-merged", WALL),
                ("building-other-merged", WALL),
                ("river", WALL),
            ];
            for (name, class) in want {
                assert_eq!(of(name), class, "{name}");
            }
            // Every class that names a COCO category names one that exists.
            for c in TABLE.iter().filter_map(|c| c.coco) {
                assert!(coco::CATEGORIES.iter().any(|k| k.0 == c), "{c}");
            }
            // Things stay things and stuff stuff.
            for (id, &(name, thing)) in coco::CATEGORIES.iter().enumerate() {
                let c = coco::to_class(id);
                assert!(c == NONE || is_thing(c) == thing, "{name}");
            }
            assert_eq!(coco::to_class(133), NONE, "past the table");
        }
    }
}

impl Shape {
    /// The semantic class id of an obstacle of this shape that names none (see [`class`]).
    pub fn class(&self) -> u8 {
        match self {
            Shape::Box { .. } => class::BOX,
            Shape::Wall { .. } => class::WALL,
            Shape::Cylinder { .. } | Shape::Capsule { .. } => class::CYLINDER,
            Shape::Mesh { .. } => class::BOX,
            Shape::Sphere { .. } => class::SPHERE,
        }
    }
}

impl Scene {
    /// Number of physics steps per camera frame.
    pub fn steps_per_frame(&self) -> u32 {
        self.physics.rate_hz / self.rig.rate_hz
    }

    /// Half-width of the path corridor (m): the robot's half-width plus
    /// `controller.corridor_margin`. What the controller brakes within and what counts as
    /// "in the path" for ground truth.
    pub fn corridor_half_width(&self) -> f64 {
        self.robot.size[1] / 2.0 + self.controller.corridor_margin
    }

    /// The robot's route ([`route::Route`]).
    pub fn route(&self) -> route::Route {
        route::Route::new(self.robot.start, &self.robot.route)
    }

    /// Display name of obstacle `index` (its `name`, or `"<shape>#<index>"`).
    pub fn obstacle_name(&self, index: usize) -> String {
        let o = &self.obstacles[index];
        o.name.clone().unwrap_or_else(|| format!("{}#{index}", class::name(o.class())))
    }
}

/// The JSON Schema of scene files, for editor completion (`parallax schema`). Any number may
/// also be written as a distribution (see [`load`]); the schema says so.
pub fn schema() -> serde_json::Value {
    let mut v = serde_json::to_value(schemars::schema_for!(Scene)).expect("schemas serialise");
    load::allow_distributions(&mut v);
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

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
        assert_eq!(s.obstacles[1].position_on(s.obstacles[1].initial_schedule(), 2.0), [3.0, -1.0]);
    }

    #[test]
    fn waypoints_interpolate_and_hold() {
        let s = parse("[[obstacle]]\nshape = \"sphere\"\nradius = 0.3\nat = [5, 0]\nmotion = { waypoints = [[1, 5, 2], [3, 5, -2]] }\n").unwrap();
        let o = &s.obstacles[0];
        assert_eq!(o.position_on(o.initial_schedule(), 0.0), [5.0, 2.0]);
        assert_eq!(o.position_on(o.initial_schedule(), 2.0), [5.0, 0.0]);
        assert_eq!(o.position_on(o.initial_schedule(), 9.0), [5.0, -2.0]);
    }

    #[test]
    fn a_triggered_motion_waits_runs_on_its_own_clock_and_stops() {
        let s = parse(
            "duration_s = 9\n[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [20, 4]\nmotion = { velocity = [0, -2] }\n\
             start = { robot_within_m = 8.0 }\nstop = { time_s = 6.0 }\n",
        )
        .unwrap();
        let o = &s.obstacles[0];
        assert_eq!((o.start, o.stop), (Some(Trigger::RobotWithinM(8.0)), Some(Trigger::TimeS(6.0))));
        let robot = |x: f64| RobotView { front: [x, 0.0], heading: [1.0, 0.0], speed: 5.0 };
        let mut sch = o.initial_schedule();
        assert_eq!(sch, Schedule::default(), "waits for its trigger");
        // 8.94 m away at x = 12: not yet; 7.2 m at x = 14 (t = 3): it starts.
        sch = o.advance_schedule(sch, 2.5, &robot(12.0));
        assert_eq!(sch.started, None);
        assert_eq!(o.position_on(sch, 2.5), [20.0, 4.0]);
        sch = o.advance_schedule(sch, 3.0, &robot(14.0));
        assert_eq!(sch.started, Some(3.0));
        assert_eq!(o.position_on(sch, 4.0), [20.0, 2.0], "one second into its motion");
        // Stops at t = 6, held there.
        sch = o.advance_schedule(sch, 6.0, &robot(30.0));
        assert_eq!(sch.stopped, Some(6.0));
        assert_eq!(o.position_on(sch, 8.0), [20.0, -2.0]);
        // A time-to-collision trigger: 10 m ahead at 5 m/s is 2 s; beside or behind, never.
        let ttc = Trigger::TtcBelowS(2.5);
        assert!(ttc.holds(0.0, &robot(10.0), [20.0, 3.0]));
        assert!(!ttc.holds(0.0, &robot(5.0), [20.0, 3.0]), "3 s away");
        assert!(!ttc.holds(0.0, &robot(21.0), [20.0, 3.0]), "behind the robot");
        assert!(!ttc.holds(0.0, &RobotView { speed: 0.0, ..robot(19.0) }, [20.0, 3.0]), "standing");
        // Without triggers a motion runs from t = 0.
        let plain =
            parse("[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [5, 0]\nmotion = { velocity = [1, 0] }\n")
                .unwrap();
        assert_eq!(plain.obstacles[0].initial_schedule().started, Some(0.0));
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

    #[test]
    fn distributions_are_sampled_from_the_seed() {
        let text = "seed = 7\n[robot]\nspeed = { uniform = [2.0, 4.0] }\nmass = { choice = [10, 20, 30] }\n\
                    [rig]\nwidth = { uniform = [320, 330] }\n\
                    [[obstacle]]\nshape = \"sphere\"\nradius = 0.5\nat = [{ normal = [5.0, 0.1] }, 0]\n\
                    material = { texture = { choice = [\"noise\", \"checker\", \"none\"] } }\n";
        let a = parse(text).unwrap();
        let b = parse(text).unwrap();
        assert_eq!(a, b, "same seed, same scene");
        assert!((2.0..=4.0).contains(&a.robot.speed));
        assert!([10.0, 20.0, 30.0].contains(&a.robot.mass));
        assert!((320..=330).contains(&a.rig.width));
        assert!((a.obstacles[0].at[0] - 5.0).abs() < 1.0);
        let other = parse(&text.replace("seed = 7", "seed = 8")).unwrap();
        assert_ne!(a.robot.speed, other.robot.speed, "another seed, another draw");
    }

    #[test]
    fn a_bad_draw_is_reported_at_the_distribution() {
        let e = parse("[robot]\nmass = { uniform = [-2.0, -1.0] }\n").unwrap_err();
        assert_eq!(e, "s.toml:2:8: robot.mass: must be a finite number > 0");
        let e = parse("[robot]\nspeed = { uniform = [3.0] }\n").unwrap_err();
        assert_eq!(e, "s.toml:2:21: uniform: needs [low, high], two numbers");
        // Positions after a rewritten value still map to the original text.
        let e = parse("[robot]\nspeed = { normal = [3.0, 0.5] }\nmass = -1\n").unwrap_err();
        assert_eq!(e, "s.toml:3:8: robot.mass: must be a finite number > 0");
    }

    #[test]
    fn only_a_single_key_inline_table_is_a_distribution() {
        // Two keys, or a `[table]` header: plain data, which the scene types then reject.
        let e = parse("[robot]\nspeed = { uniform = [2.0, 2.0], x = 1 }\n").unwrap_err();
        assert!(e.starts_with("s.toml:2:9: invalid type: map, expected f64"), "{e}");
        let e = parse("[robot.speed]\nuniform = [2.0, 2.0]\n").unwrap_err();
        assert!(e.contains("invalid type: map, expected f64"), "{e}");
    }

    #[test]
    fn every_malformed_distribution_is_an_error_at_its_argument() {
        let cases = [
            ("{ uniform = [1.0, 2.0, 3.0] }", "uniform: needs [low, high], two numbers"),
            ("{ uniform = [1.0, \"a\"] }", "uniform: needs [low, high], two numbers"),
            ("{ uniform = [1.0, 2.0, \"a\"] }", "uniform: needs [low, high], two numbers"),
            ("{ uniform = [3.0, 1.0] }", "uniform: needs finite [low, high] with low <= high"),
            ("{ uniform = [-inf, 1.0] }", "uniform: needs finite [low, high] with low <= high"),
            ("{ uniform = [1.0, nan] }", "uniform: needs finite [low, high] with low <= high"),
            ("{ normal = [1.0] }", "normal: needs [mean, sd], two numbers"),
            ("{ normal = [1.0, -0.5] }", "normal: needs finite [mean, sd] with sd >= 0"),
            ("{ normal = [inf, 1.0] }", "normal: needs finite [mean, sd] with sd >= 0"),
            ("{ normal = [1.0, inf] }", "normal: needs finite [mean, sd] with sd >= 0"),
            ("{ choice = [] }", "choice: needs a non-empty list of values"),
            ("{ choice = 3 }", "choice: needs a non-empty list of values"),
        ];
        for (dist, why) in cases {
            let e = parse(&format!("[robot]\nspeed = {dist}\n")).unwrap_err();
            let col = dist.find('=').unwrap() + 2 + "speed = ".len() + 1;
            assert_eq!(e, format!("s.toml:2:{col}: {why}"), "{dist}");
        }
    }

    #[test]
    fn uniform_draws_integers_only_between_integer_bounds() {
        for seed in 0..8 {
            let s = parse(&format!(
                "seed = {seed}\n[robot]\nspeed = {{ uniform = [2, 3.5] }}\nmass = {{ uniform = [20, 22] }}\n"
            ))
            .unwrap();
            assert!((2.0..=3.5).contains(&s.robot.speed) && s.robot.speed.fract() != 0.0, "{}", s.robot.speed);
            assert!([20.0, 21.0, 22.0].contains(&s.robot.mass), "{}", s.robot.mass);
        }
    }

    #[test]
    fn includes_replace_arrays_other_than_obstacles() {
        let dir = std::env::temp_dir().join(format!("parallax-include-arrays-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("base.toml"), "[ground.material]\ncolor = [0.1, 0.2, 0.3]\n").unwrap();
        let s = Scene::from_str_named(
            "include = [\"base.toml\"]\n[ground.material]\ncolor = [0.4, 0.5, 0.6]\n",
            &dir.join("d.toml"),
        )
        .unwrap();
        assert_eq!(s.ground.material.color, [0.4, 0.5, 0.6]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A glTF file's meshes through their nodes' transforms, +Y up turned to +Z up, each
    /// triangle in its primitive's base colour; a shipped asset stands as tall as it was made.
    #[test]
    fn gltf_meshes_come_through_their_nodes_in_the_world_frame() {
        use base64::Engine as _;
        let dir = std::env::temp_dir().join(format!("parallax-gltf-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // One triangle (0,0,0) (1,0,0) (0,1,0) in glTF coordinates, drawn by two nodes: as is,
        // and a child turned 90° about glTF's x and moved 2 along its y (up), in red.
        let bytes: Vec<u8> = [0f32, 0., 0., 1., 0., 0., 0., 1., 0.].iter().flat_map(|v| v.to_le_bytes()).collect();
        let uri = format!(
            "data:application/octet-stream;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&bytes)
        );
        let h = std::f32::consts::FRAC_1_SQRT_2;
        let doc = serde_json::json!({
            "asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "children": [1]}, {"mesh": 1, "rotation": [h, 0.0, 0.0, h], "translation": [0.0, 2.0, 0.0]}],
            "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.0, 0.0, 1.0]}}],
            "meshes": [
                {"primitives": [{"attributes": {"POSITION": 0}}]},
                {"primitives": [{"attributes": {"POSITION": 0}, "material": 0}]}
            ],
            "buffers": [{"uri": uri, "byteLength": 36}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 36}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]}]
        });
        std::fs::write(dir.join("t.gltf"), doc.to_string()).unwrap();
        let s = Scene::from_str_named(
            "[[obstacle]]\nshape = \"mesh\"\nmesh = \"t.gltf\"\nat = [5, 0]\n",
            &dir.join("s.toml"),
        )
        .unwrap();
        let m = s.obstacles[0].trimesh.as_ref().unwrap();
        assert_eq!(m.triangles.len(), 2);
        // In the world frame before centring: the first triangle (0,0,0) (1,0,0) (0,0,1); the
        // child's, its y turned to glTF's z and lifted 2: (0,0,2) (1,0,2) (0,-1,2). Centred on
        // the box x 0..1, y -1..0, z 0..2.
        let world: Vec<[f32; 3]> = m.vertices.iter().map(|v| [v[0] + 0.5, v[1] - 0.5, v[2] + 1.0]).collect();
        let near = |a: [f32; 3], b: [f32; 3]| (0..3).all(|k| (a[k] - b[k]).abs() < 1e-6);
        for (want, got) in
            [[0., 0., 0.], [1., 0., 0.], [0., 0., 1.], [0., 0., 2.], [1., 0., 2.], [0., -1., 2.]].iter().zip(&world)
        {
            assert!(near(*want, *got), "{want:?} vs {got:?}");
        }
        assert!(m.half_extents.iter().zip([0.5, 0.5, 1.0]).all(|(a, b)| (a - b).abs() < 1e-6), "{:?}", m.half_extents);
        assert_eq!(m.colors, [[1.0; 3], [1.0, 0.0, 0.0]], "glTF's default material is white");
        std::fs::remove_dir_all(&dir).unwrap();
        // The shipped cone (tools/make_assets.py): 0.7 m tall on a 0.38 m base, Z up.
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/s.toml");
        let cone =
            Scene::from_str_named("[[obstacle]]\nshape = \"mesh\"\nmesh = \"traffic_cone.glb\"\nat = [5, 0]\n", &root)
                .unwrap();
        let h = cone.obstacles[0].trimesh.as_ref().unwrap().half_extents;
        assert!((h[2] - 0.35).abs() < 1e-6 && (h[0] - 0.19).abs() < 1e-6 && (h[1] - 0.19).abs() < 1e-6, "{h:?}");
    }

    #[test]
    fn meshes_resolve_against_the_file_that_names_them() {
        let dir = std::env::temp_dir().join(format!("parallax-include-mesh-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("sub")).unwrap();
        // One quad (two triangles once triangulated), 2 m × 4 m × 0, off-centre.
        std::fs::write(dir.join("sub/quad.obj"), "v 1 1 0\nv 3 1 0\nv 3 5 0\nv 1 5 0\nf 1 2 3 4\n").unwrap();
        let sphere = "[[obstacle]]\nshape = \"sphere\"\nradius = 0.3\nat = [6, 0]\n";
        std::fs::write(dir.join("a.toml"), sphere).unwrap();
        std::fs::write(
            dir.join("sub/b.toml"),
            format!("{sphere}[[obstacle]]\nshape = \"mesh\"\nmesh = \"quad.obj\"\nscale = 0.5\nat = [8, 0]\n"),
        )
        .unwrap();
        let main = format!(
            "include = [\"a.toml\", \"sub/b.toml\"]\n{sphere}[[obstacle]]\nshape = \"mesh\"\nmesh = \"sub/quad.obj\"\nat = [9, 0]\n"
        );
        let s = Scene::from_str_named(&main, &dir.join("d.toml")).unwrap();
        assert_eq!(s.obstacles.len(), 5);
        let (included, own) = (s.obstacles[2].trimesh.as_ref().unwrap(), s.obstacles[4].trimesh.as_ref().unwrap());
        assert_eq!(own.triangles.len(), 2, "the quad is triangulated");
        assert_eq!(own.half_extents, [1.0, 2.0, 0.0]);
        assert_eq!(included.half_extents, [0.5, 1.0, 0.0], "scale 0.5");
        assert!(own.vertices.contains(&[-1.0, -2.0, 0.0]), "centred on its bounding box: {:?}", own.vertices);
        // A mesh that is the first obstacle of its file, after a file with obstacles: still
        // resolved against its own file (sub/), not the one before it.
        std::fs::write(
            dir.join("sub/c.toml"),
            format!("[[obstacle]]\nshape = \"mesh\"\nmesh = \"quad.obj\"\nat = [8, 0]\n{sphere}"),
        )
        .unwrap();
        let first = Scene::from_str_named("include = [\"a.toml\", \"sub/c.toml\"]\n", &dir.join("d.toml")).unwrap();
        assert_eq!(first.obstacles[1].trimesh.as_ref().map(|m| m.triangles.len()), Some(2));
        // Scale applies to every axis: a tetrahedron 2 × 4 × 6 m at scale 0.5.
        std::fs::write(dir.join("tet.obj"), "v 0 0 0\nv 2 0 0\nv 0 4 0\nv 0 0 6\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
            .unwrap();
        let tet = Scene::from_str_named(
            "[[obstacle]]\nshape = \"mesh\"\nmesh = \"tet.obj\"\nscale = 0.5\nat = [8, 0]\n",
            &dir.join("d.toml"),
        )
        .unwrap();
        assert_eq!(tet.obstacles[0].trimesh.as_ref().unwrap().half_extents, [0.5, 1.0, 1.5]);
        // A missing mesh is reported in the file and at the obstacle that names it.
        let e = Scene::from_str_named(&main.replace("sub/quad.obj", "nope.obj"), &dir.join("d.toml")).unwrap_err();
        assert!(
            e.to_string().starts_with(&format!("{}:8:8: obstacle[4].mesh: cannot load", dir.join("d.toml").display())),
            "{e}"
        );
        std::fs::write(
            dir.join("sub/b.toml"),
            format!("{sphere}[[obstacle]]\nshape = \"mesh\"\nmesh = \"nope.obj\"\nat = [8, 0]\n"),
        )
        .unwrap();
        let e = Scene::from_str_named(&main, &dir.join("d.toml")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with(&format!("{}:7:8: obstacle[2].mesh: cannot load", dir.join("sub/b.toml").display())),
            "{e}"
        );
        // Two objects in one file: each triangle indexes its own object's vertices.
        let one = |obj: &str| {
            std::fs::write(dir.join("m.obj"), obj).unwrap();
            Scene::from_str_named(
                "[[obstacle]]\nshape = \"mesh\"\nmesh = \"m.obj\"\nat = [9, 0]\n",
                &dir.join("m.toml"),
            )
        };
        let two = one("o a\nv 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\no b\nv 0 0 1\nv 1 0 1\nv 0 1 1\nf 4 5 6\n").unwrap();
        let m = two.obstacles[0].trimesh.as_ref().unwrap();
        assert_eq!(m.triangles, [[0, 1, 2], [3, 4, 5]]);
        assert_eq!(m.vertices[3], [-0.5, -0.5, 0.5], "the second object's first vertex, centred");
        // A file without faces is refused.
        let e = one("v 0 0 0\nv 1 0 0\nv 0 1 0\n").unwrap_err().to_string();
        assert!(e.contains("has no triangles"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn includes_merge_tables_and_append_obstacles() {
        let dir = std::env::temp_dir().join(format!("parallax-include-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("base.toml"), "duration_s = 3\n[robot]\nspeed = 4\nmass = 30\n[[obstacle]]\nshape = \"sphere\"\nradius = 0.3\nat = [6, 0]\n").unwrap();
        std::fs::write(dir.join("bad_base.toml"), "[robot]\nmass = -3\n").unwrap();
        let s = Scene::from_str_named("include = [\"base.toml\"]\n[robot]\nspeed = 2\n[[obstacle]]\nshape = \"box\"\nsize = [1, 1, 1]\nat = [9, 0]\n", &dir.join("d.toml")).unwrap();
        assert_eq!((s.duration_s, s.robot.speed, s.robot.mass), (3.0, 2.0, 30.0));
        assert_eq!(s.obstacles.len(), 2);
        assert_eq!(s.obstacles[0].shape, ShapeKind::Sphere);
        // A bad value set in the included file is reported there.
        let e = Scene::from_str_named("include = [\"bad_base.toml\"]\n", &dir.join("d.toml")).unwrap_err();
        assert!(e.to_string().ends_with("bad_base.toml:2:8: robot.mass: must be a finite number > 0"), "{e}");
        let e = Scene::from_str_named("include = [\"d.toml\"]\n", &dir.join("d.toml")).unwrap_err();
        assert!(e.to_string().ends_with("d.toml:1:12: include: `d.toml` includes itself (a cycle)"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unknown_names_get_a_suggestion_and_a_caret() {
        let e = Scene::from_str_named("[robot]\nsped = 3\n", Path::new("s.toml")).unwrap_err();
        assert_eq!(e.to_string(), "s.toml:2:1: unknown field `sped`; did you mean `speed`?");
        assert_eq!(e.snippet().unwrap(), "2 | sped = 3\n  | ^^^^");
        let e = parse("[[obstacle]]\nshape = \"sphre\"\nradius = 1\nat = [5, 0]\n").unwrap_err();
        assert_eq!(e, "s.toml:2:9: unknown variant `sphre`; did you mean `sphere`?");
    }

    #[test]
    fn fov_gives_the_focal_length() {
        let s = parse("[rig]\nfov_deg = 90\nwidth = 640\n").unwrap();
        assert!((s.rig.focal() - 320.0).abs() < 1e-9);
        assert_eq!(parse("").unwrap().rig.focal(), 554.0);
        let e = parse("[rig]\nfov_deg = 90\nfocal_px = 500\n").unwrap_err();
        assert_eq!(e, "s.toml:2:11: rig.fov_deg: give focal_px or fov_deg, not both");
    }

    #[test]
    fn the_schema_knows_every_table() {
        let v = schema();
        let props = v["properties"].as_object().unwrap();
        for key in ["robot", "rig", "sensor", "detector", "controller", "obstacle", "expect", "include"] {
            assert!(props.contains_key(key), "{key}");
        }
        assert!(v["$defs"]["Distribution"].is_object());
    }

    #[test]
    fn the_schema_lets_every_number_be_a_distribution() {
        let v = schema();
        let dist = serde_json::json!({ "$ref": "#/$defs/Distribution" });
        let allows = |s: &serde_json::Value| s["anyOf"].as_array().is_some_and(|a| a.contains(&dist));
        let speed = &v["$defs"]["Robot"]["properties"]["speed"];
        assert!(allows(speed), "{speed}");
        assert!(speed["description"].is_string() && speed["default"].is_number(), "hover text stays: {speed}");
        // Inside arrays, in optional numbers, and in the variants of an enum (a list of schemas).
        assert!(allows(&v["$defs"]["Obstacle"]["properties"]["at"]["items"]));
        let scale = &v["$defs"]["Obstacle"]["properties"]["scale"];
        assert!(allows(scale), "optional numbers too: {scale}");
        let motion = v["$defs"]["Motion"]["anyOf"].as_array().expect("Motion's variants");
        assert!(allows(&motion[0]["properties"]["velocity"]["items"]), "{}", motion[0]);
    }
}
