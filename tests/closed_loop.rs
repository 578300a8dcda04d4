//! The closed loop, end to end with the real renderer, physics and detector (GT segmenter).

use parallax_scene::Scene;
use parallax_sim::{Outcome, RunOptions, run};

fn go(s: &Scene) -> parallax_sim::RunSummary {
    run(s, &RunOptions::default(), |_| {}).unwrap()
}

#[test]
fn paper_case_10ms_25m_250ms_collides() {
    // The headline scene, as shipped. Stopping needs 2.5 m (latency) + 6.37 m (braking):
    // the 2.5 m threshold cannot stop the robot, and the testbed must say so.
    let s = Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    let r = go(&s);
    let Outcome::Collided { time, impact_speed, obstacle } = r.outcome else { panic!("{:?}", r.outcome) };
    assert_eq!(obstacle, 0);
    // Front face at 11.7 m, robot front at 0.3 m: 11.4 m at 10 m/s.
    assert!((time - 1.14).abs() < 0.011, "{time}");
    let decided = r.first_detection_s.expect("the detector does see the box");
    // The box crosses 2.5 m (optical centre to face) at t = 0.89 s; the next frame is at 0.90 s.
    assert!((decided - 0.90).abs() < 0.051, "{decided}");
    assert!(time < decided + s.controller.latency_s, "the latency outlasts the remaining gap");
    assert!(impact_speed > 9.9, "hit at full speed: {impact_speed}");
    // Why: the 2.5 m rule brakes only well inside the 9.37 m that stopping needs.
    let cause = r.cause.expect("a collision has a cause");
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Policy, true), "{cause:?}");
}

/// The box-ahead family at 10 m/s with the stopping-distance policy, GT segmenter: seed 1 in
/// the paper's per-frame mode, with `hold_s`, with tracking.
fn box_ahead_10ms(hold_s: f64, tracking: bool) -> parallax_sim::RunSummary {
    let mut s = Scene::from_file_seeded("plans/families/box_ahead.toml", 1).unwrap();
    s.robot.speed = 10.0;
    s.controller.policy = parallax_scene::BrakePolicy::StoppingDistance;
    s.controller.hold_s = hold_s;
    s.detector.tracking = tracking;
    s.detector.segmenter = "gt".into();
    go(&s)
}

#[test]
fn one_bad_depth_frame_releases_the_brakes_unless_held() {
    // Per frame, one corrupted keypoint in the mean of five reads the box far away: the
    // decision flips to "no brake" and the robot drives into the box.
    let r = box_ahead_10ms(0.0, false);
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::BrakeReleased, true), "{cause:?}");
    // Holding the brakes for 1 s stops it, with or without tracking. (Tracking alone does not
    // here: it still releases once, late, and touches the box at 1 m/s.)
    for (hold, tracking) in [(1.0, false), (1.0, true)] {
        let r = box_ahead_10ms(hold, tracking);
        let Outcome::Stopped { clearance, .. } = r.outcome else {
            panic!("hold {hold}, tracking {tracking}: {:?}", r.outcome)
        };
        assert!(clearance > 0.0 && r.cause.is_none(), "hold {hold}, tracking {tracking}: {clearance} m, {:?}", r.cause);
    }
}

#[test]
fn a_segment_without_depth_is_free_space_to_the_paper_and_an_obstacle_when_unmeasured_counts() {
    // The texture-less box with keypoints inset into the segment: every window is flat, no
    // keypoint matches. The paper's rule drives into it (cause `no-depth`); with
    // `unmeasured = "obstacle"` the large in-path segment without depth is braked for.
    let mut s = Scene::from_file("scenes/low_texture_box.toml").unwrap();
    s.detector.keypoints = parallax_scene::KeypointMode::Inset;
    s.detector.segmenter = "gt".into();
    let r = go(&s);
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::NoDepth, true), "{cause:?}");
    s.detector.unmeasured = parallax_scene::Unmeasured::Obstacle;
    let r = go(&s);
    let Outcome::Stopped { clearance, .. } = r.outcome else { panic!("{:?}", r.outcome) };
    // It brakes as soon as the segment is large enough (2 % of the image): with no depth
    // there is no telling how near, so it stops early rather than late.
    assert!(clearance > 1.0 && r.cause.is_none(), "{clearance} m");
}

#[test]
fn an_obstacle_that_enters_the_path_inside_the_stopping_distance_is_unavoidable() {
    // At 10 m/s stopping needs 9.37 m; a box crossing at 6 m/s enters the corridor about
    // 2 m ahead of the robot. No policy could stop: the cause says so, and it is not counted
    // as an avoidable failure.
    let s = Scene::from_str_named(
        "duration_s = 2\n[robot]\nspeed = 10\n[controller]\npolicy = \"stopping-distance\"\n[detector]\nsegmenter = \"gt\"\n\
         [[obstacle]]\nname = \"crosser\"\nshape = \"box\"\nsize = [0.6, 0.6, 1.0]\nat = [7.0, 3.4]\nmotion = { velocity = [0, -6] }\n",
        std::path::Path::new("crossing.toml"),
    )
    .unwrap();
    let r = go(&s);
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Unavoidable, false), "{cause:?}");
}

/// A curb across the path, coloured and textured like the ground, `height` m tall, 16 m
/// ahead of a robot at 10 m/s (stopping-distance policy: it needs 9.37 m), seen by `segmenter`.
/// Seed 1 draws the textures: the learned segmenter's misses depend on them (seed 0's 8 cm
/// curb is read at 8.06 m: late rather than not segmented).
fn curb(height: f64, segmenter: &str) -> parallax_sim::RunSummary {
    let s = Scene::from_str_named(
        &format!(
            "seed = 1\nduration_s = 3\n[robot]\nspeed = 10\nbrake_friction = 0.8\n[controller]\npolicy = \"stopping-distance\"\n\
             [detector]\nsegmenter = \"{segmenter}\"\n[[obstacle]]\nname = \"curb\"\nshape = \"box\"\nsize = [0.3, 1.5, {height}]\nat = [16.0, 0.0]\n\
             material = {{ color = [0.45, 0.42, 0.38], texture = \"noise\", scale = 0.08, contrast = 0.6 }}\n"
        ),
        std::path::Path::new("curb.toml"),
    )
    .unwrap();
    go(&s)
}

#[test]
fn a_low_curb_the_learned_segmenter_misses_is_not_segmented_and_a_taller_one_is_late() {
    use parallax_sim::cause::Cause;
    // 8 cm: the shipped model never gives it a segment before the impact (measured: none at
    // 9.57 m, the last frame that could still stop).
    let r = curb(0.08, "learned");
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (Cause::NotSegmented, true), "{cause:?}");
    // 12 cm: segmented and read right, but only from 8.07 m (measured), inside the 9.37 m.
    let r = curb(0.12, "learned");
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (Cause::Late, true), "{cause:?}");
    // Both were avoidable: the ground-truth segmenter stops for the lower one.
    let r = curb(0.08, "gt");
    assert!(matches!(r.outcome, Outcome::Stopped { .. }) && r.cause.is_none(), "{:?}", r.outcome);
}

#[test]
fn an_arm_the_learned_segmenter_leaves_out_is_a_lateral_error() {
    // A block beside the path with a thin arm (5 × 6 cm, 0.3 m up) reaching into it, 16 m
    // ahead at 10 m/s. The shipped model segments the block but not the arm: the keypoints
    // sit on the block, outside the corridor, with the depth right — the robot drives into
    // the arm. The ground-truth segment includes the arm, whose tip is in the corridor: it stops.
    let text = |segmenter: &str| {
        format!(
            "seed = 1\nduration_s = 3\n[robot]\nspeed = 10\nbrake_friction = 0.8\n[controller]\npolicy = \"stopping-distance\"\n\
             [detector]\nsegmenter = \"{segmenter}\"\n[[obstacle]]\nname = \"block\"\nshape = \"mesh\"\nmesh = \"meshes/block_with_arm.obj\"\n\
             at = [16.0, 0.65]\nmaterial = {{ color = [0.75, 0.35, 0.2], texture = \"noise\", scale = 0.04, contrast = 0.8 }}\n"
        )
    };
    let scene = |segmenter| Scene::from_str_named(&text(segmenter), std::path::Path::new("tests/arm.toml")).unwrap();
    let r = go(&scene("learned"));
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::LateralError, true), "{cause:?}");
    let r = go(&scene("gt"));
    assert!(matches!(r.outcome, Outcome::Stopped { .. }) && r.cause.is_none(), "{:?}", r.outcome);
}

#[test]
fn an_overhead_beam_is_a_nuisance_stop_of_cause_segmentation() {
    // A beam across the path 1.6 m up, above the robot and its camera: nothing to brake for,
    // but the detector has no notion of height. Its depths are right, so the segment (an
    // object that is not in the path) is the cause, not a false match.
    let s = Scene::from_str_named(
        "duration_s = 3\n[robot]\nspeed = 10\n[controller]\npolicy = \"stopping-distance\"\n[detector]\nsegmenter = \"gt\"\n\
         [[obstacle]]\nname = \"beam\"\nshape = \"box\"\nsize = [0.3, 3.0, 0.3]\nat = [14.0, 0.0]\nelevation = 1.6\n\
         material = { color = [0.75, 0.35, 0.2], texture = \"noise\", scale = 0.04, contrast = 0.8 }\n",
        std::path::Path::new("beam.toml"),
    )
    .unwrap();
    let r = go(&s);
    assert!(r.nuisance_brake, "{:?}", r.outcome);
    assert!(!matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Segmentation, true), "{cause:?}");
}

#[test]
fn a_rig_that_reads_depth_too_far_collides_with_cause_depth_error() {
    // The true baseline 4 cm shorter than calibrated: every depth reads 1.5× too far, so at
    // the last frame braking could still stop the robot the box reads beyond the reach.
    let s = Scene::from_str_named(
        "duration_s = 3\n[robot]\nspeed = 10\n[controller]\npolicy = \"stopping-distance\"\n[detector]\nsegmenter = \"gt\"\n\
         [sensor]\nbaseline_error_m = -0.04\n[[obstacle]]\nname = \"box\"\nshape = \"box\"\nsize = [0.8, 1.2, 1.0]\nat = [16.0, 0.0]\n\
         material = { texture = \"noise\", scale = 0.05, contrast = 0.8 }\n",
        std::path::Path::new("far_reading.toml"),
    )
    .unwrap();
    let r = go(&s);
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::DepthError, true), "{cause:?}");
}

#[test]
fn a_dropped_frame_at_the_one_chance_to_brake_is_the_cause() {
    // The stopping-distance scene: its 0.5 m margin is one frame's travel at 10 m/s and
    // 20 Hz, so one frame (t = 0.20 s, the box 9.4 m away) has it within reach and beyond
    // the 9.37 m stopping needs. Through a sensor that drops 30 % of frames, seed 3 drops
    // 0.10–0.20 s: the next frame sees the box too near, and the robot hits it slowed.
    let mut s = Scene::from_file("scenes/box_ahead_10ms_stopping_policy.toml").unwrap();
    s.seed = 3;
    s.detector.segmenter = "gt".into();
    s.sensor.frame_drop_rate = 0.3;
    let r = go(&s);
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    assert!(r.dropped_frames > 0);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::DroppedFrame, true), "{cause:?}");
    assert!((cause.time - 0.20).abs() < 1e-6, "{cause:?}");
    // The same seed without drops stops: the dropped frame is why.
    s.sensor.frame_drop_rate = 0.0;
    assert!(matches!(go(&s).outcome, Outcome::Stopped { .. }));
}

#[test]
fn a_false_match_beside_the_path_is_a_nuisance_stop_with_its_cause() {
    // The learned segmenter's segment of an object beside the path takes in background; one
    // extreme keypoint matches it and reads 2.4 m where the truth is 9 m: the robot brakes
    // for nothing. The GT segmenter's segments do not, and it drives on.
    let scene = Scene::from_file("scenes/objects_beside_path.toml").unwrap();
    let r = go(&scene);
    assert!(r.nuisance_brake, "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::FalseMatch, true), "{cause:?}");
    let mut gt = scene.clone();
    gt.detector.segmenter = "gt".into();
    let r = go(&gt);
    assert!(!r.nuisance_brake && r.cause.is_none() && r.brake_onset_s.is_none(), "{:?}", r.cause);
}

#[test]
fn slow_robot_stops_short_of_a_wall() {
    let r = go(&Scene::from_file("scenes/wall_ahead_2ms.toml").unwrap());
    let Outcome::Stopped { clearance, .. } = r.outcome else { panic!("{:?}", r.outcome) };
    // The rig sits at the robot's front face, so depth = gap. Decision at a gap ≤ 2.5 m
    // (frames every 0.1 m), then 0.5 m of latency and 0.255 m of braking: ≈ 1.65–1.75 m.
    println!("stopped {clearance:.3} m short of the wall");
    assert!(clearance > 1.6 && clearance < 1.8, "stopped {clearance} m from the wall");
    let v = r.brake_onset_speed.unwrap();
    assert!((v - 2.0).abs() < 0.01, "braked from cruise: {v}");
}

#[test]
fn wall_beside_the_path_does_not_brake() {
    let r = go(&Scene::from_file("scenes/wall_beside_path.toml").unwrap());
    assert!(matches!(r.outcome, Outcome::TimedOut { .. }), "{:?}", r.outcome);
    assert_eq!(r.brake_onset_s, None, "no braking for a wall 0.7 m beside the robot");
    assert!(r.min_clearance_m > 0.69, "{}", r.min_clearance_m);
}

#[test]
fn robot_stops_for_a_crossing_pedestrian() {
    let r = go(&Scene::from_file("scenes/pedestrian_crossing.toml").unwrap());
    assert!(matches!(r.outcome, Outcome::Stopped { .. }), "{:?}", r.outcome);
    assert!(r.min_clearance_m > 0.2, "{}", r.min_clearance_m);
}

#[test]
fn same_scene_same_run() {
    let s = Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    let (a, b) = (go(&s), go(&s));
    assert_eq!(a.outcome, b.outcome);
    assert_eq!(a.first_detection_s, b.first_detection_s);
    assert_eq!(a.min_clearance_m, b.min_clearance_m);
}

/// A scene from its text (named `name.toml`).
fn inline(name: &str, text: &str) -> Scene {
    Scene::from_str_named(text, std::path::Path::new(&format!("{name}.toml"))).unwrap()
}

/// A pedestrian (r = 0.25 m) crossing at 1.5 m/s toward −y at x = 20.2 m, in front of a robot
/// at 6 m/s under `policy`, GT segmenter: `elevation` lifts it off the ground (an overhead
/// sign moving across, say).
fn crossing(policy: &str, elevation: f64) -> Scene {
    inline(
        "crossing",
        &format!(
            "duration_s = 5\n[robot]\nspeed = 6\n[controller]\npolicy = \"{policy}\"\n[detector]\nsegmenter = \"gt\"\n\
             [[obstacle]]\nname = \"pedestrian\"\n\
             shape = \"cylinder\"\nradius = 0.25\nheight = 1.7\nat = [20.2, 4.0]\nelevation = {elevation}\n\
             motion = {{ velocity = [0.0, -1.5] }}\n\
             material = {{ color = [0.25, 0.35, 0.6], texture = \"noise\", scale = 0.04, contrast = 0.8 }}\n"
        ),
    )
}

#[test]
fn a_brake_decided_while_a_pedestrian_crosses_the_path_is_no_nuisance_stop() {
    // Decided with the pedestrian in the path; by the time the brakes engage, after the
    // 250 ms latency, it has left it. Judged at the decision, the brake was needed.
    let s = crossing("threshold", 0.0);
    let r = go(&s);
    let first = r.brake_events.first().expect("it brakes for the pedestrian");
    let y = |t: f64| 4.0 - 1.5 * t;
    let reach = s.corridor_half_width() + 0.25;
    assert!(first.brake && first.obstacle == Some(0), "{first:?}");
    assert!(y(first.decided_s).abs() < reach, "in the path at the decision: y = {}", y(first.decided_s));
    let onset = r.brake_onset_s.unwrap();
    assert!(y(onset).abs() >= reach, "out of the path when the brakes engage: y = {}", y(onset));
    assert!(!r.nuisance_brake && r.cause.is_none(), "{:?}", r.cause);
    // Released once it had gone, and drove on.
    assert!(r.brake_events.iter().any(|e| !e.brake), "{:?}", r.brake_events);
    assert!(matches!(r.outcome, Outcome::TimedOut { .. }), "{:?}", r.outcome);
}

#[test]
fn a_brake_for_something_that_never_enters_the_path_is_still_a_nuisance_stop() {
    // The same crossing 1.6 m up, above the robot and its camera: the detector, which has no
    // notion of height, brakes for it (the stopping-distance policy: 4.6 m out, where it is
    // still in view); it never was in the path.
    let r = go(&crossing("stopping-distance", 1.6));
    assert!(r.brake_onset_s.is_some() && r.nuisance_brake, "{:?}", r.brake_events);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Segmentation, true), "{cause:?}");
    assert!((cause.time - r.brake_events[0].decided_s).abs() < 1e-9, "the decisive frame is the decision's: {cause:?}");
}

/// A cart 0.8 m long coming head-on at `speed` from `x` m, halting at `halt_s` (None: never),
/// toward a robot at `robot` m/s under the stopping-distance policy with a 1 s hold, GT
/// segmenter, tracking on or off.
fn head_on(robot: f64, x: f64, speed: f64, halt_s: Option<f64>, tracking: bool) -> Scene {
    let motion = match halt_s {
        Some(t) => format!("{{ waypoints = [[0.0, {x}, 0.0], [{t}, {}, 0.0]] }}", x - speed * t),
        None => format!("{{ velocity = [{}, 0.0] }}", -speed),
    };
    inline(
        "head_on",
        &format!(
            "duration_s = 5\n[robot]\nspeed = {robot}\n[controller]\npolicy = \"stopping-distance\"\nhold_s = 1.0\n\
             [detector]\nsegmenter = \"gt\"\ntracking = {tracking}\n[[obstacle]]\nname = \"cart\"\nshape = \"box\"\n\
             size = [0.8, 0.6, 0.7]\nat = [{x}, 0.0]\nmotion = {motion}\n\
             material = {{ color = [0.3, 0.4, 0.7], texture = \"noise\", scale = 0.04, contrast = 0.8 }}\n"
        ),
    )
}

#[test]
fn a_head_on_cart_is_braked_for_with_its_closing_speed_and_the_robot_stops_short() {
    // The case: 6 m/s from 40 m, halting after 2.2 s; the robot at 10 m/s. A standing
    // box's reach (9.87 m) would brake at 1.90 s and hit the cart at 5.3 m/s.
    let r = go(&head_on(10.0, 40.0, 6.0, Some(2.2), true));
    let Outcome::Stopped { clearance, .. } = r.outcome else { panic!("{:?} {:?}", r.outcome, r.cause) };
    assert!(clearance > 0.5, "{clearance}");
    let first = r.brake_events[0];
    let (reach, closing) = (first.reach_m.unwrap(), first.closing_speed.unwrap());
    assert!(closing > 3.0 && reach > 15.0, "braked for it closing at {closing} m/s, reach {reach} m");
    assert!(first.decided_s < 1.7, "{first:?}");
}

#[test]
fn an_obstacle_that_keeps_coming_after_the_robot_stopped_is_unavoidable() {
    // A robot at 2 m/s stops for a cart rolling at 1.5 m/s toward it, which rolls on into it.
    let r = go(&head_on(2.0, 12.0, 1.5, None, false));
    let Outcome::Collided { impact_speed, time, .. } = r.outcome else { panic!("{:?}", r.outcome) };
    assert!((impact_speed - 1.5).abs() < 0.1, "hit by the cart alone: {impact_speed} m/s");
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Unavoidable, false), "{cause:?}");
    assert!(cause.detail.starts_with("hit while standing") && cause.time < time, "{cause:?}");
}

#[test]
fn a_box_beyond_a_curve_is_stopped_for_along_the_route() {
    let mut s = Scene::from_file("scenes/box_beyond_curve.toml").unwrap();
    s.detector.segmenter = "gt".into();
    let r = go(&s);
    let Outcome::Stopped { clearance, .. } = r.outcome else { panic!("{:?}", r.outcome) };
    assert!(clearance > 0.9 && r.cause.is_none(), "{clearance} {:?}", r.cause);
    // Braked for the box once round the curve, on the last leg (x = 14, heading +Y).
    let first = r.brake_events[0];
    assert!(first.obstacle == Some(0) && first.decided_s > 6.0, "{first:?}");
    // Without the route the robot drives straight on past it: nothing in its path.
    s.robot.route.clear();
    let r = go(&s);
    assert!(matches!(r.outcome, Outcome::TimedOut { .. }) && r.brake_events.is_empty(), "{:?}", r.outcome);
}

#[test]
fn a_closing_speed_the_per_frame_depths_do_not_resolve_is_the_cause() {
    // The head-on cart without tracking: at 15–30 m the shipped rig's depths move in
    // whole-pixel steps a 6 m/s closing speed is lost in, so the controller takes the cart as
    // standing until it is inside the 18.8 m it needs; it reads it right all along.
    let r = go(&head_on(10.0, 40.0, 6.0, Some(2.2), false));
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::ClosingSpeed, true), "{cause:?}");
    assert!(cause.detail.contains("closing at 6.0 m/s"), "{}", cause.detail);
}

#[test]
fn a_cart_coming_faster_than_the_robot_can_stop_for_is_unavoidable() {
    // 8 m/s head-on from 14 m at a robot at 10 m/s: first seen 13.4 m out, beyond the 9.37 m a
    // standing box needs but well inside the 21.8 m that stopping short of this one needs
    // (it closes 8·(0.3 + 10/7.85) m meanwhile).
    let r = go(&head_on(10.0, 14.0, 8.0, None, true));
    assert!(matches!(r.outcome, Outcome::Collided { .. }), "{:?}", r.outcome);
    let cause = r.cause.unwrap();
    assert_eq!((cause.cause, cause.avoidable), (parallax_sim::cause::Cause::Unavoidable, false), "{cause:?}");
    assert!(cause.detail.contains("inside the 21."), "{}", cause.detail);
}
