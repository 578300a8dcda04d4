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
//! Modules: `options` (the segmenter a run uses and the run's options), `summary` (what a run
//! leaves: [`RunSummary`] and its parts), `truth` (ground truth per frame: the path, the
//! prospect, each obstacle's sighting), [`cause`] (why a run collided or stopped for
//! nothing), `pictures` (the evidence pictures a run keeps for a report: [`Stages::run_pictured`]),
//! `blocks` (the loop's blocks), [`calib`] (calibration shots of the checkerboard through the
//! scene's rig); this file holds the loop itself, [`Stages`] and [`shoot`] (the sensor's frame
//! of the world over its readout, exposure and eye skew: the world at sub-frame instants).
//!
//! Must not: implement any stage itself.

mod blocks;
pub mod calib;
pub mod cause;
mod options;
mod pictures;
mod summary;
mod truth;

pub use blocks::{Perception, builtin_controller, client_info, policy};
pub use options::{Model, RunOptions, SegmenterChoice};
/// The graphics backend a run renders on: the renderer's choice, named here so that whoever
/// only runs the loop needs no renderer of its own.
pub use parallax_render::Backend;
pub use pictures::{PICTURE_WIDTH, Picture, Pictures, picture};
pub use summary::*;

use parallax_control::STOPPED_SPEED;
use parallax_record::{RecordError, Recorder};
use parallax_render::{DrawItem, RenderError, Renderer};
use parallax_scene::Scene;
use parallax_types::Collision;
use parallax_types::{BrakeControl, Segmenter};
use parallax_types::{Rig, RigModel, StereoFrame};
use parallax_world::World;
use std::time::Instant;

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
    /// An external detector or controller failed (exited, crashed, hung past its timeout,
    /// answered garbage or another protocol version): one line naming the frame; the
    /// recording, if any, holds the run up to there.
    #[error("{0}")]
    External(String),
    #[error("{0}")]
    Config(String),
    /// One of the loop's own threads stopped early (a failure while running, not bad input).
    #[error("{0}")]
    Stopped(String),
}

impl From<parallax_types::BlockError> for SimError {
    fn from(e: parallax_types::BlockError) -> Self {
        match e {
            parallax_types::BlockError::Segment(e) => SimError::Segment(e),
            parallax_types::BlockError::External(why) => SimError::External(why),
        }
    }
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

/// What stopping from `speed` (m/s) needs in `scene` for an obstacle that stands: its
/// latency and frame period, then braking at the deceleration braking really gives
/// ([`World::braking_deceleration`]) — the need the run's causes judge by and `parallax run`
/// prints ([`parallax_control::stopping_distance`], the one formula).
pub fn stopping_need(scene: &Scene, speed: f64) -> parallax_control::StoppingDistance {
    parallax_control::stopping_distance(
        speed,
        scene.controller.latency_s,
        scene.rig.frame_period_s(),
        World::braking_deceleration(scene),
    )
}

/// Everything to draw for the world as it stands: the ground and every obstacle.
pub fn draw_items(scene: &Scene, world: &World) -> Vec<DrawItem> {
    items_at(scene, &world.obstacles(), world.time())
}

/// The ground and the obstacles at `poses` at time `t` (an animated mesh in its pose then).
fn items_at(scene: &Scene, poses: &[parallax_types::ObstaclePose], t: f64) -> Vec<DrawItem> {
    let mut items = vec![DrawItem::ground(scene)];
    items.extend(poses.iter().map(|p| {
        let mut item = DrawItem::obstacle(scene, p.index, p.position, p.rotation);
        if let Some(m) = scene.obstacles[p.index].posed_mesh(p.schedule, t) {
            item.mesh = parallax_render::Mesh::Triangles(m);
        }
        item
    }));
    items
}

/// What the sensor of `scene` takes of `world` starting now, into `frame`: through the
/// physical rig, stamped with the calibrated one, over the sensor's readout, exposure and eye
/// skew (the world at each sub-frame instant: [`World::robot_at`], [`World::obstacles_at`]).
pub fn shoot(scene: &Scene, renderer: &mut Renderer, rigs: &RigModel, world: &World, frame: &mut StereoFrame) {
    renderer.render_over_time(
        rigs,
        &scene.light,
        &scene.sensor,
        |dt| {
            let robot = world.robot_at(dt);
            let items = items_at(scene, &world.obstacles_at(dt), world.time() + dt);
            parallax_render::exposure::View { position: robot.position, rotation: robot.rotation, items }
        },
        frame,
    );
    frame.time = world.time();
}

/// Renders `scene` as it stands at t = 0 (the robot at its start) into `frame`, as the loop's
/// camera does ([`shoot`]).
pub fn render_initial(scene: &Scene, renderer: &mut Renderer, frame: &mut StereoFrame) {
    shoot(scene, renderer, &RigModel::of(scene), &World::new(scene), frame);
}

/// The first frame of `scene` ([`render_initial`] on a renderer of its own): as the sensor
/// saw it, rectified as the detector sees it, and what the paper's detector makes of it with
/// the ground-truth segmenter — what `parallax snapshot` shows.
pub struct FirstFrame {
    /// The raw frame (distorted, unrectified on a real lens; the calibration on it).
    pub raw: StereoFrame,
    /// The frame the detector works on.
    pub rectified: StereoFrame,
    pub detections: parallax_types::Detections,
}

/// [`FirstFrame`] of `scene`.
pub fn first_frame(scene: &Scene, backend: Backend) -> Result<FirstFrame, SimError> {
    let rig = Rig::from_scene(scene);
    let mut renderer = Renderer::new(rig.intrinsics.width, rig.intrinsics.height, backend)?;
    let mut raw = StereoFrame::new(&rig);
    render_initial(scene, &mut renderer, &mut raw);
    let mut rectified = raw.clone();
    parallax_detect::rectify::Rectify::new(true).apply(&mut rectified);
    let seg = parallax_detect::GtSegmenter.segment(&rectified)?;
    let detections = parallax_detect::Detector::new(scene.detector.clone()).detect(&rectified, &seg);
    Ok(FirstFrame { raw, rectified, detections })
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

/// The costly parts of a run, built once and kept across runs by whoever runs many (a
/// suite's or a plan's worker): the renderer (device, pipeline, shaders) and the segmenters
/// (an ONNX Runtime session each). They hold no state from one run to the next.
#[derive(Default)]
pub struct Stages {
    renderer: Option<(Backend, u32, u32, Renderer)>,
    segmenters: Vec<(SegmenterChoice, Box<dyn Segmenter>)>,
}

impl Stages {
    /// A renderer for the scene's image size on the run's backend, and the run's segmenter
    /// (none when an external detector replaces the paper's): reused when they were built before.
    fn for_run(
        &mut self,
        scene: &Scene,
        opts: &RunOptions,
    ) -> Result<(&mut Renderer, Option<&mut dyn Segmenter>), SimError> {
        let (rig, backend) = (Rig::from_scene(scene), opts.backend);
        let (w, h) = (rig.intrinsics.width, rig.intrinsics.height);
        if !matches!(&self.renderer, Some((b, rw, rh, _)) if (*b, *rw, *rh) == (backend, w, h)) {
            self.renderer = None; // one device at a time
            self.renderer = Some((backend, w, h, Renderer::new(w, h, backend)?));
        }
        let renderer = &mut self.renderer.as_mut().expect("just built").3;
        if opts.clients_for(scene)?.detector.is_some() {
            return Ok((renderer, None));
        }
        let choice = &opts.segmenter_for(scene)?;
        let k = match self.segmenters.iter().position(|(c, _)| c == choice) {
            Some(k) => k,
            None => {
                self.segmenters.push((choice.clone(), choice.build()?));
                self.segmenters.len() - 1
            }
        };
        Ok((renderer, Some(self.segmenters[k].1.as_mut())))
    }

    /// Runs `scene` in closed loop until collision, standstill or `duration_s`, on these
    /// stages. `progress` gets the simulation time after every processed frame. A run an
    /// external process ended early (it failed) is a summary too, its `error` set: the
    /// outcome is `interrupted` there, and the recording holds the run up to there.
    pub fn run(&mut self, scene: &Scene, opts: &RunOptions, progress: impl FnMut(f64)) -> Result<RunSummary, SimError> {
        let t0 = Instant::now();
        let (renderer, segmenter) = self.for_run(scene, opts)?;
        let startup_s = t0.elapsed().as_secs_f64();
        let (summary, _) = closed_loop(scene, opts, renderer, segmenter, None, false, progress)?;
        Ok(RunSummary { startup_s, ..summary })
    }

    /// [`Stages::run`] with `controller` deciding every processed frame in place of the
    /// scene's (a program driving the loop frame by frame: the Python `parallax.Sim`).
    pub fn run_controlled(
        &mut self,
        scene: &Scene,
        opts: &RunOptions,
        controller: Box<dyn BrakeControl>,
        progress: impl FnMut(f64),
    ) -> Result<RunSummary, SimError> {
        let t0 = Instant::now();
        let (renderer, segmenter) = self.for_run(scene, opts)?;
        let startup_s = t0.elapsed().as_secs_f64();
        let (summary, _) = closed_loop(scene, opts, renderer, segmenter, Some(controller), false, progress)?;
        Ok(RunSummary { startup_s, ..summary })
    }

    /// [`Stages::run`], keeping every processed frame's [`Picture`] while it runs: gives back
    /// the first and the decisive one with the summary (what a report shows of the run).
    pub fn run_pictured(
        &mut self,
        scene: &Scene,
        opts: &RunOptions,
        progress: impl FnMut(f64),
    ) -> Result<(RunSummary, Pictures), SimError> {
        let t0 = Instant::now();
        let (renderer, segmenter) = self.for_run(scene, opts)?;
        let startup_s = t0.elapsed().as_secs_f64();
        let (summary, pictures) = closed_loop(scene, opts, renderer, segmenter, None, true, progress)?;
        Ok((RunSummary { startup_s, ..summary }, pictures))
    }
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
    segmenter: Option<&mut dyn Segmenter>,
    controller: Option<Box<dyn BrakeControl>>,
    keep_pictures: bool,
    mut progress: impl FnMut(f64),
) -> Result<(RunSummary, Pictures), SimError> {
    use blocks::{Camera, Detect, Evidence, Perception, Sink};
    let wall = Instant::now();
    let mut world = World::new(scene);
    let mut camera = Camera::new(scene, renderer);
    let adapter = camera.adapter().to_owned();
    let clients = opts.clients_for(scene)?;
    let info = blocks::client_info(scene, camera.rig());
    // The system under test: the paper's detector or an external one, the built-in policy or
    // an external controller (each started once per run, before anything is written).
    let mut perception: Box<dyn parallax_types::Perceiver + '_> = match (&clients.detector, segmenter) {
        (Some(spec), _) => Box::new(parallax_external::ExternalDetector::start(spec, &info)?),
        (None, Some(segmenter)) => Box::new(Perception::new(scene, segmenter)),
        (None, None) => unreachable!("Stages::for_run builds a segmenter unless the detector is external"),
    };
    let mut controller: Box<dyn BrakeControl> = match (controller, &clients.controller) {
        (Some(c), None) => c,
        (Some(_), Some(_)) => {
            return Err(SimError::Config("a run driven frame by frame takes no external controller".into()));
        }
        (None, Some(spec)) => Box::new(parallax_external::ExternalController::start(spec, &info)?),
        (None, None) => Box::new(blocks::builtin_controller(scene)),
    };
    let segmenter_name = perception.name().to_owned();
    let mut evidence = Evidence::new(scene, &world, opts.baseline_every);
    // The recording's scene names the segmenter (or external programs) the run used, whoever
    // chose them, so that a replay uses them too.
    let mut as_run = scene.clone();
    match &clients.detector {
        Some(spec) => as_run.detector.command = spec.command.clone(),
        None => as_run.detector.segmenter = opts.segmenter_for(scene)?.spec(),
    }
    if let Some(spec) = &clients.controller {
        as_run.controller.command = spec.command.clone();
    }
    let recorder = opts.record.as_deref().map(|p| Recorder::create(p, &as_run, camera.rig())).transpose()?;
    // Measured latency may be shorter than a frame: then nothing may overlap.
    let measured = scene.controller.latency == parallax_scene::LatencyMode::Measured;
    let pipelined = !opts.sequential && !measured && can_pipeline(scene);

    let steps_per_frame = scene.steps_per_frame() as u64;
    let total_steps = (scene.duration_s * scene.physics.rate_hz as f64).round() as u64;
    let stop_requested = || opts.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
    let dt = scene.physics.step_s() as f32;
    let mut album = pictures::Album::default();

    let summary = std::thread::scope(|threads| {
        let threads = pipelined.then_some(threads);
        let mut sink = Sink::new(recorder, threads, &segmenter_name, camera.rig());
        let mut detect = Detect::new(perception.as_mut(), threads);
        // A detected frame: the controller's decision, the evidence, the recording.
        let mut decide =
            |done: blocks::Done, sink: &mut Sink, controller: &mut dyn BrakeControl, evidence: &mut Evidence| {
                let (t, robot) = (done.captured.frame.time, &done.captured.robot);
                let pose = glam::Affine3A::from_rotation_translation(robot.rotation, robot.position);
                let decision = controller.decide(&parallax_types::ControlInput {
                    time: t,
                    speed: robot.speed,
                    pose,
                    detections: &done.perceived.detections,
                    frame: &done.captured.frame,
                    perception_s: done.perceived.segment_s + done.perceived.stereo_s,
                })?;
                evidence.frame(scene, &done, &decision, &*controller);
                if keep_pictures {
                    album.keep(picture(&done.captured.frame, &done.perceived.detections, decision.brake));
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
        // The frames, until the run ends or a block fails (an external process: then the
        // recording is finished up to there and says why).
        let mut frames = || -> Result<(), SimError> {
            while world.steps() < total_steps {
                if world.steps().is_multiple_of(steps_per_frame) {
                    if stop_requested() {
                        outcome =
                            Some(Outcome::Interrupted { time: world.time(), clearance: world.clearance().distance });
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
                        decide(done, &mut sink, controller.as_mut(), &mut evidence)?;
                    }
                    sink.flush_events()?;
                    if let Some(done) = this {
                        decide(done, &mut sink, controller.as_mut(), &mut evidence)?;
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
                    outcome =
                        Some(Outcome::Collided { time: c.time, impact_speed: c.impact_speed, obstacle: c.obstacle });
                    break;
                }
                let r = world.robot();
                if r.braking && r.speed.abs() < STOPPED_SPEED {
                    let stopped = Outcome::Stopped { time: world.time(), clearance: world.clearance().distance };
                    evidence.standing(world.time());
                    outcome = Some(
                        watch_standing(scene, &mut world, &mut evidence, &mut sink, total_steps).unwrap_or(stopped),
                    );
                    break;
                }
            }
            if let Some(done) = detect.finish()? {
                decide(done, &mut sink, controller.as_mut(), &mut evidence)?;
            }
            Ok(())
        };
        let failed = match frames() {
            Ok(()) => None,
            Err(SimError::External(why)) => {
                outcome
                    .get_or_insert(Outcome::Interrupted { time: world.time(), clearance: world.clearance().distance });
                Some(why)
            }
            Err(e) => return Err(e),
        };
        drop(detect);
        sink.flush_events()?;
        let outcome =
            outcome.unwrap_or(Outcome::TimedOut { time: world.time(), clearance: world.clearance().distance });
        let wall_time_s = wall.elapsed().as_secs_f64();
        let mut summary = evidence.summary(scene, &world, outcome, segmenter_name.clone(), adapter, wall_time_s);
        summary.controller = controller.name().to_owned();
        summary.error = failed;
        let mut summary = sink.finish(summary)?;
        if let (Some(why), Some(path)) = (summary.error.as_mut(), &summary.recording) {
            *why = format!("{why} ({} holds the run up to there)", path.display());
        }
        Ok(summary)
    })?;
    let pictures = album.pictures(summary.cause.as_ref().map(|c| c.time), scene.rig.frame_period_s());
    Ok((summary, pictures))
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::truth::{in_path, prospect};
    use parallax_scene::route::Route;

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
