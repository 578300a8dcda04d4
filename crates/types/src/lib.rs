//! # parallax-types — the data that crosses stages
//!
//! Plain named types, one per port of the loop, so that a dependency between stage crates
//! means "uses that stage", never "needs its type": the camera and its frames (render's
//! output, detect's input), the segmentation and the segmenter trait, detections and
//! keypoints (detect's output, control's and record's input), the plant's command and
//! outputs (world), the controller's decision.
//!
//! Owns: these types and the pure functions that define them (the rig's geometry and eye
//! poses, the lens's distortion and the stereo rectification ([`lens`]), the grey level of a
//! pixel, the true obstacle mask of an image).
//!
//! Must not: do any stage's work — no rendering, physics, matching or deciding — or depend
//! on a stage crate. Its dependencies are glam, serde and the scene description.

use glam::{Affine3A, Mat3A, Quat, Vec3};
use parallax_scene::{Scene, class};
use schemars::JsonSchema;
use serde::Serialize;

pub mod lens;
pub use lens::{Distortion, Lens, Rectification, Remap};

// ---- The camera (render's output) ----

/// Pinhole intrinsics, shared by both cameras (pixels; OpenCV convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    pub width: u32,
    pub height: u32,
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    /// Principal points' x-difference, right − left (pixels): depth is `fx·B / (d + doffs)`.
    /// 0 for Parallax's rig; Middlebury's `doffs` for its pairs.
    pub doffs: f32,
}

/// The stereo rig: intrinsics, baseline and where it sits on the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rig {
    pub intrinsics: Intrinsics,
    /// Distance between the optical centres (m). The left camera is at `+B/2` along robot Y.
    pub baseline: f32,
    /// robot ← rig centre, with optical axes (x right, y down, z forward).
    pub mount: Affine3A,
    /// Pitch of the right camera against the left about its optical x axis (rad): a
    /// vertical misalignment rectification did not remove. 0 for a calibrated rig.
    pub right_pitch: f32,
    /// Distortion and the eyes' relative rotation: the rig's departure from an ideal
    /// rectified pair, which the detector's rectification undoes.
    pub lens: Lens,
}

impl Rig {
    /// The rig of `scene` as calibrated (what the detector believes), mounted on its robot.
    pub fn from_scene(scene: &Scene) -> Rig {
        let r = &scene.rig;
        let intrinsics = Intrinsics {
            width: r.width,
            height: r.height,
            fx: r.focal() as f32,
            fy: r.focal() as f32,
            cx: (r.width as f32 - 1.0) / 2.0,
            cy: (r.height as f32 - 1.0) / 2.0,
            doffs: 0.0,
        };
        // Optical axes in robot coordinates: x = −Y, y = −Z, z = +X; then pitch down about x.
        let optical = Mat3A::from_cols(Vec3::NEG_Y.into(), Vec3::NEG_Z.into(), Vec3::X.into());
        let pitch = Mat3A::from_rotation_x(-(r.pitch_deg as f32).to_radians());
        let mount = Affine3A::from_mat3_translation(
            (optical * pitch).into(),
            Vec3::new(r.mount_forward as f32, 0.0, (r.mount_height - scene.robot.size[2] / 2.0) as f32),
        );
        Rig {
            intrinsics,
            baseline: r.baseline as f32,
            mount,
            right_pitch: 0.0,
            lens: Lens::of_sensor(&scene.sensor, true),
        }
    }

    /// The rig as it physically is, with the `[sensor]` calibration errors of `scene`: what
    /// the renderer images through.
    pub fn physical(scene: &Scene) -> Rig {
        let s = &scene.sensor;
        let mut rig = Rig::from_scene(scene);
        let f = rig.intrinsics.fx;
        rig.intrinsics.fx *= 1.0 + s.focal_error as f32;
        rig.intrinsics.fy *= 1.0 + s.focal_error as f32;
        rig.baseline += s.baseline_error_m as f32;
        // A point on the optical axis lands `px` rows lower in the right image.
        rig.right_pitch = (s.vertical_misalignment_px as f32 / f).atan();
        rig.lens = Lens::of_sensor(s, false);
        rig
    }

    /// robot ← (left, right) optical frames: where the eyes sit on the robot.
    pub fn eye_mounts(&self) -> [Affine3A; 2] {
        let half = self.baseline / 2.0;
        // Optical x points to robot −Y: the left eye (robot +Y) is at optical x = −B/2.
        let [left, right] = [-half, half].map(|x| self.mount * Affine3A::from_translation(Vec3::new(x, 0.0, 0.0)));
        let right = match self.lens.right_rotation == glam::DVec3::ZERO {
            true => right,
            false => right * Affine3A::from_mat3(self.lens.right_orientation().as_mat3()),
        };
        // Pitching the camera up by θ (about optical x) moves its image of the scene down by f·tan θ.
        [left, right * Affine3A::from_rotation_x(self.right_pitch)]
    }

    /// The lens with the right eye's whole orientation against the left — its known rotation
    /// and its pitch error ([`Rig::right_pitch`]) — as one rotation vector: what a stereo
    /// calibration of this rig recovers as `R`.
    pub fn stereo_lens(&self) -> Lens {
        let pitch = glam::DMat3::from_rotation_x(self.right_pitch as f64);
        Lens { right_rotation: lens::rotation_vector(self.lens.right_orientation() * pitch), ..self.lens }
    }

    /// world ← (left, right) optical frames for a robot at `position` with `rotation`.
    pub fn eye_poses(&self, position: Vec3, rotation: Quat) -> [Affine3A; 2] {
        let robot = Affine3A::from_rotation_translation(rotation, position);
        self.eye_mounts().map(|eye| robot * eye)
    }
}

/// A rig twice: as it physically is (what the renderer images through) and as calibrated
/// (the intrinsics and baseline stamped on the frame: what the detector believes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigModel {
    pub physical: Rig,
    pub calibrated: Rig,
}

impl RigModel {
    /// `scene`'s rig with its `[sensor]` calibration errors.
    pub fn of(scene: &Scene) -> RigModel {
        RigModel { physical: Rig::physical(scene), calibrated: Rig::from_scene(scene) }
    }

    /// A rig that is exactly as calibrated.
    pub fn exact(rig: Rig) -> RigModel {
        RigModel { physical: rig, calibrated: rig }
    }
}

/// One camera's image and ground truth, row-major, `width × height` pixels.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CameraImage {
    /// RGB8, 3 bytes per pixel.
    pub rgb: Vec<u8>,
    /// Grey levels ([`luma`] of `rgb`), 1 byte per pixel: what block matching reads.
    pub grey: Vec<u8>,
    /// Depth along the optical axis (m); `+∞` where nothing was hit (sky).
    pub depth: Vec<f32>,
    /// Instance id per pixel: `k + 1` for obstacle `k`, 0 for ground and sky.
    pub instance: Vec<u16>,
    /// Semantic class per pixel (see `parallax_scene::class`).
    pub class: Vec<u8>,
}

impl CameraImage {
    /// The true obstacle mask: pixels of anything but sky and drivable ground whose true
    /// depth is within `threshold` (m). What a perfect detector would flag.
    pub fn obstacle_truth(&self, threshold: f32) -> Vec<bool> {
        let mut out = Vec::new();
        self.obstacle_truth_into(threshold, &mut out);
        out
    }

    /// [`CameraImage::obstacle_truth`] into a reused buffer (per-frame use).
    pub fn obstacle_truth_into(&self, threshold: f32, out: &mut Vec<bool>) {
        out.clear();
        out.extend(
            self.class
                .iter()
                .zip(&self.depth)
                .map(|(&c, &d)| c != class::NONE && !class::is_drivable(c) && d <= threshold),
        );
    }
}

/// A stereo pair with ground truth, the renderer's output: a rectified pair, or raw images
/// through a real lens ([`StereoFrame::lens`]), which the detector rectifies.
#[derive(Debug, Clone, PartialEq)]
pub struct StereoFrame {
    /// Simulation time of capture (s).
    pub time: f64,
    pub intrinsics: Intrinsics,
    pub baseline: f32,
    /// world ← left optical frame at capture.
    pub left_pose: Affine3A,
    /// The calibration's lens: [`Lens::IDEAL`] for a rectified pair; otherwise the images are
    /// raw (distorted, unrectified) and the detector rectifies them.
    pub lens: Lens,
    pub left: CameraImage,
    pub right: CameraImage,
}

impl StereoFrame {
    /// An empty frame of the rig's size, to be filled by the renderer (`parallax_render::Renderer::render`).
    pub fn new(rig: &Rig) -> StereoFrame {
        let n = (rig.intrinsics.width * rig.intrinsics.height) as usize;
        let image = || CameraImage {
            rgb: vec![0; n * 3],
            grey: vec![0; n],
            depth: vec![0.0; n],
            instance: vec![0; n],
            class: vec![0; n],
        };
        StereoFrame {
            time: 0.0,
            intrinsics: rig.intrinsics,
            baseline: rig.baseline,
            left_pose: Affine3A::IDENTITY,
            lens: Lens::IDEAL,
            left: image(),
            right: image(),
        }
    }
}

/// BT.601 luma of an 8-bit RGB pixel, rounded: the grey level block matching reads. Integer
/// arithmetic, so grey images are exactly reproducible from recorded RGB.
pub fn luma(rgb: &[u8]) -> u8 {
    ((299 * rgb[0] as u32 + 587 * rgb[1] as u32 + 114 * rgb[2] as u32 + 500) / 1000) as u8
}

// ---- Segmentation (the detector's first input) ----

/// One segment of a [`Segmentation`] (a thing instance or a stuff region).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Segment {
    /// The label value its pixels carry in [`Segmentation::labels`].
    pub label: u16,
    /// Semantic class (see `parallax_scene::class`).
    pub class: u8,
    /// Number of pixels.
    pub area: u32,
}

/// A panoptic segmentation of the left image: one label per pixel (0 = unlabelled).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Segmentation {
    pub width: u32,
    pub height: u32,
    pub labels: Vec<u16>,
    pub segments: Vec<Segment>,
}

impl Segmentation {
    /// A segmentation given as a label image (e.g. a PNG from another tool): every distinct
    /// non-zero value is one object, of class `class`; 0 is unlabelled.
    pub fn from_label_image(values: &[u32], width: u32, height: u32, class: u8) -> Segmentation {
        let mut ids = std::collections::BTreeMap::new();
        let labels: Vec<u16> = values
            .iter()
            .map(|&v| {
                if v == 0 {
                    return 0;
                }
                let next = ids.len() as u16 + 1;
                *ids.entry(v).or_insert(next)
            })
            .collect();
        let mut area = vec![0u32; ids.len() + 1];
        for &l in &labels {
            area[l as usize] += 1;
        }
        let segments =
            (1..=ids.len() as u16).map(|label| Segment { label, class, area: area[label as usize] }).collect();
        Segmentation { width, height, labels, segments }
    }
}

/// A segmenter failed on a frame (e.g. its inference runtime reported an error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentError(pub String);
impl std::fmt::Display for SegmentError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "segmentation failed: {}", self.0)
    }
}
impl std::error::Error for SegmentError {}

/// Turns a left image into a [`Segmentation`]. Implementations: the oracle
/// (`parallax_detect::GtSegmenter`) and the learned one (`parallax-panoptic`). `Send`: the
/// closed loop segments one frame on its own thread while it renders the next.
pub trait Segmenter: Send {
    /// Short name recorded with each run (`gt`, `learned:panoptic.onnx`, …).
    fn name(&self) -> &str;
    fn segment(&mut self, frame: &StereoFrame) -> Result<Segmentation, SegmentError>;
}

// ---- Detections (the detector's output) ----

/// Which of the five keypoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum KeypointKind {
    Centroid,
    MinX,
    MaxX,
    MinY,
    MaxY,
}
pub const KINDS: [KeypointKind; 5] =
    [KeypointKind::Centroid, KeypointKind::MinX, KeypointKind::MaxX, KeypointKind::MinY, KeypointKind::MaxY];

/// Why a point has no disparity. An invalid point is never given a depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum MatchFailure {
    /// The window (or the disparity search) leaves the image.
    OutOfImage,
    /// The left window is too flat to match (texture test).
    LowTexture,
    /// Another disparity, away from the best, matches almost as well (uniqueness test).
    Ambiguous,
    /// The best match is at the end of the search range: the point is nearer than the
    /// range covers.
    OutOfRange,
    /// Best disparity ≈ 0: the point is at infinity for this rig.
    NoDisparity,
    /// Matched back from the right image, the point lands more than
    /// 1 px away from where it started (left–right check; `parallax_detect::stereo::LR_TOLERANCE_PX`): an occlusion or a
    /// false match.
    Inconsistent,
    /// An external detector gave this point, or the object it belongs to, no depth (its
    /// matching is its own; no disparity is known).
    Unreported,
}

/// How a keypoint's disparity is written: the number (px), or why there is none.
#[derive(Serialize, JsonSchema)]
#[serde(untagged)]
enum DisparityJson {
    /// Disparity (px).
    Px(f32),
    Failure(MatchFailure),
}

fn disparity_json<S: serde::Serializer>(d: &Result<f32, MatchFailure>, s: S) -> Result<S::Ok, S::Error> {
    match *d {
        Ok(px) => DisparityJson::Px(px),
        Err(f) => DisparityJson::Failure(f),
    }
    .serialize(s)
}

/// One of an object's five keypoints and what block matching made of it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Keypoint {
    pub kind: KeypointKind,
    /// Pixel position in the left image (matched at the nearest pixel).
    pub x: f32,
    pub y: f32,
    /// Disparity (px) or why there is none; written as the number, or the failure's name.
    #[serde(serialize_with = "disparity_json")]
    #[schemars(with = "DisparityJson")]
    pub disparity: Result<f32, MatchFailure>,
    /// `f·B/(d + doffs)` (m) for a valid disparity; with `unmeasured = "obstacle"`, also the
    /// bound [`Keypoint::nearer_than`] for a point beyond the search range.
    pub depth: Option<f32>,
    /// Best match at the end of the search range: the point is nearer than this,
    /// `f·B/(max_disparity + doffs)` (m). Never free space, whatever the setting.
    pub nearer_than: Option<f32>,
    /// The pixel's ray in the left optical frame, scaled to z = 1 (x right, y down, z forward).
    pub ray: [f32; 3],
    /// The point in the left optical frame (m): `depth · ray`, when there is a depth.
    pub camera: Option<[f32; 3]>,
}

/// The detector's verdict on one segment.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ObjectDetection {
    /// Segment label in the segmentation.
    pub label: u16,
    pub class: u8,
    pub area: u32,
    pub keypoints: [Keypoint; 5],
    /// Aggregate of the keypoint depths (m); `None` when no keypoint has one.
    pub depth: Option<f32>,
    /// No depth at all, and (with `unmeasured = "obstacle"`) large enough that this is not
    /// free space: an obstacle of unknown depth.
    pub unmeasured: bool,
    /// Depth within the threshold, or unmeasured.
    pub obstacle: bool,
    /// The object's own speed toward the robot (m/s; negative going away), as the tracker
    /// estimates it from its range rate and the robot's speed; `None` without tracking.
    pub closing_speed: Option<f32>,
    /// The keypoints were placed by Parallax, not measured: an external detector gave the
    /// object's region and depth but no points, so the paper's five points of the region
    /// carry the object's depth (for the corridor test). A cause that judges keypoints says
    /// it cannot. Not written when false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keypoints_placed: bool,
}

/// Binary obstacle image: 255 where a pixel belongs to an obstacle, else 0.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ObstacleMask {
    pub width: u32,
    pub height: u32,
    pub data: Vec<u8>,
}

/// Everything the detector says about one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Detections {
    pub objects: Vec<ObjectDetection>,
    pub mask: ObstacleMask,
}

// ---- The perception and control blocks (the system under test) ----

/// What a perception block made of one frame: the detections, and the segmentation whose
/// labels they name (an external detector's regions, as a label image).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Percept {
    pub segmentation: Segmentation,
    pub detections: Detections,
    /// Wall-clock seconds of its segmentation step, where the block has one of its own (0
    /// otherwise): the rest of its time is the stereo stage's.
    pub segment_s: f64,
}

/// A perception or control block failed: its segmenter, or an external process (which
/// exited, crashed, hung or answered what the protocol does not allow).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum BlockError {
    Segment(SegmentError),
    /// An external process broke the protocol or the run's timing: one line that names the
    /// frame, what was expected and what came.
    External(String),
}
impl std::fmt::Display for BlockError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BlockError::Segment(e) => e.fmt(f),
            BlockError::External(why) => f.write_str(why),
        }
    }
}
impl std::error::Error for BlockError {}
impl From<SegmentError> for BlockError {
    fn from(e: SegmentError) -> Self {
        BlockError::Segment(e)
    }
}

/// Perception, the first half of the system under test: a stereo frame in (rectified pair,
/// calibration, time), what is in it out. Implementations: the paper's detector over a
/// segmenter, per frame or tracked (`parallax_sim::Perception`), and an external process
/// (`parallax_external`). Frames come in capture order; `Send`: the loop may run it on a
/// thread of its own.
pub trait Perceiver: Send {
    /// Short name recorded with each run (`gt`, `learned:panoptic.onnx`, `external:prog`).
    fn name(&self) -> &str;
    /// The next frame, taken with the robot at `speed` (its odometry, m/s).
    fn perceive(&mut self, frame: &StereoFrame, speed: f32) -> Result<Percept, BlockError>;
}

/// What a controller is told on each processed frame.
#[derive(Debug, Clone, Copy)]
pub struct ControlInput<'a> {
    /// Capture time of the frame (s).
    pub time: f64,
    /// The robot's odometry speed (m/s).
    pub speed: f32,
    /// world ← robot: its localisation.
    pub pose: Affine3A,
    pub detections: &'a Detections,
    /// The frame the detections are of. The built-in policies and external controllers see
    /// none of it (the protocol sends none); a simulation client stepping the loop (the
    /// Python `parallax.Sim`) shows it, ground truth and all, to its user.
    pub frame: &'a StereoFrame,
    /// The wall-clock seconds perception took on the frame (measured, never fed back unless
    /// the controller charges it as latency: `[controller] latency = "measured"`).
    pub perception_s: f64,
}

/// What a controller made of one detected object on a frame (for the causes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Judgement {
    /// The object's segment label.
    pub label: u16,
    /// Its closing speed as the controller took it (m/s).
    pub closing: f32,
    /// The reach it was judged against (m; None under the threshold policy).
    pub reach: Option<f32>,
}

/// Control, the second half of the system under test: detections and the robot's state in,
/// a brake decision out, which reaches the brakes at [`Decision::effective`]. The built-in
/// policies (`parallax_control::Controller`) and an external process implement it.
pub trait BrakeControl: Send {
    /// Short name recorded with each run (`threshold`, `external:prog`).
    fn name(&self) -> &str;
    /// Decides on a frame.
    fn decide(&mut self, input: &ControlInput) -> Result<Decision, BlockError>;
    /// The brake command in force at simulation time `time`: the latest decision effective by then.
    fn command(&mut self, time: f64) -> BrakeCommand;
    /// What the last decision made of each object (empty when the controller does not say).
    fn judged(&self) -> &[Judgement] {
        &[]
    }
    /// How far out it brakes at `speed` for an object closing at `closing` (m); None: the
    /// detector's threshold, or a controller that does not say.
    fn reach(&self, _speed: f32, _closing: f32) -> Option<f32> {
        None
    }
}

// ---- The plant (world) ----

/// What the controller asks of the plant each physics step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BrakeCommand {
    /// Lock the wheels.
    pub brake: bool,
}

/// Kinematic state of the robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotState {
    /// Simulation time (s).
    pub time: f64,
    /// Centre of the body in the world frame (m).
    pub position: Vec3,
    /// Body orientation (world ← robot); robot frame is X forward, Y left, Z up.
    pub rotation: Quat,
    /// World-frame velocity (m/s).
    pub velocity: Vec3,
    /// Forward speed (m/s).
    pub speed: f32,
    /// Wheels locked this step.
    pub braking: bool,
}

/// Pose of one obstacle (index into `Scene::obstacles`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObstaclePose {
    pub index: usize,
    /// Centre of the obstacle's bounding box (m).
    pub position: Vec3,
    /// Rotation about Z (world ← obstacle).
    pub rotation: Quat,
    /// When its motion started and stopped so far (its triggers).
    pub schedule: parallax_scene::Schedule,
}

/// The robot touched an obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Collision {
    /// Simulation time of the physics step where contact began (s).
    pub time: f64,
    /// Obstacle index into `Scene::obstacles`.
    pub obstacle: usize,
    /// Robot speed relative to the obstacle just before contact (m/s).
    pub impact_speed: f32,
}

/// Ground-truth distance between the robot's body and the nearest obstacle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clearance {
    /// Metres; 0 when touching or overlapping; infinite with no obstacles.
    pub distance: f32,
    pub obstacle: Option<usize>,
}

// ---- The controller's decision ----

/// What the controller decided on one frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Decision {
    /// Capture time of the frame (s).
    pub time: f64,
    /// When the decision reaches the brakes (s).
    pub effective: f64,
    pub brake: bool,
    /// Braking only because of `hold_s`: no in-path obstacle on this frame.
    pub held: bool,
    /// Label of the nearest in-path obstacle that caused braking.
    pub cause: Option<u16>,
    /// Its depth (m).
    pub cause_depth: Option<f32>,
    /// The distance it was judged against (m): the stopping-distance policy's reach for it,
    /// its closing speed and the latch included; `None` under the threshold policy (the
    /// detector's own verdict) and on a frame without an in-path obstacle.
    pub reach: Option<f32>,
    /// Its speed toward the robot as the controller estimated it (m/s, 0 for a standing one).
    pub closing_speed: Option<f32>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3A;

    #[test]
    fn luma_is_rounded_integer_bt601() {
        for (rgb, grey) in [
            ([0, 0, 0], 0),
            ([255, 255, 255], 255),
            ([255, 0, 0], 76),
            ([0, 255, 0], 150),
            ([0, 0, 255], 29),
            ([10, 20, 30], 18),
        ] {
            assert_eq!(luma(&rgb), grey, "{rgb:?}");
        }
    }

    #[test]
    fn the_true_obstacle_mask_is_near_non_ground_pixels() {
        let img = CameraImage {
            class: vec![class::NONE, class::GROUND, class::BOX, class::BOX, class::WALL],
            depth: vec![1.0, 1.0, 2.0, 3.0, 2.5],
            ..Default::default()
        };
        assert_eq!(img.obstacle_truth(2.5), [false, false, true, false, true]);
        let mut out = vec![true; 9];
        img.obstacle_truth_into(1.0, &mut out);
        assert_eq!(out, [false; 5], "the buffer is refilled");
    }

    #[test]
    fn a_label_image_becomes_one_segment_per_value() {
        let s = Segmentation::from_label_image(&[0, 7, 7, 9, 0, 9, 9], 7, 1, class::BOX);
        assert_eq!(s.labels, [0, 1, 1, 2, 0, 2, 2]);
        assert_eq!(
            s.segments,
            [Segment { label: 1, class: class::BOX, area: 2 }, Segment { label: 2, class: class::BOX, area: 3 }]
        );
        assert_eq!((s.width, s.height), (7, 1));
        assert_eq!(SegmentError("no session".into()).to_string(), "segmentation failed: no session");
    }

    #[test]
    fn the_calibrated_rig_sits_where_the_scene_says() {
        let scene = Scene::from_str_named(
            "[rig]\nwidth = 320\nheight = 240\nmount_height = 0.5\nmount_forward = 0.25\npitch_deg = 10\n[robot]\nsize = [0.6, 0.4, 0.3]\n",
            std::path::Path::new("t.toml"),
        )
        .unwrap();
        let rig = Rig::from_scene(&scene);
        // Pixel centres at integers: the principal point is the image centre.
        assert_eq!((rig.intrinsics.cx, rig.intrinsics.cy), (159.5, 119.5));
        // robot ← rig: 0.25 m forward, 0.5 m above the ground = 0.35 m above the body centre.
        let t = rig.mount.translation;
        assert!((t - Vec3A::new(0.25, 0.0, 0.35)).length() < 1e-6, "{t:?}");
        // Optical z (forward) pitched 10° down: robot (cos 10°, 0, −sin 10°); optical x is robot −Y.
        let z = rig.mount.matrix3 * Vec3A::Z;
        let down = 10f32.to_radians();
        assert!((z - Vec3A::new(down.cos(), 0.0, -down.sin())).length() < 1e-6, "{z:?}");
        assert!((rig.mount.matrix3 * Vec3A::X - Vec3A::NEG_Y).length() < 1e-6);
    }

    #[test]
    fn the_physical_rig_carries_the_sensor_errors() {
        let scene = |s: &str| Scene::from_str_named(s, std::path::Path::new("t.toml")).unwrap();
        let nominal = Rig::from_scene(&scene(""));
        let r = Rig::physical(&scene("[sensor]\nbaseline_error_m = 0.005\nfocal_error = 0.02\n"));
        // baseline_error_m is true − calibrated: the physical baseline is longer.
        assert!((r.baseline - (nominal.baseline + 0.005)).abs() < 1e-6, "{} vs {}", r.baseline, nominal.baseline);
        assert!((r.intrinsics.fx - nominal.intrinsics.fx * 1.02).abs() < 1e-3);
        assert!((r.intrinsics.fy - nominal.intrinsics.fy * 1.02).abs() < 1e-3);
        let [l, rr] = r.eye_poses(Vec3::ZERO, Quat::IDENTITY);
        assert!(((l.translation - rr.translation).length() - r.baseline).abs() < 1e-6, "eyes a baseline apart");
        // 1.5 px of vertical misalignment is a pitch of atan(1.5/f) of the right eye.
        let m = Rig::physical(&scene("[sensor]\nvertical_misalignment_px = 1.5\n"));
        assert!((m.right_pitch - (1.5 / nominal.intrinsics.fx).atan()).abs() < 1e-7);
        assert_eq!(Rig::physical(&scene("")), nominal, "no errors: the calibrated rig");
    }
}
