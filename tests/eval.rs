//! `parallax eval`: sharded runs merge into exactly the unsharded result; resuming redoes
//! nothing; the report carries the verdict, Table 1 and plots.

use std::path::Path;
use std::process::Command;

const PLAN: &str = "tests/plans/tiny.toml";

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

fn eval(out: &Path, extra: &[&str]) -> String {
    let o = parallax().args(["eval", PLAN, "--out"]).arg(out).args(extra).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    stdout
}

/// The records of a results file without what measures the machine (wall-clock times).
fn content(path: &Path) -> Vec<serde_json::Value> {
    let mut records: Vec<serde_json::Value> =
        std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    for r in &mut records {
        let s = r["summary"].as_object_mut().unwrap();
        for k in ["wall_time_s", "realtime_factor", "median", "startup_s"] {
            s.remove(k);
        }
        if let Some(b) = s.get_mut("baseline").and_then(|b| b.as_object_mut()) {
            b.remove("time_s");
            b.remove("detector_time_s");
        }
    }
    records.sort_by_key(|r| r["index"].as_u64());
    records
}

#[test]
fn four_shards_merged_equal_one_unsharded_run() {
    let dir = std::env::temp_dir().join(format!("parallax-eval-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let (whole, shards, merged) = (dir.join("whole"), dir.join("shards"), dir.join("merged"));

    let out = eval(&whole, &[]);
    assert!(out.contains("8 runs in the plan, 8 in shard 0/1 (0 already done)"), "{out}");
    for k in 0..4 {
        if k == 1 {
            // Shard 1 comes from a Kubernetes Indexed Job's environment instead of the flag.
            let o = parallax()
                .args(["eval", PLAN, "--out"])
                .arg(&shards)
                .env("JOB_COMPLETION_INDEX", "1")
                .env("JOB_COMPLETIONS", "4")
                .output()
                .unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        } else {
            eval(&shards, &["--shard", &format!("{k}/4")]);
        }
    }
    for k in 0..4 {
        assert_eq!(content(&shards.join(format!("results-{k}-of-4.jsonl"))).len(), 2, "shard {k}");
    }
    let m = parallax()
        .args(["eval", "merge"])
        .arg(&shards)
        .arg("--out")
        .arg(&merged)
        .args(["--plan", PLAN])
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    // Three of the four shards: the merge names what is missing and refuses to report.
    let partial = dir.join("partial");
    let only3: Vec<std::path::PathBuf> = (0..3).map(|k| dir.join(format!("shard-{k}"))).collect();
    for (k, d) in only3.iter().enumerate() {
        std::fs::create_dir_all(d).unwrap();
        for f in [format!("results-{k}-of-4.jsonl"), "plan.sha256".into()] {
            std::fs::copy(shards.join(&f), d.join(&f)).unwrap();
        }
    }
    let m = parallax()
        .args(["eval", "merge"])
        .args(&only3)
        .arg("--out")
        .arg(&partial)
        .args(["--plan", PLAN])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.starts_with("error: 2 of 8 runs of plan `tiny` are missing: tiny/")
            && stderr.contains("rerun --shard 3/4 of plan `tiny`")
            && stderr.contains("--allow-partial"),
        "{stderr}"
    );
    assert!(!partial.join("report.md").exists(), "no report presented as whole");
    assert!(!partial.join("results.jsonl").exists(), "no partial results presented as whole");
    // Another plan's results under the same run ids (a longer duration) are refused.
    let other = dir.join("other.toml");
    let text = std::fs::read_to_string(PLAN).unwrap().replace("seeds = 2", "seeds = 2\nduration_s = 9.0");
    std::fs::write(
        &other,
        text.replace("tiny_family.toml", &format!("{}/tests/plans/tiny_family.toml", env!("CARGO_MANIFEST_DIR"))),
    )
    .unwrap();
    let m = parallax()
        .args(["eval", "merge"])
        .arg(&shards)
        .arg("--out")
        .arg(dir.join("wrong"))
        .arg("--plan")
        .arg(&other)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&m.stderr);
    assert_eq!(m.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds results of a different plan") && stderr.contains("--any-plan"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "one line: {stderr}");
    assert!(!dir.join("wrong").join("results.jsonl").exists());
    // Told to, it merges them: the plan's run ids are all there.
    let m = parallax()
        .args(["eval", "merge"])
        .arg(&shards)
        .arg("--out")
        .arg(dir.join("told"))
        .arg("--plan")
        .arg(&other)
        .arg("--any-plan")
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    assert_eq!(content(&dir.join("told").join("results.jsonl")).len(), 8);
    let m = parallax()
        .args(["eval", "merge"])
        .args(&only3)
        .arg("--out")
        .arg(&partial)
        .args(["--plan", PLAN, "--allow-partial"])
        .output()
        .unwrap();
    assert!(m.status.success(), "{}", String::from_utf8_lossy(&m.stderr));
    assert!(std::fs::read_to_string(partial.join("report.md")).unwrap().contains("PARTIAL: 2 of 8 runs missing."));

    let (a, b) = (content(&whole.join("results.jsonl")), content(&merged.join("results.jsonl")));
    assert_eq!(a.len(), 8);
    assert_eq!(a, b, "merged shards differ from the unsharded run");
    // Byte for byte once re-serialised (floats round-trip exactly: serde_json float_roundtrip).
    let bytes = |v: &[serde_json::Value]| v.iter().map(|r| serde_json::to_string(r).unwrap()).collect::<Vec<_>>();
    assert_eq!(bytes(&a), bytes(&b));

    // Resuming: everything is done, nothing is appended.
    let out = eval(&whole, &[]);
    assert!(out.contains("(8 already done), 0 run"), "{out}");
    assert_eq!(content(&whole.join("results.jsonl")).len(), 8);

    let md = std::fs::read_to_string(merged.join("report.md")).unwrap();
    assert!(md.contains("## Safety verdict") && md.contains("## Table 1") && md.contains("95 % CI"), "{md}");
    report_agrees_with_results(&md, &merged.join("results.jsonl"));
    let html = std::fs::read_to_string(merged.join("report.html")).unwrap();
    assert!(html.matches("<svg").count() >= 4 && html.contains("data:image/png;base64,"), "plots and a sample frame");
    assert!(
        html.contains("Object depth error vs true range") && md.contains("| 2–4 m |"),
        "the depth-fidelity plot and table"
    );
    assert!(!html.contains("src=\"http") && !html.contains("<script") && !html.contains("<link"), "self-contained");
    // Every section is there, rendered: the verdict as a colour-coded matrix, no raw Markdown.
    for section in [
        "<h2>Safety verdict</h2>",
        "<h2>Table 1",
        "<h2>Depth fidelity",
        "<h2>Sweep cells",
        "<h2>Failures",
        "<h2>Plots</h2>",
    ] {
        assert!(html.contains(section), "{section} missing");
    }
    assert!(html.contains("<table class=\"verdict\">") && html.matches("<td class=\"").count() >= 4, "verdict matrix");
    // The failure gallery: each failed run's decisive frame, re-created at the time its cause
    // names (every cause once before any twice, at most 12).
    let failed: Vec<serde_json::Value> =
        content(&merged.join("results.jsonl")).into_iter().filter(|r| !r["summary"]["cause"].is_null()).collect();
    assert!(!failed.is_empty(), "the tiny plan has failures to show");
    let (_, gallery) = html.split_once("<h2>Failure gallery").expect("a failure gallery");
    assert_eq!(gallery.matches("<figure>").count(), failed.len().min(12), "one frame per failed run");
    for r in failed.iter().take(12) {
        let t = r["summary"]["cause"]["time"].as_f64().unwrap();
        let caption = format!("{}: {} (", r["id"].as_str().unwrap(), r["summary"]["cause"]["cause"].as_str().unwrap());
        let at = gallery.find(&caption).unwrap_or_else(|| panic!("{caption} not in the gallery"));
        assert!(gallery[at..].contains(&format!("at t = {t:.2} s")), "{caption}: the frame of the decisive time");
    }
    assert!(!html.contains("###") && !html.contains("**") && !html.contains("<p>- "), "raw Markdown left in the HTML");
    assert!(!html.contains('`') && !html.contains("*Stopping"), "raw Markdown left in the HTML");
    // The pictures came with the merge: every one a record names is in the merged folder.
    for r in content(&merged.join("results.jsonl")) {
        for shot in ["first_frame", "decisive_frame"] {
            if let Some(file) = r[shot]["file"].as_str() {
                assert!(merged.join(file).is_file(), "{file} of {} not merged", r["id"]);
            }
        }
        assert_eq!(r["decisive_frame"].is_null(), r["summary"]["cause"].is_null(), "a failed run keeps its frame");
    }

    // Re-writing the reports from the folders alone: no renderer may open (the backend named
    // is none there is, and no Vulkan or GL driver can be found), and the report is the same.
    for folder in [&merged, &whole] {
        let (md, html) = (folder.join("report.md"), folder.join("report.html"));
        let (md_then, html_then) = (std::fs::read(&md).unwrap(), std::fs::read(&html).unwrap());
        std::fs::remove_file(&md).unwrap();
        std::fs::remove_file(&html).unwrap();
        let o = parallax()
            .args(["eval", "report"])
            .arg(folder)
            .env("PARALLAX_BACKEND", "nowhere")
            .env("VK_ICD_FILENAMES", "/nonexistent.json")
            .env("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent.json")
            .env("PARALLAX_MODEL", "/nonexistent.onnx")
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("verdict    tiny 6 m/s, threshold 2.5 m (gt): 2/2 collided")
        );
        assert!(std::fs::read(&md).unwrap() == md_then, "{}: report.md differs", folder.display());
        assert!(std::fs::read(&html).unwrap() == html_then, "{}: report.html differs", folder.display());
    }
    // A folder without the sweep's header: one line saying what to do, exit 2.
    let o = parallax().args(["eval", "report"]).arg(&only3[0]).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("sweep.json") && stderr.contains("parallax eval PLAN --out"), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_bad_plan_is_one_clear_error() {
    let dir = std::env::temp_dir().join(format!("parallax-badplan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("p.toml"), "name = \"x\"\nseeds = 2\n[[family]]\nname = \"f\"\nscene = \"missing.toml\"\n")
        .unwrap();
    let o = parallax().args(["eval"]).arg(dir.join("p.toml")).arg("--out").arg(dir.join("out")).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr.contains("family `f`") && stderr.contains("cannot read scene file"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

/// The exit code comes from the error: a model the plan names that is not there is the
/// user's to fix (2), an output that cannot be written is a failure while running (3).
#[test]
fn an_eval_error_carries_its_own_exit_code() {
    let dir = std::env::temp_dir().join(format!("parallax-evalexit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/box_ahead_2ms.toml");
    let plan = |sweep: &str| {
        format!("name = \"x\"\nseeds = 1\nduration_s = 0.2\n[[family]]\nname = \"f\"\nscene = {scene:?}\n{sweep}")
    };
    std::fs::write(dir.join("model.toml"), plan("[sweep]\nsegmenter = [\"no-such-model.onnx\"]\n")).unwrap();
    let o = parallax().args(["eval"]).arg(dir.join("model.toml")).arg("--out").arg(dir.join("a")).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no-such-model.onnx"), "{stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert_eq!(stderr.matches("not found").count(), 1, "said once: {stderr}");
    // The output folder is a file: it cannot be made.
    std::fs::write(dir.join("plain.toml"), plan("")).unwrap();
    std::fs::write(dir.join("taken"), "a file").unwrap();
    let o = parallax().args(["eval"]).arg(dir.join("plain.toml")).arg("--out").arg(dir.join("taken")).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{stderr}");
    assert!(stderr.contains("taken"), "{stderr}");
    assert_eq!(stderr.matches("File exists").count(), 1, "said once: {stderr}");
    let _ = std::fs::remove_dir_all(dir);
}

/// The report's sweep-cell table against results.jsonl read as raw JSON, cell by cell: runs,
/// collisions and nuisance stops.
fn report_agrees_with_results(md: &str, results: &Path) {
    use std::collections::BTreeMap;
    type Key = (String, String, String, String);
    let mut truth: BTreeMap<Key, (u64, u64, u64)> = BTreeMap::new();
    for line in std::fs::read_to_string(results).unwrap().lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        let key = (
            r["family"].as_str().unwrap().to_owned(),
            format!("{} m/s", r["speed"].as_f64().unwrap()),
            // The report names a threshold policy with its threshold.
            match r["policy"].as_str().unwrap() {
                "threshold" => format!("threshold {} m", r["threshold_m"].as_f64().unwrap()),
                p => p.to_owned(),
            },
            r["summary"]["segmenter"].as_str().unwrap().to_owned(),
        );
        let e = truth.entry(key).or_default();
        e.0 += 1;
        e.1 += (r["summary"]["outcome"]["kind"] == "collided") as u64;
        e.2 += r["summary"]["nuisance_brake"].as_bool().unwrap() as u64;
    }
    let table = md.split("## Sweep cells").nth(1).expect("a sweep-cell table").split("\n## ").next().unwrap();
    let mut reported: BTreeMap<Key, (u64, u64, u64)> = BTreeMap::new();
    for row in table.lines().filter(|l| l.starts_with("| ") && !l.starts_with("| family") && !l.starts_with("| ---")) {
        let c: Vec<&str> = row.trim_matches('|').split('|').map(str::trim).collect();
        let key = (c[0].to_owned(), c[1].to_owned(), c[2].to_owned(), c[4].to_owned());
        reported.insert(key, (c[5].parse().unwrap(), c[6].parse().unwrap(), c[12].parse().unwrap()));
    }
    assert_eq!(reported, truth, "report.md's cells against results.jsonl");
    assert!(truth.values().any(|v| v.1 > 0), "the tiny plan has collisions to count: {truth:?}");
}

#[test]
fn a_folder_of_another_plan_is_refused_unless_forced() {
    let dir = std::env::temp_dir().join(format!("parallax-fingerprint-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run =
        |plan: &str, extra: &[&str]| parallax().args(["eval", plan, "--out"]).arg(&dir).args(extra).output().unwrap();
    assert!(run("tests/plans/exit_stress.toml", &[]).status.success());
    assert!(run("tests/plans/exit_stress.toml", &[]).status.success(), "the same plan resumes");
    let o = run(PLAN, &[]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("holds results of a different plan") && stderr.contains("--force"), "{stderr}");
    assert_eq!(content(&dir.join("results.jsonl")).len(), 4, "nothing mixed in");
    let o = run(PLAN, &["--force"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let runs = content(&dir.join("results.jsonl"));
    assert_eq!(runs.len(), 8, "only the tiny plan's runs");
    assert!(runs.iter().all(|r| r["family"] == "tiny" && r["id"].as_str().unwrap().contains(",policy=")));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn fail_unless_safe_gates_on_every_cell_and_prints_one_verdict_line_each() {
    let dir = std::env::temp_dir().join(format!("parallax-eval-gate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let run = |plan: &str, out: &str, extra: &[&str]| {
        parallax().args(["eval", plan, "--out"]).arg(dir.join(out)).args(extra).output().unwrap()
    };
    // The tiny plan collides at 6 m/s under the paper's threshold: exit 1, and why.
    let o = run(PLAN, "tiny", &["--fail-unless-safe"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(stdout.lines().filter(|l| l.starts_with("verdict    tiny ")).count(), 4, "{stdout}");
    assert!(stdout.contains("verdict    tiny 6 m/s, threshold 2.5 m (gt): 2/2 collided (100 %"), "{stdout}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("--fail-unless-safe: 4 of 4 cells are not shown safe"));
    // Without the flag the same verdict prints and the command succeeds (resuming: no run redone).
    let o = run(PLAN, "tiny", &[]);
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("(8 already done)"));
    // A plan that meets its target passes the gate.
    let o = run("tests/plans/safe.toml", "safe", &["--fail-unless-safe"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout.contains("safe       1 of 1 cells keep the collision rate below 50 %"), "{stdout}");
    // One safe cell of two is not enough.
    let o = run("tests/plans/mixed.toml", "mixed", &["--fail-unless-safe"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("safe       1 of 2 cells"), "{stdout}");
    // A shard cannot decide: bad input, nothing run.
    let o = run(PLAN, "shard", &["--fail-unless-safe", "--shard", "0/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("pass it to `parallax eval merge"));
    assert!(!dir.join("shard").exists(), "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}
