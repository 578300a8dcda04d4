//! The system under test as the user's own programs (`docs/protocol.md`): external detectors
//! and controllers in the loop, what a broken one does to a run, and what a scene may start.
//!
//! The Python clients need numpy and opencv-python-headless: the interpreter `PARALLAX_PYTHON`
//! names (`.ci/run` sets its `.venv`), else a virtual environment these tests make once in
//! Cargo's test folder from PyPI (as the learned segmenter fetches ONNX Runtime).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn parallax() -> Command {
    Command::new(env!("CARGO_BIN_EXE_parallax"))
}

/// The interpreter the Python clients run with (see the file's doc).
fn python() -> String {
    static PYTHON: OnceLock<String> = OnceLock::new();
    PYTHON
        .get_or_init(|| {
            if let Ok(p) = std::env::var("PARALLAX_PYTHON") {
                return p;
            }
            let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-clients");
            let exe = venv.join("bin/python");
            let ready = venv.join("ready");
            if !ready.exists() {
                let made = Command::new("python3").arg("-m").arg("venv").arg(&venv).status();
                assert!(made.is_ok_and(|s| s.success()), "python3 -m venv {} failed", venv.display());
                let pip = Command::new(&exe)
                    .args(["-m", "pip", "install", "--quiet", "numpy", "opencv-python-headless"])
                    .status();
                assert!(pip.is_ok_and(|s| s.success()), "pip install numpy opencv-python-headless failed");
                std::fs::write(&ready, "").unwrap();
            }
            exe.display().to_string()
        })
        .clone()
}

fn python_has(modules: &str) {
    let ok = Command::new(python()).args(["-c", &format!("import {modules}")]).status().is_ok_and(|s| s.success());
    assert!(ok, "{} cannot import {modules}", python());
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("parallax-external-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `scenes/box_ahead_2ms.toml` with `extra` TOML (tables) added, written into `dir`.
fn box_scene(dir: &Path, extra: &str) -> PathBuf {
    let base = std::fs::canonicalize("scenes/base/slow_robot.toml").unwrap();
    let text = std::fs::read_to_string("scenes/box_ahead_2ms.toml")
        .unwrap()
        .replace("include = [\"base/slow_robot.toml\"]", &format!("include = [{:?}]", base.display().to_string()))
        .replace("[[obstacle]]", &format!("{extra}\n[[obstacle]]"));
    let path = dir.join("box.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// `examples/clients/null_detector.c`, compiled into `dir`.
fn null_detector(dir: &Path) -> PathBuf {
    let exe = dir.join("null_detector");
    let cc = Command::new("cc").args(["-O2", "-o"]).arg(&exe).arg("examples/clients/null_detector.c").status().unwrap();
    assert!(cc.success());
    exe
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The frames and the summary a recording holds, read back from a finished file.
fn recorded(path: &Path) -> (usize, serde_json::Map<String, serde_json::Value>) {
    let bytes = std::fs::read(path).unwrap();
    let decisions = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/controller/decision")
        .count();
    assert!(mcap::Summary::read(&bytes).unwrap().is_some(), "a finished file has a summary");
    let mut out = serde_json::Map::new();
    for record in mcap::read::LinearReader::new(&bytes).unwrap() {
        if let mcap::records::Record::Metadata(m) = record.unwrap()
            && m.name == "run_summary"
        {
            out.extend(m.metadata.into_iter().map(|(k, v)| (k, serde_json::Value::String(v))));
        }
    }
    (decisions, out)
}

#[test]
fn the_opencv_detector_stops_the_robot_and_meets_the_scenes_expectations() {
    python_has("numpy, cv2");
    let cmd = format!("{} examples/opencv_detector.py", python());
    let out = parallax().args(["test", "scenes/box_ahead_2ms.toml", "--detector-cmd", &cmd]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", stderr(&out));
    assert!(text.contains("PASS") && text.contains("stopped"), "{text}");
}

#[test]
fn the_ttc_controller_stops_short_of_the_box() {
    python_has("numpy");
    let dir = tmp("ttc");
    let rec = dir.join("ttc.mcap");
    let cmd = format!("{} examples/ttc_controller.py", python());
    let out = parallax()
        .args(["run", "scenes/box_ahead_2ms.toml", "--segmenter", "gt", "--controller-cmd", &cmd, "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let (frames, summary) = recorded(&rec);
    assert!(frames > 20, "{frames} frames");
    assert_eq!(summary["controller"], "external:ttc");
    let outcome: serde_json::Value = serde_json::from_str(summary["outcome"].as_str().unwrap()).unwrap();
    assert_eq!(outcome["kind"], "stopped", "{outcome}");
    assert!(outcome["clearance"].as_f64().unwrap() > 0.3, "{outcome}");
}

/// Each broken client ends the run with one line naming the frame and exit code 4, and the
/// recording up to that frame is finished and readable, its summary saying why.
#[test]
fn a_broken_client_ends_the_run_with_one_line_exit_4_and_a_readable_recording() {
    let dir = tmp("faults");
    let scene = box_scene(&dir, "[detector]\ntimeout_s = 1.0\n");
    for (mode, says) in [
        ("crash", "exited with code 3 where DETECTIONS was expected"),
        ("segv", "was killed by signal 11 (SIGSEGV)"),
        ("hang", "gave no DETECTIONS within 1.000 s (its timeout_s)"),
        ("garbage", "answered garbage where DETECTIONS was expected: bytes \"he\" where a message header"),
        ("wrong-frame", "answered garbage where DETECTIONS was expected: DETECTIONS for frame 12"),
        ("error", "reported an error instead of DETECTIONS: the model file is missing"),
    ] {
        let rec = dir.join(format!("{mode}.mcap"));
        let cmd = format!("{} tests/clients/faulty.py {mode} 5", python());
        let t0 = std::time::Instant::now();
        let out = parallax().arg("run").arg(&scene).args(["--detector-cmd", &cmd, "--out"]).arg(&rec).output().unwrap();
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(4), "{mode}: {err}");
        assert_eq!(err.lines().count(), 1, "{mode}: one line: {err}");
        assert!(err.starts_with("error: frame 5 (t = 0.250 s): the detector `"), "{mode}: {err}");
        assert!(err.contains(says), "{mode}: {err}");
        assert!(err.contains("holds the run up to there"), "{mode}: {err}");
        assert!(t0.elapsed().as_secs_f64() < 15.0, "{mode}: a hung client is stopped at its timeout");
        let (frames, summary) = recorded(&rec);
        assert_eq!(frames, 5, "{mode}: frames 0 to 4 decided and recorded");
        assert!(summary["error"].as_str().unwrap().contains(says), "{mode}: {summary:?}");
    }
}

#[test]
fn a_client_of_another_protocol_version_is_refused_at_the_handshake() {
    let dir = tmp("version");
    let rec = dir.join("v.mcap");
    let cmd = format!("{} tests/clients/faulty.py version", python());
    let out = parallax()
        .args(["run", "scenes/box_ahead_2ms.toml", "--detector-cmd", &cmd, "--out"])
        .arg(&rec)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert_eq!(
        stderr(&out).trim_end(),
        format!("error: handshake: the detector `{cmd}` speaks protocol version 2; this Parallax speaks version 1")
    );
    assert!(!rec.exists() && !dir.join("v.partial.mcap").exists(), "nothing written before the run began");
    let missing = parallax()
        .args(["run", "scenes/box_ahead_2ms.toml", "--no-record", "--detector-cmd", "/nonexistent/detector --fast"])
        .output()
        .unwrap();
    assert_eq!(missing.status.code(), Some(4));
    assert!(
        stderr(&missing).starts_with("error: could not start the detector `/nonexistent/detector --fast`: "),
        "{}",
        stderr(&missing)
    );
}

/// A scene file is data: the program its `[detector] command` names starts only with
/// --allow-commands.
#[test]
fn a_scene_starts_no_program_unless_the_command_line_allows_it() {
    let dir = tmp("allow");
    let marker = dir.join("started");
    let scene = box_scene(&dir, &format!("[detector]\ncommand = [\"touch\", {:?}]\n", marker.display().to_string()));
    let out = parallax().arg("run").arg(&scene).arg("--no-record").output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out)
            .contains("a scene file is data and starts no program unless the command line says --allow-commands")
    );
    assert!(stderr(&out).contains("`touch "), "{}", stderr(&out));
    assert!(!marker.exists(), "nothing was started");
    // Allowed, it starts (touch exits at once: the handshake fails, exit 4).
    let out = parallax().arg("run").arg(&scene).args(["--no-record", "--allow-commands"]).output().unwrap();
    assert_eq!(out.status.code(), Some(4), "{}", stderr(&out));
    assert!(marker.exists());
    // The suite too refuses it, as an error of that scene.
    std::fs::remove_file(&marker).unwrap();
    let out = parallax().arg("test").arg(&scene).output().unwrap();
    let all = format!("{}{}", String::from_utf8_lossy(&out.stdout), stderr(&out));
    assert!(!out.status.success() && all.contains("--allow-commands"), "{all}");
    assert!(!marker.exists(), "nothing was started");
}

/// The compiled client: the protocol written from docs/protocol.md in C. Same scene, same
/// seed, same recording content (an external detector keeps runs deterministic).
#[test]
fn a_c_client_written_from_the_spec_runs_and_replays_identically() {
    let dir = tmp("c");
    let exe = null_detector(&dir);
    let run = |name: &str| {
        let rec = dir.join(name);
        let out = parallax()
            .args(["run", "scenes/box_ahead_2ms.toml", "--detector-cmd"])
            .arg(&exe)
            .arg("--out")
            .arg(&rec)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        parallax_record::read::Recording::open(&rec).unwrap().content_digest().unwrap()
    };
    assert_eq!(run("a.mcap"), run("b.mcap"));
}

/// A plan sweeps detectors: the paper's beside the OpenCV stack, one report comparing them;
/// a crashing detector's runs are errors of those runs (the others go on), and a plan that
/// names a program starts it only with --allow-commands.
#[test]
fn a_plan_compares_an_external_detector_with_the_papers_and_survives_a_broken_one() {
    python_has("numpy, cv2");
    let dir = tmp("plan");
    let scene = std::fs::canonicalize("scenes/box_ahead_2ms.toml").unwrap();
    let root = std::env::current_dir().unwrap();
    let opencv = format!("{} {}", python(), root.join("examples/opencv_detector.py").display());
    let crash = format!("{} {} crash 3", python(), root.join("tests/clients/faulty.py").display());
    let plan = dir.join("plan.toml");
    std::fs::write(
        &plan,
        format!(
            "name = \"detectors\"\nseeds = 2\n[[family]]\nname = \"box\"\nscene = {:?}\n[sweep]\nsegmenter = [\"gt\"]\n\
             detector = [\"paper\", {opencv:?}, {crash:?}]\n",
            scene.display().to_string()
        ),
    )
    .unwrap();
    let out = dir.join("out");
    let refused = parallax().arg("eval").arg(&plan).arg("--out").arg(&out).output().unwrap();
    assert_eq!(refused.status.code(), Some(2), "{}", stderr(&refused));
    assert!(stderr(&refused).contains("--allow-commands") && !out.join("results.jsonl").exists());
    let ran = parallax().arg("eval").arg(&plan).arg("--out").arg(&out).arg("--allow-commands").output().unwrap();
    assert!(ran.status.success(), "{}", stderr(&ran));
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("results.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 6, "every run recorded, the failed ones too");
    let of = |needle: &str| lines.iter().filter(|l| l["id"].as_str().unwrap().contains(needle)).collect::<Vec<_>>();
    for r in of("detector=paper").iter().chain(&of("opencv")) {
        assert!(r["summary"]["error"].is_null(), "{r}");
        assert_eq!(r["summary"]["outcome"]["kind"], "stopped", "{}", r["id"]);
    }
    for r in of("faulty") {
        let e = r["summary"]["error"].as_str().unwrap();
        assert!(e.starts_with("frame 3 (t = 0.150 s): the detector `") && e.contains("exited with code 3"), "{e}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(report.contains("(external:opencv-sgbm): 0/2 collided"), "{report}");
    assert!(report.contains("(gt): 0/2 collided"), "{report}");
}

/// `latency = "measured"`: each decision reaches the brakes after the time perception and
/// control really took (the null C client answers in well under a millisecond), recorded with
/// the decision — not the scene's 0.25 s.
#[test]
fn a_measured_latency_is_the_response_time_recorded_with_each_decision() {
    let dir = tmp("measured");
    let exe = null_detector(&dir);
    let scene = box_scene(&dir, "[controller]\nlatency = \"measured\"\n");
    let rec = dir.join("m.mcap");
    let out =
        parallax().arg("run").arg(&scene).arg("--detector-cmd").arg(&exe).arg("--out").arg(&rec).output().unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let bytes = std::fs::read(&rec).unwrap();
    let latencies: Vec<f64> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/controller/decision")
        .map(|m| {
            let d: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            d["effective"].as_f64().unwrap() - d["time"].as_f64().unwrap()
        })
        .collect();
    assert!(latencies.len() > 20);
    assert!(latencies.iter().all(|&l| l > 0.0 && l < 0.05), "{latencies:?}");
}
