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
