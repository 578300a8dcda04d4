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
