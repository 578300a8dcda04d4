//! Evaluation at scale: a plan (scenario families × a parameter sweep × N seeds) expanded
//! into independent runs, run in parallel, sharded across machines by index, resumable,
//! with one JSON line per finished run.
//!
//! ```toml
//! name = "example"
//! seeds = 8                 # runs per family and sweep cell (seeds 0..8 of each family)
//! duration_s = 6.0          # overrides the scenes' duration
//! baseline_every = 5        # also run the pixel-level baseline on every 5th frame (0: off)
//! target_rate = 0.05        # "safe" = the collision rate's 95 % upper bound is below this
//!
//! [[family]]
//! name = "box-in-path"
//! scene = "../scenes/random_obstacle.toml"   # relative to the plan; its distributions are
//!                                            # drawn anew for every seed
//! [sweep]                   # every axis optional; absent = the scene's own value
//! speed = [2.0, 5.0, 10.0]
//! policy = ["threshold", "stopping-distance"]
//! threshold_m = [2.5]
//! latency_s = [0.25]
//! segmenter = ["learned", "gt"]
//! noise_sd = [0.0]
//! baseline_error_m = [0.0]
//! tracking = [false, true]  # [detector] tracking
//! aggregate = ["mean"]      # [detector] aggregate: mean | median
//! hold_s = [0.0, 1.0]       # [controller] hold_s
//! lr_check = [false, true]  # [detector] lr_check
//! unmeasured = ["free", "obstacle"]  # [detector] unmeasured
//! detector = ["paper", "python3 examples/opencv_detector.py"]  # the paper's, or an external
//!                           # detector's command line (docs/protocol.md; needs --allow-commands)
//! controller = ["builtin", "python3 examples/ttc_controller.py"]  # likewise, for the controller
//! ```
//!
//! The plan alone decides each run's shard ([`deal`]: the runs dealt out to the N shards in
//! the order of a hash of their ids, so each shard gets a mix of the plan's axes and their
//! counts differ by at most one), so any number of machines split the same plan without
//! talking to each other, and merging the shards' JSON lines gives exactly the unsharded
//! result.

use crate::EvalError;
pub use crate::results::{Cell, RunRecord, finished, is_results_file, policy_name, read_records, unmeasured_name};
use parallax_scene::{BrakePolicy, DepthAggregate, Scene, Unmeasured};
use parallax_sim::{RunOptions, RunSummary, SegmenterChoice};
use rayon::prelude::*;
use serde::Deserialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// A parsed plan file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub name: String,
    pub seeds: u64,
    #[serde(default)]
    pub duration_s: Option<f64>,
    #[serde(default)]
    pub baseline_every: u32,
    /// Write an MCAP per run (off by default in sweeps).
    #[serde(default)]
    pub record: bool,
    /// The collision rate a policy must be shown to stay below (95 % upper bound) to be
    /// called safe; default 5 %.
    #[serde(default = "default_target_rate")]
    pub target_rate: f64,
    #[serde(rename = "family")]
    pub families: Vec<Family>,
    #[serde(default)]
    pub sweep: Sweep,
    /// The command line allowed the plan to start the programs it names (`--allow-commands`):
    /// never read from the file.
    #[serde(skip)]
    pub allow_commands: bool,
    /// An external detector / controller for every run, from the command line
    /// (`--detector-cmd`, `--controller-cmd`; over the scenes' and the sweep's): never read
    /// from the file.
    #[serde(skip)]
    pub detector_cmd: Option<Vec<String>>,
    #[serde(skip)]
    pub controller_cmd: Option<Vec<String>>,
    /// Diagnose every failed run as it fails (`--explain`: `parallax explain`'s re-runs, up to
    /// 15 a failure): the report's failures then say which stage fixes each. Never read from
    /// the file.
    #[serde(skip)]
    pub explain: bool,
}

fn default_target_rate() -> f64 {
    0.05
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Family {
    pub name: String,
    pub scene: PathBuf,
}

/// The swept parameters; each axis absent keeps the scene's value.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    pub speed: Option<Vec<f64>>,
    pub policy: Option<Vec<BrakePolicy>>,
    pub threshold_m: Option<Vec<f64>>,
    pub latency_s: Option<Vec<f64>>,
    pub segmenter: Option<Vec<String>>,
    pub noise_sd: Option<Vec<f64>>,
    pub baseline_error_m: Option<Vec<f64>>,
    /// `[detector] tracking`.
    pub tracking: Option<Vec<bool>>,
    /// `[detector] aggregate`: mean | median.
    pub aggregate: Option<Vec<DepthAggregate>>,
    /// `[controller] hold_s`.
    pub hold_s: Option<Vec<f64>>,
    /// `[detector] lr_check`.
    pub lr_check: Option<Vec<bool>>,
    /// `[detector] unmeasured`: free | obstacle.
    pub unmeasured: Option<Vec<Unmeasured>>,
    /// The detector: `paper` (the scene's own), or an external detector's command line.
    pub detector: Option<Vec<String>>,
    /// The controller: `builtin` (the scene's policy), or an external controller's command line.
    pub controller: Option<Vec<String>>,
}

/// A detector or controller axis value: None for `own` (`paper`, `builtin`: the scene's), else
/// the command's words.
pub fn command_of(value: &str, own: &str) -> Result<Option<Vec<String>>, String> {
    match value {
        v if v == own => Ok(None),
        cmd => match shlex::split(cmd) {
            Some(words) if !words.is_empty() => Ok(Some(words)),
            _ => Err(format!("`{cmd}` is neither \"{own}\" nor a command line")),
        },
    }
}

/// One run of the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Position in the plan's enumeration (families, then cells, then seeds).
    pub index: u64,
    /// Stable name: family, cell and seed.
    pub id: String,
    pub family: usize,
    pub cell: Cell,
    pub seed: u64,
}

/// Which share of the runs this process does: the runs [`deal`] gives shard `k` of `n`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: u64,
    pub n: u64,
}

impl Shard {
    pub const ALL: Shard = Shard { k: 0, n: 1 };

    /// `K/N` as given on the command line.
    pub fn parse(s: &str) -> Result<Shard, EvalError> {
        let bad = || EvalError::Input(format!("--shard `{s}`: expected K/N with 0 <= K < N, e.g. 0/4"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (k.trim().parse().map_err(|_| bad())?, n.trim().parse().map_err(|_| bad())?);
        if n == 0 || k >= n {
            return Err(bad());
        }
        Ok(Shard { k, n })
    }

    /// From a job array's environment. The shard index is the array index as it is, and the
    /// shard count is what the plan was split into, declared by the user: `shards`
    /// (`--shards N`), else `PARALLAX_SHARDS`, else for a Kubernetes Indexed Job
    /// `JOB_COMPLETIONS` (the manifest sets it to `completions`).
    /// - Kubernetes: shard `JOB_COMPLETION_INDEX` of N.
    /// - Slurm: shard `SLURM_ARRAY_TASK_ID` of N. Slurm's own task count is the size of this
    ///   submission, not of the split: a stepped (`--array=0-6:2`), listed (`1,3,7`) or
    ///   resubmitted (`--array=3`) array runs exactly the shards it names, so N must be
    ///   declared and an index beyond it is an error.
    pub fn from_env(get: impl Fn(&str) -> Option<String>, shards: Option<u64>) -> Result<Option<Shard>, EvalError> {
        let input = |m: &str| EvalError::Input(m.into());
        let num = |k: &str| -> Result<Option<u64>, EvalError> {
            get(k).map(|v| v.trim().parse().map_err(|_| input(&format!("{k}={v} is not a number")))).transpose()
        };
        let declared = match shards {
            Some(n) => Some(n),
            None => num("PARALLAX_SHARDS")?,
        };
        let shard = |k: u64, n: u64, from: &str| -> Result<Option<Shard>, EvalError> {
            if k >= n {
                return Err(input(&format!(
                    "{from}={k} is not a shard of {n} (shards are 0 to {})",
                    n.saturating_sub(1)
                )));
            }
            Shard::parse(&format!("{k}/{n}")).map(Some)
        };
        if let Some(k) = num("JOB_COMPLETION_INDEX")? {
            let n = match declared {
                Some(n) => n,
                None => num("JOB_COMPLETIONS")?.ok_or_else(|| {
                    input("JOB_COMPLETION_INDEX is set but JOB_COMPLETIONS is not: set it to the Job's completions (or pass --shards N)")
                })?,
            };
            return shard(k, n, "JOB_COMPLETION_INDEX");
        }
        if let Some(k) = num("SLURM_ARRAY_TASK_ID")? {
            let n = declared.ok_or_else(|| {
                input("SLURM_ARRAY_TASK_ID is set: pass --shards N (or set PARALLAX_SHARDS), the number of shards the plan is split into; the task id is the shard index")
            })?;
            return shard(k, n, "SLURM_ARRAY_TASK_ID");
        }
        if declared.is_some() {
            return Err(input(
                "--shards (or PARALLAX_SHARDS) needs a job array's index (SLURM_ARRAY_TASK_ID or JOB_COMPLETION_INDEX); outside one, use --shard K/N",
            ));
        }
        Ok(None)
    }

    /// The results file of this shard in `dir`.
    pub fn results_file(&self, dir: &Path) -> PathBuf {
        if *self == Shard::ALL {
            dir.join("results.jsonl")
        } else {
            dir.join(format!("results-{}-of-{}.jsonl", self.k, self.n))
        }
    }
}

impl Plan {
    /// Reads and checks a plan file (its families' scenes too): every error is the user's,
    /// one line with the file (and line:column where the TOML says).
    pub fn from_file(path: &Path) -> Result<Plan, EvalError> {
        Plan::read(path).map_err(EvalError::Input)
    }

    fn read(path: &Path) -> Result<Plan, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: cannot read plan: {e}", path.display()))?;
        let mut plan: Plan = toml::from_str(&text).map_err(|e| {
            let at = e.span().map(|s| {
                let before = &text[..s.start];
                format!(
                    ":{}:{}",
                    before.matches('\n').count() + 1,
                    before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1
                )
            });
            format!("{}{}: {}", path.display(), at.unwrap_or_default(), e.message().trim())
        })?;
        let base = path.parent().unwrap_or(Path::new(""));
        for f in &mut plan.families {
            f.scene = base.join(&f.scene);
            Scene::from_file(&f.scene).map_err(|e| format!("{}: family `{}`: {e}", path.display(), f.name))?;
        }
        if plan.families.is_empty() || plan.seeds == 0 {
            return Err(format!("{}: a plan needs at least one [[family]] and seeds >= 1", path.display()));
        }
        if !(plan.target_rate > 0.0 && plan.target_rate < 1.0) {
            return Err(format!("{}: target_rate must lie strictly between 0 and 1 (e.g. 0.05)", path.display()));
        }
        let sw = &plan.sweep;
        let positive = |name: &str, v: &Option<Vec<f64>>, zero_ok: bool| -> Result<(), String> {
            match v {
                Some(v) if v.is_empty() || v.iter().any(|x| !x.is_finite() || *x < 0.0 || (!zero_ok && *x == 0.0)) => {
                    Err(format!(
                        "{}: sweep.{name}: needs a non-empty list of finite numbers {}",
                        path.display(),
                        if zero_ok { ">= 0" } else { "> 0" }
                    ))
                }
                _ => Ok(()),
            }
        };
        positive("speed", &sw.speed, true)?;
        positive("threshold_m", &sw.threshold_m, false)?;
        positive("latency_s", &sw.latency_s, true)?;
        positive("noise_sd", &sw.noise_sd, true)?;
        positive("hold_s", &sw.hold_s, true)?;
        for (name, empty) in [
            ("tracking", sw.tracking.as_ref().is_some_and(Vec::is_empty)),
            ("aggregate", sw.aggregate.as_ref().is_some_and(Vec::is_empty)),
            ("lr_check", sw.lr_check.as_ref().is_some_and(Vec::is_empty)),
            ("unmeasured", sw.unmeasured.as_ref().is_some_and(Vec::is_empty)),
        ] {
            if empty {
                return Err(format!("{}: sweep.{name} needs a non-empty list", path.display()));
            }
        }
        for s in sw.segmenter.iter().flatten() {
            s.parse::<SegmenterChoice>().map_err(|e| format!("{}: sweep.segmenter: {e}", path.display()))?;
        }
        for d in sw.detector.iter().flatten() {
            command_of(d, "paper").map_err(|e| format!("{}: sweep.detector: {e}", path.display()))?;
        }
        for c in sw.controller.iter().flatten() {
            command_of(c, "builtin").map_err(|e| format!("{}: sweep.controller: {e}", path.display()))?;
        }
        Ok(plan)
    }

    /// Every run of the plan, in index order.
    pub fn runs(&self) -> Vec<RunSpec> {
        let s = &self.sweep;
        // The cartesian product, first axis outermost (the order of the runs and their indices).
        fn expand<T: Clone>(cells: Vec<Cell>, axis: &Option<Vec<T>>, set: impl Fn(&mut Cell, T)) -> Vec<Cell> {
            let Some(values) = axis else { return cells };
            cells
                .into_iter()
                .flat_map(|c| {
                    values
                        .iter()
                        .map(|v| {
                            let mut c = c.clone();
                            set(&mut c, v.clone());
                            c
                        })
                        .collect::<Vec<_>>()
                })
                .collect()
        }
        let mut cells = vec![Cell::default()];
        cells = expand(cells, &s.speed, |c, v| c.speed = Some(v));
        cells = expand(cells, &s.policy, |c, v| c.policy = Some(v));
        cells = expand(cells, &s.threshold_m, |c, v| c.threshold_m = Some(v));
        cells = expand(cells, &s.latency_s, |c, v| c.latency_s = Some(v));
        cells = expand(cells, &s.segmenter, |c, v| c.segmenter = Some(v));
        cells = expand(cells, &s.noise_sd, |c, v| c.noise_sd = Some(v));
        cells = expand(cells, &s.baseline_error_m, |c, v| c.baseline_error_m = Some(v));
        cells = expand(cells, &s.tracking, |c, v| c.tracking = Some(v));
        cells = expand(cells, &s.aggregate, |c, v| c.aggregate = Some(v));
        cells = expand(cells, &s.hold_s, |c, v| c.hold_s = Some(v));
        cells = expand(cells, &s.lr_check, |c, v| c.lr_check = Some(v));
        cells = expand(cells, &s.unmeasured, |c, v| c.unmeasured = Some(v));
        cells = expand(cells, &s.detector, |c, v| c.detector = Some(v));
        cells = expand(cells, &s.controller, |c, v| c.controller = Some(v));
        let mut runs = vec![];
        for (f, fam) in self.families.iter().enumerate() {
            for cell in &cells {
                for seed in 0..self.seeds {
                    let id = format!("{}/{}/seed={seed}", fam.name, cell_name(cell));
                    runs.push(RunSpec { index: runs.len() as u64, id, family: f, cell: cell.clone(), seed });
                }
            }
        }
        runs
    }
}

fn cell_name(c: &Cell) -> String {
    let mut parts = vec![];
    let mut put = |k: &str, v: Option<String>| {
        if let Some(v) = v {
            parts.push(format!("{k}={v}"));
        }
    };
    put("speed", c.speed.map(|v| v.to_string()));
    put("policy", c.policy.map(|p| policy_name(p).to_owned()));
    put("threshold", c.threshold_m.map(|v| v.to_string()));
    put("latency", c.latency_s.map(|v| v.to_string()));
    put("segmenter", c.segmenter.clone());
    put("noise", c.noise_sd.map(|v| v.to_string()));
    put("baseline_error", c.baseline_error_m.map(|v| v.to_string()));
    put("tracking", c.tracking.map(|v| v.to_string()));
    put("aggregate", c.aggregate.map(|a| aggregate_name(a).to_owned()));
    put("hold", c.hold_s.map(|v| v.to_string()));
    put("lr_check", c.lr_check.map(|v| v.to_string()));
    put("unmeasured", c.unmeasured.map(|u| unmeasured_name(u).to_owned()));
    // A command line as a name without spaces or slashes (run ids are paths of names).
    let word = |ch: char| if ch.is_ascii_alphanumeric() || "._-".contains(ch) { ch } else { '_' };
    put("detector", c.detector.as_ref().map(|d| d.chars().map(word).collect()));
    put("controller", c.controller.as_ref().map(|d| d.chars().map(word).collect()));
    if parts.is_empty() { "default".into() } else { parts.join(",") }
}

pub fn aggregate_name(a: DepthAggregate) -> &'static str {
    match a {
        DepthAggregate::Mean => "mean",
        DepthAggregate::Median => "median",
    }
}

/// The scene of one run: the family's file drawn with the run's seed, the cell applied.
pub fn scene_of(plan: &Plan, run: &RunSpec) -> Result<Scene, EvalError> {
    let fam = &plan.families[run.family];
    let mut s = Scene::from_file_seeded(&fam.scene, run.seed).map_err(|e| EvalError::Input(e.to_string()))?;
    apply_cell(&mut s, &run.cell)?;
    if let Some(d) = plan.duration_s {
        s.duration_s = d;
    }
    s.name = format!("{}-{}", fam.name, run.index);
    Ok(s)
}

/// A sweep cell's values laid over `s` (the one place the sweep's axes meet the scene's keys;
/// a cell's segmenter goes to the run's options, and into `detector.segmenter`).
pub fn apply_cell(s: &mut Scene, c: &Cell) -> Result<(), EvalError> {
    if let Some(v) = &c.segmenter {
        s.detector.segmenter = v.clone();
    }
    if let Some(v) = c.speed {
        s.robot.speed = v;
    }
    if let Some(p) = c.policy {
        s.controller.policy = p;
    }
    if let Some(t) = c.threshold_m {
        s.detector.threshold_m = t;
    }
    if let Some(l) = c.latency_s {
        s.controller.latency_s = l;
    }
    if let Some(n) = c.noise_sd {
        s.sensor.noise_sd = n;
    }
    if let Some(t) = c.tracking {
        s.detector.tracking = t;
    }
    if let Some(a) = c.aggregate {
        s.detector.aggregate = a;
    }
    if let Some(d) = &c.detector
        && let Some(command) = command_of(d, "paper").map_err(EvalError::Input)?
    {
        s.detector.command = command;
    }
    if let Some(d) = &c.controller
        && let Some(command) = command_of(d, "builtin").map_err(EvalError::Input)?
    {
        s.controller.command = command;
    }
    if let Some(h) = c.hold_s {
        s.controller.hold_s = h;
    }
    if let Some(v) = c.lr_check {
        s.detector.lr_check = v;
    }
    if let Some(u) = c.unmeasured {
        s.detector.unmeasured = u;
    }
    if let Some(b) = c.baseline_error_m {
        s.sensor.baseline_error_m = b;
    }
    Ok(())
}

/// The segmenter a run's cell names, if it names one (checked when the plan was read).
fn segmenter_of(run: &RunSpec) -> Result<Option<SegmenterChoice>, EvalError> {
    let parse = |s: &str| s.parse::<SegmenterChoice>().map_err(|e| EvalError::Input(format!("run {}: {e}", run.id)));
    run.cell.segmenter.as_deref().map(parse).transpose()
}

/// Keeps the complete lines of a results file, so appending after a crash stays valid.
fn repair(path: &Path) -> std::io::Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    if !text.is_empty() && !text.ends_with('\n') {
        let keep = text.rfind('\n').map_or(0, |i| i + 1);
        std::fs::write(path, &text[..keep])?;
    }
    Ok(())
}

/// How a sweep went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweepStats {
    /// Runs of this shard, and of those the ones already done before this call.
    pub runs: u64,
    pub skipped: u64,
    pub failed: u64,
    pub wall_s: f64,
    /// Resident memory (kB) before the first run, once the first [`WARM_RUNS`] runs have
    /// finished (renderers and ONNX Runtime loaded), and after the last run.
    pub rss_start_kb: Option<u64>,
    pub rss_warm_kb: Option<u64>,
    /// After how many runs `rss_warm_kb` was taken ([`WARM_RUNS`], or fewer in a short plan).
    pub warm_runs: u64,
    pub rss_end_kb: Option<u64>,
}

/// Resident memory of this process (Linux `/proc/self/status`), kB.
pub fn rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines().find_map(|l| l.strip_prefix("VmRSS:")).and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// Runs after which resident memory counts as warmed up ([`SweepStats::rss_warm_kb`]): from
/// there to the last run it should stay flat.
pub const WARM_RUNS: u64 = 10;

/// Runs this shard's share of `plan` on `jobs` threads (each learned segmenter with
/// `threads` ONNX Runtime threads), appending one JSON line per finished run to the shard's
/// results file in `out`; runs already there are not redone. `done` is called after each run
/// with (finished so far, total for this shard). Once `stop` is set (Ctrl-C), the runs going
/// end at their next frame and are not written (a rerun redoes them), and no more start.
#[allow(clippy::too_many_arguments)]
pub fn run_plan(
    plan: &Plan,
    out: &Path,
    shard: Shard,
    jobs: usize,
    threads: usize,
    backend: parallax_sim::Backend,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    done: impl Fn(u64, u64) + Sync,
) -> Result<SweepStats, EvalError> {
    let named = |axis: &Option<Vec<String>>, own: &str, key: &'static str| {
        axis.iter().flatten().find(|v| v.as_str() != own).map(|v| (key, v.clone()))
    };
    if !plan.allow_commands
        && let Some((key, v)) = named(&plan.sweep.detector, "paper", "detector")
            .or_else(|| named(&plan.sweep.controller, "builtin", "controller"))
    {
        return Err(EvalError::Input(format!(
            "plan `{}` sweeps {key} = \"{v}\": a plan file is data and starts no program unless the command line \
             says --allow-commands",
            plan.name
        )));
    }
    let t0 = std::time::Instant::now();
    let rss_start_kb = rss_kb();
    std::fs::create_dir_all(out).map_err(EvalError::write(out))?;
    let file = shard.results_file(out);
    repair(&file).map_err(EvalError::write(&file))?;
    let have: std::collections::HashSet<String> = finished(out)?.into_iter().map(|r| r.id).collect();
    let runs = plan.runs();
    let mine: Vec<RunSpec> =
        deal(&runs, shard.n).into_iter().zip(runs).filter(|&(k, _)| k == shard.k).map(|(_, r)| r).collect();
    let todo: Vec<&RunSpec> = mine.iter().filter(|r| !have.contains(&r.id)).collect();
    let skipped = (mine.len() - todo.len()) as u64;
    let writer =
        Mutex::new(std::fs::OpenOptions::new().create(true).append(true).open(&file).map_err(EvalError::write(&file))?);
    let count = std::sync::atomic::AtomicU64::new(skipped);
    let warm_at = skipped + WARM_RUNS.min(todo.len() as u64);
    let rss_warm = Mutex::new(None);
    let failed = std::sync::atomic::AtomicU64::new(0);
    let result: Result<(), EvalError> = crate::on_joined_pool(jobs, || {
        let stages = crate::StagePool::default();
        todo.par_iter().try_for_each(|run| {
            let stopped = || stop.as_ref().is_some_and(|s| s.load(std::sync::atomic::Ordering::Relaxed));
            if stopped() {
                return Ok(());
            }
            let record = one_run(plan, run, out, threads, backend, &stages, stop.clone());
            let line = match record {
                // Stopped from outside: redone when the plan resumes. A run a failed external
                // process ended is kept: an error of that run, reported as such.
                Ok(r)
                    if r.summary.error.is_none()
                        && matches!(r.summary.outcome, parallax_sim::Outcome::Interrupted { .. }) =>
                {
                    return Ok(());
                }
                Ok(r) => serde_json::to_string(&r).expect("records serialise"),
                Err(e) => {
                    failed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    return Err(e);
                }
            };
            let mut w = writer.lock().expect("writer lock");
            writeln!(w, "{line}").and_then(|_| w.flush()).map_err(EvalError::write(&file))?;
            drop(w);
            let n = count.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            if n == warm_at {
                *rss_warm.lock().expect("rss lock") = rss_kb();
            }
            done(n, mine.len() as u64);
            Ok(())
        })
    })?;
    result?;
    Ok(SweepStats {
        runs: mine.len() as u64,
        skipped,
        failed: failed.into_inner(),
        wall_s: t0.elapsed().as_secs_f64(),
        rss_start_kb,
        rss_warm_kb: rss_warm.into_inner().expect("rss lock"),
        warm_runs: warm_at - skipped,
        rss_end_kb: rss_kb(),
    })
}

/// The scene and options of `plan`'s run `id` (as `results.jsonl` names it), on `opts`
/// (its backend, the command line's programs): the run as the sweep ran it.
pub fn run_of(plan: &Plan, id: &str, opts: RunOptions) -> Result<(Scene, RunOptions), EvalError> {
    let runs = plan.runs();
    let Some(run) = runs.iter().find(|r| r.id == id) else {
        let near = runs.iter().map(|r| r.id.as_str()).min_by_key(|r| strsim::levenshtein(r, id)).unwrap_or("");
        return Err(EvalError::Input(format!("plan `{}` has no run `{id}` (the nearest: `{near}`)", plan.name)));
    };
    let opts = RunOptions {
        segmenter: opts.segmenter.clone().or(segmenter_of(run)?),
        baseline_every: None,
        allow_commands: opts.allow_commands || plan.allow_commands,
        detector_cmd: opts.detector_cmd.or_else(|| plan.detector_cmd.clone()),
        controller_cmd: opts.controller_cmd.or_else(|| plan.controller_cmd.clone()),
        ..opts
    };
    Ok((scene_of(plan, run)?, opts))
}

fn one_run(
    plan: &Plan,
    run: &RunSpec,
    out: &Path,
    threads: usize,
    backend: parallax_sim::Backend,
    stages: &crate::StagePool,
    stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
) -> Result<RunRecord, EvalError> {
    let scene = scene_of(plan, run)?;
    let context = format!("run {} ({})", run.index, run.id);
    let o = RunOptions {
        record: plan.record.then(|| out.join("recordings").join(format!("run-{:06}.mcap", run.index))),
        backend,
        segmenter: segmenter_of(run)?,
        threads: Some(threads),
        baseline_every: (plan.baseline_every > 0).then_some(plan.baseline_every),
        stop,
        allow_commands: plan.allow_commands,
        detector_cmd: plan.detector_cmd.clone(),
        controller_cmd: plan.controller_cmd.clone(),
        ..Default::default()
    };
    let (summary, pictures): (RunSummary, _) = stages.run_pictured(&scene, &o).map_err(EvalError::sim(context))?;
    // The pictures a report shows of this run, kept beside its results before its line is
    // written: a seed-0 run's first frame (its family's sample) and a failed run's decisive one.
    let keep = |picture: Option<parallax_sim::Picture>, role: &str| {
        picture.map(|p| crate::results::Shot::write(out, run.index, role, &p)).transpose()
    };
    let explained = match summary.cause.is_some() && plan.explain {
        true => Some(crate::explain::explain_run(&scene, &o, &summary, stages, 1)?),
        false => None,
    };
    let first_frame = keep(pictures.first.filter(|_| run.seed == 0), "first")?;
    let decisive_frame = keep(pictures.decisive, "decisive")?;
    Ok(RunRecord {
        index: run.index,
        id: run.id.clone(),
        family: plan.families[run.family].name.clone(),
        seed: run.seed,
        cell: run.cell.clone(),
        speed: scene.robot.speed,
        policy: scene.controller.policy,
        threshold_m: scene.detector.threshold_m,
        latency_s: scene.controller.latency_s,
        tracking: scene.detector.tracking,
        hold_s: scene.controller.hold_s,
        lr_check: scene.detector.lr_check,
        unmeasured: scene.detector.unmeasured,
        focal_px: scene.rig.focal(),
        baseline_m: scene.rig.baseline,
        margin_m: scene.controller.margin_m,
        camera: scene.sensor.camera(),
        decel: parallax_world::World::braking_deceleration(&scene),
        frame_period_s: scene.rig.frame_period_s(),
        summary,
        first_frame,
        decisive_frame,
        explained,
    })
}

/// The records of the results files of `dirs` (shards): one per run id, in plan order.
/// With `plan`, every folder must hold that plan's results (its fingerprint, which
/// `parallax eval` leaves beside them): a folder of another plan — other runs, settings or
/// scenes under the same run ids — is refused, naming it (`None` merges whatever is there).
pub fn merged(dirs: &[PathBuf], plan: Option<&Plan>) -> Result<Vec<RunRecord>, EvalError> {
    let mine = plan.map(fingerprint).transpose()?;
    let mut all = vec![];
    for d in dirs {
        if !d.is_dir() {
            return Err(EvalError::Input(format!("{}: not a folder of eval results", d.display())));
        }
        if let (Some(mine), Some(plan)) = (&mine, plan) {
            match std::fs::read_to_string(d.join(FINGERPRINT_FILE)) {
                Ok(theirs) if theirs.trim() == mine => {}
                Ok(theirs) => {
                    return Err(other_plan(
                        d,
                        &theirs,
                        plan,
                        mine,
                        "merge only this plan's shards, or pass --any-plan",
                    ));
                }
                Err(_) => {
                    return Err(EvalError::Input(format!(
                        "{}: no {FINGERPRINT_FILE}, so nothing says these results are plan `{}`'s: merge the folders `parallax eval` wrote, or pass --any-plan",
                        d.display(),
                        plan.name
                    )));
                }
            }
        }
        all.extend(finished(d)?);
    }
    all.sort_by_key(|r| r.index);
    all.dedup_by(|a, b| a.id == b.id);
    Ok(all)
}

/// Writes `records` as `out/results.jsonl`, whole or not at all, with the pictures they kept
/// copied from the folders `from` they were merged from (first the pictures, then the results
/// that name them).
pub fn write_results(out: &Path, records: &[RunRecord], from: &[PathBuf]) -> Result<PathBuf, EvalError> {
    std::fs::create_dir_all(out).map_err(EvalError::write(out))?;
    for shot in records.iter().flat_map(|r| r.first_frame.iter().chain(&r.decisive_frame)) {
        let to = out.join(&shot.file);
        let Some(source) = from.iter().map(|d| d.join(&shot.file)).find(|p| p.is_file()) else { continue };
        if to.canonicalize().ok() != source.canonicalize().ok() {
            std::fs::create_dir_all(out.join(crate::results::PICTURES_DIR)).map_err(EvalError::write(out))?;
            std::fs::copy(&source, &to).map_err(EvalError::write(&to))?;
        }
    }
    let mut text = String::new();
    for r in records {
        text += &serde_json::to_string(r).expect("records serialise");
        text.push('\n');
    }
    let path = out.join("results.jsonl");
    write_whole(&path, &text)?;
    Ok(path)
}

/// Writes `text` to `path` whole or not at all: aside first (a name no reader takes), then
/// renamed over it, so a reader — another shard, a merge — never sees it half-written.
fn write_whole(path: &Path, text: &str) -> Result<(), EvalError> {
    let name = path.file_name().and_then(|n| n.to_str()).expect("a file name");
    let tmp = path.with_file_name(format!("{name}.{}.tmp", std::process::id()));
    std::fs::write(&tmp, text).map_err(EvalError::write(&tmp))?;
    std::fs::rename(&tmp, path).map_err(EvalError::write(path))
}

/// The shard count `N` of the `results-K-of-N.jsonl` files in `dirs`, when they all agree.
pub fn shard_count(dirs: &[PathBuf]) -> Option<u64> {
    let counts: std::collections::BTreeSet<u64> = dirs
        .iter()
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flatten()
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            name.strip_prefix("results-")?.strip_suffix(".jsonl")?.split_once("-of-")?.1.parse().ok()
        })
        .collect();
    (counts.len() == 1).then(|| *counts.first().expect("one"))
}

/// A digest of what `plan`'s runs are: every run's id, the plan's run settings, and each
/// family's resolved scene (includes and defaults filled in).
pub fn fingerprint(plan: &Plan) -> Result<String, EvalError> {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(format!("{:?}|{}|{}\n", plan.duration_s, plan.baseline_every, plan.record));
    for r in plan.runs() {
        h.update(r.id.as_bytes());
        h.update(b"\n");
    }
    for f in &plan.families {
        let scene = Scene::from_file(&f.scene).map_err(|e| EvalError::Input(e.to_string()))?;
        h.update(serde_json::to_vec(&scene).expect("scenes serialise"));
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

/// `folder` holds results of another plan than `plan` (fingerprints `theirs` and `mine`).
fn other_plan(folder: &Path, theirs: &str, plan: &Plan, mine: &str, what_to_do: &str) -> EvalError {
    let theirs = theirs.trim();
    EvalError::Input(format!(
        "{} holds results of a different plan (fingerprint {}…, `{}` is {}…): {what_to_do}",
        folder.display(),
        &theirs[..12.min(theirs.len())],
        plan.name,
        &mine[..12]
    ))
}

/// The file in an output folder that names the plan its results belong to.
pub const FINGERPRINT_FILE: &str = "plan.sha256";

/// Makes `out` the folder of `plan`'s results: a new folder gets the plan's fingerprint; one
/// that holds another plan's results is refused, unless `force`, which discards them.
pub fn claim_output(plan: &Plan, out: &Path, force: bool) -> Result<(), EvalError> {
    let mine = fingerprint(plan)?;
    let path = out.join(FINGERPRINT_FILE);
    std::fs::create_dir_all(out).map_err(EvalError::write(out))?;
    match std::fs::read_to_string(&path) {
        Ok(theirs) if theirs.trim() == mine => return Ok(()),
        Ok(theirs) if !force => {
            return Err(other_plan(out, &theirs, plan, &mine, "use another --out folder, or --force to discard them"));
        }
        Ok(_) => discard_results(out)?,
        Err(_) if force => discard_results(out)?,
        Err(_) if !finished(out)?.is_empty() => {
            // Another shard of this plan may have claimed the folder a moment ago.
            if std::fs::read_to_string(&path).is_ok_and(|theirs| theirs.trim() == mine) {
                return Ok(());
            }
            return Err(EvalError::Input(format!(
                "{} holds results without a plan fingerprint: use another --out folder, or --force to discard them",
                out.display()
            )));
        }
        Err(_) => {}
    }
    // Shards may claim the folder at once.
    write_whole(&path, &format!("{mine}\n"))
}

/// Removes the results files in `out` (for `--force`).
fn discard_results(out: &Path) -> Result<(), EvalError> {
    for entry in std::fs::read_dir(out).map_err(EvalError::write(out))? {
        let p = entry.map_err(EvalError::write(out))?.path();
        if is_results_file(&p) {
            std::fs::remove_file(&p).map_err(EvalError::write(&p))?;
        }
    }
    Ok(())
}

/// The shard of `n` each of `runs` (a plan's, in plan order) falls in: the runs dealt out
/// round-robin in the order of a hash of their ids. Dealt in plan order, the shards lined up
/// with the plan's inner axes (4 shards of a 64-run plan: all the ground-truth runs in some,
/// all the learned ones in others — 36 s against 97–99 s); dealt this way each shard gets a
/// mix, and the counts differ by at most one.
pub fn deal(runs: &[RunSpec], n: u64) -> Vec<u64> {
    use sha2::{Digest, Sha256};
    let key = |r: &RunSpec| {
        let h = Sha256::digest(r.id.as_bytes());
        u64::from_le_bytes(h[..8].try_into().expect("eight bytes"))
    };
    let mut order: Vec<(u64, usize)> = runs.iter().enumerate().map(|(i, r)| (key(r), i)).collect();
    order.sort_unstable();
    let mut shard = vec![0; runs.len()];
    for (rank, &(_, i)) in order.iter().enumerate() {
        shard[i] = rank as u64 % n.max(1);
    }
    shard
}

/// The runs of `plan` that `records` lack, in plan order.
pub fn missing(plan: &Plan, records: &[RunRecord]) -> Vec<RunSpec> {
    let have: std::collections::HashSet<&str> = records.iter().map(|r| r.id.as_str()).collect();
    plan.runs().into_iter().filter(|r| !have.contains(r.id.as_str())).collect()
}

/// Writes `out`'s [`Header`](crate::results::Header) for `plan` (with `notes`: how the runs
/// were made), then its report ([`crate::report::write`]); returns the report's paths.
pub fn write_report(plan: &Plan, out: &Path, notes: &str) -> Result<[PathBuf; 2], EvalError> {
    let header = crate::results::Header { plan: plan.name.clone(), target_rate: plan.target_rate, notes: notes.into() };
    header.write(out)?;
    crate::report::write(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_come_from_the_flag_or_a_job_array() {
        assert_eq!(Shard::parse("2/4").ok(), Some(Shard { k: 2, n: 4 }));
        assert!(Shard::parse("4/4").is_err() && Shard::parse("x").is_err());
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        let k8s = Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "3"), ("JOB_COMPLETIONS", "8")]), None).ok();
        assert_eq!(k8s, Some(Some(Shard { k: 3, n: 8 })));
        assert!(Shard::from_env(env(&[("JOB_COMPLETION_INDEX", "1")]), None).is_err());
        assert_eq!(Shard::from_env(env(&[]), None).ok(), Some(None));
        // Slurm: the task id is the shard, of the declared count, whatever the array's shape.
        // `--array=0-6:2` of 8 shards: task 6 (min 0, count 4) is shard 6/8, not 6/4.
        let stepped: &[_] =
            &[("SLURM_ARRAY_TASK_ID", "6"), ("SLURM_ARRAY_TASK_MIN", "0"), ("SLURM_ARRAY_TASK_COUNT", "4")];
        assert_eq!(Shard::from_env(env(stepped), Some(8)).ok(), Some(Some(Shard { k: 6, n: 8 })));
        // `--array=1,3,7`: task 7 (min 1, count 3) is shard 7/8.
        let listed: &[_] =
            &[("SLURM_ARRAY_TASK_ID", "7"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_COUNT", "3")];
        assert_eq!(Shard::from_env(env(listed), Some(8)).ok(), Some(Some(Shard { k: 7, n: 8 })));
        // A resubmitted failed task, `--array=1`, is shard 1/8 again, not the whole plan.
        let again: &[_] =
            &[("SLURM_ARRAY_TASK_ID", "1"), ("SLURM_ARRAY_TASK_MIN", "1"), ("SLURM_ARRAY_TASK_COUNT", "1")];
        assert_eq!(Shard::from_env(env(again), Some(8)).ok(), Some(Some(Shard { k: 1, n: 8 })));
        let declared: &[_] = &[("SLURM_ARRAY_TASK_ID", "1"), ("PARALLAX_SHARDS", "8")];
        assert_eq!(Shard::from_env(env(declared), None).ok(), Some(Some(Shard { k: 1, n: 8 })));
        // Undeclared, or an index beyond the split: refused, saying what to do.
        let e = Shard::from_env(env(again), None).unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("pass --shards N"), "{e}");
        let e = Shard::from_env(env(listed), Some(4)).unwrap_err().to_string();
        assert_eq!(e, "SLURM_ARRAY_TASK_ID=7 is not a shard of 4 (shards are 0 to 3)");
        assert!(Shard::from_env(env(&[]), Some(4)).unwrap_err().to_string().contains("--shard K/N"));
    }

    #[test]
    fn shards_get_even_counts_and_a_mix_of_the_plan() {
        let plan = Plan::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../plans/example.toml")).unwrap();
        let runs = plan.runs();
        for n in [2, 3, 4, 7] {
            let dealt = deal(&runs, n);
            for k in 0..n {
                let mine: Vec<&RunSpec> = runs.iter().zip(&dealt).filter(|&(_, &s)| s == k).map(|(r, _)| r).collect();
                let (lo, hi) = (runs.len() as u64 / n, runs.len() as u64 / n + 1);
                assert!((lo..=hi).contains(&(mine.len() as u64)), "shard {k}/{n}: {} runs", mine.len());
                // Both segmenters, both families, every speed: a mix, not a slice of the plan.
                let has = |f: &dyn Fn(&RunSpec) -> bool| mine.iter().any(|r| f(r));
                assert!(
                    has(&|r| r.id.contains("segmenter=gt")) && has(&|r| r.id.contains("segmenter=learned")),
                    "{k}/{n}"
                );
                assert!(has(&|r| r.family == 0) && has(&|r| r.family == 1), "{k}/{n}");
                for v in [2.0, 5.0, 10.0] {
                    assert!(has(&|r| r.cell.speed == Some(v)), "{k}/{n} at {v} m/s");
                }
            }
        }
        // The plan alone decides: the same plan deals the same way.
        assert_eq!(deal(&runs, 4), deal(&plan.runs(), 4));
    }
}
