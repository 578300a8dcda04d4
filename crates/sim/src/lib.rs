//! # parallax-sim — the closed loop
//!
//! Wires the stages into one run: scene → world (physics) → render (stereo frame) →
//! detect (segmentation, object depths, obstacle mask) → control (brake command) → back
//! into the world, with every frame handed to the recorder. Physics steps at the scene's
//! fixed rate; the camera fires every `physics.rate_hz / rig.rate_hz` steps.
//!
//! The loop is a handful of blocks (`src/blocks.rs`: camera, perception, controller, evidence,
//! recording sink) with typed hand-overs. Where the response latency is at least a frame
//! ([`can_pipeline`]) it detects frame k on one thread while it steps the world to frame k + 1
//! and renders it on another, and writes the recording on a third; the result is exactly the
//! sequential loop's ([`RunOptions::sequential`]; `tests/determinism.rs` compares recordings).
//! [`Stages`] keeps the costly stages (renderer, segmenter) for a worker's next run.
//!
//! Owns the run's outcome ([`RunSummary`]): collided, stopped, timed out or interrupted, clearances,
//! brake/release events and timings. After a standstill the world steps on (no frames) only
//! while a moving obstacle is still on its way into the standing robot: hit while standing. Wall-clock time is read only to *report* stage timings; it never feeds back
//! into the loop, so the same scene gives the same run.
//!
//! Must not: implement any stage itself.

mod blocks;
pub mod cause;

pub use blocks::{Perception, policy};

use cause::{Diagnosis, Sighting};
use parallax_control::STOPPED_SPEED;
use parallax_detect::{GtSegmenter, ObjectPrecision, ObjectRecall, PrecisionRecall};
use parallax_panoptic::LearnedSegmenter;
use parallax_record::{RecordError, Recorder};
use parallax_render::{Backend, DrawItem, RenderError, Renderer};
use parallax_scene::Scene;
use parallax_scene::route::Route;
use parallax_types::Collision;
use parallax_types::Segmenter;
use parallax_types::{Rig, RigModel, StereoFrame};
use parallax_world::World;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

/// Which segmenter feeds the detector.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum SegmenterChoice {
    /// The oracle: segments from the renderer's ground-truth ids.
    #[default]
    Gt,
    /// A Panoptic-DeepLab ONNX model run by ONNX Runtime with `threads` intra-op threads.
    Learned { model: Model, threads: usize },
}

/// The learned segmenter's model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Model {
    /// Built into the binary (`PARALLAX_MODEL` replaces it).
    Shipped(parallax_panoptic::Shipped),
    File(PathBuf),
}

impl std::str::FromStr for SegmenterChoice {
    type Err = String;
    /// `gt`, `learned` (the shipped model, built in, 2 threads), `learned-float` /
    /// `learned-int8` (either shipped variant) or a path to an `.onnx` file.
    fn from_str(s: &str) -> Result<Self, String> {
        use parallax_panoptic::Shipped;
        let learned = |model| SegmenterChoice::Learned { model, threads: 2 };
        Ok(match s {
            "gt" => SegmenterChoice::Gt,
            "learned" => learned(Model::Shipped(Shipped::default())),
            "learned-float" => learned(Model::Shipped(Shipped::Float)),
            "learned-int8" => learned(Model::Shipped(Shipped::Int8)),
            path if path.ends_with(".onnx") => learned(Model::File(path.into())),
            other => {
                return Err(format!(
                    "unknown segmenter `{other}`: use gt, learned, learned-float, learned-int8 or a path to a .onnx model"
                ));
            }
        })
    }
}

impl SegmenterChoice {
    /// The choice as `detector.segmenter` spells it (what [`SegmenterChoice::from_str`]
    /// reads back): `gt`, `learned-float`, `learned-int8` or the model's path.
    pub fn spec(&self) -> String {
        use parallax_panoptic::Shipped;
        match self {
            SegmenterChoice::Gt => "gt".into(),
            SegmenterChoice::Learned { model: Model::Shipped(Shipped::Float), .. } => "learned-float".into(),
            SegmenterChoice::Learned { model: Model::Shipped(Shipped::Int8), .. } => "learned-int8".into(),
            SegmenterChoice::Learned { model: Model::File(path), .. } => path.display().to_string(),
        }
    }

    /// The same choice with `threads` ONNX Runtime threads (if learned).
    pub fn with_threads(self, threads: usize) -> SegmenterChoice {
        match self {
            SegmenterChoice::Learned { model, .. } => SegmenterChoice::Learned { model, threads },
            gt => gt,
        }
    }

    /// Gt or learned, for expectations that differ between them.
    pub fn kind(&self) -> parallax_scene::SegmenterKind {
        match self {
            SegmenterChoice::Gt => parallax_scene::SegmenterKind::Gt,
            SegmenterChoice::Learned { .. } => parallax_scene::SegmenterKind::Learned,
        }
    }

    /// Builds the segmenter.
    pub fn build(&self) -> Result<Box<dyn Segmenter>, SimError> {
        Ok(match self {
            SegmenterChoice::Gt => Box::new(GtSegmenter),
            SegmenterChoice::Learned { model: Model::File(path), threads } => {
                Box::new(LearnedSegmenter::from_file(path, *threads)?)
            }
            SegmenterChoice::Learned { model: Model::Shipped(which), threads } => {
                Box::new(LearnedSegmenter::shipped(*which, *threads)?)
            }
        })
    }
}

/// How to run a scene.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Write the MCAP recording here.
    pub record: Option<PathBuf>,
    pub backend: Backend,
    /// Overrides the scene's `detector.segmenter`.
    pub segmenter: Option<SegmenterChoice>,
    /// Also run the pixel-level baseline (dense block matching) on every n-th processed
    /// frame, scored like the detector: the paper's Table 1 comparison on the same frames.
    pub baseline_every: Option<u32>,
    /// Set from outside (Ctrl-C, SIGTERM) to end the run at the next frame: the outcome is
    /// [`Outcome::Interrupted`] and the recording is finished properly up to there.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Run every block on this thread, one after the other, even where the loop could detect
    /// a frame while it renders the next ([`can_pipeline`]): the reference the pipelined loop
    /// is tested against (same run, same recording content).
    pub sequential: bool,
    /// ONNX Runtime intra-op threads for a learned segmenter, whichever chose it (None: 2).
    pub threads: Option<usize>,
}

impl RunOptions {
    /// The segmenter a run of `scene` uses: the override, else the scene's
    /// `detector.segmenter`; with [`RunOptions::threads`]. The one place that decides it.
    pub fn segmenter_for(&self, scene: &Scene) -> Result<SegmenterChoice, SimError> {
        let choice = match &self.segmenter {
            Some(s) => s.clone(),
            None => {
                scene.detector.segmenter.parse().map_err(|e| SimError::Config(format!("detector.segmenter: {e}")))?
            }
        };
        Ok(match self.threads {
            Some(t) => choice.with_threads(t),
            None => choice,
        })
    }
}

/// One obstacle on one frame: the mean true depth of its pixels and the object depth the
/// detector gave its segment (None: segmented, but no depth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthReading {
    pub true_m: f32,
    pub depth_m: Option<f32>,
}

/// A clearance is infinite in a scene without obstacles; JSON has no infinity, so it is
/// written `null` and read back as infinite (a plain f32 would write `null` and fail to read).
mod clearance {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f32, s: S) -> Result<S::Ok, S::Error> {
        match v.is_finite() {
            true => s.serialize_f32(*v),
            false => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::INFINITY))
    }
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Outcome {
    /// The robot hit an obstacle.
    Collided { time: f64, impact_speed: f32, obstacle: usize },
    /// The robot braked to a standstill.
    Stopped {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
    /// `duration_s` elapsed first.
    TimedOut {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
    /// Stopped from outside ([`RunOptions::stop`]) before any of the above.
    Interrupted {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
}

/// Median wall-clock seconds per frame of each stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    pub render_s: f64,
    pub segment_s: f64,
    pub stereo_s: f64,
    /// Segmentation + stereo stage: the detector's time per frame.
    pub detector_s: f64,
    /// What recording a frame cost the loop itself: the whole write when recording inline,
    /// the hand-over to the recording thread when pipelined (0 without a recording).
    #[serde(default)]
    pub record_s: f64,
}

/// The pixel-level baseline's scores over a run (every n-th frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselineScore {
    pub frames: u64,
    /// Its masks, and the object-level detector's on the same frames, against the truth.
    pub mask: PrecisionRecall,
    pub detector_mask: PrecisionRecall,
    /// The same two masks scored without the drivable ground's pixels (the baseline, which
    /// knows no classes, flags near ground as obstacle).
    #[serde(default)]
    pub mask_no_ground: PrecisionRecall,
    #[serde(default)]
    pub detector_mask_no_ground: PrecisionRecall,
    pub objects: ObjectRecall,
    pub detector_objects: ObjectRecall,
    /// The detector's object-level precision on the same frames (the baseline has no objects).
    #[serde(default)]
    pub detector_object_precision: ObjectPrecision,
    /// Median seconds per frame of dense matching + mask, and of the detector.
    pub time_s: f64,
    pub detector_time_s: f64,
}

/// The controller's decision changed: the brakes go on, or off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BrakeEvent {
    /// Capture time of the frame whose decision changed (s).
    pub decided_s: f64,
    /// When the change reaches the brakes, after the response latency (s); later than the
    /// run's end when it never did.
    pub effective_s: f64,
    /// On (true) or released (false).
    pub brake: bool,
    /// The robot's speed on that frame (m/s).
    pub speed: f32,
    /// Braking for: the obstacle its segment covers (scene index, ground truth), if one does.
    pub obstacle: Option<usize>,
    /// Braking for: the depth the detector gave that segment (m).
    pub depth_m: Option<f32>,
    /// Braking for: the stopping-distance policy's reach for it, its closing speed and the
    /// latch included (m; None under the threshold policy).
    pub reach_m: Option<f32>,
    /// Braking for: the closing speed the controller took for it (m/s).
    pub closing_speed: Option<f32>,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub scene: String,
    pub segmenter: String,
    pub adapter: String,
    pub outcome: Outcome,
    pub frames: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub realtime_factor: f64,
    /// Smallest ground-truth clearance over every physics step (m).
    #[serde(with = "clearance")]
    pub min_clearance_m: f32,
    /// Time the brakes first engaged (s).
    pub brake_onset_s: Option<f64>,
    /// Robot speed at brake onset (m/s).
    pub brake_onset_speed: Option<f32>,
    /// Time the controller first decided to brake (capture time of that frame, s).
    pub first_detection_s: Option<f64>,
    /// Largest deceleration of the robot over the run, impact excluded (m/s²).
    pub max_deceleration: f32,
    /// Frames the sensor dropped (`sensor.frame_drop_rate`): never seen by the detector.
    pub dropped_frames: u64,
    /// Every change of the controller's decision, in order: each brake and each release.
    #[serde(default)]
    pub brake_events: Vec<BrakeEvent>,
    /// The obstacle masks of every processed frame against the true obstacle masks.
    pub mask: PrecisionRecall,
    /// Object-level recall of those masks (true obstacle objects touched by the mask).
    pub objects: ObjectRecall,
    /// Distance driven from brake onset to standstill (m), when the robot stopped.
    pub stopping_distance_m: Option<f32>,
    /// Ground-truth clearance / speed at brake onset (s).
    pub ttc_at_brake_s: Option<f32>,
    /// The brakes engaged while no obstacle lay in the robot's path (ground truth).
    pub nuisance_brake: bool,
    /// Why the run collided or stopped for nothing (None when it did neither), from ground
    /// truth, with the decisive frame's time: [`cause`].
    pub cause: Option<Diagnosis>,
    /// When the run ended an obstacle still lay ahead in the robot's path (ground truth): a
    /// run that timed out so never reached it, and says nothing about avoiding it.
    pub obstacle_ahead_at_end: bool,
    /// The pixel-level baseline on the same frames, when asked for.
    pub baseline: Option<BaselineScore>,
    /// Depth fidelity: every visible, segmented obstacle in the path or entering it (the ones
    /// a decision rests on) on every processed frame, its true depth against the detector's
    /// object depth.
    #[serde(default)]
    pub depth_readings: Vec<DepthReading>,
    pub median: StageTimes,
    /// Wall-clock seconds spent building the renderer and the segmenter before the loop (0
    /// when they were reused from an earlier run); `wall_time_s` is the loop alone.
    #[serde(default)]
    pub startup_s: f64,
    pub recording: Option<PathBuf>,
    /// Size of the finished recording (bytes).
    #[serde(default)]
    pub recording_bytes: Option<u64>,
}

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Panoptic(#[from] parallax_panoptic::PanopticError),
    #[error(transparent)]
    Segment(#[from] parallax_types::SegmentError),
    #[error("{0}")]
    Config(String),
    /// One of the loop's own threads stopped early (a failure while running, not bad input).
    #[error("{0}")]
    Stopped(String),
}

impl SimError {
    /// Whether the user can fix this in the input: a missing or unreadable model, a bad
    /// setting. Otherwise something failed while running (renderer, inference, writing).
    pub fn is_bad_input(&self) -> bool {
        use parallax_panoptic::PanopticError;
        matches!(
            self,
            SimError::Config(_) | SimError::Panoptic(PanopticError::MissingModel { .. } | PanopticError::Model { .. })
        )
    }
}

/// The median of wall-clock timings (the upper middle of an even count; 0 for none): the
/// one definition behind every stage time the loop, the report and `parallax bench` print.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Everything to draw for the world as it stands: the ground and every obstacle.
pub fn draw_items(scene: &Scene, world: &World) -> Vec<DrawItem> {
    let mut items = vec![DrawItem::ground(scene)];
    items.extend(world.obstacles().iter().map(|p| DrawItem::obstacle(scene, p.index, p.position, p.rotation)));
    items
}

/// Renders `scene` as it stands at t = 0 (the robot at its start) into `frame`: through the
/// physical rig, stamped with the calibrated one, as the loop's camera does.
pub fn render_initial(scene: &Scene, renderer: &mut Renderer, frame: &mut StereoFrame) {
    let world = World::new(scene);
    let robot = world.robot();
    renderer.render(
        &RigModel::of(scene),
        &scene.light,
        robot.position,
        robot.rotation,
        &draw_items(scene, &world),
        frame,
    );
    frame.time = 0.0;
}

/// The pixel-level baseline's obstacle mask of `frame` (dense block matching, 15 × 15
/// windows, the detector's disparity range `0..=max_disparity` and threshold: the same
/// search as the object-level detector, so that nothing near is hidden from one of them).
pub fn pixel_baseline(frame: &StereoFrame, scene: &Scene) -> Vec<u8> {
    use parallax_detect::dense::{DenseConfig, disparity_map, obstacle_mask};
    use parallax_detect::stereo::Grey;
    let (w, h) = (frame.intrinsics.width as usize, frame.intrinsics.height as usize);
    let config = DenseConfig { max_disparity: scene.detector.max_disparity as usize + 1, ..DenseConfig::default() };
    let disp = disparity_map(
        Grey { data: &frame.left.grey, width: w, height: h },
        Grey { data: &frame.right.grey, width: w, height: h },
        &config,
    );
    obstacle_mask(&disp, frame.intrinsics.fx, frame.baseline, 0.0, scene.detector.threshold_m as f32)
}

/// Ground truth: does any obstacle lie in the robot's path ahead?
pub(crate) fn path_blocked(scene: &Scene, world: &World, robot: &parallax_types::RobotState) -> bool {
    let route = scene.route();
    world.obstacles().iter().any(|p| in_path(scene, &route, robot, p))
}

/// Ground truth: does obstacle `p` lie in the robot's path ahead?
fn in_path(scene: &Scene, route: &Route, robot: &parallax_types::RobotState, p: &parallax_types::ObstaclePose) -> bool {
    let (r, o) = (robot.position, p.position);
    in_path_at(scene, route, route.project([r.x as f64, r.y as f64]).0, p.index, [o.x as f64, o.y as f64])
}

/// Ground truth: does obstacle `index`, its centre at `at`, lie in the path ahead of a robot
/// whose centre is `along` m along the route: its footprint (the bounding rectangle of its
/// rotated outline) overlapping the corridor along the route ahead of the robot's front,
/// below the robot's top and camera?
fn in_path_at(scene: &Scene, route: &Route, along: f64, index: usize, at: [f64; 2]) -> bool {
    let hw = scene.corridor_half_width();
    let front = along + scene.robot.size[0] / 2.0;
    let o = &scene.obstacles[index];
    let [ex, ey] = o.footprint_half_extents();
    let (s, lateral) = route.project(at);
    s + ex > front && lateral.abs() < hw + ey && o.elevation < scene.robot.size[2] + scene.rig.mount_height
}

/// Ground truth about the time a decision on this frame governs: the robot drives on along
/// its route at its speed through the response latency, then brakes to a stop at `decel`,
/// while each obstacle follows its own motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Prospect {
    /// The obstacle lies in the robot's path now, or enters it before the robot has stopped:
    /// a brake for it is no nuisance.
    pub in_path: bool,
    /// How far the obstacle itself closes on the robot, along the route, from now until a
    /// robot braking after the latency and a frame has stopped (m; 0 if it stands or goes
    /// away).
    pub approach_m: f64,
    /// Its speed toward the robot along the route now (m/s; negative going away).
    pub closing_speed: f64,
}

/// [`Prospect`] of obstacle `p` for the robot as it stands at this frame.
fn prospect(
    scene: &Scene,
    route: &Route,
    robot: &parallax_types::RobotState,
    p: &parallax_types::ObstaclePose,
    decel: f64,
) -> Prospect {
    let now = in_path(scene, route, robot, p);
    let o = &scene.obstacles[p.index];
    if !o.is_moving() {
        // A standing obstacle beside the path stays beside it; one ahead stays ahead until reached.
        return Prospect { in_path: now, approach_m: 0.0, closing_speed: 0.0 };
    }
    let (t, v) = (robot.time, robot.speed.max(0.0) as f64);
    let latency = scene.controller.latency_s;
    let stop_s = v / decel;
    let travel = |tau: f64| {
        let b = (tau - latency).clamp(0.0, stop_s);
        v * tau.min(latency) + v * b - 0.5 * decel * b * b
    };
    let dt = scene.physics.step_s();
    let along = route.project([robot.position.x as f64, robot.position.y as f64]).0;
    let steps = ((latency + stop_s) / dt).ceil() as u64;
    let in_path = now
        || (1..=steps).any(|k| {
            let tau = k as f64 * dt;
            in_path_at(scene, route, along + travel(tau), p.index, o.position_on(p.schedule, t + tau))
        });
    // An obstacle closes on the robot by moving back along the route.
    let s = |tau: f64| route.project(o.position_on(p.schedule, t + tau)).0;
    let horizon = latency + scene.rig.frame_period_s() + stop_s;
    Prospect { in_path, approach_m: (s(0.0) - s(horizon)).max(0.0), closing_speed: (s(0.0) - s(dt)) / dt }
}

/// Ground truth about every obstacle on this frame, and what the detector and controller
/// made of it: the evidence [`cause::collision`] reads.
pub(crate) fn sightings(
    scene: &Scene,
    captured: &blocks::Captured,
    perceived: &blocks::Perceived,
    decision: &parallax_types::Decision,
    route: &Route,
    decel: f64,
    judged: &[parallax_control::Judgement],
) -> Vec<Sighting> {
    let (frame, robot, poses) = (&captured.frame, &captured.robot, &captured.poses);
    let (segmentation, detections) = (&perceived.segmentation, &perceived.detections);
    let n = scene.obstacles.len();
    let (mut px, mut depth_sum) = (vec![0u32; n + 1], vec![0f64; n + 1]);
    // Per obstacle, the segment labels on its pixels and how many: a few labels each, so a
    // short list beats a map on this per-frame pass over every obstacle pixel.
    let mut overlap: Vec<Vec<(u16, u32)>> = vec![Vec::new(); n + 1];
    for ((&id, &d), &label) in frame.left.instance.iter().zip(&frame.left.depth).zip(&segmentation.labels) {
        if id > 0 && (id as usize) <= n {
            let i = id as usize;
            px[i] += 1;
            depth_sum[i] += d as f64;
            match overlap[i].iter_mut().find(|(l, _)| *l == label) {
                Some((_, k)) => *k += 1,
                None => overlap[i].push((label, 1)),
            }
        }
    }
    poses
        .iter()
        .map(|p| {
            let id = p.index + 1;
            let count = px[id];
            let object = detections
                .objects
                .iter()
                .map(|o| (o, overlap[id].iter().find(|(l, _)| *l == o.label).map_or(0, |&(_, k)| k)))
                .filter(|&(_, k)| k > 0 && 3 * k >= count)
                .max_by_key(|&(_, k)| k)
                .map(|(o, _)| o);
            let prospect = prospect(scene, route, robot, p, decel);
            Sighting {
                obstacle: p.index,
                in_path: in_path(scene, route, robot, p),
                in_path_soon: prospect.in_path,
                approach_m: prospect.approach_m,
                closing_speed: prospect.closing_speed as f32,
                need: 0.0,
                reach: 0.0,
                policy_reach: object.map(|o| {
                    judged
                        .iter()
                        .find(|j| j.label == o.label)
                        .and_then(|j| j.reach)
                        .map_or(scene.detector.threshold_m, f64::from)
                }),
                closing_read: object.and_then(|o| judged.iter().find(|j| j.label == o.label)).map(|j| j.closing),
                visible: count > 0 && count >= scene.detector.min_area_px,
                true_depth: if count > 0 { (depth_sum[id] / count as f64) as f32 } else { f32::INFINITY },
                segmented: object.is_some(),
                depth: object.and_then(|o| o.depth),
                braked_for: decision.brake && object.is_some_and(|o| decision.cause == Some(o.label)),
            }
        })
        .collect()
}

/// A nuisance stop's cause on the frame that decided it: a keypoint whose depth disagrees
/// with the ground-truth depth under it is a false match; otherwise the segment was wrong.
pub(crate) fn nuisance(
    frame: &StereoFrame,
    detections: &parallax_types::Detections,
    decision: &parallax_types::Decision,
) -> Diagnosis {
    let w = frame.intrinsics.width as usize;
    let object = detections.objects.iter().find(|o| Some(o.label) == decision.cause);
    let wrong = object.and_then(|o| {
        o.keypoints.iter().find_map(|k| {
            let d = k.depth?;
            let truth = frame.left.depth[k.y.round() as usize * w + k.x.round() as usize];
            (!cause::reads_right(d, truth)).then_some((k.kind, d, truth))
        })
    });
    let (cause, detail) = match wrong {
        Some((kind, d, truth)) => {
            (cause::Cause::FalseMatch, format!("{kind:?} keypoint read {d:.2} m where the truth is {truth:.2} m"))
        }
        None => (
            cause::Cause::Segmentation,
            "braked for a segment whose depths agree with the truth, on something not in the path (beside it, or above the robot)".into(),
        ),
    };
    Diagnosis { cause, avoidable: true, time: frame.time, obstacle: None, detail }
}

/// The costly parts of a run, built once and kept across runs by whoever runs many (a
/// suite's or a plan's worker): the renderer (device, pipeline, shaders) and the segmenters
/// (an ONNX Runtime session each). They hold no state from one run to the next.
#[derive(Default)]
pub struct Stages {
    renderer: Option<(Backend, u32, u32, Renderer)>,
    segmenters: Vec<(SegmenterChoice, Box<dyn Segmenter>)>,
}

impl Stages {
    /// A renderer for the scene's image size on the run's backend, and the run's segmenter:
    /// reused when they were built before.
    fn for_run(&mut self, scene: &Scene, opts: &RunOptions) -> Result<(&mut Renderer, &mut dyn Segmenter), SimError> {
        let (rig, backend, choice) = (Rig::from_scene(scene), opts.backend, &opts.segmenter_for(scene)?);
        let (w, h) = (rig.intrinsics.width, rig.intrinsics.height);
        if !matches!(&self.renderer, Some((b, rw, rh, _)) if (*b, *rw, *rh) == (backend, w, h)) {
            self.renderer = None; // one device at a time
            self.renderer = Some((backend, w, h, Renderer::new(w, h, backend)?));
        }
        let k = match self.segmenters.iter().position(|(c, _)| c == choice) {
            Some(k) => k,
            None => {
                self.segmenters.push((choice.clone(), choice.build()?));
                self.segmenters.len() - 1
            }
        };
        let renderer = &mut self.renderer.as_mut().expect("just built").3;
        Ok((renderer, self.segmenters[k].1.as_mut()))
    }

    /// Runs `scene` in closed loop until collision, standstill or `duration_s`, on these
    /// stages. `progress` gets the simulation time after every processed frame.
    pub fn run(&mut self, scene: &Scene, opts: &RunOptions, progress: impl FnMut(f64)) -> Result<RunSummary, SimError> {
        let t0 = Instant::now();
        let (renderer, segmenter) = self.for_run(scene, opts)?;
        let startup_s = t0.elapsed().as_secs_f64();
        let (summary, _) = closed_loop(scene, opts, renderer, segmenter, None, progress)?;
        Ok(RunSummary { startup_s, ..summary })
    }

    /// Runs `scene` again up to the first processed frame taken at or after simulation time
    /// `time` (a failure's decisive frame, say; for a frame the sensor dropped, the next one it
    /// did not) and gives it back as the detector saw it; None when the run ended before. The
    /// run is the same run, frame for frame, as any other of the same scene and options.
    pub fn frame_at(&mut self, scene: &Scene, opts: &RunOptions, time: f64) -> Result<Option<Snapshot>, SimError> {
        let (renderer, segmenter) = self.for_run(scene, opts)?;
        let opts = RunOptions { record: None, ..opts.clone() };
        Ok(closed_loop(scene, &opts, renderer, segmenter, Some(time), |_| {})?.1)
    }
}

/// One processed frame as the loop saw it: the stereo frame, what the detector made of it
/// and what the controller decided.
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub frame: StereoFrame,
    pub segmentation: parallax_types::Segmentation,
    pub detections: parallax_types::Detections,
    pub decision: parallax_types::Decision,
}

/// Runs `scene` in closed loop until collision, standstill or `duration_s` (building its
/// renderer and segmenter; [`Stages::run`] reuses them across runs). `progress` gets the
/// simulation time after every processed frame.
pub fn run(scene: &Scene, opts: &RunOptions, progress: impl FnMut(f64)) -> Result<RunSummary, SimError> {
    Stages::default().run(scene, opts, progress)
}

/// Whether the loop may detect frame k while it steps the world to frame k + 1 and renders
/// it: every brake decision of frame k takes effect after the response latency, so when that
/// is later than the last physics step before frame k + 1, no step before frame k + 1 can
/// depend on it, and running both at once gives exactly the sequential run.
pub fn can_pipeline(scene: &Scene) -> bool {
    let frame_period = scene.rig.frame_period_s();
    let step = scene.physics.step_s();
    scene.controller.latency_s >= frame_period - step / 2.0
}

/// The loop itself: wires the blocks of `blocks.rs` together, on one thread
/// ([`RunOptions::sequential`], or when [`can_pipeline`] says no) or on three (this one
/// steps physics and renders, one detects the previous frame, one writes the recording).
/// Both give the same run and the same recording content.
fn closed_loop(
    scene: &Scene,
    opts: &RunOptions,
    renderer: &mut Renderer,
    segmenter: &mut dyn Segmenter,
    keep_at: Option<f64>,
    mut progress: impl FnMut(f64),
) -> Result<(RunSummary, Option<Snapshot>), SimError> {
    use blocks::{Camera, Detect, Evidence, Perception, Sink};
    let wall = Instant::now();
    let mut world = World::new(scene);
    let mut camera = Camera::new(scene, renderer);
    let adapter = camera.adapter().to_owned();
    let segmenter_name = segmenter.name().to_owned();
    let mut perception = Perception::new(scene, segmenter);
    let mut controller = blocks::controller(scene, camera.rig());
    let mut evidence = Evidence::new(scene, &world, opts.baseline_every);
    // The recording's scene names the segmenter the run used, whoever chose it, so that a
    // replay uses it too.
    let mut as_run = scene.clone();
    as_run.detector.segmenter = opts.segmenter_for(scene)?.spec();
    let recorder = opts.record.as_deref().map(|p| Recorder::create(p, &as_run, camera.rig())).transpose()?;
    let pipelined = !opts.sequential && can_pipeline(scene);

    let steps_per_frame = scene.steps_per_frame() as u64;
    let total_steps = (scene.duration_s * scene.physics.rate_hz as f64).round() as u64;
    let stop_requested = || opts.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
    let dt = scene.physics.step_s() as f32;
    // The frame to keep (`Stages::frame_at`): the first processed at or after the time asked
    // for. Once kept, the run ends at the next frame.
    let kept = std::cell::RefCell::new(None);
    let half_frame = 0.5 / scene.rig.rate_hz as f64;

    let summary = std::thread::scope(|threads| {
        let threads = pipelined.then_some(threads);
        let mut sink = Sink::new(recorder, threads, &segmenter_name, camera.rig());
        let mut detect = Detect::new(&mut perception, threads);
        // A detected frame: the controller's decision, the evidence, the recording.
        let mut decide = |done: blocks::Done,
                          sink: &mut Sink,
                          controller: &mut parallax_control::Controller,
                          evidence: &mut Evidence| {
            let (t, robot) = (done.captured.frame.time, &done.captured.robot);
            let pose = glam::Affine3A::from_rotation_translation(robot.rotation, robot.position);
            let decision = controller.observe_at(t, robot.speed, pose, &done.perceived.detections);
            evidence.frame(scene, &done, &decision, controller);
            if keep_at.is_some_and(|k| t > k - half_frame) && kept.borrow().is_none() {
                *kept.borrow_mut() = Some(Snapshot {
                    frame: done.captured.frame.clone(),
                    segmentation: done.perceived.segmentation.clone(),
                    detections: done.perceived.detections.clone(),
                    decision,
                });
            }
            progress(t);
            let t0 = Instant::now();
            let recording = sink.records();
            sink.frame(done, decision)?;
            if recording {
                evidence.recorded(t0.elapsed().as_secs_f64());
            }
            Ok::<(), SimError>(())
        };
        let mut outcome = None;
        while world.steps() < total_steps {
            if world.steps().is_multiple_of(steps_per_frame) {
                if stop_requested() || kept.borrow().is_some() {
                    outcome = Some(Outcome::Interrupted { time: world.time(), clearance: world.clearance().distance });
                    break;
                }
                // This frame renders while the one in flight is still being detected: the world
                // it images was stepped before that frame's decision could reach any step.
                let captured = camera.capture(scene, &world, sink.spare_frame());
                // The frame in flight is decided before any step its decision could reach; the
                // worker, free again, starts on this frame meanwhile (inline, it is done here).
                let previous = detect.finish()?;
                let (this, dropped) = match captured {
                    Ok(captured) => (detect.start(captured)?, None),
                    Err(unused) => (None, Some(unused)),
                };
                if let Some(done) = previous {
                    decide(done, &mut sink, &mut controller, &mut evidence)?;
                }
                sink.flush_events()?;
                if let Some(done) = this {
                    decide(done, &mut sink, &mut controller, &mut evidence)?;
                }
                if let Some(unused) = dropped {
                    evidence.dropped(world.time());
                    sink.return_frame(unused);
                }
            }

            let t = world.time();
            let cmd = controller.command(t);
            if cmd.brake {
                evidence.braking(&world, t);
            }
            let speed_before = world.robot().speed;
            let hits: Vec<Collision> = world.step(cmd);
            evidence.stepped(&world, speed_before, dt, !hits.is_empty());
            for c in &hits {
                sink.collision(*c);
            }
            if let Some(c) = hits.first() {
                outcome = Some(Outcome::Collided { time: c.time, impact_speed: c.impact_speed, obstacle: c.obstacle });
                break;
            }
            let r = world.robot();
            if r.braking && r.speed.abs() < STOPPED_SPEED {
                let stopped = Outcome::Stopped { time: world.time(), clearance: world.clearance().distance };
                evidence.standing(world.time());
                outcome =
                    Some(watch_standing(scene, &mut world, &mut evidence, &mut sink, total_steps).unwrap_or(stopped));
                break;
            }
        }
        if let Some(done) = detect.finish()? {
            decide(done, &mut sink, &mut controller, &mut evidence)?;
        }
        drop(detect);
        sink.flush_events()?;
        let outcome =
            outcome.unwrap_or(Outcome::TimedOut { time: world.time(), clearance: world.clearance().distance });
        let wall_time_s = wall.elapsed().as_secs_f64();
        let summary = evidence.summary(scene, &world, outcome, segmenter_name.clone(), adapter, wall_time_s);
        sink.finish(summary)
    })?;
    Ok((summary, kept.into_inner()))
}

/// After a standstill the run's question is answered, unless a moving obstacle is still on
/// its way into the standing robot: then the world steps on, the robot braked, no frames
/// taken, until that obstacle hits (the collision, which the causes call `unavoidable`: hit
/// while standing) or the scene's duration ends (None: the run stopped).
fn watch_standing(
    scene: &Scene,
    world: &mut World,
    evidence: &mut blocks::Evidence,
    sink: &mut blocks::Sink,
    total_steps: u64,
) -> Option<Outcome> {
    let dt = scene.physics.step_s();
    let robot = world.robot();
    let end = total_steps as f64 * dt;
    // The robot stands where it is: the triggers still to fire fire for it as it stands.
    let view = world.robot_view();
    let reaches = |p: &parallax_types::ObstaclePose| {
        let o = &scene.obstacles[p.index];
        let he = o.geometry().half_extents();
        let radius = he[0].hypot(he[1]);
        let (hx, hy) = (scene.robot.size[0] / 2.0 + radius, scene.robot.size[1] / 2.0 + radius);
        let (rx, ry) = (robot.position.x as f64, robot.position.y as f64);
        let mut schedule = p.schedule;
        o.is_moving()
            && o.elevation < scene.robot.size[2]
            && (0..=((end - world.time()) / dt).ceil() as u64).any(|k| {
                let t = world.time() + k as f64 * dt;
                schedule = o.advance_schedule(schedule, t, &view);
                let [x, y] = o.position_on(schedule, t);
                (x - rx).abs() < hx && (y - ry).abs() < hy
            })
    };
    if !world.obstacles().iter().any(reaches) {
        return None;
    }
    let brake = parallax_types::BrakeCommand { brake: true };
    while world.steps() < total_steps {
        let speed_before = world.robot().speed;
        let hits = world.step(brake);
        evidence.braking(world, world.time());
        evidence.stepped(world, speed_before, dt as f32, !hits.is_empty());
        for c in &hits {
            sink.collision(*c);
        }
        if let Some(c) = hits.first() {
            return Some(Outcome::Collided { time: c.time, impact_speed: c.impact_speed, obstacle: c.obstacle });
        }
    }
    None
}

/// The summary as MCAP metadata (string → string; nested values as JSON).
pub(crate) fn summary_metadata(s: &RunSummary) -> BTreeMap<String, String> {
    let v = serde_json::to_value(s).expect("summaries serialise");
    v.as_object()
        .expect("summary is an object")
        .iter()
        .filter(|(k, _)| k.as_str() != "recording")
        .map(|(k, v)| (k.clone(), v.as_str().map_or_else(|| v.to_string(), str::to_owned)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A robot at `speed` m/s at the origin heading +X (250 ms latency, 0.8 g), one
    /// pedestrian (r = 0.25 m) at `at` with `motion`, and the pose of it at t = 0.
    fn walker(
        speed: f64,
        at: [f64; 2],
        motion: &str,
    ) -> (Scene, parallax_types::RobotState, parallax_types::ObstaclePose) {
        let scene = Scene::from_str_named(
            &format!(
                "[robot]\nspeed = {speed}\n[[obstacle]]\nshape = \"cylinder\"\nradius = 0.25\nheight = 1.7\n\
                 at = [{}, {}]\n{motion}\n",
                at[0], at[1]
            ),
            std::path::Path::new("walker.toml"),
        )
        .unwrap();
        let world = World::new(&scene);
        (scene.clone(), world.robot(), world.obstacles()[0])
    }

    #[test]
    fn a_prospect_sees_an_obstacle_entering_the_path_before_the_robot_could_stop() {
        let decel = 0.8 * 9.81;
        // 6 m/s: 0.25 s of latency, then 0.76 s braking. The corridor's edge is 0.3 m out, so a
        // pedestrian (r = 0.25) is in the path once its centre is within 0.55 m.
        let route = Route::new([0.0, 0.0], &[]);
        let p = |at, motion| {
            let (s, r, o) = walker(6.0, at, motion);
            prospect(&s, &route, &r, &o, decel)
        };
        // 1.2 m beside, walking in at 1.5 m/s: in 0.43 s, before the robot stops (1.01 s).
        let entering = p([12.0, 1.2], "motion = { velocity = [0.0, -1.5] }");
        assert!(entering.in_path && entering.approach_m == 0.0 && entering.closing_speed == 0.0, "{entering:?}");
        // 2.2 m beside: 1.1 s to enter, after the robot would have stopped — no need to brake.
        assert!(!p([12.0, 2.2], "motion = { velocity = [0.0, -1.5] }").in_path);
        // Walking away, or standing beside: never.
        assert!(!p([12.0, 1.2], "motion = { velocity = [0.0, 1.5] }").in_path);
        assert!(!p([12.0, 1.2], "").in_path);
        // Inside the latency alone (0.25 s: 0.375 m) it need not wait for the stop; 0.9 m
        // beside (0.23 s to the edge) is in, 1.5 m (0.63 s) only thanks to the stop.
        assert!(p([12.0, 0.9], "motion = { velocity = [0.0, -1.5] }").in_path);
        assert!(p([12.0, 1.5], "motion = { velocity = [0.0, -1.5] }").in_path);
        // Behind the robot's front, crossing: not in its path ahead.
        assert!(!p([-2.0, 1.2], "motion = { velocity = [0.0, -1.5] }").in_path);
        // Coming head-on at 2 m/s: it closes 2·(0.25 + 0.05 + 6/7.85) = 2.13 m meanwhile.
        let coming = p([20.0, 0.0], "motion = { velocity = [-2.0, 0.0] }");
        assert!(coming.in_path && (coming.closing_speed - 2.0).abs() < 1e-9, "{coming:?}");
        assert!((coming.approach_m - 2.0 * (0.3 + 6.0 / decel)).abs() < 1e-9, "{coming:?}");
        // Going away at 2 m/s: closes nothing, closing speed negative.
        let going = p([20.0, 0.0], "motion = { velocity = [2.0, 0.0] }");
        assert!(going.approach_m == 0.0 && (going.closing_speed + 2.0).abs() < 1e-9, "{going:?}");
    }

    #[test]
    fn the_path_follows_the_route() {
        // A left turn at x = 10 onto +Y: a box at (10, 6) is in the path, one at (16, 0) —
        // straight ahead of the start — is not.
        let text = "[robot]\nspeed = 3\nroute = [[10.0, 0.0], [10.0, 20.0]]\n\
                    [[obstacle]]\nshape = \"box\"\nsize = [0.6, 0.6, 0.6]\nat = [10.0, 6.0]\n\
                    [[obstacle]]\nshape = \"box\"\nsize = [0.6, 0.6, 0.6]\nat = [16.0, 0.0]\n";
        let scene = Scene::from_str_named(text, std::path::Path::new("turn.toml")).unwrap();
        let world = World::new(&scene);
        let (robot, poses) = (world.robot(), world.obstacles());
        let route = scene.route();
        assert!(in_path(&scene, &route, &robot, &poses[0]));
        assert!(!in_path(&scene, &route, &robot, &poses[1]));
        // A footprint's own extent: a long, thin wall along the path 0.6 m beside its axis is
        // beside the 0.3 m corridor (0.1 m half-width); turned across it (yaw 90°), it is in.
        let wall = |yaw: f64| {
            let text =
                format!("[[obstacle]]\nshape = \"wall\"\nsize = [4.0, 0.2, 1.0]\nat = [6.0, 0.6]\nyaw_deg = {yaw}\n");
            let s = Scene::from_str_named(&text, std::path::Path::new("wall.toml")).unwrap();
            let w = World::new(&s);
            in_path(&s, &s.route(), &w.robot(), &w.obstacles()[0])
        };
        assert!(!wall(0.0) && wall(90.0));
        // Without the route, the other way round.
        let mut straight = scene.clone();
        straight.robot.route.clear();
        let route = straight.route();
        assert!(!in_path(&straight, &route, &robot, &poses[0]) && in_path(&straight, &route, &robot, &poses[1]));
    }

    #[test]
    fn a_segmenter_choice_reads_back_from_its_spec() {
        for spec in ["gt", "learned-float", "learned-int8", "models/mine.onnx"] {
            let choice: SegmenterChoice = spec.parse().unwrap();
            assert_eq!(choice.spec(), spec);
            assert_eq!(choice.spec().parse::<SegmenterChoice>().unwrap(), choice);
        }
        assert_eq!("learned".parse::<SegmenterChoice>().unwrap().spec(), "learned-float");
    }

    #[test]
    fn an_infinite_clearance_survives_json() {
        // A scene without obstacles: nothing is ever near. The results file must read back.
        let o = Outcome::TimedOut { time: 6.0, clearance: f32::INFINITY };
        let text = serde_json::to_string(&o).unwrap();
        assert_eq!(text, r#"{"kind":"timed-out","time":6.0,"clearance":null}"#);
        assert_eq!(serde_json::from_str::<Outcome>(&text).unwrap(), o);
        let near = Outcome::Stopped { time: 1.0, clearance: 0.5 };
        assert_eq!(serde_json::from_str::<Outcome>(&serde_json::to_string(&near).unwrap()).unwrap(), near);
    }
}
