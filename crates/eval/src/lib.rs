//! # parallax-eval — verdicts on runs
//!
//! Owns what a run *means*: checking a [`RunSummary`] against its scene's `[expect]`
//! ([`check`]), running a suite of scenes in parallel ([`run_suite`]) and reporting it as a
//! table or JUnit XML ([`junit`]), and replaying a recording's frames through the detector
//! ([`replay`]).
//!
//! Must not: simulate, render or detect itself (it calls `parallax-sim`), or change a scene
//! to make it pass.

pub mod middlebury;
pub mod report;
pub mod sweep;

use parallax_detect::{Detector, PrecisionRecall};
use parallax_record::read::Recording;
use parallax_scene::{Expect, Scene};
use parallax_sim::{Outcome, RunOptions, RunSummary, SegmenterChoice};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// What [`replay`] found.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Replay {
    pub frames: u64,
    /// The re-run detector's masks against the recorded ground truth.
    pub replayed: PrecisionRecall,
    /// The recorded masks against the same truth.
    pub recorded: PrecisionRecall,
    /// Frames whose re-run mask equals the recorded mask bit for bit.
    pub identical_frames: u64,
    /// Pixels (all frames) where the re-run mask differs from the recorded one.
    pub differing_pixels: u64,
}

/// Re-runs the detector open-loop on every frame of `recording` with `segmenter` and the
/// recorded detector settings: a detector regression check without re-simulating.
pub fn replay(recording: &Recording, segmenter: &SegmenterChoice) -> Result<Replay, String> {
    let scene = &recording.scene;
    let mut seg = segmenter.build().map_err(|e| e.to_string())?;
    let mut detector = Detector::new(scene.detector.clone());
    let mut out = Replay {
        frames: 0,
        replayed: PrecisionRecall::default(),
        recorded: PrecisionRecall::default(),
        identical_frames: 0,
        differing_pixels: 0,
    };
    let mut failure = None;
    recording
        .for_each_frame(|r| {
            if failure.is_some() {
                return;
            }
            let segmentation = match seg.segment(&r.frame) {
                Ok(s) => s,
                Err(e) => return failure = Some(e.to_string()),
            };
            let mask = detector.detect(&r.frame, &segmentation).mask.data;
            let truth = r.frame.left.obstacle_truth(scene.detector.threshold_m as f32);
            out.replayed.add(&mask, &truth);
            out.recorded.add(&r.mask, &truth);
            let differ = mask.iter().zip(&r.mask).filter(|(a, b)| a != b).count() as u64;
            out.differing_pixels += differ;
            out.identical_frames += (differ == 0) as u64;
            out.frames += 1;
        })
        .map_err(|e| e.to_string())?;
    match failure {
        Some(e) => Err(e),
        None => Ok(out),
    }
}

/// One expectation, checked.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Check {
    /// The `[expect]` key.
    pub name: &'static str,
    pub wanted: String,
    pub got: String,
    pub pass: bool,
}

/// Checks every expectation of `expect` against the run `s`.
pub fn check(expect: &Expect, s: &RunSummary) -> Vec<Check> {
    let mut out = vec![];
    let mut add = |name, wanted: String, got: String, pass| out.push(Check { name, wanted, got, pass });
    let (collided, impact) = match s.outcome {
        Outcome::Collided { impact_speed, .. } => (true, Some(impact_speed)),
        _ => (false, None),
    };
    if let Some(want) = expect.collided {
        add("collided", want.to_string(), collided.to_string(), collided == want);
    }
    if let Some(want) = expect.braked {
        let got = s.brake_onset_s.is_some();
        let detail = s.brake_onset_s.map_or("false".into(), |t| format!("true (at {t:.3} s)"));
        add("braked", want.to_string(), detail, got == want);
    }
    if let Some(t) = expect.stopped_within_s {
        let (got, pass) = match s.outcome {
            Outcome::Stopped { time, .. } => (format!("stopped at {time:.3} s"), time <= t),
            Outcome::Collided { time, .. } => (format!("collided at {time:.3} s"), false),
            Outcome::TimedOut { time, .. } => (format!("still moving at {time:.3} s"), false),
        };
        add("stopped_within_s", format!("<= {t} s"), got, pass);
    }
    if let Some(c) = expect.min_clearance_m {
        let got = s.min_clearance_m as f64;
        add("min_clearance_m", format!(">= {c} m"), format!("{got:.3} m"), got >= c);
    }
    if let Some(a) = expect.max_deceleration {
        let got = s.max_deceleration as f64;
        add("max_deceleration", format!("<= {a} m/s²"), format!("{got:.2} m/s²"), got <= a);
    }
    if let Some(v) = expect.max_impact_speed {
        let got = impact.map_or("no collision".into(), |i| format!("{i:.2} m/s"));
        add("max_impact_speed", format!("<= {v} m/s"), got, impact.is_none_or(|i| i as f64 <= v));
    }
    if let Some(r) = expect.min_recall {
        let got = s.mask.recall();
        add("min_recall", format!(">= {r}"), format!("{got:.3}"), got >= r);
    }
    if let Some(p) = expect.min_precision {
        let got = s.mask.precision();
        add("min_precision", format!(">= {p}"), format!("{got:.3}"), got >= p);
    }
    out
}

/// The verdict on one scene file.
#[derive(Debug, Clone)]
pub struct SceneResult {
    pub path: PathBuf,
    /// The run and its checks, or why there was no run (bad file, no renderer…).
    pub result: Result<(RunSummary, Vec<Check>), String>,
    pub wall: Duration,
}

impl SceneResult {
    pub fn passed(&self) -> bool {
        matches!(&self.result, Ok((_, checks)) if checks.iter().all(|c| c.pass))
    }
    /// The failed checks (or the error), one line each.
    pub fn failures(&self) -> Vec<String> {
        match &self.result {
            Ok((_, checks)) => checks
                .iter()
                .filter(|c| !c.pass)
                .map(|c| format!("{}: wanted {}, got {}", c.name, c.wanted, c.got))
                .collect(),
            Err(e) => vec![e.clone()],
        }
    }
}

/// The scene files under `paths` (files as given, folders searched recursively for
/// `*.toml`), sorted, that carry `[expect]` — or fail to load, which is reported, not skipped.
pub fn discover(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut files = vec![];
    for p in paths {
        if p.is_dir() {
            walk(p, &mut files).map_err(|e| format!("{}: {e}", p.display()))?;
        } else if p.exists() {
            files.push(p.clone());
        } else {
            return Err(format!("{}: no such file or folder", p.display()));
        }
    }
    files.sort();
    files.dedup();
    Ok(files.into_iter().filter(|f| Scene::from_file(f).map_or(true, |s| s.expect.is_some())).collect())
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let p = entry?.path();
        if p.is_dir() {
            walk(&p, out)?;
        } else if p.extension().is_some_and(|e| e == "toml") {
            out.push(p);
        }
    }
    Ok(())
}

/// Runs every scene in `files` on `jobs` threads (without recording) and checks its
/// expectations. `done` is called as each finishes; results come back in `files` order.
pub fn run_suite(
    files: &[PathBuf],
    jobs: usize,
    opts: &RunOptions,
    done: impl Fn(&SceneResult) + Sync,
) -> Result<Vec<SceneResult>, String> {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(jobs.max(1)).build().map_err(|e| e.to_string())?;
    Ok(pool.install(|| {
        files
            .par_iter()
            .map(|path| {
                let t = Instant::now();
                let result = Scene::from_file(path).map_err(|e| e.to_string()).and_then(|scene| {
                    let run = parallax_sim::run(&scene, &RunOptions { record: None, ..opts.clone() }, |_| {})
                        .map_err(|e| format!("{}: {e}", path.display()))?;
                    let checks = check(scene.expect.as_ref().unwrap_or(&Expect::default()), &run);
                    Ok((run, checks))
                });
                let r = SceneResult { path: path.clone(), result, wall: t.elapsed() };
                done(&r);
                r
            })
            .collect()
    }))
}

/// A plain-text table of the results: one row per scene, failures underneath.
pub fn table(results: &[SceneResult]) -> String {
    let mut out = format!("{:<44} {:<6} {:<28} {:>9} {:>7}\n", "scene", "result", "outcome", "clearance", "wall");
    for r in results {
        let (outcome, clearance) = match &r.result {
            Ok((s, _)) => (
                match s.outcome {
                    Outcome::Collided { time, impact_speed, .. } => {
                        format!("collided {time:.2} s @ {impact_speed:.1} m/s")
                    }
                    Outcome::Stopped { time, .. } => format!("stopped {time:.2} s"),
                    Outcome::TimedOut { time, .. } => format!("drove on to {time:.1} s"),
                },
                format!("{:.2} m", s.min_clearance_m),
            ),
            Err(_) => ("error".into(), "-".into()),
        };
        let verdict = if r.passed() { "pass" } else { "FAIL" };
        let wall = format!("{:.1} s", r.wall.as_secs_f64());
        out += &format!("{:<44} {verdict:<6} {outcome:<28} {clearance:>9} {wall:>7}\n", r.path.display().to_string());
        for f in r.failures() {
            out += &format!("    {f}\n");
        }
    }
    let passed = results.iter().filter(|r| r.passed()).count();
    out += &format!("{passed} of {} scenes passed\n", results.len());
    out
}

/// The results as JUnit XML (one test case per scene, one suite), for CI dashboards.
pub fn junit(results: &[SceneResult]) -> String {
    use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};
    let mut suite = TestSuite::new("parallax scenes");
    for r in results {
        let status = if r.passed() {
            TestCaseStatus::success()
        } else {
            let kind = if r.result.is_err() { NonSuccessKind::Error } else { NonSuccessKind::Failure };
            let mut s = TestCaseStatus::non_success(kind);
            s.set_message(r.failures().join("; "));
            s
        };
        let mut case = TestCase::new(r.path.display().to_string(), status);
        case.set_classname("scenes");
        case.set_time(r.wall);
        if let Ok((_, checks)) = &r.result {
            let lines: Vec<String> =
                checks.iter().map(|c| format!("{}: wanted {}, got {} ({})", c.name, c.wanted, c.got, c.pass)).collect();
            case.set_system_out(lines.join("\n"));
        }
        suite.add_test_case(case);
    }
    let mut report = Report::new("parallax test");
    report.add_test_suite(suite);
    report.to_string().expect("JUnit serialises to memory")
}

#[cfg(test)]
mod tests {
    use super::*;
    use parallax_sim::StageTimes;

    fn summary(outcome: Outcome) -> RunSummary {
        RunSummary {
            scene: "s".into(),
            segmenter: "gt".into(),
            adapter: "-".into(),
            outcome,
            frames: 10,
            sim_time_s: 1.0,
            wall_time_s: 1.0,
            realtime_factor: 1.0,
            min_clearance_m: 0.4,
            brake_onset_s: Some(0.5),
            brake_onset_speed: Some(2.0),
            first_detection_s: Some(0.25),
            max_deceleration: 7.8,
            dropped_frames: 0,
            mask: PrecisionRecall { tp: 90, fp: 10, fn_: 30 },
            objects: Default::default(),
            stopping_distance_m: Some(0.3),
            ttc_at_brake_s: Some(1.0),
            nuisance_brake: false,
            baseline: None,
            median: StageTimes::default(),
            recording: None,
        }
    }

    #[test]
    fn expectations_are_checked_against_the_run() {
        let s = summary(Outcome::Stopped { time: 1.2, clearance: 0.4 });
        let e = Expect {
            collided: Some(false),
            braked: Some(true),
            stopped_within_s: Some(1.0),
            min_clearance_m: Some(0.3),
            max_deceleration: Some(8.0),
            max_impact_speed: Some(1.0),
            min_recall: Some(0.8),
            min_precision: Some(0.9),
        };
        let verdict: Vec<(&str, bool)> = check(&e, &s).iter().map(|c| (c.name, c.pass)).collect();
        assert_eq!(
            verdict,
            [
                ("collided", true),
                ("braked", true),
                ("stopped_within_s", false),
                ("min_clearance_m", true),
                ("max_deceleration", true),
                ("max_impact_speed", true),
                ("min_recall", false),
                ("min_precision", true),
            ]
        );
        let hit = summary(Outcome::Collided { time: 0.9, impact_speed: 3.0, obstacle: 0 });
        let c = check(&Expect { max_impact_speed: Some(2.0), ..Default::default() }, &hit);
        assert_eq!((c[0].pass, c[0].got.as_str()), (false, "3.00 m/s"));
    }

    #[test]
    fn junit_names_every_scene_and_failure() {
        let ok = SceneResult {
            path: "scenes/a.toml".into(),
            result: Ok((summary(Outcome::Stopped { time: 1.0, clearance: 0.4 }), vec![])),
            wall: Duration::from_millis(1500),
        };
        let bad =
            SceneResult { path: "scenes/b.toml".into(), result: Err("b.toml:1:1: oops".into()), wall: Duration::ZERO };
        let xml = junit(&[ok, bad]);
        assert!(xml.contains(r#"tests="2""#) && xml.contains(r#"errors="1""#), "{xml}");
        assert!(xml.contains("scenes/a.toml") && xml.contains("b.toml:1:1: oops"), "{xml}");
    }
}
