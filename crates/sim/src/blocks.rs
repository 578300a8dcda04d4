//! The blocks the closed loop wires together, each with what it takes and gives:
//!
//! | block | takes | gives |
//! | --- | --- | --- |
//! | [`Camera`] | the world as it stands | a [`Captured`] frame through the physical rig (or a drop) |
//! | [`Perception`] | a captured frame | [`Perceived`]: segmentation, detections, stage times |
//! | [`Detect`] | captured frames, in order | each frame's [`Done`], inline or one frame behind on a thread |
//! | the controller | detections, speed, time | decisions; the brake command in force at a time |
//! | [`Evidence`] | every frame, decision and physics step | the run's [`RunSummary`] |
//! | [`Sink`] | frames, decisions, collisions | the MCAP recording, inline or on a thread |
//!
//! Nothing here reads wall-clock time into the loop: stage times are measured, never used.

use crate::cause::{self, Diagnosis, FrameFacts};
use crate::{BaselineScore, BrakeEvent, DepthReading, Outcome, RunSummary, SimError, StageTimes, median};
use parallax_control::{Controller, ControllerConfig, Policy};
use parallax_detect::{Detector, ObjectRecall, PrecisionRecall, rectify::Rectify, track::Tracker};
use parallax_record::{DetectorReport, FrameRecord, RecordError, Recorder};
use parallax_render::Renderer;
use parallax_scene::{BrakePolicy, Expect, Scene};
use parallax_types::{
    BlockError, BrakeControl, Clearance, Collision, Decision, Detections, ObstaclePose, Perceiver, Percept, Rig,
    RigModel, RobotState, Segmentation, Segmenter, StereoFrame,
};
use parallax_world::World;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

/// One camera frame and the world it was taken in.
pub(crate) struct Captured {
    pub frame: StereoFrame,
    pub robot: RobotState,
    pub poses: Vec<ObstaclePose>,
    pub clearance: Clearance,
    /// Wall-clock seconds of render + readback + sensor effects.
    pub render_s: f64,
}

/// What perception made of a frame.
pub(crate) struct Perceived {
    pub segmentation: Segmentation,
    pub detections: Detections,
    pub segment_s: f64,
    pub stereo_s: f64,
}

/// A detected frame, ready for the controller.
pub(crate) struct Done {
    pub captured: Captured,
    pub perceived: Perceived,
}

/// The sensor: has the renderer image the world through the physical rig (stamped with the
/// calibrated one, that the detector believes) and applies the sensor's effects (noise,
/// drops: each its own seeded stream).
pub(crate) struct Camera<'r> {
    renderer: &'r mut Renderer,
    rigs: RigModel,
    noise: ChaCha8Rng,
    drops: ChaCha8Rng,
}

impl<'r> Camera<'r> {
    pub fn new(scene: &Scene, renderer: &'r mut Renderer) -> Camera<'r> {
        // Independent streams, so that adding noise does not change which frames drop.
        let mut noise = ChaCha8Rng::seed_from_u64(scene.seed);
        noise.set_stream(1);
        let mut drops = ChaCha8Rng::seed_from_u64(scene.seed);
        drops.set_stream(2);
        // Nothing downstream reads the right eye's truth (the recording holds the left's).
        renderer.read_right_truth(false);
        Camera { renderer, rigs: RigModel::of(scene), noise, drops }
    }

    /// The calibrated rig.
    pub fn rig(&self) -> &Rig {
        &self.rigs.calibrated
    }

    pub fn adapter(&self) -> &str {
        self.renderer.adapter()
    }

    /// Takes the world as it stands into `frame`; gives the frame back unused when the
    /// sensor drops it.
    #[expect(clippy::result_large_err, reason = "the frame is handed back for reuse, not propagated as an error")]
    pub fn capture(&mut self, scene: &Scene, world: &World, mut frame: StereoFrame) -> Result<Captured, StereoFrame> {
        if self.drops.random::<f64>() < scene.sensor.frame_drop_rate {
            return Err(frame);
        }
        let robot = world.robot();
        let poses = world.obstacles();
        let t0 = Instant::now();
        crate::shoot(scene, self.renderer, &self.rigs, world, &mut frame);
        parallax_render::expose(&mut frame, &scene.sensor, &mut self.noise);
        Ok(Captured { frame, robot, poses, clearance: world.clearance(), render_s: t0.elapsed().as_secs_f64() })
    }
}

/// The paper's detector as the loop's perception block: segmentation, the object-level
/// detector and (if on) the tracker, frame by frame, in order, as the loop runs them and as a
/// replay of a recording runs them again.
pub struct Perception<'s> {
    segmenter: &'s mut dyn Segmenter,
    detector: Detector,
    tracker: Option<Tracker>,
    threshold_m: f64,
}

impl<'s> Perception<'s> {
    /// The perception of `scene`'s detector settings over `segmenter`.
    pub fn new(scene: &Scene, segmenter: &'s mut dyn Segmenter) -> Perception<'s> {
        Perception {
            segmenter,
            detector: Detector::new(scene.detector.clone()),
            tracker: scene.detector.tracking.then(Tracker::default),
            threshold_m: scene.detector.threshold_m,
        }
    }
}

impl Perceiver for Perception<'_> {
    fn name(&self) -> &str {
        self.segmenter.name()
    }

    fn perceive(&mut self, f: &StereoFrame, speed: f32) -> Result<Percept, BlockError> {
        let t0 = Instant::now();
        let segmentation = self.segmenter.segment(f)?;
        let segment_s = t0.elapsed().as_secs_f64();
        let mut detections = self.detector.detect(f, &segmentation);
        if let Some(tr) = self.tracker.as_mut() {
            tr.update(f.time, speed, &f.intrinsics, self.threshold_m, &segmentation, &mut detections);
        }
        Ok(Percept { segmentation, detections, segment_s })
    }
}

/// `perceiver` on a captured frame, rectified first if it is raw (the detector's own step:
/// its time is the stereo stage's; the frame stays rectified for what follows), timed.
fn perceive(perceiver: &mut dyn Perceiver, rectify: &mut Rectify, c: &mut Captured) -> Result<Perceived, BlockError> {
    let t0 = Instant::now();
    rectify.apply(&mut c.frame);
    let p = perceiver.perceive(&c.frame, c.robot.speed)?;
    let total = t0.elapsed().as_secs_f64();
    Ok(Perceived {
        segmentation: p.segmentation,
        detections: p.detections,
        segment_s: p.segment_s,
        stereo_s: (total - p.segment_s).max(0.0),
    })
}

/// Perception driven frame by frame: inline (each frame is done when it is started), or on
/// its own thread, one frame behind (a frame is done when the next one starts, or at the end).
pub(crate) enum Detect<'a> {
    Inline(&'a mut dyn Perceiver, Box<Rectify>),
    Worker { to: Option<SyncSender<Captured>>, from: Receiver<Result<Done, BlockError>>, in_flight: bool },
}

impl<'a> Detect<'a> {
    pub fn new<'scope, 'env>(
        perception: &'a mut dyn Perceiver,
        threads: Option<&'scope Scope<'scope, 'env>>,
    ) -> Detect<'a>
    where
        'a: 'scope,
    {
        let Some(threads) = threads else { return Detect::Inline(perception, Box::default()) };
        let (to, frames) = sync_channel::<Captured>(1);
        let (results, from) = sync_channel(1);
        threads.spawn(move || {
            let mut rectify = Rectify::default();
            for mut captured in frames {
                let done =
                    perceive(perception, &mut rectify, &mut captured).map(|perceived| Done { captured, perceived });
                let failed = done.is_err();
                if results.send(done).is_err() || failed {
                    break;
                }
            }
        });
        Detect::Worker { to: Some(to), from, in_flight: false }
    }

    /// Starts perceiving `captured`; inline, gives it back done.
    pub fn start(&mut self, mut captured: Captured) -> Result<Option<Done>, SimError> {
        match self {
            Detect::Inline(p, rectify) => {
                let perceived = perceive(*p, rectify, &mut captured)?;
                Ok(Some(Done { captured, perceived }))
            }
            Detect::Worker { to, in_flight, .. } => {
                debug_assert!(!*in_flight, "one frame in flight at a time");
                to.as_ref().expect("open until dropped").send(captured).map_err(|_| worker_gone())?;
                *in_flight = true;
                Ok(None)
            }
        }
    }

    /// The frame in flight, done (None if there is none).
    pub fn finish(&mut self) -> Result<Option<Done>, SimError> {
        match self {
            Detect::Inline(..) => Ok(None),
            Detect::Worker { from, in_flight, .. } if *in_flight => {
                *in_flight = false;
                Ok(Some(from.recv().map_err(|_| worker_gone())??))
            }
            Detect::Worker { .. } => Ok(None),
        }
    }
}

impl Drop for Detect<'_> {
    fn drop(&mut self) {
        // Closing the channel ends the worker's loop, so the scope can join it.
        if let Detect::Worker { to, .. } = self {
            to.take();
        }
    }
}

fn worker_gone() -> SimError {
    SimError::Stopped("the detector's thread stopped".into())
}

/// The braking policy `scene` configures: the detector's threshold, or the stopping distance
/// with the deceleration the controller assumes (`controller.decel`, else the one braking
/// really gives), the frame period and the margin.
pub fn policy(scene: &Scene) -> Policy {
    let c = &scene.controller;
    match c.policy {
        BrakePolicy::Threshold => Policy::Threshold { threshold_m: scene.detector.threshold_m as f32 },
        BrakePolicy::StoppingDistance => Policy::StoppingDistance {
            decel: c.decel.unwrap_or_else(|| World::braking_deceleration(scene)) as f32,
            frame_period: scene.rig.frame_period_s() as f32,
            margin: c.margin_m as f32,
        },
    }
}

/// The built-in controller `scene` configures (its policy, latency, hold, corridor and
/// route), for the left camera of its calibrated rig.
pub fn builtin_controller(scene: &Scene) -> Controller {
    let [left_camera, _] = Rig::from_scene(scene).eye_mounts();
    let c = &scene.controller;
    let controller = Controller::new(ControllerConfig {
        policy: policy(scene),
        latency_s: c.latency_s,
        hold_s: c.hold_s,
        corridor_half_width: scene.corridor_half_width() as f32,
        route: scene.route(),
        left_camera,
    });
    match c.latency {
        parallax_scene::LatencyMode::Fixed => controller,
        parallax_scene::LatencyMode::Measured => controller.measured_latency(),
    }
}

/// What an external client is told of the run of `scene` through `rig` (calibrated).
pub fn client_info(scene: &Scene, rig: &Rig) -> parallax_external::RunInfo {
    parallax_external::RunInfo {
        seed: scene.seed,
        rig: *rig,
        frame_period_s: scene.rig.frame_period_s(),
        latency_s: scene.controller.latency_s,
        threshold_m: scene.detector.threshold_m as f32,
        corridor_half_width: scene.corridor_half_width() as f32,
        decel: World::braking_deceleration(scene) as f32,
        camera_height_m: scene.rig.mount_height as f32,
        pitch_rad: (scene.rig.pitch_deg as f32).to_radians(),
        front_m: (scene.robot.size[0] / 2.0) as f32,
        scene: scene.name.clone(),
    }
}

/// Everything the summary is made of, collected frame by frame and step by step.
pub(crate) struct Evidence {
    baseline_every: Option<u32>,
    threshold: f32,
    decel: f64,
    /// The robot's route: what "in the path" follows.
    route: parallax_scene::route::Route,
    truth: Vec<bool>,
    frames: u64,
    /// Capture times of the frames the sensor dropped.
    dropped: Vec<f64>,
    mask: PrecisionRecall,
    objects: ObjectRecall,
    baseline: Option<BaselineScore>,
    t_render: Vec<f64>,
    t_segment: Vec<f64>,
    t_stereo: Vec<f64>,
    t_record: Vec<f64>,
    t_baseline: Vec<f64>,
    t_detector_on_baseline: Vec<f64>,
    first_detection: Option<f64>,
    facts: Vec<FrameFacts>,
    /// The previous frame's decision braked.
    was_braking: bool,
    events: Vec<BrakeEvent>,
    /// The first brake decided with nothing in the path or entering it, and when it reached
    /// the brakes.
    nuisance_at: Option<(Diagnosis, f64)>,
    /// The last physics step the brakes were on (s).
    last_braking: Option<f64>,
    /// When the robot came to a standstill.
    standing_since: Option<f64>,
    min_clearance: f32,
    max_deceleration: f32,
    brake_onset: Option<(f64, f32)>,
    onset: Option<glam::Vec3>,
    ttc_at_brake: Option<f32>,
    /// The signals requirements are over, when the scene states any.
    trace: Option<parallax_scene::stl::Trace>,
}

impl Evidence {
    pub fn new(scene: &Scene, world: &World, baseline_every: Option<u32>) -> Evidence {
        Evidence {
            baseline_every,
            threshold: scene.detector.threshold_m as f32,
            decel: World::braking_deceleration(scene),
            route: scene.route(),
            truth: Vec::new(),
            frames: 0,
            dropped: vec![],
            mask: PrecisionRecall::default(),
            objects: ObjectRecall::default(),
            baseline: baseline_every.map(|_| BaselineScore::default()),
            t_render: vec![],
            t_segment: vec![],
            t_stereo: vec![],
            t_record: vec![],
            t_baseline: vec![],
            t_detector_on_baseline: vec![],
            first_detection: None,
            facts: vec![],
            was_braking: false,
            events: vec![],
            nuisance_at: None,
            last_braking: None,
            standing_since: None,
            min_clearance: world.clearance().distance,
            max_deceleration: 0.0,
            brake_onset: None,
            onset: None,
            ttc_at_brake: None,
            trace: scene.expect.as_ref().is_some_and(Expect::requires).then(parallax_scene::stl::Trace::default),
        }
    }

    /// What handing a frame to the recording cost the loop (s).
    pub fn recorded(&mut self, seconds: f64) {
        self.t_record.push(seconds);
    }

    /// The sensor dropped the frame captured at `time`.
    pub fn dropped(&mut self, time: f64) {
        self.dropped.push(time);
    }

    /// A detected frame and the controller's decision on it.
    pub fn frame(&mut self, scene: &Scene, done: &Done, decision: &Decision, controller: &dyn BrakeControl) {
        let (frame, robot) = (&done.captured.frame, &done.captured.robot);
        let p = &done.perceived;
        self.t_render.push(done.captured.render_s);
        self.t_segment.push(p.segment_s);
        self.t_stereo.push(p.stereo_s);
        frame.left.obstacle_truth_into(self.threshold, &mut self.truth);
        let truth = &self.truth;
        let min_area = scene.detector.min_area_px;
        self.mask.add(&p.detections.mask.data, truth);
        self.objects.add(&p.detections.mask.data, truth, &frame.left.instance, min_area);
        if let (Some(b), Some(n)) = (self.baseline.as_mut(), self.baseline_every)
            && self.frames.is_multiple_of(n.max(1) as u64)
        {
            let t4 = Instant::now();
            let dense = crate::pixel_baseline(frame, scene);
            self.t_baseline.push(t4.elapsed().as_secs_f64());
            self.t_detector_on_baseline.push(p.segment_s + p.stereo_s);
            let mask = &p.detections.mask.data;
            b.frames += 1;
            b.mask.add(&dense, truth);
            b.detector_mask.add(mask, truth);
            let off_ground = |i: usize| !parallax_scene::class::is_drivable(frame.left.class[i]);
            b.mask_no_ground.add_where(&dense, truth, off_ground);
            b.detector_mask_no_ground.add_where(mask, truth, off_ground);
            b.detector_object_precision.add(&p.segmentation, &p.detections, truth);
            b.objects.add(&dense, truth, &frame.left.instance, min_area);
            b.detector_objects.add(mask, truth, &frame.left.instance, min_area);
        }
        if decision.brake && self.first_detection.is_none() {
            self.first_detection = Some(frame.time);
        }
        let need = crate::stopping_need(scene, robot.speed as f64).total();
        let seen_frame = crate::truth::Seen {
            frame,
            robot,
            poses: &done.captured.poses,
            segmentation: &p.segmentation,
            detections: &p.detections,
        };
        let mut seen =
            crate::truth::sightings(scene, &seen_frame, decision, &self.route, self.decel, controller.judged());
        for s in &mut seen {
            s.need = need + s.approach_m;
            s.reach = controller.reach(robot.speed, s.closing_speed).map_or(scene.detector.threshold_m, f64::from);
        }
        // A brake is judged on the world of the frame that decided it: needed when an obstacle
        // lies in the path then, or enters it while the robot would drive through the latency
        // and stop — not on the world when the brakes engage, after the latency.
        let starts_braking = decision.brake && !self.was_braking;
        if starts_braking && self.nuisance_at.is_none() && !cause::brake_needed(&seen) {
            self.nuisance_at = Some((crate::truth::nuisance(frame, &p.detections, decision), decision.effective));
        }
        if decision.brake != self.was_braking {
            let braked_for = seen.iter().find(|s| s.braked_for);
            self.events.push(BrakeEvent {
                decided_s: decision.time,
                effective_s: decision.effective,
                brake: decision.brake,
                speed: robot.speed,
                obstacle: braked_for.map(|s| s.obstacle),
                depth_m: decision.cause_depth,
                reach_m: decision.reach,
                closing_speed: decision.closing_speed,
            });
        }
        if let Some(trace) = self.trace.as_mut() {
            let in_path = seen.iter().any(|s| s.in_path);
            let depth_error = seen
                .iter()
                .filter(|s| s.in_path)
                .filter_map(|s| s.depth.map(|d| (d - s.true_depth).abs() as f64))
                .fold(0.0, f64::max);
            trace.push(
                frame.time,
                parallax_scene::stl::Sample {
                    clearance: done.captured.clearance.distance as f64,
                    speed: robot.speed as f64,
                    brake: decision.brake,
                    in_path,
                    path_clear: !cause::brake_needed(&seen),
                    depth_error,
                },
            );
        }
        self.was_braking = decision.brake;
        self.facts.push(FrameFacts { time: frame.time, speed: robot.speed, brake: decision.brake, sightings: seen });
        self.frames += 1;
    }

    /// The brakes are commanded on for the step at `t`.
    pub fn braking(&mut self, world: &World, t: f64) {
        self.last_braking = Some(t);
        if self.brake_onset.is_none() {
            let r = world.robot();
            self.brake_onset = Some((t, r.speed));
            self.onset = Some(r.position);
            self.ttc_at_brake = Some(world.clearance().distance / r.speed.max(1e-3));
        }
    }

    /// The robot came to a standstill at `t`.
    pub fn standing(&mut self, t: f64) {
        self.standing_since.get_or_insert(t);
    }

    /// A physics step was taken from `speed_before`; `collided` if it ended in contact.
    pub fn stepped(&mut self, world: &World, speed_before: f32, dt: f32, collided: bool) {
        self.min_clearance = self.min_clearance.min(world.clearance().distance);
        if !collided {
            self.max_deceleration = self.max_deceleration.max((speed_before - world.robot().speed) / dt);
        }
    }

    pub fn summary(
        mut self,
        scene: &Scene,
        world: &World,
        outcome: Outcome,
        segmenter: String,
        adapter: String,
        wall_time_s: f64,
    ) -> RunSummary {
        if let Some(b) = self.baseline.as_mut() {
            b.time_s = median(&mut self.t_baseline);
            b.detector_time_s = median(&mut self.t_detector_on_baseline);
        }
        let mut detector_s: Vec<f64> = self.t_segment.iter().zip(&self.t_stereo).map(|(a, b)| a + b).collect();
        let median = StageTimes {
            render_s: median(&mut self.t_render),
            segment_s: median(&mut self.t_segment),
            stereo_s: median(&mut self.t_stereo),
            detector_s: median(&mut detector_s),
            record_s: median(&mut self.t_record),
        };
        let end = world.robot().position;
        let (onset, brake_onset) = (self.onset, self.brake_onset);
        // A nuisance stop: the brakes engaged on a decision that nothing needed.
        let nuisance = self
            .nuisance_at
            .as_ref()
            .filter(|(_, effective)| self.last_braking.is_some_and(|t| t >= effective - 1e-9))
            .map(|(d, _)| d);
        RunSummary {
            scene: scene.name.clone(),
            segmenter,
            adapter,
            outcome,
            frames: self.frames,
            sim_time_s: world.time(),
            wall_time_s,
            realtime_factor: world.time() / wall_time_s,
            min_clearance_m: self.min_clearance,
            brake_onset_s: brake_onset.map(|b| b.0),
            brake_onset_speed: brake_onset.map(|b| b.1),
            first_detection_s: self.first_detection,
            max_deceleration: self.max_deceleration,
            dropped_frames: self.dropped.len() as u64,
            brake_events: self.events,
            mask: self.mask,
            objects: self.objects,
            stopping_distance_m: onset
                .filter(|_| matches!(outcome, Outcome::Stopped { .. }))
                .map(|p| (end - p).truncate().length()),
            ttc_at_brake_s: self.ttc_at_brake,
            cause: match (outcome, nuisance) {
                (Outcome::Collided { time, obstacle, .. }, _) => {
                    Some(cause::collision(&self.facts, &self.dropped, self.standing_since, obstacle, time))
                }
                (_, Some(d)) => Some(d.clone()),
                _ => None,
            },
            nuisance_brake: nuisance.is_some(),
            obstacle_ahead_at_end: crate::truth::path_blocked(scene, world, &world.robot()),
            baseline: self.baseline,
            depth_readings: self
                .facts
                .iter()
                .flat_map(|f| &f.sightings)
                .filter(|s| s.visible && s.segmented && s.in_path_soon && s.true_depth.is_finite())
                .map(|s| DepthReading { true_m: s.true_depth, depth_m: s.depth })
                .collect(),
            median,
            startup_s: 0.0,
            recording: None,
            recording_bytes: None,
            controller: String::new(),
            error: None,
            trace: self.trace,
        }
    }
}

/// What the recording thread is handed, in the order the sequential loop writes it.
enum Entry {
    Frame(Box<(Done, Decision)>),
    Collision(Collision),
}

/// The recording (if any) and the pool of frame buffers: written inline, or on its own
/// thread, which hands each frame's buffers back when it has written them. Collisions wait
/// for the frame in flight, so that the file holds the messages in the sequential order.
pub(crate) struct Sink<'scope> {
    writer: Writer<'scope>,
    segmenter: String,
    spare: Vec<StereoFrame>,
    events: Vec<Collision>,
    rig: Rig,
}

enum Writer<'scope> {
    None,
    Inline(Box<Recorder>), // boxed: the recorder's buffers dwarf the other variants
    Thread {
        to: SyncSender<Entry>,
        back: Receiver<StereoFrame>,
        handle: ScopedJoinHandle<'scope, Result<Recorder, RecordError>>,
    },
}

/// Writes one detected frame with its decision.
fn write_frame(rec: &mut Recorder, done: &Done, decision: &Decision, segmenter: &str) -> Result<(), RecordError> {
    let (c, p) = (&done.captured, &done.perceived);
    rec.frame(&FrameRecord {
        frame: &c.frame,
        robot: &c.robot,
        clearance: c.clearance,
        obstacles: &c.poses,
        detections: &p.detections,
        report: DetectorReport { segmenter, segment_s: p.segment_s, stereo_s: p.stereo_s },
        decision,
    })
}

impl<'scope> Sink<'scope> {
    pub fn new<'env>(
        recorder: Option<Recorder>,
        threads: Option<&'scope Scope<'scope, 'env>>,
        segmenter: &str,
        rig: &Rig,
    ) -> Sink<'scope> {
        let writer = match (recorder, threads) {
            (None, _) => Writer::None,
            (Some(rec), None) => Writer::Inline(Box::new(rec)),
            (Some(mut rec), Some(threads)) => {
                let (to, entries) = sync_channel::<Entry>(2);
                let (give_back, back) = sync_channel(4);
                let name = segmenter.to_owned();
                let handle = threads.spawn(move || {
                    for entry in entries {
                        match entry {
                            Entry::Frame(b) => {
                                let (done, decision) = *b;
                                write_frame(&mut rec, &done, &decision, &name)?;
                                let _ = give_back.try_send(done.captured.frame);
                            }
                            Entry::Collision(c) => rec.collision(&c)?,
                        }
                    }
                    Ok(rec)
                });
                Writer::Thread { to, back, handle }
            }
        };
        Sink { writer, segmenter: segmenter.to_owned(), spare: vec![], events: vec![], rig: *rig }
    }

    /// Whether there is a recording.
    pub fn records(&self) -> bool {
        !matches!(self.writer, Writer::None)
    }

    /// A frame buffer to render into: one handed back, or a new one.
    pub fn spare_frame(&mut self) -> StereoFrame {
        if let Writer::Thread { back, .. } = &self.writer
            && let Ok(f) = back.try_recv()
        {
            return f;
        }
        self.spare.pop().unwrap_or_else(|| StereoFrame::new(&self.rig))
    }

    pub fn return_frame(&mut self, frame: StereoFrame) {
        self.spare.push(frame);
    }

    /// Records a detected frame and its decision.
    pub fn frame(&mut self, done: Done, decision: Decision) -> Result<(), SimError> {
        match &mut self.writer {
            Writer::None => self.spare.push(done.captured.frame),
            Writer::Inline(rec) => {
                write_frame(rec, &done, &decision, &self.segmenter)?;
                self.spare.push(done.captured.frame);
            }
            Writer::Thread { to, .. } => {
                if to.send(Entry::Frame(Box::new((done, decision)))).is_err() {
                    return Err(self.writer_error());
                }
            }
        }
        Ok(())
    }

    /// A collision, written once the frame in flight is.
    pub fn collision(&mut self, c: Collision) {
        self.events.push(c);
    }

    /// Writes the collisions that waited for the frame in flight.
    pub fn flush_events(&mut self) -> Result<(), SimError> {
        for c in std::mem::take(&mut self.events) {
            match &mut self.writer {
                Writer::None => {}
                Writer::Inline(rec) => rec.collision(&c)?,
                Writer::Thread { to, .. } => {
                    if to.send(Entry::Collision(c)).is_err() {
                        return Err(self.writer_error());
                    }
                }
            }
        }
        Ok(())
    }

    /// The recording thread stopped early: its error.
    fn writer_error(&mut self) -> SimError {
        match std::mem::replace(&mut self.writer, Writer::None) {
            Writer::Thread { to, handle, .. } => {
                drop(to);
                match handle.join() {
                    Ok(Err(e)) => e.into(),
                    Ok(Ok(_)) => SimError::Stopped("the recording thread stopped".into()),
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
            _ => SimError::Stopped("the recording thread stopped".into()),
        }
    }

    /// Writes the cause and the summary and closes the file; the summary gets its path.
    pub fn finish(self, mut summary: RunSummary) -> Result<RunSummary, SimError> {
        let mut rec = match self.writer {
            Writer::None => return Ok(summary),
            Writer::Inline(rec) => *rec,
            Writer::Thread { to, handle, .. } => {
                drop(to);
                match handle.join() {
                    Ok(r) => r?,
                    Err(panic) => std::panic::resume_unwind(panic),
                }
            }
        };
        if let Some(d) = &summary.cause {
            rec.cause(d.time, d.cause.name(), d.avoidable, &d.detail)?;
        }
        let path = rec.finish(crate::summary_metadata(&summary))?;
        summary.recording_bytes = std::fs::metadata(&path).ok().map(|m| m.len());
        summary.recording = Some(path);
        Ok(summary)
    }
}
