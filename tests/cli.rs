//! The `parallax` program as a user runs it.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

#[test]
fn bad_scenes_give_one_line_file_line_col_errors() {
    let mut n = 0;
    for entry in std::fs::read_dir("tests/bad_scenes").unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let expect = text.lines().next().unwrap().strip_prefix("# expect: ").expect("first line: # expect: MESSAGE");
        let out = parallax()
            .current_dir("tests")
            .arg("run")
            .arg(path.strip_prefix("tests").unwrap())
            .arg("--no-record")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{}: {stderr}", path.display());
        assert_eq!(stderr.trim_end(), format!("error: {expect}"), "{}", path.display());
        assert!(!stderr.contains("panicked"));
        n += 1;
    }
    assert!(n >= 30, "corpus has {n} scenes");
}

#[test]
fn check_reports_every_bad_file_with_a_caret() {
    let mut files: Vec<_> = std::fs::read_dir("tests/bad_scenes").unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let out = parallax()
        .current_dir("tests")
        .arg("check")
        .args(files.iter().map(|p| p.strip_prefix("tests").unwrap()))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"));
    let errors: Vec<&str> = stderr.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(errors.len(), files.len() + 1, "{stderr}");
    assert_eq!(errors.last(), Some(&format!("error: {0} of {0} scene files have errors", files.len()).as_str()));
    // Each positioned error is followed by its source line and a caret line.
    let negative = stderr.split("error: ").find(|e| e.starts_with("bad_scenes/negative_size.toml")).unwrap();
    assert_eq!(negative.lines().skip(1).collect::<Vec<_>>(), ["4 | size = [1, -2, 3]", "  |            ^^"]);
    let good = parallax().args(["check", "scenes/box_ahead_10ms.toml"]).output().unwrap();
    assert!(good.status.success());
    assert_eq!(
        String::from_utf8_lossy(&good.stdout).trim(),
        "scenes/box_ahead_10ms.toml: ok (1 obstacles, has [expect])"
    );
    // --map draws the scene from above, its distributions as further draws.
    let map = std::env::temp_dir().join(format!("parallax-map-{}.svg", std::process::id()));
    let out = parallax()
        .args(["check", "plans/families/box_ahead.toml", "--draws", "5", "--map"])
        .arg(&map)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("(5 further draws)"));
    let svg = std::fs::read_to_string(&map).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("box-ahead: top view"), "{svg}");
    let _ = std::fs::remove_file(&map);
}

#[test]
fn missing_scene_file_is_a_clear_error() {
    let out = parallax().args(["run", "no/such/scene.toml"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.starts_with("error: no/such/scene.toml: cannot read scene file"), "{stderr}");
}

#[test]
fn run_prints_the_outcome_and_writes_the_recording() {
    let dir = std::env::temp_dir().join(format!("parallax-cli-{}", std::process::id()));
    let out_path = dir.join("box.mcap");
    let out = parallax().args(["run", "scenes/box_ahead_10ms.toml", "--out"]).arg(&out_path).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("outcome    COLLIDED at t = 1.14"), "{stdout}");
    // The one stopping-distance formula (parallax_control::stopping_distance): 10 m/s over
    // 250 ms latency + one 50 ms frame, then 100/(2·0.8·9.81) m of braking.
    assert!(stdout.contains("needs 9.37 m (3.00 m over latency + one frame, 6.37 m braking at 0.80 g)"), "{stdout}");
    assert!(stdout.contains("stages     per frame, medians: render "), "{stdout}");
    // The size it prints is the file's.
    let mb = std::fs::metadata(&out_path).unwrap().len() as f64 / 1e6;
    assert!(stdout.contains(&format!("{} ({mb:.1} MB, ", out_path.display())), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Sends `signal` to a running child and waits for it: its exit code, stdout and stderr.
fn signal_and_wait(child: std::process::Child, signal: i32) -> (Option<i32>, String, String) {
    // SAFETY: sending a signal to our own child process, which is still running.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
    let out = child.wait_with_output().unwrap();
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

/// Starts `parallax run` on a long slow scene recording into `dir`, and waits until its
/// partial recording holds a few flushed batches of frames.
fn start_long_run(dir: &std::path::Path) -> (std::process::Child, std::path::PathBuf) {
    std::fs::create_dir_all(dir).unwrap();
    let scene = dir.join("long.toml");
    std::fs::write(&scene, "duration_s = 60\n[robot]\nspeed = 0.5\n[detector]\nsegmenter = \"gt\"\n").unwrap();
    let rec = dir.join("long.mcap");
    let child = parallax()
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&rec)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Named so that tools going by the extension open it.
    let partial = dir.join("long.partial.mcap");
    let start = Instant::now();
    while std::fs::metadata(&partial).map_or(0, |m| m.len()) < 8 << 20 {
        assert!(start.elapsed() < Duration::from_secs(60), "no recording appeared");
        std::thread::sleep(Duration::from_millis(50));
    }
    (child, rec)
}

#[test]
fn a_killed_run_leaves_a_partial_recording_that_replay_reads() {
    let dir = std::env::temp_dir().join(format!("parallax-kill-{}", std::process::id()));
    let (mut child, rec) = start_long_run(&dir);
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!rec.exists(), "an unfinished run is never given the final name");
    let partial = dir.join("long.partial.mcap");
    let out = parallax().arg("replay").arg(&partial).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    let recovered: u64 = stdout
        .split("unfinished recording (the run was killed before it ended): ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(recovered >= 10, "at least one flushed batch of frames: {recovered}");
    assert!(stdout.contains(&format!("{recovered} of {recovered} frames identical")), "{stdout}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn ctrl_c_and_sigterm_finish_the_recording_and_exit_128_plus_the_signal() {
    for (signal, code, name) in [(libc::SIGINT, 130, "SIGINT"), (libc::SIGTERM, 143, "SIGTERM")] {
        let dir = std::env::temp_dir().join(format!("parallax-{name}-{}", std::process::id()));
        let (child, rec) = start_long_run(&dir);
        let (status, stdout, stderr) = signal_and_wait(child, signal);
        assert_eq!(status, Some(code), "{name}: {stderr}");
        assert!(stderr.trim_end().ends_with(&format!("{} holds the run up to there", rec.display())), "{stderr}");
        assert!(stderr.contains(&format!("error: interrupted by {name} at t = ")), "{stderr}");
        assert!(stdout.contains("outcome    INTERRUPTED at t = "));
        // A finished file under its final name, its summary saying how the run ended.
        assert!(rec.exists() && !dir.join("long.partial.mcap").exists());
        let r = parallax_record::read::Recording::open(&rec).unwrap();
        assert!(!r.unfinished);
        let bytes = std::fs::read(&rec).unwrap();
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary section");
        let index = summary.metadata_indexes.iter().find(|m| m.name == "run_summary").expect("run_summary");
        let meta = mcap::read::metadata(&bytes, index).unwrap();
        assert!(meta.metadata.values().any(|v| v.contains("interrupted")), "{:?}", meta.metadata);
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn ctrl_c_stops_an_eval_between_runs_and_the_same_command_resumes() {
    let dir = std::env::temp_dir().join(format!("parallax-eval-int-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Three runs of 20 simulated seconds each (a slow robot, nothing in its way).
    std::fs::write(
        dir.join("family.toml"),
        "duration_s = 20\n[robot]\nspeed = 0.5\n[rig]\nwidth = 160\nheight = 120\n[detector]\nsegmenter = \"gt\"\n",
    )
    .unwrap();
    let plan = dir.join("plan.toml");
    std::fs::write(&plan, "name = \"slow\"\nseeds = 3\n[[family]]\nname = \"slow\"\nscene = \"family.toml\"\n")
        .unwrap();
    let out = dir.join("out");
    let eval = || {
        let mut c = parallax();
        c.arg("eval").arg(&plan).arg("--out").arg(&out).args(["--jobs", "1"]);
        c.stdout(Stdio::piped()).stderr(Stdio::piped());
        c
    };
    let child = eval().spawn().unwrap();
    let results = out.join("results.jsonl");
    let start = Instant::now();
    while std::fs::read_to_string(&results).map_or(0, |t| t.lines().count()) < 1 {
        assert!(start.elapsed() < Duration::from_secs(120), "no run finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    let (status, _, stderr) = signal_and_wait(child, libc::SIGINT);
    assert_eq!(status, Some(130), "{stderr}");
    let line = stderr.lines().last().unwrap_or_default();
    assert!(
        line.starts_with("error: interrupted by SIGINT with ") && line.ends_with("(no report written)"),
        "{stderr}"
    );
    let kept = std::fs::read_to_string(&results).unwrap();
    assert!((1..3).contains(&kept.lines().count()), "the run in flight is not written:\n{kept}");
    for l in kept.lines() {
        assert!(serde_json::from_str::<serde_json::Value>(l).is_ok(), "a whole record: {l}");
    }
    assert!(!out.join("report.md").exists(), "nothing reported for a part of the plan");
    // The same command carries on and finishes the plan.
    let resumed = eval().output().unwrap();
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    let stdout = String::from_utf8_lossy(&resumed.stdout);
    assert!(stdout.contains(&format!("({} already done)", kept.lines().count())), "{stdout}");
    assert_eq!(std::fs::read_to_string(&results).unwrap().lines().count(), 3);
    assert!(out.join("report.md").exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn ctrl_c_stops_a_suite_without_writing_its_junit() {
    let dir = std::env::temp_dir().join(format!("parallax-test-int-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let junit = dir.join("suite.xml");
    let child = parallax()
        .args(["test", "scenes", "--jobs", "1", "--segmenter", "gt", "--junit"])
        .arg(&junit)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The suite takes far longer than this on any machine: it is stopped part-way.
    std::thread::sleep(Duration::from_secs(3));
    let (status, _, stderr) = signal_and_wait(child, libc::SIGTERM);
    assert_eq!(status, Some(143), "{stderr}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: interrupted by SIGTERM after ") && last.ends_with("suite.xml not written"),
        "{stderr}"
    );
    assert!(!junit.exists(), "no JUnit for a suite that did not run to its end");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn missing_onnx_runtime_is_a_clear_error() {
    let out = parallax()
        .args(["run", "scenes/box_ahead_10ms.toml", "--no-record", "--segmenter", "learned"])
        .env("ORT_DYLIB_PATH", "/no/such/libonnxruntime.so")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3), "a setup failure while running");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.trim_end(),
        "error: ONNX Runtime 1.32.0: ORT_DYLIB_PATH=/no/such/libonnxruntime.so is not a file: point it at libonnxruntime.so.1.32.0, or unset it to fetch the pinned wheel"
    );
}

#[test]
fn degenerate_arguments_get_one_line_errors_not_panics() {
    // Every subcommand with zero, negative and huge numbers, empty and wrong files and
    // mismatched sizes: one `error:` line (clap adds only its `--help` hint), exit code 2
    // (bad input, README "Exit codes"), no panic, nothing written.
    let dir = std::env::temp_dir().join(format!("parallax-degenerate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("empty_folder")).unwrap();
    let f = |name: &str| dir.join(name).to_string_lossy().into_owned();
    std::fs::write(f("empty"), "").unwrap();
    std::fs::write(f("text.png"), "not an image").unwrap();
    std::fs::write(f("garbage.toml"), "\u{0}\u{1} = = [").unwrap();
    std::fs::write(f("calib.txt"), "cam0=[100 0 2; 0 100 2; 0 0 1]\nbaseline=100\nndisp=4\n").unwrap();
    std::fs::write(f("calib0.txt"), "cam0=[100 0 2; 0 100 2; 0 0 1]\nbaseline=100\nndisp=0\n").unwrap();
    for (name, side) in [("a.png", 8), ("b.png", 8), ("small.png", 5)] {
        image::save_buffer(f(name), &vec![128u8; side * side], side as u32, side as u32, image::ColorType::L8).unwrap();
    }
    let pair = |l: &str, r: &str, c: &str| -> Vec<String> {
        vec!["--left".into(), f(l), "--right".into(), f(r), "--calib".into(), f(c)]
    };
    let good = pair("a.png", "b.png", "calib.txt");
    let stereo = |extra: &[&str], p: Vec<String>| -> Vec<String> {
        let mut v: Vec<String> = vec!["stereo".into(), "--out".into(), f("d.pfm")];
        v.extend(p);
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let detect = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = vec!["detect".into(), "--out".into(), f("m.png"), "--segmentation".into(), f("a.png")];
        v.extend(good.clone());
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let words = |a: &[&str]| a.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let out = f("out");
    let cases: Vec<Vec<String>> = vec![
        words(&["test", "--jobs", "0"]),
        words(&["test", "--jobs", "100000"]),
        words(&["test", &f("empty_folder")]),
        words(&["eval", "plans/example.toml", "--out", &out, "--jobs", "0"]),
        words(&["eval", &f("empty"), "--out", &out]),
        words(&["eval", &f("garbage.toml"), "--out", &out]),
        words(&["eval", "merge", &f("no_such_folder"), "--out", &out]),
        words(&["eval", "plans/example.toml"]),
        words(&["bench", "--frames", "0"]),
        words(&["bench", "--frames", "99999999999999999999999"]),
        words(&["run", &f("garbage.toml"), "--no-record"]),
        words(&["run", &f("missing.toml"), "--no-record"]),
        words(&["run", "scenes/box_ahead_2ms.toml", "--no-record", "--segmenter", &f("text.png")]),
        words(&["run", "scenes/box_ahead_2ms.toml", "--no-record", "--threads", "0"]),
        words(&["snapshot", &f("garbage.toml"), "--out", &out]),
        words(&["check", "scenes/box_ahead_2ms.toml", "scenes/box_ahead_10ms.toml", "--map", &f("m.svg")]),
        words(&["replay", &f("empty")]),
        words(&["replay", &f("text.png")]),
        words(&["replay", "x.mcap", "--min-identical", "95"]),
        words(&["replay", "x.mcap", "--min-identical", "-0.5"]),
        words(&["panoptic-eval", "--count", "0"]),
        words(&["dataset", "--out", &out, "--count", "0", "--seed", "1"]),
        words(&["dataset", "--out", &out, "--count", "1", "--seed", "1", "--min-objects", "5", "--max-objects", "2"]),
        stereo(&["--window", "16"], good.clone()),
        stereo(&["--window", "0"], good.clone()),
        stereo(&["--max-disparity", "0"], good.clone()),
        stereo(&["--max-disparity", "-3"], good.clone()),
        stereo(&["--threshold", "-1"], good.clone()),
        stereo(&["--threshold", "nan"], good.clone()),
        stereo(&["--repeat", "0"], good.clone()),
        stereo(&[], pair("empty", "b.png", "calib.txt")),
        stereo(&[], pair("text.png", "b.png", "calib.txt")),
        stereo(&[], pair("a.png", "small.png", "calib.txt")),
        stereo(&[], pair("a.png", "b.png", "calib0.txt")),
        stereo(&[], pair("a.png", "b.png", "empty")),
        stereo(&[], pair("a.png", "b.png", "missing.txt")),
        detect(&["--max-disparity", "0"]),
        detect(&["--window", "63"]),
        detect(&["--threshold", "0"]),
        {
            let mut v = detect(&[]);
            v[4] = f("small.png");
            v
        },
    ];
    for args in &cases {
        let o = parallax().args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        let lines: Vec<&str> =
            stderr.lines().filter(|l| !l.trim().is_empty() && !l.starts_with("For more information")).collect();
        assert!(lines.len() == 1 && lines[0].starts_with("error: "), "{args:?}: {stderr}");
    }
    for written in ["out", "d.pfm", "m.png"] {
        assert!(!dir.join(written).exists(), "{written} was written");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_shipped_model_is_found_from_any_directory() {
    // The learned segmenter is built into the binary: a run from elsewhere needs no files.
    let elsewhere = std::env::temp_dir();
    let scene = std::env::current_dir().unwrap().join("scenes/box_ahead_2ms.toml");
    let out = parallax().current_dir(&elsewhere).arg("run").arg(&scene).arg("--no-record").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("segmenter learned:panoptic.onnx") && stdout.contains("STOPPED"), "{stdout}");
    // PARALLAX_MODEL replaces it, and a missing file says so in one line.
    let out = parallax()
        .current_dir(&elsewhere)
        .env("PARALLAX_MODEL", "/no/such/model.onnx")
        .arg("run")
        .arg(&scene)
        .arg("--no-record")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "bad input: {stderr}");
    assert!(stderr.contains("model /no/such/model.onnx not found") && stderr.trim().lines().count() == 1, "{stderr}");
}

#[test]
fn a_model_that_breaks_the_contract_is_bad_input_before_anything_runs() {
    let dir = std::env::temp_dir().join(format!("parallax-bad-model-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out_file = dir.join("r.mcap");
    let out = parallax()
        .args([
            "run",
            "scenes/box_ahead_2ms.toml",
            "--segmenter",
            "crates/panoptic/tests/fixtures/offset_of_rank_3.onnx",
        ])
        .arg("--out")
        .arg(&out_file)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "bad input: {stderr}");
    assert_eq!(stderr.trim().lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("error: model ") && stderr.contains("output `offset` has shape [2, 240, 320]"),
        "{stderr}"
    );
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "nothing written");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run`'s policy line gives the reach the controller brakes at: with the deceleration the
/// scene has it assume (`controller.decel`), not the one braking really gives.
#[test]
fn run_prints_the_reach_the_controller_brakes_at() {
    let dir = std::env::temp_dir().join(format!("parallax-reach-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("sd.toml");
    std::fs::write(
        &scene,
        "duration_s = 0.2\n[robot]\nspeed = 10.0\n[controller]\npolicy = \"stopping-distance\"\ndecel = 4.0\n[detector]\nsegmenter = \"gt\"\n",
    )
    .unwrap();
    let o = parallax().arg("run").arg(&scene).output().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}{}", String::from_utf8_lossy(&o.stderr));
    // 10 m/s: 3.0 m over latency and a frame + 100/8 = 12.5 m braking at 4 m/s² + 0.5 m.
    assert!(out.contains("(reach 16.00 m at 10.0 m/s for a standing one)"), "{out}");
    // The physics line stays the physical need (0.8 g).
    assert!(out.contains("stopping from 10.0 m/s needs 9.37 m"), "{out}");
    let _ = std::fs::remove_dir_all(dir);
}
