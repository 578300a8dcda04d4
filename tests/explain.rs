//! `parallax explain`: which stage to fix, found by re-running a failed run with one stage at a
//! time at its ideal.

use std::process::Command;

fn explain(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_parallax")).arg("explain").args(args).output().unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into(),
        String::from_utf8_lossy(&o.stderr).into(),
    )
}

#[test]
fn the_papers_10_ms_case_is_fixed_by_the_policy_only() {
    let dir = std::env::temp_dir().join(format!("parallax-explain-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("e.json");
    let (code, out, err) =
        explain(&["scenes/box_ahead_10ms.toml", "--segmenter", "gt", "--json", json.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("collided at 10.00 m/s; cause from ground truth: policy"), "{out}");
    // The depth, the latency: still a collision. Only the policy stops it.
    assert!(out.contains("with       ground-truth depth at the keypoints: collided"), "{out}");
    assert!(out.contains("with       zero response latency: collided"), "{out}");
    assert!(out.contains("verdict    fixed by: the stopping-distance policy\n"), "{out}");
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(e["fixed_by"], serde_json::json!([["policy"]]));
    assert_eq!(e["already_ideal"], serde_json::json!(["segmentation", "sensor"]));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_8_cm_curb_the_learned_segmenter_misses_is_fixed_by_ground_truth_segmentation() {
    // tests/closed_loop.rs's curb: not segmented by the shipped model, a collision at 10 m/s
    // under the stopping-distance policy.
    let dir = std::env::temp_dir().join(format!("parallax-explain-curb-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("curb.toml");
    std::fs::write(
        &scene,
        "name = \"curb-8cm\"\nseed = 1\nduration_s = 3\n[robot]\nspeed = 10\nbrake_friction = 0.8\n\
         [controller]\npolicy = \"stopping-distance\"\n[detector]\nsegmenter = \"learned\"\n[[obstacle]]\n\
         name = \"curb\"\nshape = \"box\"\nsize = [0.3, 1.5, 0.08]\nat = [16.0, 0.0]\n\
         material = { color = [0.45, 0.42, 0.38], texture = \"noise\", scale = 0.08, contrast = 0.6 }\n",
    )
    .unwrap();
    let (code, out, err) = explain(&[scene.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("collided at 10.00 m/s; cause from ground truth: not-segmented"), "{out}");
    assert!(out.contains("ideal      already: the stopping-distance policy"), "{out}");
    assert!(out.contains("verdict    fixed by: ground-truth segmentation\n"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_learned_segmenter_s_nuisance_stop_is_fixed_by_ground_truth_segmentation() {
    // The known failure of the learned segmenter beside the path: its segment bleeds past a
    // cylinder and a border keypoint matches the background.
    let (code, out, err) = explain(&["scenes/objects_beside_path.toml", "--segmenter", "learned"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("nuisance stop"), "{out}");
    assert!(out.contains("with       ground-truth segmentation: ran to its end without a collision — FIXED"), "{out}");
    assert!(out.contains("with       the stopping-distance policy: stopped for nothing"), "{out}");
    assert!(out.lines().any(|l| l.starts_with("verdict    fixed by: ground-truth segmentation")), "{out}");
}

#[test]
fn a_run_that_did_not_fail_has_nothing_to_explain_and_a_wrong_run_id_is_one_line() {
    let (code, out, _) = explain(&["scenes/box_ahead_2ms.toml", "--segmenter", "gt"]);
    assert_eq!(code, 0);
    assert!(out.contains("verdict    nothing to explain: it stopped"), "{out}");
    assert!(!out.contains("with "), "no re-runs: {out}");
    let (code, _, err) = explain(&["tiny/speed=6,policy=thresholds/seed=0", "--plan", "tests/plans/tiny.toml"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.starts_with("error: plan `tiny` has no run `tiny/speed=6,policy=thresholds/seed=0` (the nearest: `tiny/speed=6,policy=threshold/seed=0`)"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn a_run_of_a_plan_is_explained_as_the_sweep_ran_it() {
    // The tiny plan's 6 m/s threshold runs collide (tests/eval.rs): its seed 0, by its id.
    let (code, out, err) = explain(&["tiny/speed=6,policy=threshold/seed=0", "--plan", "tests/plans/tiny.toml"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("explain    `tiny") && out.contains("(seed 0): collided"), "{out}");
    assert!(out.contains("verdict    fixed by: the stopping-distance policy"), "{out}");
}

#[test]
fn eval_explain_says_which_stage_fixes_each_failed_run() {
    let dir = std::env::temp_dir().join(format!("parallax-eval-explain-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let o = Command::new(env!("CARGO_BIN_EXE_parallax"))
        .args(["eval", "tests/plans/tiny.toml", "--explain", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("| which stage fixes it (explain) |"), "{md}");
    let failed: Vec<serde_json::Value> = std::fs::read_to_string(dir.join("results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|r| !r["summary"]["cause"].is_null())
        .collect();
    assert!(!failed.is_empty());
    for r in &failed {
        // Each failed run: its explanation stored with it, and its verdict in its row.
        assert_eq!(r["explained"]["fixed_by"], serde_json::json!([["policy"]]), "{}", r["id"]);
        let row = md.lines().find(|l| l.starts_with(&format!("| {} |", r["id"].as_str().unwrap()))).unwrap();
        assert!(row.ends_with("| fixed by: the stopping-distance policy |"), "{row}");
    }
    // Runs that did not fail carry none.
    assert!(
        std::fs::read_to_string(dir.join("results.jsonl")).unwrap().matches("\"explained\"").count() == failed.len()
    );
    let _ = std::fs::remove_dir_all(dir);
}
