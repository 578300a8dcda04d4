//! `parallax replay` against the golden recording in `recordings/`.

use parallax_record::read::Recording;
use parallax_sim::SegmenterChoice;
use std::process::Command;

const GOLDEN: &str = "recordings/golden_box.mcap";

#[test]
fn golden_recording_replays_bit_identically() {
    let size = std::fs::metadata(GOLDEN).unwrap().len();
    assert!(size <= 2 << 20, "golden fixture is {size} bytes");
    let rec = Recording::open(GOLDEN.as_ref()).unwrap();
    assert_eq!(rec.scene.name, "golden-box");
    let r = parallax_eval::replay(&rec, &SegmenterChoice::Gt).unwrap();
    assert!(r.frames >= 15, "{r:?}");
    assert_eq!(
        (r.identical_frames, r.differing_pixels),
        (r.frames, 0),
        "the detector no longer reproduces the recording"
    );
    assert_eq!(r.replayed, r.recorded);
    assert!(r.recorded.precision().unwrap() > 0.95 && r.recorded.recall().unwrap() > 0.8, "{r:?}");
}

#[test]
fn replay_with_another_segmenter_compares_it() {
    let out = Command::new(env!("CARGO_BIN_EXE_parallax"))
        .args(["replay", GOLDEN, "--segmenter", "learned", "--min-identical", "0"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let line = stdout.lines().find(|l| l.starts_with("replayed vs ground truth")).unwrap();
    let recall: f64 = line.split("recall").nth(1).unwrap().trim().trim_end_matches('%').trim().parse().unwrap();
    assert!(recall > 50.0, "{stdout}");
}

#[test]
fn a_bad_recording_is_one_clear_error() {
    let dir = std::env::temp_dir().join(format!("parallax-badrec-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.mcap");
    std::fs::write(&bad, b"not an mcap file").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_parallax")).arg("replay").arg(&bad).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2));
    assert!(stderr.starts_with(&format!("error: {}: not a readable MCAP file", bad.display())), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Runs `scene` (the box-ahead family's seed 1 at 8 m/s, stopping-distance policy, 2 s) with
/// `setting` applied and `segmenter` chosen on the command line's way (an override, not the
/// scene's key), records it, and replays it as `parallax replay` does: with the segmenter
/// the recording names.
fn record_and_replay(name: &str, segmenter: &str, setting: impl Fn(&mut parallax_scene::Scene)) {
    let mut scene = parallax_scene::Scene::from_file_seeded("plans/families/box_ahead.toml", 1).unwrap();
    (scene.robot.speed, scene.duration_s) = (8.0, 2.0);
    scene.controller.policy = parallax_scene::BrakePolicy::StoppingDistance;
    setting(&mut scene);
    let dir = std::env::temp_dir().join(format!("parallax-replay-{name}-{}", std::process::id()));
    let path = dir.join("run.mcap");
    let opts = parallax_sim::RunOptions {
        record: Some(path.clone()),
        segmenter: Some(segmenter.parse().unwrap()),
        ..Default::default()
    };
    let run = parallax_sim::run(&scene, &opts, |_| {}).unwrap();
    let rec = Recording::open(&path).unwrap();
    let choice: SegmenterChoice = rec.scene.detector.segmenter.parse().unwrap();
    assert_eq!(choice, segmenter.parse().unwrap(), "{name}: the recording names the segmenter the run used");
    let r = parallax_eval::replay(&rec, &choice).unwrap();
    assert_eq!(r.frames, run.frames, "{name}");
    assert_eq!((r.identical_frames, r.differing_pixels), (r.frames, 0), "{name}: {r:?}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn replay_reproduces_a_tracked_run_frame_for_frame() {
    record_and_replay("tracking", "gt", |s| s.detector.tracking = true);
    record_and_replay("tracking-learned", "learned", |s| s.detector.tracking = true);
}

#[test]
fn replay_reproduces_runs_with_a_hold_and_with_dropped_frames() {
    record_and_replay("hold", "learned", |s| (s.controller.hold_s, s.detector.tracking) = (1.0, true));
    record_and_replay("drops", "learned", |s| (s.sensor.frame_drop_rate, s.detector.tracking) = (0.3, true));
}

#[test]
fn replay_uses_the_segmenter_the_run_used() {
    // The scene says `learned`; the run was told gt, int8 or float: each replays as run.
    for segmenter in ["gt", "learned-int8", "learned-float"] {
        record_and_replay(segmenter, segmenter, |s| s.detector.segmenter = "learned".into());
    }
}
