//! Ground truth about the world as each frame saw it: what lies in the robot's path along its
//! route, what will enter it before the robot could stop (the prospect), what each obstacle
//! looked like to the detector (its [`Sighting`]s), and what a nuisance stop's segment was. The
//! causes ([`crate::cause`]) are judged on these.

use crate::cause::{Diagnosis, Sighting};
use parallax_scene::Scene;
use parallax_scene::route::Route;
use parallax_types::{Detections, ObstaclePose, RobotState, Segmentation, StereoFrame};

/// One processed frame as the ground truth judges it: the picture with its truth, the world
/// it was taken in, and what the detector made of it.
#[derive(Clone, Copy)]
pub(crate) struct Seen<'a> {
    pub frame: &'a StereoFrame,
    pub robot: &'a RobotState,
    pub poses: &'a [ObstaclePose],
    pub segmentation: &'a Segmentation,
    pub detections: &'a Detections,
}
use parallax_world::World;

/// Ground truth: does any obstacle lie in the robot's path ahead?
pub(crate) fn path_blocked(scene: &Scene, world: &World, robot: &parallax_types::RobotState) -> bool {
    let route = scene.route();
    world.obstacles().iter().any(|p| in_path(scene, &route, robot, p))
}

/// Ground truth: does obstacle `p` lie in the robot's path ahead?
pub(crate) fn in_path(
    scene: &Scene,
    route: &Route,
    robot: &parallax_types::RobotState,
    p: &parallax_types::ObstaclePose,
) -> bool {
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
pub(crate) fn prospect(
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
    seen: &Seen,
    decision: &parallax_types::Decision,
    route: &Route,
    decel: f64,
    judged: &[parallax_control::Judgement],
) -> Vec<Sighting> {
    let Seen { frame, robot, poses, segmentation, detections } = *seen;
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
                keypoints_placed: object.is_some_and(|o| o.keypoints_placed),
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
            (!crate::cause::reads_right(d, truth)).then_some((k.kind, d, truth))
        })
    });
    let placed = object.is_some_and(|o| o.keypoints_placed);
    let (cause, detail) = match wrong {
        // An external detector that gave no keypoints: no match of its own to blame, its
        // region held something at another depth.
        Some((kind, d, truth)) if placed => (
            crate::cause::Cause::Segmentation,
            format!(
                "the external detector's region read {d:.2} m; at its {kind:?} point (placed by Parallax: the \
                 detector gave no keypoints) the truth is {truth:.2} m"
            ),
        ),
        Some((kind, d, truth)) => {
            (crate::cause::Cause::FalseMatch, format!("{kind:?} keypoint read {d:.2} m where the truth is {truth:.2} m"))
        }
        None => (
            crate::cause::Cause::Segmentation,
            "braked for a segment whose depths agree with the truth, on something not in the path (beside it, or above the robot)".into(),
        ),
    };
    Diagnosis { cause, avoidable: true, time: frame.time, obstacle: None, detail }
}
