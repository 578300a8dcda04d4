//! Same scene + seed → the same recording content, run after run (one machine, one backend).

use parallax_record::read::Recording;
use parallax_scene::Scene;
use parallax_sim::{RunOptions, run};

#[test]
fn ten_reruns_record_identical_content() {
    // The noisy-sensor scene exercises every seeded stream (noise, frame drops) with the
    // learned segmenter; shortened to keep the test quick.
    let mut scene = Scene::from_file("scenes/noisy_sensor.toml").unwrap();
    scene.duration_s = 1.0;
    let dir = std::env::temp_dir().join(format!("parallax-det-{}", std::process::id()));
    let mut digests = vec![];
    for i in 0..10 {
        let path = dir.join(format!("run{i}.mcap"));
        run(&scene, &RunOptions { record: Some(path.clone()), ..Default::default() }, |_| {}).unwrap();
        digests.push(Recording::open(&path).unwrap().content_digest().unwrap());
    }
    assert!(digests.iter().all(|d| d == &digests[0]), "{digests:#?}");
    // And the digest does see the content: another seed records something else.
    scene.seed += 1;
    let path = dir.join("other.mcap");
    run(&scene, &RunOptions { record: Some(path.clone()), ..Default::default() }, |_| {}).unwrap();
    assert_ne!(Recording::open(&path).unwrap().content_digest().unwrap(), digests[0]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_pipelined_loop_records_what_the_sequential_one_does() {
    // Detecting frame k while frame k + 1 renders, and recording on a thread, must change
    // nothing: not the run, not one message of the recording. Covered: a collision (the run
    // ends with a frame in flight and the collision waits for it), sensor noise and dropped
    // frames with the learned segmenter, tracking and the hold.
    let dir = std::env::temp_dir().join(format!("parallax-pipe-{}", std::process::id()));
    let mut noisy = Scene::from_file("scenes/noisy_sensor.toml").unwrap();
    noisy.duration_s = 1.5;
    let mut held = Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    held.detector.tracking = true;
    held.controller.hold_s = 1.0;
    for (name, scene) in
        [("collides", Scene::from_file("scenes/box_ahead_10ms.toml").unwrap()), ("noisy", noisy), ("held", held)]
    {
        assert!(parallax_sim::can_pipeline(&scene), "{name}: latency {} s", scene.controller.latency_s);
        let go = |sequential: bool| {
            let path = dir.join(format!("{name}-{sequential}.mcap"));
            let s = run(&scene, &RunOptions { record: Some(path.clone()), sequential, ..Default::default() }, |_| {})
                .unwrap();
            (s, Recording::open(&path).unwrap().content_digest().unwrap())
        };
        let ((a, da), (b, db)) = (go(false), go(true));
        assert_eq!(da, db, "{name}: recordings differ");
        assert_eq!((a.outcome, a.frames, a.dropped_frames), (b.outcome, b.frames, b.dropped_frames), "{name}");
        assert_eq!(
            (a.first_detection_s, a.min_clearance_m, a.cause),
            (b.first_detection_s, b.min_clearance_m, b.cause)
        );
        assert_eq!((a.mask, a.objects, a.depth_readings), (b.mask, b.objects, b.depth_readings), "{name}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_latency_shorter_than_a_frame_runs_sequentially() {
    // Frame k's decision would take effect before frame k + 1 is taken: the loop cannot
    // detect it while it renders the next one, and does not.
    let mut scene = Scene::from_file("scenes/box_ahead_10ms.toml").unwrap();
    scene.controller.latency_s = 0.5 / scene.rig.rate_hz as f64;
    assert!(!parallax_sim::can_pipeline(&scene));
    scene.controller.latency_s = 1.0 / scene.rig.rate_hz as f64;
    assert!(
        parallax_sim::can_pipeline(&scene),
        "a latency of exactly one frame is after the last step before the next"
    );
}

/// The run's content: its summary less the clock (wall time, the real-time factor, the
/// stage medians, the start-up time).
fn content(s: parallax_sim::RunSummary) -> parallax_sim::RunSummary {
    parallax_sim::RunSummary { wall_time_s: 0.0, realtime_factor: 0.0, median: Default::default(), startup_s: 0.0, ..s }
}

proptest::proptest! {
    #![proptest_config(proptest::test_runner::Config { cases: 24, failure_persistence: None, ..Default::default() })]

    /// The same scene and seed give the same summary, whatever the scene: random robot
    /// speed, obstacle (shape, place, motion), sensor noise and frame drops, tracking, hold,
    /// policy and seed; each run twice (the second on the stages the first built).
    #[test]
    fn the_same_scene_and_seed_give_the_same_summary(
        seed in 0u64..1000,
        speed in 2.0f64..10.0,
        shape in proptest::sample::select(vec!["size = [0.5, 1.0, 1.0]\nshape = \"box\"", "shape = \"cylinder\"\nradius = 0.3\nheight = 1.7", "shape = \"sphere\"\nradius = 0.4"]),
        at in (6.0f64..20.0, -1.5f64..1.5),
        moving in proptest::option::of(-2.0f64..2.0),
        noise in 0.0f64..6.0,
        drops in 0.0f64..0.3,
        tracking: bool,
        hold in proptest::sample::select(vec![0.0, 0.5]),
        policy in proptest::sample::select(vec!["threshold", "stopping-distance"]),
    ) {
        let motion = moving.map_or(String::new(), |vy| format!("motion = {{ velocity = [0, {vy}] }}\n"));
        let text = format!(
            "seed = {seed}\nduration_s = 1.5\n[robot]\nspeed = {speed}\n[rig]\nwidth = 160\nheight = 120\nfocal_px = 140\n\
             [sensor]\nnoise_sd = {noise}\nframe_drop_rate = {drops}\n[detector]\nsegmenter = \"gt\"\ntracking = {tracking}\n\
             [controller]\npolicy = \"{policy}\"\nhold_s = {hold}\n[[obstacle]]\n{shape}\nat = [{}, {}]\n{motion}",
            at.0, at.1
        );
        let scene = Scene::from_str_named(&text, std::path::Path::new("case.toml")).unwrap();
        let mut stages = parallax_sim::Stages::default();
        let first = stages.run(&scene, &RunOptions::default(), |_| {}).unwrap();
        let second = stages.run(&scene, &RunOptions::default(), |_| {}).unwrap();
        proptest::prop_assert_eq!(content(first), content(second), "{}", text);
    }
}
