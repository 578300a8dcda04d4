//! # parallax-eval — verdicts on runs
//!
//! Owns what a run *means*: checking a [`RunSummary`] against its scene's `[expect]`, each
//! check with its robustness ([`check`]), running a suite of scenes in parallel
//! ([`run_suite`]) and reporting it as a table or JUnit XML ([`junit`]), replaying a
//! recording's frames through the detector ([`replay`]), and over many runs: evaluation plans
//! ([`sweep`], [`results`]), their report ([`report`], written from a results folder alone),
//! which stage a failure's fix lies in ([`explain`]), and the search for failures a sweep
//! misses, each shrunk to its simplest scene with its boundaries ([`falsify`]).
//!
//! Must not: simulate, render or detect itself (it calls `parallax-sim`), or change a scene
//! to make it pass.

mod error;
pub mod explain;
pub mod falsify;
pub mod middlebury;
pub mod report;
pub mod results;
pub mod sweep;

pub use error::EvalError;

use parallax_detect::PrecisionRecall;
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

/// Re-runs perception open-loop on every frame of `recording`, in order, with `segmenter` and
/// the recorded detector settings — the tracker too (`tracking = true`), fed the recorded
/// odometry: a detector regression check without re-simulating.
pub fn replay(recording: &Recording, segmenter: &SegmenterChoice) -> Result<Replay, EvalError> {
    use parallax_types::Perceiver;
    let scene = &recording.scene;
    let context = || "replaying the recording";
    let mut seg = segmenter.build().map_err(EvalError::sim(context()))?;
    let mut perception = parallax_sim::Perception::new(scene, seg.as_mut());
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
            let mask = match perception.perceive(&r.frame, r.speed) {
                Ok(p) => p.detections.mask.data,
                Err(e) => return failure = Some(e),
            };
            let truth = r.frame.left.obstacle_truth(scene.detector.threshold_m as f32);
            out.replayed.add(&mask, &truth);
            out.recorded.add(&r.mask, &truth);
            let differ = mask.iter().zip(&r.mask).filter(|(a, b)| a != b).count() as u64;
            out.differing_pixels += differ;
            out.identical_frames += (differ == 0) as u64;
            out.frames += 1;
        })
        .map_err(|e| EvalError::Input(e.to_string()))?;
    match failure {
        Some(e) => Err(EvalError::sim(context())(e.into())),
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
    /// How far the run was from violating it (≥ 0 exactly when it passes), in the check's own
    /// unit: metres of clearance to spare, seconds of margin, m/s² of deceleration, a fraction
    /// of recall; for yes/no checks a count (`docs/rules.md`, *Robustness of the checks*). A
    /// search moves toward failures by it before it finds one.
    pub robustness: f64,
}

/// Checks every expectation of `expect` against the run `s`.
pub fn check(expect: &Expect, s: &RunSummary) -> Vec<Check> {
    let mut out = vec![];
    let mut add = |name, wanted: String, got: String, robustness: f64| {
        out.push(Check { name, wanted, got, pass: robustness >= 0.0, robustness })
    };
    let (collided, impact) = match s.outcome {
        Outcome::Collided { impact_speed, .. } => (true, Some(impact_speed as f64)),
        _ => (false, None),
    };
    // Not colliding holds by the smallest clearance; colliding, by the impact speed.
    let no_collision = impact.map_or(s.min_clearance_m as f64, |v| -v.max(f64::MIN_POSITIVE));
    if let Some(want) = expect.collided {
        let r = match (want, impact) {
            (false, _) => no_collision,
            (true, Some(v)) => v,
            (true, None) => -(s.min_clearance_m as f64).max(f64::MIN_POSITIVE),
        };
        add("collided", want.to_string(), collided.to_string(), r);
    }
    if let Some(want) = expect.braked {
        let got = s.brake_onset_s.is_some();
        let detail = s.brake_onset_s.map_or("false".into(), |t| format!("true (at {t:.3} s)"));
        // Counted in brake-on decisions: how many there were (braked = true wants one).
        let ons = s.brake_events.iter().filter(|e| e.brake).count().max(got as usize) as f64;
        let r = match (want, got) {
            (true, true) => ons - 1.0,
            (true, false) => -1.0,
            (false, true) => -ons,
            (false, false) => 0.0,
        };
        add("braked", want.to_string(), detail, r);
    }
    // Seconds short of stopping by `t`: the run's end (or its collision) past `t` counts.
    let stopped_by = |t: f64| match s.outcome {
        Outcome::Stopped { time, .. } => (format!("stopped at {time:.3} s"), t - time),
        Outcome::Collided { time, .. } => (format!("collided at {time:.3} s"), -(time - t).abs().max(1e-3)),
        Outcome::TimedOut { time, .. } => (format!("still moving at {time:.3} s"), -(time - t).abs().max(1e-3)),
        Outcome::Interrupted { time, .. } => (format!("interrupted at {time:.3} s"), -(time - t).abs().max(1e-3)),
    };
    if let Some(t) = expect.stopped_within_s {
        let (got, r) = stopped_by(t);
        add("stopped_within_s", format!("<= {t} s"), got, r);
    }
    if let Some(c) = expect.min_clearance_m {
        let got = s.min_clearance_m as f64;
        add("min_clearance_m", format!(">= {c} m"), format!("{got:.3} m"), got - c);
    }
    if let Some(a) = expect.max_deceleration {
        let got = s.max_deceleration as f64;
        add("max_deceleration", format!("<= {a} m/s²"), format!("{got:.2} m/s²"), a - got);
    }
    if let Some(v) = expect.max_impact_speed {
        let got = impact.map_or("no collision".into(), |i| format!("{i:.2} m/s"));
        add("max_impact_speed", format!("<= {v} m/s"), got, v - impact.unwrap_or(0.0));
    }
    // Over an empty truth mask recall is not applicable (and precision with nothing
    // flagged): an expectation on it cannot be met, so the scene says so instead of passing.
    let fraction = |v: Option<f64>, none: &str| v.map_or_else(|| format!("n/a ({none})"), |v| format!("{v:.3}"));
    let above = |got: Option<f64>, want: f64| got.map_or(-want.max(f64::MIN_POSITIVE), |g| g - want);
    if let Some(r) = expect.min_recall {
        let got = s.mask.recall();
        add("min_recall", format!(">= {r}"), fraction(got, "no true obstacle pixels"), above(got, r));
    }
    if let Some(p) = expect.min_precision {
        let got = s.mask.precision();
        add("min_precision", format!(">= {p}"), fraction(got, "nothing flagged"), above(got, p));
    }
    if let Some([lo, hi]) = expect.stop_clearance_m {
        let (got, r) = match s.outcome {
            Outcome::Stopped { clearance, .. } => {
                let c = clearance as f64;
                (format!("stopped {clearance:.3} m short"), (c - lo).min(hi - c))
            }
            // Not stopped: short by the impact speed, or by stopping at all.
            Outcome::Collided { time, .. } => (format!("collided at {time:.3} s"), no_collision),
            Outcome::TimedOut { time, .. } => (format!("still moving at {time:.3} s"), -1.0),
            Outcome::Interrupted { time, .. } => (format!("interrupted at {time:.3} s"), -1.0),
        };
        add("stop_clearance_m", format!("stopped {lo}–{hi} m short"), got, r);
    }
    // Temporal requirements: each holds when its robustness is ≥ 0 (the scene check parsed
    // them; the run kept its signals because they are there).
    for text in &expect.require {
        let formula: parallax_scene::stl::Formula = text.parse().expect("the scene check parsed it");
        match &s.trace {
            Some(trace) => {
                let r = formula.robustness(trace);
                add("require", text.clone(), if r >= 0.0 { "it holds" } else { "it is violated" }.into(), r);
            }
            None => add("require", text.clone(), "no signals kept".into(), f64::NEG_INFINITY),
        }
    }
    out
}

/// What a scene's run came to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Every check passed.
    Pass,
    /// A check failed.
    Fail,
    /// A check failed, as `known_failure` declares: the suite still passes.
    XFail,
    /// Every check passed although `known_failure` says one should not: the suite fails
    /// until the key is removed, so that a fix is noticed.
    XPass,
    /// No run: a bad scene file, no renderer, no model…
    Error,
}

impl Status {
    pub fn label(self) -> &'static str {
        match self {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::XFail => "XFAIL",
            Status::XPass => "XPASS",
            Status::Error => "ERROR",
        }
    }
    /// Whether the suite can pass with this result.
    pub fn ok(self) -> bool {
        matches!(self, Status::Pass | Status::XFail)
    }
}

/// The verdict on one scene file.
#[derive(Debug, Clone)]
pub struct SceneResult {
    pub path: PathBuf,
    /// The run and its checks, or why there was no run (bad file, no renderer…).
    pub result: Result<(RunSummary, Vec<Check>), String>,
    /// The scene's `known_failure` for the segmenter it ran with.
    pub known_failure: Option<String>,
    pub wall: Duration,
}

impl SceneResult {
    pub fn status(&self) -> Status {
        match (&self.result, &self.known_failure) {
            (Err(_), _) => Status::Error,
            (Ok((_, checks)), known) => match (checks.iter().all(|c| c.pass), known.is_some()) {
                (true, false) => Status::Pass,
                (false, false) => Status::Fail,
                (false, true) => Status::XFail,
                (true, true) => Status::XPass,
            },
        }
    }
    /// Whether the scene ran to its end (not stopped from outside, nor skipped for it).
    pub fn finished(&self) -> bool {
        self.result.as_ref().is_ok_and(|(run, _)| !matches!(run.outcome, Outcome::Interrupted { .. }))
    }
    /// Whether the suite can pass with this result (PASS or XFAIL).
    pub fn passed(&self) -> bool {
        self.status().ok()
    }
    /// The failed checks (or the error), one line each; for XPASS, the stale known failure.
    pub fn failures(&self) -> Vec<String> {
        match &self.result {
            Ok((_, checks)) => {
                let mut lines: Vec<String> = checks
                    .iter()
                    .filter(|c| !c.pass)
                    .map(|c| format!("{}: wanted {}, got {}", c.name, c.wanted, c.got))
                    .collect();
                if let Some(why) = &self.known_failure {
                    lines.push(match self.status() {
                        Status::XPass => format!("known failure now passes: remove `known_failure` (\"{why}\")"),
                        _ => format!("known failure: {why}"),
                    });
                }
                lines
            }
            Err(e) => vec![e.clone()],
        }
    }
}

/// The scene files under `paths` (files as given, folders searched recursively for
/// `*.toml`), sorted, that carry `[expect]` — or fail to load, which is reported, not skipped.
pub fn discover(paths: &[PathBuf]) -> Result<Vec<PathBuf>, EvalError> {
    let mut files = vec![];
    for p in paths {
        if p.is_dir() {
            walk(p, &mut files).map_err(|e| EvalError::Input(format!("{}: {e}", p.display())))?;
        } else if p.exists() {
            files.push(p.clone());
        } else {
            return Err(EvalError::Input(format!("{}: no such file or folder", p.display())));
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

/// Runs `work` on a pool of `jobs` threads and joins every thread of the pool — to the end
/// of its exit, thread-local destructors included — before returning.
///
/// A dropped `rayon::ThreadPool` only asks its threads to stop, and `std::thread::scope`
/// (rayon's `build_scoped`) waits for their closures but not for their thread-local
/// destructors. A worker that drove a GL renderer frees its EGL thread state as it exits; if
/// `main` has returned by then, libEGL's exit-time destructor frees the same state: heap
/// corruption or SIGSEGV at exit in about 1 process in 50–100 (`tests/exit_stress.rs`).
/// `JoinHandle::join` is `pthread_join`, which returns only once the thread is gone.
pub fn on_joined_pool<R: Send>(jobs: usize, work: impl FnOnce() -> R + Send) -> Result<R, EvalError> {
    let handles = std::sync::Mutex::new(Vec::new());
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.max(1))
        .spawn_handler(|thread| {
            let handle = std::thread::Builder::new().name("parallax-worker".into()).spawn(|| thread.run())?;
            handles.lock().expect("handles lock").push(handle);
            Ok(())
        })
        .build()
        .map_err(|e| EvalError::Runtime(format!("starting {jobs} worker threads: {e}")))?;
    let out = pool.install(work);
    drop(pool);
    for handle in handles.into_inner().expect("handles lock") {
        // A worker's panic already reached `install`'s caller; nothing is left to report.
        let _ = handle.join();
    }
    Ok(out)
}

/// The runs of one pool share their costly stages: a run takes a set (or builds one) and puts
/// it back, so each worker builds its renderer and segmenter once rather than once a run.
/// Made inside [`on_joined_pool`]'s work, so the sets are dropped before its threads end.
#[derive(Default)]
pub(crate) struct StagePool(std::sync::Mutex<Vec<parallax_sim::Stages>>);

impl StagePool {
    /// `run` on a worker's stages (built on the first use).
    fn with<T>(&self, run: impl FnOnce(&mut parallax_sim::Stages) -> T) -> T {
        let mut stages = self.0.lock().expect("stage pool").pop().unwrap_or_default();
        let out = run(&mut stages);
        self.0.lock().expect("stage pool").push(stages);
        out
    }

    pub(crate) fn run(&self, scene: &Scene, opts: &RunOptions) -> Result<RunSummary, parallax_sim::SimError> {
        self.with(|s| s.run(scene, opts, |_| {}))
    }

    /// [`parallax_sim::Stages::run_pictured`] on a worker's stages.
    pub(crate) fn run_pictured(
        &self,
        scene: &Scene,
        opts: &RunOptions,
    ) -> Result<(RunSummary, parallax_sim::Pictures), parallax_sim::SimError> {
        self.with(|s| s.run_pictured(scene, opts, |_| {}))
    }
}

/// Runs every scene in `files` on `jobs` threads (without recording) and checks its
/// expectations. `done` is called as each finishes; results come back in `files` order.
pub fn run_suite(
    files: &[PathBuf],
    jobs: usize,
    opts: &RunOptions,
    done: impl Fn(&SceneResult) + Sync,
) -> Result<Vec<SceneResult>, EvalError> {
    on_joined_pool(jobs, || {
        let stages = StagePool::default();
        files
            .par_iter()
            .map(|path| {
                let t = Instant::now();
                let mut known_failure = None;
                let stopped = opts.stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
                let result = if stopped {
                    Err("not run: interrupted".into())
                } else {
                    Scene::from_file(path).map_err(|e| e.to_string())
                };
                let result = result.and_then(|scene| {
                    let fail = |e: String| format!("{}: {e}", path.display());
                    let kind = opts.segmenter_for(&scene).map_err(|e| fail(e.to_string()))?.kind();
                    let expect = scene.expect.clone().unwrap_or_default().for_segmenter(kind);
                    known_failure = expect.known_failure.clone();
                    let run = stages
                        .run(&scene, &RunOptions { record: None, ..opts.clone() })
                        .and_then(parallax_sim::RunSummary::failed)
                        .map_err(|e| fail(e.to_string()))?;
                    let checks = check(&expect, &run);
                    Ok((run, checks))
                });
                let r = SceneResult { path: path.clone(), result, known_failure, wall: t.elapsed() };
                done(&r);
                r
            })
            .collect()
    })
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
                    Outcome::Interrupted { time, .. } => format!("interrupted at {time:.1} s"),
                },
                format!("{:.2} m", s.min_clearance_m),
            ),
            Err(_) => ("error".into(), "-".into()),
        };
        let verdict = r.status().label();
        let wall = format!("{:.1} s", r.wall.as_secs_f64());
        out += &format!("{:<44} {verdict:<6} {outcome:<28} {clearance:>9} {wall:>7}\n", r.path.display().to_string());
        for f in r.failures() {
            out += &format!("    {f}\n");
        }
    }
    let count = |s: Status| results.iter().filter(|r| r.status() == s).count();
    out += &format!("{} of {} scenes passed", count(Status::Pass), results.len());
    for (s, what) in [
        (Status::XFail, "known failures"),
        (Status::XPass, "known failures now passing"),
        (Status::Fail, "failed"),
        (Status::Error, "errors"),
    ] {
        if count(s) > 0 {
            out += &format!(", {} {what} ({})", count(s), s.label());
        }
    }
    out += "\n";
    out
}

/// When and where a suite ran, for its JUnit report.
#[derive(Debug, Clone)]
pub struct SuiteRun {
    pub started: chrono::DateTime<chrono::FixedOffset>,
    pub elapsed: Duration,
    pub hostname: String,
}

/// Times a suite for its JUnit report (wall clock: what CI dashboards show, never the loop's).
pub struct SuiteClock(chrono::DateTime<chrono::FixedOffset>, Instant);

impl SuiteClock {
    pub fn start() -> SuiteClock {
        SuiteClock(chrono::Local::now().fixed_offset(), Instant::now())
    }
    /// The suite as it ran until now, on this host.
    pub fn stop(&self) -> SuiteRun {
        SuiteRun::ended(self.0, self.1.elapsed())
    }
}

impl SuiteRun {
    /// A suite that started at `started` (wall clock) and has just finished, on this host.
    pub fn ended(started: chrono::DateTime<chrono::FixedOffset>, elapsed: Duration) -> SuiteRun {
        let hostname = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .ok()
            .map(|h| h.trim().to_owned())
            .filter(|h| !h.is_empty())
            .or_else(|| std::env::var("HOSTNAME").ok())
            .unwrap_or_else(|| "localhost".into());
        SuiteRun { started, elapsed, hostname }
    }
}

/// The results as JUnit XML (one test case per scene, one suite), for CI dashboards.
pub fn junit(results: &[SceneResult], run: &SuiteRun) -> String {
    use quick_junit::{NonSuccessKind, Report, TestCase, TestCaseStatus, TestSuite};
    let mut suite = TestSuite::new("parallax scenes");
    // The attributes the strict (Ant) JUnit schema requires of a testsuite; its timestamp is
    // `YYYY-MM-DDThh:mm:ss`, no fraction and no zone (quick-junit's own has both): UTC.
    let utc = run.started.with_timezone(&chrono::Utc);
    suite.extra.insert("timestamp".into(), utc.format("%Y-%m-%dT%H:%M:%S").to_string().as_str().into());
    suite.set_time(run.elapsed);
    suite.extra.insert("hostname".into(), run.hostname.as_str().into());
    // The strict schema wants of a suite a <properties>, a <system-out> and a <system-err>
    // (test cases carry no output of their own there: each scene's checks go to the suite's
    // <system-out>).
    suite.add_property(("parallax.version", env!("CARGO_PKG_VERSION")));
    let mut out = vec![];
    for r in results {
        let status = match r.status() {
            Status::Pass => TestCaseStatus::success(),
            Status::XFail => {
                let mut s = TestCaseStatus::skipped();
                s.set_message(format!("XFAIL: {}", r.failures().join("; ")));
                s
            }
            st => {
                let kind = if st == Status::Error { NonSuccessKind::Error } else { NonSuccessKind::Failure };
                let mut s = TestCaseStatus::non_success(kind);
                s.set_message(r.failures().join("; "));
                s.set_type(st.label());
                s
            }
        };
        let mut case = TestCase::new(r.path.display().to_string(), status);
        case.set_classname("scenes");
        case.set_time(r.wall);
        if let Ok((_, checks)) = &r.result {
            out.push(format!("{}:", r.path.display()));
            out.extend(checks.iter().map(|c| {
                format!(
                    "  {}: wanted {}, got {}, robustness {:+.3} ({})",
                    c.name, c.wanted, c.got, c.robustness, c.pass
                )
            }));
        }
        suite.add_test_case(case);
    }
    suite.set_system_out(out.join("\n"));
    suite.set_system_err("");
    let mut report = Report::new("parallax test");
    report.add_test_suite(suite);
    // The file is the one suite, its root element, as Ant writes it: the strict schema's
    // <testsuites> takes none of the attributes quick-junit gives it. quick-junit counts the
    // skipped cases (XFAIL) as `disabled`, which the schema does not know: its `skipped`.
    let skipped = results.iter().filter(|r| r.status() == Status::XFail).count();
    let xml = report
        .to_string()
        .expect("JUnit serialises to memory")
        .replace(&format!(" disabled=\"{skipped}\""), &format!(" skipped=\"{skipped}\""));
    let (start, end) = (xml.find("<testsuite ").expect("a suite"), xml.rfind("</testsuite>").expect("a suite"));
    format!("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{}\n", &xml[start..end + "</testsuite>".len()])
}

/// Hand-made run summaries for unit tests.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;
    use parallax_sim::StageTimes;

    pub fn summary(outcome: Outcome) -> RunSummary {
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
            brake_events: vec![],
            mask: PrecisionRecall { tp: 90, fp: 10, fn_: 30 },
            objects: Default::default(),
            stopping_distance_m: Some(0.3),
            ttc_at_brake_s: Some(1.0),
            cause: None,
            nuisance_brake: false,
            obstacle_ahead_at_end: false,
            baseline: None,
            depth_readings: vec![],
            median: StageTimes::default(),
            startup_s: 0.0,
            recording: None,
            recording_bytes: None,
            controller: "threshold".into(),
            error: None,
            trace: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::testing::summary;

    #[test]
    fn discover_finds_the_scenes_with_expectations_in_folders_and_files() {
        let dir = std::env::temp_dir().join(format!("parallax-discover-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("sub/deeper")).unwrap();
        let expecting = "[expect]\ncollided = false\n";
        std::fs::write(dir.join("b.toml"), expecting).unwrap();
        std::fs::write(dir.join("sub/deeper/a.toml"), expecting).unwrap();
        std::fs::write(dir.join("sub/plain.toml"), "seed = 1\n").unwrap(); // no [expect]: not a test
        std::fs::write(dir.join("sub/broken.toml"), "= = =\n").unwrap(); // reported, not skipped
        std::fs::write(dir.join("notes.txt"), expecting).unwrap();
        let found = discover(std::slice::from_ref(&dir)).unwrap();
        let names: Vec<_> =
            found.iter().map(|p| p.strip_prefix(&dir).unwrap().to_string_lossy().into_owned()).collect();
        assert_eq!(names, ["b.toml", "sub/broken.toml", "sub/deeper/a.toml"]);
        // A file given twice (and through its folder) is listed once.
        let twice = discover(&[dir.join("b.toml"), dir.clone(), dir.join("b.toml")]).unwrap();
        assert_eq!(twice.len(), 3);
        let e = discover(&[dir.join("missing")]).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().ends_with("missing: no such file or folder"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_suite_runs_every_scene_and_reports_its_checks() {
        // A short real run: the GT segmenter on a small frame, nothing in the way.
        let dir = std::env::temp_dir().join(format!("parallax-suite-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let scene = "duration_s = 0.3\n[rig]\nwidth = 96\nheight = 72\n[detector]\nsegmenter = \"gt\"\n";
        std::fs::write(dir.join("ok.toml"), format!("{scene}[expect]\ncollided = false\n")).unwrap();
        std::fs::write(dir.join("bad.toml"), format!("{scene}[expect]\ncollided = true\n")).unwrap();
        let files = discover(std::slice::from_ref(&dir)).unwrap();
        // A suite records nothing, whatever the options it is handed say.
        let opts = RunOptions { record: Some(dir.join("never.mcap")), ..Default::default() };
        let results = run_suite(&files, 2, &opts, |_| {}).unwrap();
        assert_eq!(results.len(), 2);
        assert!(!dir.join("never.mcap").exists() && !dir.join("never.partial.mcap").exists());
        let bad = results.iter().find(|r| r.path.ends_with("bad.toml")).unwrap();
        let ok = results.iter().find(|r| r.path.ends_with("ok.toml")).unwrap();
        assert!(ok.passed() && ok.failures().is_empty(), "{:?}", ok.failures());
        assert!(!bad.passed());
        assert_eq!(bad.failures(), ["collided: wanted true, got false"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_suite_run_names_this_host() {
        let run = SuiteRun::ended(chrono::Local::now().fixed_offset(), Duration::from_secs(3));
        match std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_owned()) {
            Ok(h) if !h.is_empty() => assert_eq!(run.hostname, h),
            _ => assert!(!run.hostname.is_empty()),
        }
        assert_eq!(run.elapsed, Duration::from_secs(3));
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
            stop_clearance_m: Some([0.3, 0.5]),
            ..Default::default()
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
                ("stop_clearance_m", true),
            ]
        );
        let hit = summary(Outcome::Collided { time: 0.9, impact_speed: 3.0, obstacle: 0 });
        let c = check(&Expect { max_impact_speed: Some(2.0), ..Default::default() }, &hit);
        assert_eq!((c[0].pass, c[0].got.as_str()), (false, "3.00 m/s"));
    }

    #[test]
    fn a_stop_band_fails_too_early_and_too_late() {
        let band = Expect { stop_clearance_m: Some([1.0, 2.0]), ..Default::default() };
        let at = |clearance| check(&band, &summary(Outcome::Stopped { time: 1.0, clearance }))[0].pass;
        assert!(at(1.0) && at(1.5) && at(2.0));
        assert!(!at(0.99) && !at(2.01), "stopped too close, or absurdly early");
        assert!(!check(&band, &summary(Outcome::TimedOut { time: 5.0, clearance: 1.5 }))[0].pass, "never stopped");
    }

    #[test]
    fn rates_over_nothing_are_not_applicable() {
        let mut s = summary(Outcome::Stopped { time: 1.0, clearance: 0.4 });
        s.mask = PrecisionRecall { tp: 0, fp: 0, fn_: 0 };
        let e = Expect { min_recall: Some(0.1), min_precision: Some(0.1), ..Default::default() };
        let c = check(&e, &s);
        assert_eq!((c[0].pass, c[0].got.as_str()), (false, "n/a (no true obstacle pixels)"));
        assert_eq!((c[1].pass, c[1].got.as_str()), (false, "n/a (nothing flagged)"));
        assert_eq!((PrecisionRecall::default().recall(), PrecisionRecall::default().precision()), (None, None));
        assert_eq!(parallax_detect::ObjectRecall::default().recall(), None);
    }

    fn run() -> SuiteRun {
        let started = chrono::DateTime::parse_from_rfc3339("2026-12-14T10:00:00+00:00").unwrap();
        SuiteRun { started, elapsed: Duration::from_millis(12_500), hostname: "ci-1".into() }
    }

    fn result(checks_pass: bool, known_failure: Option<&str>) -> SceneResult {
        let check = Check {
            name: "braked",
            wanted: "false".into(),
            got: "true".into(),
            pass: checks_pass,
            robustness: if checks_pass { 0.0 } else { -1.0 },
        };
        SceneResult {
            path: "scenes/x.toml".into(),
            result: Ok((summary(Outcome::Stopped { time: 1.0, clearance: 0.4 }), vec![check])),
            known_failure: known_failure.map(str::to_owned),
            wall: Duration::ZERO,
        }
    }

    #[test]
    fn a_scene_stopped_from_outside_or_not_run_did_not_finish() {
        assert!(result(true, None).finished());
        let mut stopped = result(true, None);
        stopped.result = Ok((summary(Outcome::Interrupted { time: 0.3, clearance: 2.0 }), vec![]));
        assert!(!stopped.finished(), "interrupted (Ctrl-C) at its next frame");
        stopped.result = Err("not run: interrupted".into());
        assert!(!stopped.finished());
    }

    #[test]
    fn known_failures_are_xfail_and_xpass() {
        assert_eq!(result(true, None).status(), Status::Pass);
        assert_eq!(result(false, None).status(), Status::Fail);
        let xfail = result(false, Some("a border keypoint"));
        assert_eq!(xfail.status(), Status::XFail);
        assert!(xfail.passed(), "a declared failure does not fail the suite");
        let xpass = result(true, Some("a border keypoint"));
        assert_eq!(xpass.status(), Status::XPass);
        assert!(!xpass.passed(), "a known failure that passes fails the suite until the key goes");
        assert!(xpass.failures().iter().any(|f| f.contains("remove `known_failure`")), "{:?}", xpass.failures());
        let t = table(&[result(true, None), xfail.clone(), xpass.clone()]);
        assert!(t.contains("XFAIL") && t.contains("XPASS"), "{t}");
        assert!(
            t.ends_with("1 of 3 scenes passed, 1 known failures (XFAIL), 1 known failures now passing (XPASS)\n"),
            "{t}"
        );
        let xml = junit(&[xfail, xpass], &run());
        assert!(xml.contains("<skipped") && xml.contains("XFAIL: "), "{xml}");
        assert!(xml.contains(r#"type="XPASS""#), "{xml}");
    }

    #[test]
    fn expectations_can_differ_per_segmenter() {
        use parallax_scene::SegmenterKind;
        let text = "[expect]\ncollided = false\nbraked = false\n[expect.segmenter.learned]\nknown_failure = \"nuisance stop\"\n[expect.segmenter.gt]\nmin_recall = 0.5\n";
        let scene = Scene::from_str_named(text, Path::new("t.toml")).unwrap();
        let e = scene.expect.unwrap();
        let learned = e.for_segmenter(SegmenterKind::Learned);
        assert_eq!(
            (learned.braked, learned.known_failure.as_deref(), learned.min_recall),
            (Some(false), Some("nuisance stop"), None)
        );
        let gt = e.for_segmenter(SegmenterKind::Gt);
        assert_eq!((gt.braked, gt.known_failure, gt.min_recall), (Some(false), None, Some(0.5)));
    }

    #[test]
    fn every_check_passes_exactly_when_its_robustness_is_not_negative() {
        let outcomes = [
            Outcome::Stopped { time: 2.0, clearance: 1.7 },
            Outcome::Stopped { time: 5.0, clearance: 0.0 },
            Outcome::Collided { time: 1.0, impact_speed: 3.0, obstacle: 0 },
            Outcome::TimedOut { time: 6.0, clearance: 4.0 },
            Outcome::Interrupted { time: 1.0, clearance: 2.0 },
        ];
        let mut seen = (0, 0);
        for (k, outcome) in outcomes.into_iter().enumerate() {
            for min_clearance in [0.0f32, 0.3, 1.7] {
                let mut s = summary(outcome);
                s.min_clearance_m = if matches!(outcome, Outcome::Collided { .. }) { 0.0 } else { min_clearance };
                if k % 2 == 0 {
                    (s.brake_onset_s, s.mask) = (None, PrecisionRecall::default());
                }
                for want in [false, true] {
                    let e = Expect {
                        collided: Some(want),
                        braked: Some(want),
                        stopped_within_s: Some(3.0),
                        min_clearance_m: Some(0.3),
                        max_deceleration: Some(7.8),
                        max_impact_speed: Some(2.0),
                        min_recall: Some(0.75),
                        min_precision: Some(0.9),
                        stop_clearance_m: Some([1.4, 2.0]),
                        ..Default::default()
                    };
                    for c in check(&e, &s) {
                        assert_eq!(c.pass, c.robustness >= 0.0, "{c:?} on {outcome:?}");
                        seen.0 += c.pass as usize;
                        seen.1 += !c.pass as usize;
                    }
                }
            }
        }
        assert!(seen.0 > 20 && seen.1 > 20, "{seen:?}: both kinds covered");
        // The units: metres of clearance to spare, m/s of impact, seconds of margin.
        let s = summary(Outcome::Stopped { time: 2.0, clearance: 1.7 });
        let e = Expect {
            collided: Some(false),
            stopped_within_s: Some(3.0),
            stop_clearance_m: Some([1.4, 2.0]),
            ..Default::default()
        };
        let r: Vec<f64> = check(&e, &s).iter().map(|c| c.robustness).collect();
        assert!((r[0] - 0.4).abs() < 1e-6 && (r[1] - 1.0).abs() < 1e-9 && (r[2] - 0.3).abs() < 1e-6, "{r:?}");
        let hit = summary(Outcome::Collided { time: 1.0, impact_speed: 3.0, obstacle: 0 });
        assert_eq!(check(&Expect { collided: Some(false), ..Default::default() }, &hit)[0].robustness, -3.0);
    }

    #[test]
    fn junit_names_every_scene_and_failure() {
        let ok = SceneResult {
            path: "scenes/a.toml".into(),
            result: Ok((summary(Outcome::Stopped { time: 1.0, clearance: 0.4 }), vec![])),
            known_failure: None,
            wall: Duration::from_millis(1500),
        };
        let bad = SceneResult {
            path: "scenes/b.toml".into(),
            result: Err("b.toml:1:1: oops".into()),
            known_failure: None,
            wall: Duration::ZERO,
        };
        let xml = junit(&[ok, bad], &run());
        assert!(xml.contains(r#"tests="2""#) && xml.contains(r#"errors="1""#), "{xml}");
        let suite = xml.lines().find(|l| l.contains("<testsuite ")).expect("a testsuite");
        for attr in [r#"time="12.500""#, r#"timestamp="2026-12-14T10:00:00""#, r#"hostname="ci-1""#] {
            assert!(suite.contains(attr), "{attr} in {suite}");
        }
        assert!(xml.contains(r#"type="ERROR""#), "errors and failures carry a type: {xml}");
        assert!(!xml.contains("disabled="), "the strict schema has no `disabled`: {xml}");
        assert!(xml.contains("scenes/a.toml") && xml.contains("b.toml:1:1: oops"), "{xml}");
        // What else the strict (Ant) schema requires: the suite as the root (its <testsuites>
        // takes no attributes), its <properties> first, its <system-out> and <system-err>
        // last, and no output inside a test case.
        assert!(xml.lines().nth(1).is_some_and(|l| l.starts_with("<testsuite ")) && !xml.contains("<testsuites"));
        let at = |tag: &str| xml.find(tag).unwrap_or_else(|| panic!("{tag} in {xml}"));
        assert!(at("<properties>") < at("<testcase ") && at("</testcase>") < at("<system-out>"), "{xml}");
        assert!(at("<system-out>") < at("<system-err") && at("<system-err") < at("</testsuite>"), "{xml}");
        let cases = &xml[at("<testcase ")..xml.rfind("</testcase>").unwrap()];
        assert!(!cases.contains("system-out") && !cases.contains("system-err"), "{xml}");
    }
}
