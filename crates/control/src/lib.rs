//! # parallax-control — the controller: detections in, brake commands out
//!
//! Owns the braking policy and the response latency. Both policies brake while an object the
//! detector reported lies in the robot's path — its keypoints overlap a corridor of the
//! robot's width plus a margin on each side, along the robot's route (its own plan, with its
//! localisation: [`Controller::observe_at`]) — and is near enough:
//!
//! * [`Policy::Threshold`] (the paper's): the detector flagged it, i.e. its depth is within
//!   the fixed threshold (2.5 m);
//! * [`Policy::StoppingDistance`]: its depth is within what stopping from the current speed
//!   needs with the object's own closing speed u, `(v + u)·(latency + frame period) +
//!   v²/(2·a_max) + u·v/a_max + margin` ([`stopping_distance`]): u from the tracker's range
//!   rate (`tracking = true`), else from the object's depths over the last frames
//!   ([`ClosingEstimator`]); an object going away counts as standing.
//!
//! An object of unknown depth (the detector's `unmeasured`) is braked for when its keypoint
//! rays, taken at the farthest distance that matters (the policy's reach, or the
//! threshold), lie in the corridor: nearer, they lie nearer the axis.
//!
//! A decision on a frame captured at `t` reaches the brakes at `t + latency` (paper: 250 ms).
//!
//! Input: [`Detections`] with their capture time. Output: [`BrakeCommand`] per physics step
//! and the [`Decision`] log.
//!
//! Must not: look at ground truth, render or simulate. It sees only what the detector says.
//!
//! Known and kept honest: at 10 m/s a 2.5 m threshold with 250 ms latency cannot stop the
//! robot — the latency alone eats the whole 2.5 m and braking needs `v²/(2μg)` more.

use glam::{Affine3A, Vec3};
use parallax_scene::route::Route;
pub use parallax_types::Judgement;
use parallax_types::{BlockError, BrakeCommand, BrakeControl, ControlInput, Decision, Detections, ObjectDetection};
use std::collections::VecDeque;

/// When an in-path object is near enough to brake for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Policy {
    /// The detector's verdict (depth within its fixed threshold, `threshold_m`).
    Threshold { threshold_m: f32 },
    /// Depth within `v·(latency + frame_period) + v²/(2·decel) + margin` at the current speed v.
    StoppingDistance {
        /// Braking deceleration the robot can count on (m/s²).
        decel: f32,
        /// Time between frames (s): an obstacle may appear just after a frame.
        frame_period: f32,
        /// Extra distance kept (m).
        margin: f32,
    },
}

/// The distance a robot at `speed` (m/s) needs to stop for an obstacle that appears just
/// after a frame and stands still: it travels `v·(latency + frame period)` before the brakes
/// engage, then `v²/(2·decel)` braking. [`stopping_distance_closing`] with no closing speed.
pub fn stopping_distance(speed: f64, latency_s: f64, frame_period_s: f64, decel: f64) -> StoppingDistance {
    stopping_distance_closing(speed, 0.0, latency_s, frame_period_s, decel)
}

/// The gap a robot at `speed` (m/s) needs to stop short of an obstacle that comes toward it at
/// `closing` m/s (its own speed along the robot's heading; ≤ 0 counts as standing): the robot
/// travels `v·(latency + frame period)` before the brakes engage and `v²/(2·decel)` braking,
/// and the obstacle `u·(latency + frame period + v/decel)` meanwhile. The one
/// stopping-distance formula of Parallax: the policy's reach, `parallax run`'s printout, the
/// failure causes and the evaluation's verdict all use it.
pub fn stopping_distance_closing(
    speed: f64,
    closing: f64,
    latency_s: f64,
    frame_period_s: f64,
    decel: f64,
) -> StoppingDistance {
    let (v, u) = (speed.max(0.0), closing.max(0.0));
    let response = latency_s + frame_period_s;
    StoppingDistance {
        response_m: v * response,
        braking_m: v * v / (2.0 * decel),
        closing_m: u * (response + v / decel),
    }
}

/// [`stopping_distance_closing`], in its three parts (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoppingDistance {
    /// Driven at speed before the brakes engage: latency and up to one frame period.
    pub response_m: f64,
    /// Driven while braking.
    pub braking_m: f64,
    /// Closed by the obstacle itself meanwhile (0 for a standing one).
    pub closing_m: f64,
}

impl StoppingDistance {
    pub fn total(&self) -> f64 {
        self.response_m + self.braking_m + self.closing_m
    }
}

impl Policy {
    /// The distance within which an in-path object closing at `closing` m/s triggers braking
    /// at `speed` (m): the stopping distance and margin, or the threshold — the detector's
    /// own, whose verdict the threshold policy brakes by.
    pub fn reach(&self, speed: f32, closing: f32, latency_s: f64) -> f32 {
        match *self {
            Policy::Threshold { threshold_m } => threshold_m,
            Policy::StoppingDistance { decel, frame_period, margin } => {
                let d = stopping_distance_closing(
                    speed as f64,
                    closing as f64,
                    latency_s,
                    frame_period as f64,
                    decel as f64,
                );
                d.total() as f32 + margin
            }
        }
    }
}

/// Controller settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub policy: Policy,
    /// Capture-to-brake latency (s).
    pub latency_s: f64,
    /// Keep braking until the path has been clear this long (s) after the last frame that
    /// braked; 0 releases on the first clear frame.
    pub hold_s: f64,
    /// Half-width of the path corridor (m): robot half-width + margin.
    pub corridor_half_width: f32,
    /// The route the corridor follows (the robot's own plan).
    pub route: Route,
    /// robot ← left optical frame (where the detector's camera points live).
    pub left_camera: Affine3A,
}

/// Odometry speed below which the robot counts as stopped (m/s): a hold ends there.
pub const STOPPED_SPEED: f32 = 0.01;

/// A braking policy with a response latency.
pub struct Controller {
    config: ControllerConfig,
    /// While braking under the stopping-distance policy: the reach when braking began. The
    /// reach shrinks as the robot slows; holding it keeps the brakes on for the object that
    /// triggered them instead of releasing (and cruising on) half-way.
    latched: Option<f32>,
    /// Capture time of the last frame with an in-path obstacle to brake for.
    last_seen: Option<f64>,
    closing: ClosingEstimator,
    /// What it made of each object on the last frame.
    judged: Vec<Judgement>,
    brakes: Latency,
    /// Charge each decision the perception time measured on its frame instead of the fixed
    /// latency ([`Controller::measured_latency`]).
    measured: bool,
}

/// The response latency: decisions wait here until they reach the brakes. One queue, whoever
/// decides (the built-in policies, an external controller).
#[derive(Debug, Clone, Default)]
pub struct Latency {
    pending: VecDeque<Decision>,
    active: BrakeCommand,
}

impl Latency {
    /// A decision, to reach the brakes at its `effective` time.
    pub fn push(&mut self, d: Decision) {
        self.pending.push_back(d);
    }

    /// The brake command in force at simulation time `time`.
    pub fn command(&mut self, time: f64) -> BrakeCommand {
        while let Some(d) = self.pending.front() {
            if d.effective > time + 1e-9 {
                break;
            }
            self.active = BrakeCommand { brake: d.brake };
            self.pending.pop_front();
        }
        self.active
    }
}

/// One detected object as the controller judges it.
struct Judged<'a> {
    object: &'a ObjectDetection,
    /// Lateral extent in the robot frame (m), None without a 3-D point.
    lateral: Option<(f32, f32)>,
    closing: f32,
    reach: f32,
}

impl Controller {
    pub fn new(config: ControllerConfig) -> Controller {
        Controller {
            config,
            latched: None,
            last_seen: None,
            closing: ClosingEstimator::default(),
            judged: vec![],
            brakes: Latency::default(),
            measured: false,
        }
    }

    /// The controller charging each decision the perception time measured on its frame
    /// (`[controller] latency = "measured"`: a slow detector brakes late) instead of the fixed
    /// latency, which the stopping-distance policy still assumes.
    pub fn measured_latency(self) -> Controller {
        Controller { measured: true, ..self }
    }

    /// Decides on the detections of a frame captured at `time` while the robot drives at
    /// `speed` (its own odometry, m/s), standing at the route's start facing along it.
    pub fn observe(&mut self, time: f64, speed: f32, detections: &Detections) -> Decision {
        let [x, y] = self.config.route.points()[0];
        let [hx, hy] = self.config.route.start_heading();
        let pose = Affine3A::from_rotation_translation(
            glam::Quat::from_rotation_z(hy.atan2(hx) as f32),
            Vec3::new(x as f32, y as f32, 0.0),
        );
        self.observe_at(time, speed, pose, detections)
    }

    /// [`Controller::observe`] with the robot at `pose` (world ← robot, its localisation):
    /// the corridor is the route's, in the world.
    pub fn observe_at(&mut self, time: f64, speed: f32, pose: Affine3A, detections: &Detections) -> Decision {
        self.observe_with(time, speed, pose, detections, self.config.latency_s)
    }

    /// [`Controller::observe_at`], the decision reaching the brakes `latency_s` after capture.
    fn observe_with(
        &mut self,
        time: f64,
        speed: f32,
        pose: Affine3A,
        detections: &Detections,
        latency_s: f64,
    ) -> Decision {
        let hw = self.config.corridor_half_width;
        let to_world = pose * self.config.left_camera;
        // An object of unknown depth is in the path when it would be at the farthest distance
        // that matters (the reach for a standing object, or the threshold): nearer, its rays
        // are nearer the axis.
        let horizon = self.reach(speed, 0.0);
        // Only the stopping-distance policy reads a closing speed; under the threshold the
        // per-frame estimate is not kept.
        let estimates = matches!(self.config.policy, Policy::StoppingDistance { .. });
        if estimates {
            self.closing.advance(time, speed);
        }
        let judged: Vec<Judged> = detections
            .objects
            .iter()
            .map(|o| {
                let lateral = self.lateral(to_world, o, horizon);
                let closing = match (o.closing_speed, Extent::of(o, lateral)) {
                    (Some(u), _) => u,
                    (None, Some(now)) if estimates => self.closing.estimate(time, now),
                    _ => 0.0,
                };
                Judged { object: o, lateral, closing, reach: self.reach(speed, closing) }
            })
            .collect();
        if estimates {
            self.closing.remember(time, judged.iter().filter_map(|j| Extent::of(j.object, j.lateral)).collect());
        }
        // What a decision says it was judged against: the stopping-distance policy's reach; the
        // threshold policy brakes by the detector's verdict.
        let stated = |reach: f32| matches!(self.config.policy, Policy::StoppingDistance { .. }).then_some(reach);
        self.judged = judged
            .iter()
            .map(|j| Judgement { label: j.object.label, closing: j.closing, reach: stated(j.reach) })
            .collect();
        let nearest = judged
            .iter()
            .filter(|j| match self.config.policy {
                Policy::Threshold { .. } => j.object.obstacle,
                Policy::StoppingDistance { .. } => j.object.unmeasured || j.object.depth.is_some_and(|d| d <= j.reach),
            })
            .filter(|j| j.lateral.is_some_and(|(lo, hi)| lo <= hw && hi >= -hw))
            .min_by(|a, b| a.object.depth.unwrap_or(f32::INFINITY).total_cmp(&b.object.depth.unwrap_or(f32::INFINITY)));
        if nearest.is_some() {
            self.last_seen = Some(time);
        }
        // Hold: the path cleared less than hold_s ago and the robot has not stopped yet
        // (stopped: slower than STOPPED_SPEED, as the loop counts it).
        let held = nearest.is_none()
            && speed >= STOPPED_SPEED
            && self.last_seen.is_some_and(|t| time - t < self.config.hold_s - 1e-9);
        if nearest.is_none() && !held {
            self.last_seen = None;
        }
        // The latch: braking keeps at least the reach it began with (`reach` takes the max),
        // and a hold keeps the latched reach.
        self.latched = match (nearest, held) {
            (Some(j), _) => Some(j.reach),
            (None, true) => self.latched,
            (None, false) => None,
        };
        let d = Decision {
            time,
            effective: time + latency_s,
            brake: nearest.is_some() || held,
            held,
            cause: nearest.map(|j| j.object.label),
            cause_depth: nearest.and_then(|j| j.object.depth),
            reach: nearest.and_then(|j| stated(j.reach)),
            closing_speed: nearest.map(|j| j.closing.max(0.0)),
        };
        self.brakes.push(d);
        d
    }

    /// An object's extent beside the route (m, left positive; for the straight route from
    /// the robot, its y) from its keypoints' points (`to_world`: world ← left optical frame);
    /// an object of unknown depth at `horizon`. None without a point.
    fn lateral(&self, to_world: Affine3A, o: &ObjectDetection, horizon: f32) -> Option<(f32, f32)> {
        let points = o.keypoints.iter().filter_map(|k| match (k.camera, o.unmeasured) {
            (_, true) => Some(k.ray.map(|r| r * horizon)),
            (camera, false) => camera,
        });
        points
            .map(|p| {
                let w = to_world.transform_point3(Vec3::from(p));
                self.config.route.project([w.x as f64, w.y as f64]).1 as f32
            })
            .fold(None, |acc: Option<(f32, f32)>, y| Some(acc.map_or((y, y), |(lo, hi)| (lo.min(y), hi.max(y)))))
    }

    /// The depth of the nearest detected object whose points lie in the path corridor, with
    /// the robot at `pose` (the corridor test the policies brake by; objects of unknown
    /// depth left out): what a policy of one's own (a Gymnasium agent's) can brake on.
    pub fn nearest_in_path(&self, pose: Affine3A, detections: &Detections) -> Option<f32> {
        let hw = self.config.corridor_half_width;
        let to_world = pose * self.config.left_camera;
        detections
            .objects
            .iter()
            .filter(|o| !o.unmeasured)
            .filter(|o| self.lateral(to_world, o, 0.0).is_some_and(|(lo, hi)| lo <= hw && hi >= -hw))
            .filter_map(|o| o.depth)
            .min_by(f32::total_cmp)
    }

    /// What the last [`Controller::observe`] made of each object, in detection order.
    pub fn judged(&self) -> &[Judgement] {
        &self.judged
    }

    /// How far out the policy brakes at `speed` right now for an object closing at `closing`
    /// m/s (m; the threshold policy: the detector's threshold), the latch included.
    pub fn reach(&self, speed: f32, closing: f32) -> f32 {
        self.config.policy.reach(speed, closing, self.config.latency_s).max(self.latched.unwrap_or(0.0))
    }

    /// The brake command in force at simulation time `time`.
    pub fn command(&mut self, time: f64) -> BrakeCommand {
        self.brakes.command(time)
    }
}

/// The built-in policies as the loop's controller block.
impl BrakeControl for Controller {
    fn name(&self) -> &str {
        match self.config.policy {
            Policy::Threshold { .. } => "threshold",
            Policy::StoppingDistance { .. } => "stopping-distance",
        }
    }

    fn decide(&mut self, input: &ControlInput) -> Result<Decision, BlockError> {
        let latency = if self.measured { input.perception_s } else { self.config.latency_s };
        Ok(self.observe_with(input.time, input.speed, input.pose, input.detections, latency))
    }

    fn command(&mut self, time: f64) -> BrakeCommand {
        Controller::command(self, time)
    }

    fn judged(&self) -> &[Judgement] {
        Controller::judged(self)
    }

    fn reach(&self, speed: f32, closing: f32) -> Option<f32> {
        Some(Controller::reach(self, speed, closing))
    }
}

/// Closing speeds from per-frame depths, for detections that carry none (tracking off): an
/// object is followed back through the frames of the last [`ClosingEstimator::WINDOW_S`] by
/// its lateral extent beside the route and a range that a closing speed of at most
/// [`ClosingEstimator::MAX_CLOSING`] explains (within three standard deviations of the
/// depths), and its closing speed is the weighted least-squares slope of its range corrected
/// for the robot's own travel (odometry), each depth weighted by its resolution
/// `σ_Z = Z·σ_d/d` ([`DISPARITY_SD_PX`]). A slope within twice its standard error of 0 is
/// not resolved and counts as 0, as do fewer than three frames: the prior of a static world.
/// (Far away a depth moves in whole-pixel steps of disparity: at 30 m, 2 px, a frame-to-frame
/// difference says nothing about speed.)
#[derive(Debug, Clone, Default)]
pub struct ClosingEstimator {
    frames: VecDeque<PastFrame>,
    /// Distance the robot has driven (m), integrated from its odometry speed.
    odometer: f64,
    last: Option<(f64, f32)>,
}

/// The standard deviation of a matched disparity (px) the per-frame closing speed assumes:
/// a whole pixel, as measured — a box 31 m ahead (2.15 px) read at 3 px and at 1.84 px on
/// successive frames, the block matcher's whole-pixel steps with their sub-pixel fit.
pub const DISPARITY_SD_PX: f32 = 1.0;

#[derive(Debug, Clone)]
struct PastFrame {
    time: f64,
    odometer: f64,
    objects: Vec<Extent>,
}

/// Where an object was seen: its lateral extent beside the route (left positive), depth and
/// the depth's standard deviation (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    pub lo: f32,
    pub hi: f32,
    pub depth: f32,
    pub sigma: f32,
}

impl Extent {
    /// A measured object's extent (`lateral`: beside the route), its depth's resolution
    /// from its keypoints' disparities; None for an unmeasured object or one without a
    /// valid disparity.
    fn of(o: &ObjectDetection, lateral: Option<(f32, f32)>) -> Option<Extent> {
        let ((lo, hi), depth) = (lateral?, o.depth?);
        let relative: Vec<f32> = o
            .keypoints
            .iter()
            .filter_map(|k| k.disparity.ok().filter(|&d| d > 0.0 && k.depth.is_some()))
            .map(|d| DISPARITY_SD_PX / d)
            .collect();
        (!o.unmeasured && !relative.is_empty()).then(|| Extent {
            lo,
            hi,
            depth,
            sigma: depth * relative.iter().sum::<f32>() / relative.len() as f32,
        })
    }
}

impl ClosingEstimator {
    /// How far back an object is followed (s).
    pub const WINDOW_S: f64 = 0.5;
    /// The fastest closing speed an association may imply (m/s).
    pub const MAX_CLOSING: f32 = 20.0;
    /// Lateral slack of an association (m).
    const LATERAL_SLACK: f32 = 0.3;

    /// The robot is at `time`, driving at `speed`: the odometer moves on and frames older
    /// than the window are forgotten.
    pub fn advance(&mut self, time: f64, speed: f32) {
        if let Some((t0, v0)) = self.last {
            self.odometer += 0.5 * (v0 + speed) as f64 * (time - t0);
        }
        self.last = Some((time, speed));
        while self.frames.front().is_some_and(|f| time - f.time > Self::WINDOW_S + 1e-9) {
            self.frames.pop_front();
        }
    }

    /// The closing speed of an object seen as `now` on the frame at `time` (m/s; negative
    /// going away; 0 when the depths do not resolve it).
    pub fn estimate(&self, time: f64, now: Extent) -> f32 {
        // (time, range from where the robot is now, its standard deviation)
        let mut points = vec![(time, now.depth as f64, now.sigma as f64)];
        let (mut t, mut range, mut sigma) = points[0];
        for f in self.frames.iter().rev() {
            let driven = self.odometer - f.odometer;
            let best = f
                .objects
                .iter()
                .filter(|o| o.lo <= now.hi + Self::LATERAL_SLACK && o.hi >= now.lo - Self::LATERAL_SLACK)
                .map(|o| (o.depth as f64 - driven, o.sigma as f64))
                .filter(|&(r, s)| (r - range).abs() <= Self::MAX_CLOSING as f64 * (t - f.time) + 3.0 * sigma.hypot(s))
                .min_by(|a, b| (a.0 - range).abs().total_cmp(&(b.0 - range).abs()));
            if let Some((r, s)) = best {
                points.push((f.time, r, s));
                (t, range, sigma) = (f.time, r, s);
            }
        }
        if points.len() < 3 {
            return 0.0;
        }
        let w = |p: &(f64, f64, f64)| 1.0 / (p.2 * p.2).max(1e-12);
        let sw: f64 = points.iter().map(w).sum();
        let mt = points.iter().map(|p| w(p) * p.0).sum::<f64>() / sw;
        let mr = points.iter().map(|p| w(p) * p.1).sum::<f64>() / sw;
        let sxx: f64 = points.iter().map(|p| w(p) * (p.0 - mt).powi(2)).sum();
        if sxx <= 0.0 {
            return 0.0;
        }
        let slope = points.iter().map(|p| w(p) * (p.0 - mt) * (p.1 - mr)).sum::<f64>() / sxx;
        let standard_error = 1.0 / sxx.sqrt();
        if slope.abs() <= 2.0 * standard_error {
            return 0.0;
        }
        (-slope as f32).clamp(-Self::MAX_CLOSING, Self::MAX_CLOSING)
    }

    /// The objects seen on the frame at `time`.
    pub fn remember(&mut self, time: f64, objects: Vec<Extent>) {
        self.frames.push_back(PastFrame { time, odometer: self.odometer, objects });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_types::{KINDS, Keypoint, MatchFailure, ObjectDetection};

    /// Left optical frame of a rig at the robot's front centre, looking forward.
    fn forward_camera() -> Affine3A {
        Affine3A::from_mat3(glam::Mat3::from_cols(Vec3::NEG_Y, Vec3::NEG_Z, Vec3::X))
    }

    /// f·B of the rig the test objects are seen with (px·m): a fine one, 1 px of disparity
    /// 0.4 m at 20 m.
    const FOCAL_BASELINE: f32 = 1000.0;

    fn object(lateral_x: [f32; 2], depth: f32, threshold: f32) -> ObjectDetection {
        let kp = |i: usize, x: f32| Keypoint {
            kind: KINDS[i],
            x: 0.0,
            y: 0.0,
            disparity: Ok(FOCAL_BASELINE / depth),
            depth: Some(depth),
            nearer_than: None,
            ray: [x / depth, 0.0, 1.0],
            camera: Some([x, 0.0, depth]),
        };
        let none =
            |i: usize| Keypoint { depth: None, camera: None, disparity: Err(MatchFailure::LowTexture), ..kp(i, 0.0) };
        ObjectDetection {
            label: 3,
            class: 3,
            area: 100,
            keypoints: [
                kp(0, (lateral_x[0] + lateral_x[1]) / 2.0),
                kp(1, lateral_x[0]),
                kp(2, lateral_x[1]),
                none(3),
                none(4),
            ],
            depth: Some(depth),
            unmeasured: false,
            obstacle: depth <= threshold,
            closing_speed: None,
            keypoints_placed: false,
        }
    }

    fn controller() -> Controller {
        Controller::new(ControllerConfig {
            policy: Policy::Threshold { threshold_m: 2.5 },
            latency_s: 0.25,
            hold_s: 0.0,
            corridor_half_width: 0.35,
            route: Route::new([0.0, 0.0], &[]),
            left_camera: forward_camera(),
        })
    }

    fn dets(objects: Vec<ObjectDetection>) -> Detections {
        Detections { objects, mask: Default::default() }
    }

    #[test]
    fn brakes_for_obstacle_ahead_only_after_latency() {
        let mut c = controller();
        let d = c.observe(1.0, 2.0, &dets(vec![object([-0.2, 0.2], 2.0, 2.5)]));
        assert!(d.brake && d.cause == Some(3));
        assert!(!c.command(1.0).brake);
        assert!(!c.command(1.245).brake);
        assert!(c.command(1.25).brake);
    }

    #[test]
    fn ignores_objects_beside_the_path_and_far_ones() {
        let mut c = controller();
        // Camera x = +0.5..+0.9 m is robot y = −0.5..−0.9: outside the 0.35 m corridor.
        assert!(!c.observe(0.0, 2.0, &dets(vec![object([0.5, 0.9], 1.0, 2.5)])).brake);
        // Straddling the corridor edge counts.
        assert!(c.observe(0.0, 2.0, &dets(vec![object([0.3, 0.9], 1.0, 2.5)])).brake);
        // In the path but beyond the threshold.
        assert!(!c.observe(0.0, 2.0, &dets(vec![object([-0.1, 0.1], 3.0, 2.5)])).brake);
    }

    /// An object of unknown depth (`unmeasured = "obstacle"`) whose keypoint rays run at
    /// `per_metre` m lateral per metre of depth (camera x).
    fn unmeasured(per_metre: [f32; 2]) -> ObjectDetection {
        let mut o = object(per_metre, 1.0, 2.5);
        let mid = (per_metre[0] + per_metre[1]) / 2.0;
        for (k, x) in o.keypoints.iter_mut().zip([mid, per_metre[0], per_metre[1], mid, mid]) {
            (k.depth, k.camera, k.disparity, k.ray) = (None, None, Err(MatchFailure::LowTexture), [x, 0.0, 1.0]);
        }
        (o.depth, o.unmeasured, o.obstacle) = (None, true, true);
        o
    }

    #[test]
    fn an_unmeasured_object_brakes_when_it_is_in_the_path_at_the_reach() {
        // Threshold policy: in the corridor (0.35 m) if it were at the 2.5 m threshold.
        let mut c = controller();
        let d = c.observe(0.0, 2.0, &dets(vec![unmeasured([-0.1, 0.1])]));
        assert!(d.brake && d.cause == Some(3) && d.cause_depth.is_none(), "{d:?}");
        // Rays 0.2..0.4 m per metre: 0.5..1.0 m beside the path at 2.5 m.
        assert!(!c.observe(0.1, 2.0, &dets(vec![unmeasured([0.2, 0.4])])).brake);
        // Stopping-distance policy at 10 m/s: a reach of ~10 m, so rays 0.05 m/m (0.5 m at
        // the reach) are beside the path, 0.02 m/m (0.2 m) in it.
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        assert!(c.reach(10.0, 0.0) > 9.0);
        assert!(!c.observe(0.0, 10.0, &dets(vec![unmeasured([0.05, 0.08])])).brake);
        assert!(c.observe(0.05, 10.0, &dets(vec![unmeasured([0.02, 0.08])])).brake);
        // A measured in-path obstacle is the cause when both are there.
        let d = c.observe(0.1, 10.0, &dets(vec![unmeasured([-0.01, 0.01]), object([-0.2, 0.2], 6.0, 2.5)]));
        assert_eq!(d.cause_depth, Some(6.0));
    }

    #[test]
    fn releases_when_path_clears() {
        let mut c = controller();
        c.observe(0.0, 2.0, &dets(vec![object([-0.2, 0.2], 2.0, 2.5)]));
        c.observe(0.05, 2.0, &dets(vec![]));
        assert!(c.command(0.25).brake);
        assert!(!c.command(0.30).brake);
    }

    #[test]
    fn hold_keeps_braking_through_a_blink_until_the_path_stays_clear() {
        let mut c = Controller::new(ControllerConfig { hold_s: 0.5, ..controller().config });
        let ahead = || dets(vec![object([-0.2, 0.2], 2.0, 2.5)]);
        assert!(c.observe(0.0, 2.0, &ahead()).brake);
        // One frame (and more) without the obstacle: still braking, marked as held...
        let d = c.observe(0.05, 2.0, &dets(vec![]));
        assert!(d.brake && d.held && d.cause.is_none(), "{d:?}");
        assert!(c.observe(0.45, 2.0, &dets(vec![])).brake);
        // ...until the path has been clear for hold_s after the last braking frame.
        assert!(!c.observe(0.5, 2.0, &dets(vec![])).brake);
        assert!(c.command(0.70).brake && !c.command(0.75).brake, "the release too goes through the latency");
        // A fresh sighting restarts the hold from its own frame.
        assert!(c.observe(1.0, 2.0, &ahead()).brake);
        assert!(c.observe(1.3, 2.0, &dets(vec![])).held);
        assert!(c.observe(1.4, 2.0, &ahead()).brake);
        assert!(c.observe(1.85, 2.0, &dets(vec![])).held, "0.45 s after the last sighting at 1.4 s");
        // At the stopped speed itself the robot still moves; below it, a hold ends at once.
        assert!(c.observe(1.86, STOPPED_SPEED, &dets(vec![])).held);
        assert!(!c.observe(1.87, STOPPED_SPEED * 0.99, &dets(vec![])).brake);
    }

    #[test]
    fn an_object_at_the_reach_itself_brakes_and_one_beyond_it_does_not() {
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        let reach = policy.reach(10.0, 0.0, 0.25);
        let at = |depth: f32| {
            let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
            c.observe(0.0, 10.0, &dets(vec![object([-0.2, 0.2], depth, 2.5)])).brake
        };
        assert!(at(reach), "at the reach, {reach} m");
        assert!(!at(reach + 0.01), "1 cm beyond it");
    }

    #[test]
    fn stopping_distance_policy_reaches_as_far_as_stopping_needs() {
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        // 10 m/s, 250 ms: 3.0 m of latency and frame period + 6.37 m braking + 0.5 m.
        let reach = policy.reach(10.0, 0.0, 0.25);
        assert!((reach - 9.871).abs() < 1e-3, "{reach}");
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        // A box 8 m ahead, beyond the paper's 2.5 m: the threshold policy ignores it, this one brakes.
        assert!(c.observe(0.0, 10.0, &dets(vec![object([-0.2, 0.2], 8.0, 2.5)])).brake);
        // Slowing down does not release the brakes while the box stays in the path...
        assert!(c.observe(0.5, 4.0, &dets(vec![object([-0.2, 0.2], 6.0, 2.5)])).brake);
        // ...but a clear path does, and at walking pace the box 8 m away is far enough.
        assert!(!c.observe(1.0, 1.0, &dets(vec![])).brake);
        assert!(!c.observe(1.05, 1.0, &dets(vec![object([-0.2, 0.2], 8.0, 2.5)])).brake);
    }
    #[test]
    fn the_stopping_distance_counts_what_the_obstacle_closes_meanwhile() {
        // 10 m/s, 250 ms + 50 ms, 7.848 m/s²: 3.0 + 6.37 m; a cart coming at 6 m/s closes
        // 6·(0.3 + 10/7.848) = 9.45 m more.
        let still = stopping_distance(10.0, 0.25, 0.05, 7.848);
        let coming = stopping_distance_closing(10.0, 6.0, 0.25, 0.05, 7.848);
        assert_eq!((still.closing_m, still.total()), (0.0, still.response_m + still.braking_m));
        assert!((coming.closing_m - 6.0 * (0.3 + 10.0 / 7.848)).abs() < 1e-9, "{coming:?}");
        assert_eq!((coming.response_m, coming.braking_m), (still.response_m, still.braking_m));
        // Going away counts as standing; a standing robot still needs what the obstacle closes.
        assert_eq!(stopping_distance_closing(10.0, -3.0, 0.25, 0.05, 7.848), still);
        let standing = stopping_distance_closing(0.0, 2.0, 0.25, 0.05, 7.848);
        assert!((standing.total() - 0.6).abs() < 1e-9, "{standing:?}");
    }

    #[test]
    fn a_tracked_closing_speed_widens_the_reach_for_that_object_only() {
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        let coming = |depth: f32, u: f32| ObjectDetection { closing_speed: Some(u), ..object([-0.2, 0.2], depth, 2.5) };
        // 15 m ahead: beyond the 9.87 m a standing box needs, within the 19.3 m a cart coming
        // at 6 m/s needs.
        assert!(!c.observe(0.0, 10.0, &dets(vec![coming(15.0, 0.0)])).brake);
        let d = c.observe(0.05, 10.0, &dets(vec![coming(15.0, 6.0)]));
        assert!(d.brake && d.closing_speed == Some(6.0), "{d:?}");
        assert!((d.reach.unwrap() - (9.871 + 9.452)).abs() < 1e-2, "{d:?}");
        // Going away: the standing reach.
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        let d = c.observe(0.0, 10.0, &dets(vec![coming(9.5, -4.0)]));
        assert!(d.brake && (d.reach.unwrap() - 9.871).abs() < 1e-3 && d.closing_speed == Some(0.0), "{d:?}");
        assert!(!c.observe(0.05, 10.0, &dets(vec![])).brake);
        assert!(!c.observe(0.1, 10.0, &dets(vec![coming(10.5, -4.0)])).brake);
    }

    #[test]
    fn without_tracking_the_closing_speed_comes_from_the_last_frames_depths() {
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        // The robot at 10 m/s, a cart at 6 m/s from 30 m: the gap closes 0.8 m a frame.
        let mut first = None;
        for i in 0..20 {
            let depth = 30.0 - 0.8 * i as f32;
            let d = c.observe(0.05 * i as f64, 10.0, &dets(vec![object([-0.2, 0.2], depth, 2.5)]));
            if d.brake {
                assert!((d.closing_speed.unwrap() - 6.0).abs() < 0.05, "frame {i}: {d:?}");
            }
            if d.brake && first.is_none() {
                first = Some(depth);
            }
        }
        // Braked once within the 19.3 m it needs (a frame's 0.8 m of slack), not at 9.87 m.
        let first = first.expect("brakes");
        assert!(first > 18.5 && first <= 19.4, "first braked at {first} m");
        // Through the shipped rig (f·B = 66.5 px·m) the depths at 20–30 m move in steps a
        // 6 m/s closing speed is lost in: not resolved, 0, and the standing box's reach.
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        for i in 0..12 {
            let depth = 30.0 - 0.8 * i as f32;
            let mut cart = object([-0.2, 0.2], depth, 2.5);
            let d = 66.5 / depth;
            for k in cart.keypoints.iter_mut().filter(|k| k.depth.is_some()) {
                k.disparity = Ok(d);
            }
            let d = c.observe(0.05 * i as f64, 10.0, &dets(vec![cart]));
            assert!(!d.brake, "frame {i}: {d:?}");
        }
        // A standing box beside it, seen as well, stays standing; the cart at 20 m (0.4 m of
        // depth resolution) is resolved from its fifth frame on (2σ of the slope: 5.1 m/s),
        // not before (four frames: 7.2 m/s).
        let mut c = Controller::new(ControllerConfig { policy, ..controller().config });
        for i in 0..8 {
            let depth = 12.0 - 0.5 * i as f32;
            let box_beside = object([1.0, 1.4], depth + 1.0, 2.5);
            let cart = object([-0.2, 0.2], 20.0 - 0.8 * i as f32, 2.5);
            let d = c.observe(0.05 * i as f64, 10.0, &dets(vec![box_beside, cart]));
            assert_eq!(d.brake, i >= 4, "frame {i}: {d:?}");
        }
    }

    #[test]
    fn per_frame_closing_ignores_a_reading_no_closing_speed_explains() {
        let mut e = ClosingEstimator::default();
        let at = |depth: f32| Extent { lo: -0.2, hi: 0.2, depth, sigma: 0.1 };
        // A standing box from 12 m, the robot at 10 m/s; frame 2 reads 44.8 m.
        for i in 0..6 {
            let t = 0.05 * i as f64;
            e.advance(t, 10.0);
            let depth = if i == 2 { 44.8 } else { 12.0 - 0.5 * i as f32 };
            let u = e.estimate(t, at(depth));
            if i >= 3 {
                assert!(u.abs() < 1e-3, "frame {i}: {u}");
            }
            e.remember(t, vec![at(depth)]);
        }
        // Laterally elsewhere: no association, no estimate.
        assert_eq!(e.estimate(0.3, Extent { lo: 2.0, hi: 2.4, depth: 9.0, sigma: 0.1 }), 0.0);
    }
    proptest::proptest! {
        #[test]
        fn the_stopping_need_grows_with_speed_latency_and_closing_speed(
            v in 0.0f64..30.0, dv in 0.0f64..5.0,
            latency in 0.0f64..1.0, dl in 0.0f64..0.5,
            u in -10.0f64..20.0, du in 0.0f64..5.0,
            decel in 1.0f64..12.0,
        ) {
            let need = |v, u, l| stopping_distance_closing(v, u, l, 0.05, decel).total();
            let base = need(v, u, latency);
            proptest::prop_assert!(need(v + dv, u, latency) >= base);
            proptest::prop_assert!(need(v, u, latency + dl) >= base);
            proptest::prop_assert!(need(v, u + du, latency) >= base);
            proptest::prop_assert!(base >= 0.0);
            proptest::prop_assert_eq!(stopping_distance(v, latency, 0.05, decel).total(), need(v, 0.0, latency));
        }

        #[test]
        fn the_hold_never_shortens_the_reach_nor_releases_sooner(
            frames in proptest::collection::vec((proptest::option::of(2.0f32..30.0), 0.0f32..1.0), 1..40),
            hold in 0.05f64..2.0,
        ) {
            // The same frames (an in-path box at a depth, or nothing; the robot slowing from 10 m/s)
            // to two controllers, one holding the brakes for `hold` s: it brakes on every frame
            // the other does, and its reach is never shorter.
            let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
            let mut plain = Controller::new(ControllerConfig { policy, ..controller().config });
            let mut held = Controller::new(ControllerConfig { policy, hold_s: hold, ..controller().config });
            let mut speed = 10.0f32;
            for (i, (depth, slow)) in frames.iter().enumerate() {
                let t = 0.05 * i as f64;
                let objects = depth.map(|d| vec![object([-0.2, 0.2], d, 2.5)]).unwrap_or_default();
                let (a, b) = (plain.observe(t, speed, &dets(objects.clone())), held.observe(t, speed, &dets(objects)));
                proptest::prop_assert!(!a.brake || b.brake, "frame {}: {:?} / {:?}", i, a, b);
                proptest::prop_assert!(held.reach(speed, 0.0) >= plain.reach(speed, 0.0));
                speed = (speed - slow).max(0.0);
            }
        }
    }
}
