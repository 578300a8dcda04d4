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
    assert_eq!(errors.len(), files.len(), "{stderr}");
    // Each positioned error is followed by its source line and a caret line.
    let negative = stderr.split("error: ").find(|e| e.starts_with("bad_scenes/negative_size.toml")).unwrap();
    assert_eq!(negative.lines().skip(1).collect::<Vec<_>>(), ["4 | size = [1, -2, 3]", "  |            ^^"]);
    let good = parallax().args(["check", "scenes/box_ahead_10ms.toml"]).output().unwrap();
    assert!(good.status.success());
    assert_eq!(
        String::from_utf8_lossy(&good.stdout).trim(),
        "scenes/box_ahead_10ms.toml: ok (1 obstacles, has [expect])"
    );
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
    assert!(stdout.contains("detector   "), "{stdout}");
    assert!(out_path.exists());
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn a_killed_run_leaves_a_readable_partial_recording() {
    let dir = std::env::temp_dir().join(format!("parallax-kill-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = dir.join("long.toml");
    std::fs::write(&scene, "duration_s = 60\n[robot]\nspeed = 0.5\n").unwrap();
    let rec = dir.join("long.mcap");
    let partial = dir.join("long.mcap.partial");
    let mut child = parallax()
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&rec)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for a few flushes (every 10 frames), then kill without warning.
    let start = Instant::now();
    while std::fs::metadata(&partial).map_or(0, |m| m.len()) < 8 << 20 {
        assert!(start.elapsed() < Duration::from_secs(60), "no recording appeared");
        std::thread::sleep(Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(!rec.exists(), "an unfinished run is never given the final name");
    let bytes = std::fs::read(&partial).unwrap();
    let opts = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let mut images = 0;
    for m in mcap::MessageStream::new_with_options(&bytes, opts).unwrap() {
        match m {
            Ok(m) if m.channel.topic == "/camera/left/image_rect" => images += 1,
            Ok(_) => {}
            Err(_) => break, // the torn tail
        }
    }
    assert!(images >= 10, "at least one flushed batch of frames is readable: {images}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn missing_onnx_runtime_is_a_clear_error() {
    let out = parallax()
        .args(["run", "scenes/box_ahead_10ms.toml", "--no-record", "--segmenter", "learned"])
        .env("ORT_DYLIB_PATH", "/no/such/libonnxruntime.so")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.trim_end(),
        "error: running scene `box-ahead-10ms`: ONNX Runtime 1.32.0: ORT_DYLIB_PATH=/no/such/libonnxruntime.so is not a file: point it at libonnxruntime.so.1.32.0, or unset it to fetch the pinned wheel"
    );
}

#[test]
fn degenerate_arguments_get_one_line_errors_not_panics() {
    for args in [
        &["test", "--jobs", "0"][..],
        &["eval", "plans/example.toml", "--out", "/tmp/parallax-never", "--jobs", "0"],
        &["bench", "--frames", "0"],
        &["stereo", "--left", "x.png", "--right", "y.png", "--calib", "c.txt", "--out", "d.pfm", "--window", "16"],
    ] {
        let out = parallax().args(args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(matches!(out.status.code(), Some(1 | 2)), "{args:?}: {:?} {stderr}", out.status);
        assert!(stderr.starts_with("error: "), "{args:?}: {stderr}");
    }
    assert!(!std::path::Path::new("/tmp/parallax-never").exists());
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
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("model /no/such/model.onnx not found") && stderr.trim().lines().count() == 1, "{stderr}");
}
