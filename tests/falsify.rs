//! `parallax falsify`: a search for the failures a sweep misses, each shrunk to its simplest
//! concrete scene, with the boundary along every parameter — run as users run it.

use std::path::{Path, PathBuf};
use std::process::Command;

fn parallax(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_parallax")).args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parallax-falsify-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The speed above which the paper's threshold policy cannot stop for a standing box: where
/// the stopping distance (`parallax_control::stopping_distance`, the project's one formula)
/// exceeds the threshold, with and without the frame period (the detection's phase).
fn analytic_boundary(frame_period_s: f64) -> f64 {
    let need = |v: f64| parallax_control::stopping_distance(v, 0.25, frame_period_s, 0.8 * 9.81).total();
    let (mut lo, mut hi) = (0.0, 20.0);
    for _ in 0..60 {
        let mid = (lo + hi) / 2.0;
        if need(mid) > 2.5 { hi = mid } else { lo = mid }
    }
    lo
}

#[test]
fn the_box_ahead_family_fails_above_the_analytic_speed_and_shrinks_to_a_scene_that_fails_its_test() {
    let out = temp("box");
    let o = out.to_str().unwrap();
    let args = [
        "falsify",
        "plans/families/box_ahead.toml",
        "--vary",
        "speed=1..10",
        "--budget",
        "20",
        "--out",
        o,
        "--segmenter",
        "gt",
    ];
    let (code, stdout, stderr) = parallax(&args);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("falsify.json")).unwrap()).unwrap();
    // Found within the 20 runs of the budget.
    let first = f["first_failure"].as_u64().expect("a failure");
    assert!(first <= 20, "{first}");
    assert_eq!(f["runs"]["search"], 20);
    // Shrunk: one obstacle, every value round (a nominal or a rounding), the check it fails.
    let failure = &f["failures"][0];
    assert_eq!(failure["scene"], "failure-1.toml");
    assert_eq!(failure["check"], "collided false");
    assert_eq!(failure["cause"]["cause"], "policy", "{failure}");
    // Which stage to fix: only the policy.
    assert_eq!(failure["explained"]["fixed_by"], serde_json::json!([["policy"]]), "{failure}");
    assert!(stdout.contains("cause: policy; fixed by: the stopping-distance policy"), "{stdout}");
    for v in failure["shrunk"]["values"].as_array().unwrap() {
        if let Some(x) = v["number"].as_f64() {
            assert!(((x * 100.0).round() - x * 100.0).abs() < 1e-9, "not round: {x} in {failure}");
        }
    }
    // The speed boundary, by bisection: within 0.25 m/s of the analytic one. The loop decides
    // once a frame, so the true boundary lies between the analytic speed with one frame period
    // of delay (the worst phase, the project's stopping distance: 4.34 m/s) and without it
    // (4.60 m/s); bisection finds where the failure begins.
    let speed =
        f["boundaries"].as_array().unwrap().iter().find(|b| b["parameter"] == "robot.speed").expect("a speed boundary");
    let edge = &speed["edges"][0];
    assert_eq!(edge["fails"], "above", "{speed}");
    let found = edge["value"].as_f64().unwrap();
    let (worst, best) = (analytic_boundary(0.05), analytic_boundary(0.0));
    assert!((found - worst).abs() <= 0.25, "boundary {found} m/s, analytic {worst:.3} (no frame period: {best:.3})");
    assert!(found > worst - 0.1 && found < best + 0.1, "{found} outside [{worst:.3}, {best:.3}]");
    assert!(stdout.contains("found      failure-1: fails above robot.speed = "), "{stdout}");
    // The box's distance does not matter to a threshold policy's collision.
    let at = f["boundaries"].as_array().unwrap().iter().find(|b| b["parameter"] == "obstacle[0].at[0]").unwrap();
    assert_eq!(at["edges"], serde_json::json!([]), "{at}");

    // The concrete scene: accepted by `check`, reproduced by `run`, failing in a suite.
    let scene = out.join("failure-1.toml");
    let text = std::fs::read_to_string(&scene).unwrap();
    assert!(!text.contains("uniform") && !text.contains("choice") && !text.contains("normal"), "{text}");
    assert!(text.contains("[expect]\ncollided = false"), "{text}");
    let (code, stdout, _) = parallax(&["check", scene.to_str().unwrap()]);
    assert_eq!(code, 0, "{stdout}");
    let (code, stdout, stderr) = parallax(&["run", scene.to_str().unwrap(), "--segmenter", "gt", "--no-record"]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("COLLIDED"), "{stdout}");
    let suite = temp("suite");
    std::fs::copy(&scene, suite.join("failure-1.toml")).unwrap();
    let (code, stdout, _) = parallax(&["test", suite.to_str().unwrap(), "--segmenter", "gt"]);
    assert_eq!(code, 1, "the shrunk scene fails its test: {stdout}");
    std::fs::write(suite.join("failure-1.toml"), format!("{text}known_failure = \"the paper's threshold policy\"\n"))
        .unwrap();
    let (code, stdout, _) = parallax(&["test", suite.to_str().unwrap(), "--segmenter", "gt"]);
    assert_eq!(code, 0, "declared a known failure: {stdout}");
    assert!(stdout.contains("XFAIL"), "{stdout}");

    // The report: the failure, its decisive frame, the boundary plot, the explored space.
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let frame = failure["decisive_frame"]["file"].as_str().unwrap();
    assert!(out.join(frame).is_file(), "{frame}");
    assert!(html.contains(&format!("<img src=\"{frame}\"")), "{html}");
    assert!(html.contains("fails above robot.speed") && html.matches("<svg").count() >= 2, "{html}");

    // The same command again resumes: every run is taken from falsify.jsonl, the answer is the same.
    let lines = std::fs::read_to_string(out.join("falsify.jsonl")).unwrap().lines().count();
    let (code, stdout, stderr) = parallax(&args);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert_eq!(std::fs::read_to_string(out.join("falsify.jsonl")).unwrap().lines().count(), lines);
    let again: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("falsify.json")).unwrap()).unwrap();
    assert_eq!(again, f);
    let _ = std::fs::remove_dir_all(out);
    let _ = std::fs::remove_dir_all(suite);
}

fn bad(args: &[&str]) -> String {
    let (code, stdout, stderr) = parallax(args);
    assert_eq!(code, 2, "{args:?}: {stdout}{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    stderr
}

#[test]
fn bad_input_gets_one_line_and_exit_2() {
    let out = temp("bad");
    let o = out.to_str().unwrap();
    let family = "plans/families/box_ahead.toml";
    let e = bad(&["falsify", family, "--budget", "0", "--out", o]);
    assert!(e.contains("--budget 0"), "{e}");
    let e = bad(&["falsify", "scenes/box_ahead_2ms.toml", "--budget", "5", "--out", o]);
    assert!(e.contains("nothing to vary") && e.contains("--vary"), "{e}");
    let e = bad(&["falsify", family, "--vary", "robot.sped=1..2", "--budget", "5", "--out", o]);
    assert!(e.contains("no such key; did you mean `robot.speed`?"), "{e}");
    let e = bad(&["falsify", family, "--vary", "speed=-5..1", "--budget", "5", "--out", o]);
    assert!(e.contains("--vary speed=-5..1") && e.contains("robot.speed: must be >= 0"), "{e}");
    // clap's own error (and its hint to --help).
    let (code, _, e) = parallax(&["falsify", family, "--vary", "speed=1-10", "--budget", "5", "--out", o]);
    assert_eq!(code, 2);
    assert!(e.lines().next().unwrap().contains("want KEY=LO..HI"), "{e}");
    let e = bad(&["falsify", family, "--set", "controller.polcy=x", "--budget", "5", "--out", o]);
    assert!(e.contains("did you mean `controller.policy`?"), "{e}");
    let e = bad(&["falsify", family, "--set", "controller.policy=fastest", "--budget", "5", "--out", o]);
    assert!(e.contains("policy"), "{e}");
    let e = bad(&["falsify", family, "--vary", "rig.rate_hz=20.2..20.7", "--budget", "5", "--out", o]);
    assert!(e.contains("`rig.rate_hz` takes whole numbers"), "{e}");
    let e = bad(&["falsify", "plans/verdict.toml#nope", "--budget", "5", "--out", o]);
    assert!(e.contains("no family `nope`; it has box-ahead, beside-path"), "{e}");
    let e = bad(&["falsify", "plans/verdict.toml", "--budget", "5", "--out", o]);
    assert!(e.contains("name the family to search, plans/verdict.toml#FAMILY"), "{e}");
    // Nothing was run, nothing half-written.
    assert!(!Path::new(o).join("falsify.json").exists());
    let _ = std::fs::remove_dir_all(out);
}

#[test]
fn a_search_split_into_islands_merges_to_the_same_answer_whichever_order_they_ran_in() {
    let base = [
        "falsify",
        "plans/families/box_ahead.toml",
        "--vary",
        "speed=1..10",
        "--budget",
        "6",
        "--segmenter",
        "gt",
        "--failures",
        "0",
    ];
    let merged = |order: [u64; 2], name: &str| {
        let out = temp(name);
        let o = out.to_str().unwrap().to_owned();
        for k in order {
            let shard = format!("{k}/2");
            let (code, stdout, stderr) = parallax(&[&base[..], &["--out", &o, "--shard", &shard]].concat());
            assert_eq!(code, 0, "{stdout}{stderr}");
            assert!(stdout.contains(&format!("island {k}/2 (seed {k}): 3 runs")), "{stdout}");
            assert!(!out.join("falsify.json").exists(), "an island writes no answer of its own");
        }
        let (code, _, stderr) = parallax(&[&base[..], &["--out", &o, "--merge", "3"]].concat());
        assert_eq!(code, 2, "{stderr}");
        assert!(stderr.contains("no island 0 of 3") && stderr.contains("--shard 0/3"), "{stderr}");
        let (code, stdout, stderr) = parallax(&[&base[..], &["--out", &o, "--merge", "2"]].concat());
        assert_eq!(code, 0, "{stdout}{stderr}");
        let f: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("falsify.json")).unwrap()).unwrap();
        let _ = std::fs::remove_dir_all(out);
        f
    };
    let a = merged([0, 1], "islands-a");
    let b = merged([1, 0], "islands-b");
    assert_eq!(a, b);
    assert_eq!(a["runs"]["search"], 6);
    assert_eq!(a["islands"].as_array().unwrap().len(), 2);
    assert_eq!(a["islands"][1]["seed"], 1);
    assert!(a["first_failure"].as_u64().is_some(), "{a}");
}

#[test]
fn a_plan_family_is_searched_over_its_distributions_and_its_sweep_cells() {
    let out = temp("plan");
    let o = out.to_str().unwrap();
    let args =
        ["falsify", "tests/plans/tiny.toml", "--budget", "4", "--out", o, "--segmenter", "gt", "--failures", "0"];
    let (code, stdout, stderr) = parallax(&args);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("space      sweep cell from the plan's [sweep]"), "{stdout}");
    let f: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("falsify.json")).unwrap()).unwrap();
    let cell = f["space"].as_array().unwrap().last().unwrap();
    let items: Vec<&str> = cell["domain"]["items"].as_array().unwrap().iter().map(|i| i.as_str().unwrap()).collect();
    assert_eq!(
        items,
        [
            "policy = threshold, speed = 2.0",
            "policy = stopping-distance, speed = 2.0",
            "policy = threshold, speed = 6.0",
            "policy = stopping-distance, speed = 6.0"
        ]
    );
    let _ = std::fs::remove_dir_all(out);
}
