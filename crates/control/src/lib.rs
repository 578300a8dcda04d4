//! # parallax-control — the controller: detections in, brake commands out
//!
//! Owns the braking policy and the response latency. Both policies brake while an object the
//! detector reported lies in the robot's path — its keypoints overlap a corridor of the
//! robot's width plus a margin on each side — and is near enough:
//!
//! * [`Policy::Threshold`] (the paper's): the detector flagged it, i.e. its depth is within
//!   the fixed threshold (2.5 m);
//! * [`Policy::StoppingDistance`]: its depth is within what stopping from the current speed
//!   needs, `v·(latency + frame period) + v²/(2·a_max) + margin`.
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
use parallax_types::{BrakeCommand, Decision, Detections};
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
/// after a frame: it travels `v·(latency + frame period)` before the brakes engage, then
/// `v²/(2·decel)` braking. The one stopping-distance formula of Parallax: the policy's reach,
/// `parallax run`'s printout and the evaluation's verdict all use it.
pub fn stopping_distance(speed: f64, latency_s: f64, frame_period_s: f64, decel: f64) -> StoppingDistance {
    let v = speed.max(0.0);
    StoppingDistance { response_m: v * (latency_s + frame_period_s), braking_m: v * v / (2.0 * decel) }
}

/// [`stopping_distance`], in its two parts (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StoppingDistance {
    /// Driven at speed before the brakes engage: latency and up to one frame period.
    pub response_m: f64,
    /// Driven while braking.
    pub braking_m: f64,
}

impl StoppingDistance {
    pub fn total(&self) -> f64 {
        self.response_m + self.braking_m
    }
}

impl Policy {
    /// The distance within which an in-path object triggers braking at `speed` (m), or None
    /// for the detector's own verdict.
    pub fn reach(&self, speed: f32, latency_s: f64) -> Option<f32> {
        match *self {
            Policy::Threshold { .. } => None,
            Policy::StoppingDistance { decel, frame_period, margin } => {
                let d = stopping_distance(speed as f64, latency_s, frame_period as f64, decel as f64);
                Some(d.total() as f32 + margin)
            }
        }
    }
}

/// Controller settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerConfig {
    pub policy: Policy,
    /// Capture-to-brake latency (s).
    pub latency_s: f64,
    /// Keep braking until the path has been clear this long (s) after the last frame that
    /// braked; 0 releases on the first clear frame.
    pub hold_s: f64,
    /// Half-width of the path corridor (m): robot half-width + margin.
    pub corridor_half_width: f32,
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
    pending: VecDeque<Decision>,
    active: BrakeCommand,
}

impl Controller {
    pub fn new(config: ControllerConfig) -> Controller {
        Controller { config, latched: None, last_seen: None, pending: VecDeque::new(), active: BrakeCommand::default() }
    }

    /// Decides on the detections of a frame captured at `time` while the robot drives at
    /// `speed` (its own odometry, m/s).
    pub fn observe(&mut self, time: f64, speed: f32, detections: &Detections) -> Decision {
        let hw = self.config.corridor_half_width;
        let reach = self.reach(speed);
        // An object of unknown depth is in the path when it would be at the farthest distance
        // that matters (the reach, or the threshold): nearer, its rays are nearer the axis.
        let horizon = match (reach, self.config.policy) {
            (Some(r), _) => r,
            (None, Policy::Threshold { threshold_m }) => threshold_m,
            (None, Policy::StoppingDistance { .. }) => unreachable!("the stopping-distance policy has a reach"),
        };
        let nearest = detections
            .objects
            .iter()
            .filter(|o| match reach {
                None => o.obstacle,
                Some(r) => o.unmeasured || o.depth.is_some_and(|d| d <= r),
            })
            .filter(|o| {
                let points = o.keypoints.iter().filter_map(|k| match (k.camera, o.unmeasured) {
                    (_, true) => Some(k.ray.map(|r| r * horizon)),
                    (camera, false) => camera,
                });
                let lateral: Vec<f32> =
                    points.map(|p| self.config.left_camera.transform_point3(Vec3::from(p)).y).collect();
                let lo = lateral.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = lateral.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                lo <= hw && hi >= -hw
            })
            .min_by(|a, b| a.depth.unwrap_or(f32::INFINITY).total_cmp(&b.depth.unwrap_or(f32::INFINITY)));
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
        self.latched = if nearest.is_some() || held { reach.or(self.latched) } else { None };
        let d = Decision {
            time,
            effective: time + self.config.latency_s,
            brake: nearest.is_some() || held,
            held,
            cause: nearest.map(|o| o.label),
            cause_depth: nearest.and_then(|o| o.depth),
        };
        self.pending.push_back(d);
        d
    }

    /// How far out the policy brakes at `speed` right now (m; None: the detector's own
    /// threshold), the latch included.
    pub fn reach(&self, speed: f32) -> Option<f32> {
        self.config.policy.reach(speed, self.config.latency_s).map(|r| r.max(self.latched.unwrap_or(0.0)))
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

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_types::{KINDS, Keypoint, MatchFailure, ObjectDetection};

    /// Left optical frame of a rig at the robot's front centre, looking forward.
    fn forward_camera() -> Affine3A {
        Affine3A::from_mat3(glam::Mat3::from_cols(Vec3::NEG_Y, Vec3::NEG_Z, Vec3::X))
    }

    fn object(lateral_x: [f32; 2], depth: f32, threshold: f32) -> ObjectDetection {
        let kp = |i: usize, x: f32| Keypoint {
            kind: KINDS[i],
            x: 0.0,
            y: 0.0,
            disparity: Ok(1.0),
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
        }
    }

    fn controller() -> Controller {
        Controller::new(ControllerConfig {
            policy: Policy::Threshold { threshold_m: 2.5 },
            latency_s: 0.25,
            hold_s: 0.0,
            corridor_half_width: 0.35,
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
        assert!(c.reach(10.0).unwrap() > 9.0);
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
    fn stopping_distance_policy_reaches_as_far_as_stopping_needs() {
        let policy = Policy::StoppingDistance { decel: 7.848, frame_period: 0.05, margin: 0.5 };
        // 10 m/s, 250 ms: 3.0 m of latency and frame period + 6.37 m braking + 0.5 m.
        let reach = policy.reach(10.0, 0.25).unwrap();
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
}
