//! The `scenes/` regression suite, run as a user runs it: `parallax test scenes --junit`,
//! with the learned segmenter (the default) and with the ground-truth one.

use std::process::Command;

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

/// Scene files in `scenes/` (each one has `[expect]`).
fn shipped() -> usize {
    std::fs::read_dir("scenes")
        .unwrap()
        .filter(|e| e.as_ref().unwrap().path().extension().is_some_and(|x| x == "toml"))
        .count()
}

/// Runs the suite with `segmenter` and checks it passes with exactly `xfail` known failures.
fn suite(segmenter: Option<&str>, xfail: usize) {
    let junit = std::env::temp_dir().join(format!("parallax-suite-{}-{xfail}.xml", std::process::id()));
    let mut cmd = parallax();
    cmd.args(["test", "scenes", "--junit"]).arg(&junit);
    if let Some(s) = segmenter {
        cmd.args(["--segmenter", s]);
    }
    let out = cmd.output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let scenes = shipped();
    assert!(scenes >= 12, "{scenes} scenes");
    let summary = if xfail == 0 {
        format!("{scenes} of {scenes} scenes passed\n")
    } else {
        format!("{} of {scenes} scenes passed, {xfail} known failures (XFAIL)\n", scenes - xfail)
    };
    assert!(stdout.lines().any(|l| format!("{l}\n") == summary), "{stdout}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains(&format!(r#"tests="{scenes}""#)) && xml.contains(r#"failures="0""#), "{xml}");
    assert_eq!(xml.matches("<skipped").count(), xfail, "known failures are skipped test cases: {xml}");
    let _ = std::fs::remove_file(junit);
}

#[test]
fn every_shipped_scene_meets_its_expectations_with_the_learned_segmenter() {
    // objects_beside_path: the learned segmenter's declared nuisance stop; kerb_across: the
    // kerb it never segments (trained on primitives only); ramp_up_to_box, ramp_over_crest:
    // the ramp and the ground past its crest it takes for a wall (it never saw terrain).
    suite(None, 4);
}

#[test]
fn every_shipped_scene_meets_its_expectations_with_the_gt_segmenter() {
    suite(Some("gt"), 0);
}

#[test]
fn a_failing_expectation_fails_the_suite() {
    let dir = std::env::temp_dir().join(format!("parallax-failing-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The headline scene collides; claiming otherwise must fail with exit code 1.
    let text =
        std::fs::read_to_string("scenes/box_ahead_10ms.toml").unwrap().replace("collided = true", "collided = false");
    std::fs::write(dir.join("wrong.toml"), text).unwrap();
    let out = parallax().args(["test", "--segmenter", "gt"]).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("collided: wanted false, got true"), "{stdout}");
    assert!(stdout.contains("0 of 1 scenes passed"), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_known_failure_that_passes_fails_the_suite_as_xpass() {
    let dir = std::env::temp_dir().join(format!("parallax-xpass-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // With the GT segmenter objects_beside_path passes: a known failure declared for every
    // segmenter is then stale, and the suite says so.
    let text =
        std::fs::read_to_string("scenes/objects_beside_path.toml").unwrap().replace("[expect.segmenter.learned]\n", "");
    std::fs::write(dir.join("stale.toml"), text).unwrap();
    let out = parallax().args(["test", "--segmenter", "gt"]).arg(&dir).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("XPASS") && stdout.contains("known failure now passes: remove `known_failure`"),
        "{stdout}"
    );
    let _ = std::fs::remove_dir_all(dir);
}
