//! `parallax`: the command-line front end. See `parallax --help`.

mod progress;

use anyhow::Context;
use clap::{Parser, Subcommand};
use indicatif::ProgressBar;
use parallax_detect::percent;
use parallax_scene::Scene;
use parallax_scene::class::Classes;
use parallax_sim::Backend;
use parallax_sim::{Outcome, RunOptions, RunSummary, SegmenterChoice};
use progress::Progress;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "parallax", version, about = "Simulation-in-the-loop testbed for stereo-vision obstacle detection")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// Who is tested: an external detector or controller in place of the built-in ones
/// (`docs/protocol.md`), and whether a scene or plan may start the programs it names.
#[derive(clap::Args, Clone, Default)]
struct SystemArgs {
    /// An external detector in place of the paper's: a command line (program and arguments,
    /// quoted as a shell would), started once per run, e.g. "python3 examples/opencv_detector.py".
    #[arg(long, value_parser = command_line)]
    detector_cmd: Option<CommandLine>,
    /// An external braking controller in place of the built-in policy, as --detector-cmd.
    #[arg(long, value_parser = command_line)]
    controller_cmd: Option<CommandLine>,
    /// Let scenes and plans start the programs their `command` keys name (a scene file is data:
    /// without this, such a scene is refused).
    #[arg(long)]
    allow_commands: bool,
    /// What a learned segmenter's semantic channels mean: parallax (the shipped model's
    /// table) or coco (a COCO-panoptic-trained model's 133 categories, mapped: docs/classes.md)
    /// [default: the scene's detector.classes].
    #[arg(long)]
    classes: Option<Classes>,
}

impl SystemArgs {
    fn apply(self, opts: RunOptions) -> RunOptions {
        RunOptions {
            detector_cmd: self.detector_cmd.map(|c| c.0),
            controller_cmd: self.controller_cmd.map(|c| c.0),
            allow_commands: self.allow_commands,
            classes: self.classes,
            ..opts
        }
    }
}

/// `--profile foxglove|ros2`.
fn record_profile(s: &str) -> Result<parallax_scene::RecordProfile, String> {
    match s {
        "foxglove" => Ok(parallax_scene::RecordProfile::Foxglove),
        "ros2" => Ok(parallax_scene::RecordProfile::Ros2),
        other => Err(format!("unknown profile `{other}`: use foxglove or ros2")),
    }
}

/// A program and its arguments.
#[derive(Clone)]
struct CommandLine(Vec<String>);

/// A command line split as a POSIX shell splits it (quotes, backslashes; nothing expanded).
fn command_line(s: &str) -> Result<CommandLine, String> {
    match shlex::split(s) {
        Some(words) if !words.is_empty() => Ok(CommandLine(words)),
        Some(_) => Err("is empty: give a program and its arguments".into()),
        None => Err("has an unbalanced quote".into()),
    }
}

/// A rectified stereo pair on disk.
#[derive(clap::Args)]
struct PairArgs {
    #[arg(long)]
    left: PathBuf,
    #[arg(long)]
    right: PathBuf,
    /// Middlebury calib.txt (cam0, baseline in mm, doffs, ndisp).
    #[arg(long)]
    calib: PathBuf,
}

impl PairArgs {
    fn read(&self) -> Result<parallax_eval::middlebury::Pair, Failure> {
        Ok(parallax_eval::middlebury::read_pair(&self.left, &self.right, &self.calib)?)
    }
}

#[derive(Subcommand)]
enum EvalAction {
    /// Merge shard outputs into one folder and write its report.
    Merge {
        /// Folders holding results*.jsonl of one plan.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// The plan: checks that every run is there, and writes the report.
        #[arg(long)]
        plan: Option<PathBuf>,
        /// Write the report even when runs of the plan are missing.
        #[arg(long)]
        allow_partial: bool,
        /// Merge folders whose results another plan wrote (its fingerprint differs): the
        /// plan's run ids are still what is merged (otherwise refused).
        #[arg(long, requires = "plan")]
        any_plan: bool,
        /// Exit 1 unless every cell is safe (with --plan, every run present).
        #[arg(long)]
        fail_unless_safe: bool,
    },
    /// Re-write report.md and report.html of a results folder from what it holds (its
    /// results, sweep.json and the pictures the runs kept): runs nothing, needs no GPU.
    Report {
        /// A folder `parallax eval` (or `eval merge`) wrote.
        dir: PathBuf,
    },
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene in closed loop and record it to MCAP.
    Run {
        /// Scene file (TOML), e.g. scenes/box_ahead_10ms.toml.
        scene: PathBuf,
        /// Recording path [default: recordings/<scene file name>.mcap].
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not record.
        #[arg(long, conflicts_with = "out")]
        no_record: bool,
        /// Graphics backend: auto, gl or vulkan.
        #[arg(long, default_value = "auto")]
        backend: Backend,
        /// Segmenter: learned (the shipped model, built in; PARALLAX_MODEL replaces it), learned-int8 (its int8 variant, built in), gt (ground-truth oracle) or PATH.onnx
        /// [default: the scene's detector.segmenter, itself "learned" by default].
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        /// ONNX Runtime intra-op threads for a learned segmenter.
        #[arg(long, default_value_t = 2, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
        threads: usize,
        /// Run every stage on one thread, one after the other, instead of detecting each frame
        /// while the next renders and recording on a thread of its own (same run, same recording
        /// content; slower).
        #[arg(long)]
        sequential: bool,
        /// Recording profile: foxglove (Foxglove's schemas; what `replay` reads) or ros2 (a
        /// rosbag2 file for `ros2 bag play`) [default: the scene's record.profile].
        #[arg(long, value_parser = record_profile)]
        profile: Option<parallax_scene::RecordProfile>,
        #[command(flatten)]
        system: SystemArgs,
    },
    /// Which stage to fix: re-run a failed run (a collision or a nuisance stop) with one stage
    /// at a time replaced by its ideal — ground-truth segmentation, ground-truth depth at the
    /// keypoints, an ideal sensor, zero response latency, the stopping-distance policy — then
    /// two at a time if none alone removes the failure; print which do.
    Explain {
        /// A scene file, or with --plan one of the plan's run ids (as results.jsonl names it).
        target: String,
        /// The plan whose run `TARGET` is.
        #[arg(long)]
        plan: Option<PathBuf>,
        /// The scene's seed (distributions sampled anew) [default: the scene's `seed`].
        #[arg(long, conflicts_with = "plan")]
        seed: Option<u64>,
        /// Segmenter of the run to explain [default: the scene's detector.segmenter].
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        /// Re-runs at once [default: the number of cores].
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
        jobs: Option<usize>,
        /// Also write the diagnosis as JSON here.
        #[arg(long)]
        json: Option<PathBuf>,
        #[arg(long, default_value = "auto")]
        backend: Backend,
        #[command(flatten)]
        system: SystemArgs,
    },
    /// Search a scene family for runs that break its `[expect]` (or, without one, collide):
    /// a Latin hypercube, then the cross-entropy method over its distributions and --vary
    /// ranges; shrink each failure to its simplest concrete scene (DIR/failure-K.toml) and
    /// bisect its boundary along every parameter; DIR/falsify.json and DIR/report.html.
    Falsify {
        /// A scene file (a family: its distributions are the space), or a plan's family,
        /// PLAN.toml#FAMILY (its scene, duration and sweep cells).
        target: String,
        /// Runs of the search (shrinking and boundaries come on top).
        #[arg(long, value_parser = clap::value_parser!(u64))]
        budget: u64,
        /// Output folder (a second call with the same target resumes from its runs).
        #[arg(long)]
        out: PathBuf,
        /// A scene key searched over a range, KEY=LO..HI: speed=1..10, controller.latency_s=0.1..0.5,
        /// obstacle[0].at[0]=8..20 (repeatable; a last name that one key has will do).
        #[arg(long, value_name = "KEY=LO..HI")]
        vary: Vec<parallax_eval::falsify::Vary>,
        /// A scene key held at a value for every run, KEY=VALUE: controller.policy=stopping-distance
        /// (repeatable).
        #[arg(long, value_name = "KEY=VALUE")]
        set: Vec<parallax_eval::falsify::Setting>,
        /// Seed of the search.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// cem (a Latin hypercube, then the cross-entropy method) or random (as a sweep draws).
        #[arg(long, default_value = "cem")]
        method: parallax_eval::falsify::Method,
        /// End the search at its first failure.
        #[arg(long)]
        stop_at_first: bool,
        /// How many of the failures found are shrunk and written.
        #[arg(long, default_value_t = 1)]
        failures: usize,
        /// Bisection steps of each boundary.
        #[arg(long, default_value_t = 7)]
        boundary_steps: u32,
        /// Do not diagnose the shrunk failures (by default each is re-run as `parallax explain`
        /// does, up to 15 runs, to say which stage fixes it).
        #[arg(long)]
        no_explain: bool,
        /// Segmenter of every run [default: the scene's detector.segmenter].
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        /// Runs at once [default: the number of cores].
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
        jobs: Option<usize>,
        /// Discard runs in --out that another target or requirement made (otherwise refused).
        #[arg(long)]
        force: bool,
        /// Run island K of N only: an independent search from seed + K with its share of the
        /// budget, its runs in DIR/falsify-K-of-N.jsonl, its findings in DIR/island-K-of-N.json
        /// (no shrinking) [default: in a job array, K = its index (SLURM_ARRAY_TASK_ID or
        /// JOB_COMPLETION_INDEX) of --shards].
        #[arg(long, conflicts_with_all = ["shards", "merge"])]
        shard: Option<String>,
        /// In a job array: the number of islands the search is split into.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..), conflicts_with = "merge")]
        shards: Option<u64>,
        /// Merge the N islands in DIR (every one must be there): shrink, bisect, explain and
        /// report the failures of all their runs.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        merge: Option<u64>,
        #[arg(long, default_value = "auto")]
        backend: Backend,
        #[command(flatten)]
        system: SystemArgs,
    },
    /// Render the scene's first frame and write it as PNGs (left, right as the detector sees
    /// them; left_raw, right_raw as the sensor saw them; GT depth/class, mask) and the rig's
    /// calibration as OpenCV's calibration.yaml.
    Snapshot {
        scene: PathBuf,
        /// Output folder.
        #[arg(long, default_value = "recordings/snapshot")]
        out: PathBuf,
        #[arg(long, default_value = "auto")]
        backend: Backend,
    },
    /// Shoot OpenCV's 9 × 6 checkerboard at N poses through the scene's rig (raw images,
    /// left_NN.png / right_NN.png) with the configured calibration (calibration.yaml), for
    /// cv2.calibrateCamera / cv2.stereoCalibrate.
    CalibShots {
        scene: PathBuf,
        /// How many poses of the board.
        #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..=500))]
        poses: u64,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value = "auto")]
        backend: Backend,
    },
    /// Render randomised scenes as a COCO panoptic dataset (left images, PNG segment maps, JSON).
    Dataset {
        /// Output folder (images/, panoptic/, panoptic.json).
        #[arg(long)]
        out: PathBuf,
        /// Number of images.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        count: u64,
        /// Seed of the scene family; use different seeds for training and held-out sets.
        #[arg(long)]
        seed: u64,
        #[arg(long, default_value_t = 1)]
        min_objects: u32,
        #[arg(long, default_value_t = 8)]
        max_objects: u32,
        /// Farthest obstacle placement (m).
        #[arg(long, default_value_t = 12.0)]
        max_distance: f64,
        /// The richer world on top of the primitives: the asset library with its named
        /// classes, kerbs and thin poles, shadows, sky gradients, real lenses (rectified).
        #[arg(long)]
        world: bool,
        #[arg(long, default_value = "auto")]
        backend: Backend,
    },
    /// Panoptic quality of a segmenter on held-out rendered scenes, and the detector's
    /// obstacle-mask precision/recall with it and with the GT segmenter.
    PanopticEval {
        /// Family seed of the held-out scenes (training used another).
        #[arg(long, default_value_t = 2)]
        seed: u64,
        #[arg(long, default_value_t = 300, value_parser = clap::value_parser!(u64).range(1..))]
        count: u64,
        /// learned (the shipped model, built in), learned-int8, gt or PATH.onnx.
        #[arg(long, default_value = "learned")]
        segmenter: SegmenterChoice,
        /// What the model's semantic channels mean: parallax or coco (docs/classes.md).
        #[arg(long, default_value = "parallax")]
        classes: Classes,
        /// Also write the predictions here as COCO panoptic data.
        #[arg(long)]
        export: Option<PathBuf>,
        /// Held-out scenes of the richer world (`parallax dataset --world`).
        #[arg(long)]
        world: bool,
        #[arg(long, default_value = "auto")]
        backend: Backend,
    },
    /// Check scene files without running them: syntax, unknown keys, semantic errors.
    Check {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Also draw the (one) scene from above as an SVG: robot, corridor, obstacles, their
        /// motion, and the spread of its distributions over --draws further seeds.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Further draws of the scene's distributions shown on the map.
        #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(0..=1000))]
        draws: u64,
    },
    /// Run every scene with `[expect]` under PATHS (files or folders) and check it.
    Test {
        /// Scene files or folders [default: scenes].
        paths: Vec<PathBuf>,
        /// Also write the results as JUnit XML here.
        #[arg(long)]
        junit: Option<PathBuf>,
        /// Scenes run at once [default: the number of cores].
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
        jobs: Option<usize>,
        /// Segmenter for every scene, overriding each scene's detector.segmenter.
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        #[arg(long, default_value = "auto")]
        backend: Backend,
        #[command(flatten)]
        system: SystemArgs,
    },
    /// Re-run the detector on a recording's frames and compare its obstacle masks with the
    /// recorded ground truth and the recorded detections.
    Replay {
        recording: PathBuf,
        /// Segmenter [default: the recorded scene's detector.segmenter].
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        /// Exit with 1 unless at least this share (0 to 1) of frames reproduces the recorded mask exactly.
        #[arg(long, default_value_t = 1.0, value_parser = fraction, allow_negative_numbers = true)]
        min_identical: f64,
    },
    /// Dense block-matching disparity (the pixel-level baseline) of any rectified pair, e.g.
    /// Middlebury's: writes a PFM (inf = no disparity) and optionally the obstacle mask.
    Stereo {
        #[command(flatten)]
        pair: PairArgs,
        /// Disparity map to write (PFM).
        #[arg(long)]
        out: PathBuf,
        /// Block-matching window side (odd, 3 to 15).
        #[arg(long, default_value_t = 15)]
        window: usize,
        /// Disparities searched [default: the calib's ndisp, else 64].
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=65_536), allow_negative_numbers = true)]
        max_disparity: Option<usize>,
        /// Also write the pixel-level obstacle mask (PNG): depth within --threshold.
        #[arg(long)]
        mask: Option<PathBuf>,
        /// Obstacle threshold for --mask (m).
        #[arg(long, default_value_t = 2.5, value_parser = positive, allow_negative_numbers = true)]
        threshold: f64,
        /// Match this many times and print the median time (a benchmark on your own pair).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
        repeat: u32,
        /// Clip of the horizontal-Sobel prefilter (StereoBM's `XSOBEL`, cap 31); 0 matches the
        /// grey levels themselves.
        #[arg(long, default_value_t = 31, value_parser = clap::value_parser!(u8).range(0..=127))]
        prefilter_cap: u8,
        /// Ground-truth disparity (PFM, e.g. Middlebury's disp0.pfm): print bad-1.0 / 2.0 / 4.0
        /// over its valid pixels, missing counted as bad.
        #[arg(long)]
        gt: Option<PathBuf>,
    },
    /// The object-level detector (the paper's method) on any rectified pair, e.g.
    /// Middlebury's, with a given segmentation or a segmentation model; writes the obstacle mask.
    Detect {
        #[command(flatten)]
        pair: PairArgs,
        /// Label image (PNG): each distinct non-zero value is one object.
        #[arg(long, conflicts_with = "segmenter")]
        segmentation: Option<PathBuf>,
        /// Segmentation model instead: learned or PATH.onnx.
        #[arg(long)]
        segmenter: Option<SegmenterChoice>,
        /// What the model's semantic channels mean: parallax or coco, e.g. a COCO-trained
        /// Panoptic-DeepLab with `--segmenter model.onnx --classes coco` (docs/classes.md).
        #[arg(long, default_value = "parallax", requires = "segmenter")]
        classes: Classes,
        /// Obstacle mask to write (PNG, 255 = obstacle).
        #[arg(long)]
        out: PathBuf,
        /// Obstacle threshold (m).
        #[arg(long, default_value_t = 2.5, value_parser = positive, allow_negative_numbers = true)]
        threshold: f64,
        /// Block-matching window side (odd).
        #[arg(long, default_value_t = 11)]
        window: u32,
        /// Disparities searched [default: the calib's ndisp, else 128].
        #[arg(long, value_parser = clap::value_parser!(u32).range(1..=65_536), allow_negative_numbers = true)]
        max_disparity: Option<u32>,
    },
    /// Collision-rate evaluation: scenario families × a parameter sweep × seeds, in parallel,
    /// resumable and shardable; writes results.jsonl, report.md and report.html.
    #[command(args_conflicts_with_subcommands = true)]
    Eval {
        #[command(subcommand)]
        action: Option<EvalAction>,
        /// The plan (TOML), e.g. plans/example.toml.
        plan: Option<PathBuf>,
        /// Output folder (results are appended; finished runs are not redone).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Run only shard K of N (the plan's runs dealt out by a hash of their ids) [default:
        /// in a job array, shard K = the array index (JOB_COMPLETION_INDEX or
        /// SLURM_ARRAY_TASK_ID) of --shards; else all].
        #[arg(long, conflicts_with = "shards")]
        shard: Option<String>,
        /// In a job array: the number of shards the plan is split into; the array index is the
        /// shard [default: PARALLAX_SHARDS, or JOB_COMPLETIONS for Kubernetes].
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        shards: Option<u64>,
        /// Runs at once [default: the number of cores].
        #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1024))]
        jobs: Option<usize>,
        /// Discard results in --out that another plan wrote (otherwise refused).
        #[arg(long)]
        force: bool,
        /// Exit 1 unless every cell is safe: its collision rate's 95 % upper bound below the
        /// plan's `target_rate`, with no nuisance stop (a CI gate). Not with a shard: decide
        /// on the merge.
        #[arg(long)]
        fail_unless_safe: bool,
        /// Diagnose every failed run as `parallax explain` does (up to 15 more runs each): the
        /// report's failures say which stage fixes each.
        #[arg(long)]
        explain: bool,
        #[arg(long, default_value = "auto")]
        backend: Backend,
        /// (--allow-commands also lets the plan start what its `sweep.detector` /
        /// `sweep.controller` command lines and its scenes' `command` keys name.)
        #[command(flatten)]
        system: SystemArgs,
    },
    /// Print the JSON Schema of scene files (for editor completion).
    Schema,
    /// Measure renderer, detector and closed-loop speed; prints medians.
    Bench {
        /// Frames per measurement.
        #[arg(long, default_value_t = 200, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
        frames: usize,
        #[arg(long, default_value = "auto")]
        backend: Backend,
        /// Only these sections (repeat, or comma-separated): stages, segmentation,
        /// real-cameras, recording, protocol, python, loop, throughput [default: all].
        #[arg(long, value_delimiter = ',')]
        only: Vec<parallax_bench::Section>,
    },
}

/// The exit-code table, one for every command (README, "Exit codes"). Argument errors found
/// by clap exit 2 as well.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Exit {
    /// The command ran and what it checks did not pass: a scene failed its `[expect]` (or
    /// passed a known failure), a replay differs, a merged set misses runs.
    CheckFailed,
    /// Bad input: arguments, scene, plan, calib, image, recording or model files, an output
    /// folder that another plan wrote.
    BadInput,
    /// The command failed while running: no renderer, an inference error, an output that
    /// cannot be written.
    Runtime,
    /// An external detector or controller failed: it could not be started, exited, crashed,
    /// hung past its `timeout_s`, answered garbage or spoke another protocol version.
    External,
    /// `run` was stopped by this signal (SIGINT, SIGTERM): 128 + its number, as shells report it.
    Interrupted(i32),
}

impl Exit {
    fn code(self) -> u8 {
        match self {
            Exit::CheckFailed => 1,
            Exit::BadInput => 2,
            Exit::Runtime => 3,
            Exit::External => 4,
            Exit::Interrupted(signal) => (128 + signal) as u8,
        }
    }
}

/// A failed command: what it means to the caller, and the one line that says why.
#[derive(Debug)]
struct Failure {
    exit: Exit,
    error: anyhow::Error,
}

/// `?` on an `anyhow` error (an I/O context, a renderer) is a runtime failure; input is
/// marked where it is read, with [`Classify::bad_input`].
impl From<anyhow::Error> for Failure {
    fn from(error: anyhow::Error) -> Self {
        Failure { exit: Exit::Runtime, error }
    }
}

/// An evaluation error says itself whose it is.
impl From<parallax_eval::EvalError> for Failure {
    fn from(e: parallax_eval::EvalError) -> Self {
        let exit = if e.is_bad_input() { Exit::BadInput } else { Exit::Runtime };
        Failure { exit, error: e.into() }
    }
}

/// A simulation error is the user's to fix when it names a model or a setting.
impl From<parallax_sim::SimError> for Failure {
    fn from(e: parallax_sim::SimError) -> Self {
        let exit = match &e {
            parallax_sim::SimError::External(_) => Exit::External,
            e if e.is_bad_input() => Exit::BadInput,
            _ => Exit::Runtime,
        };
        Failure { exit, error: e.into() }
    }
}

trait Classify<T> {
    fn bad_input(self) -> Result<T, Failure>;
    fn runtime(self) -> Result<T, Failure>;
}
impl<T, E: std::fmt::Display> Classify<T> for Result<T, E> {
    fn bad_input(self) -> Result<T, Failure> {
        self.map_err(|e| Failure { exit: Exit::BadInput, error: anyhow::anyhow!("{e:#}") })
    }
    fn runtime(self) -> Result<T, Failure> {
        self.map_err(|e| Failure { exit: Exit::Runtime, error: anyhow::anyhow!("{e:#}") })
    }
}

/// Fails with `exit` unless `ok`.
fn ensure(ok: bool, exit: Exit, why: impl FnOnce() -> String) -> Result<(), Failure> {
    if ok { Ok(()) } else { Err(Failure { exit, error: anyhow::Error::msg(why()) }) }
}

fn main() -> ExitCode {
    // `parallax … | head` ends quietly, as command-line tools do, instead of panicking in println.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    match dispatch(Cli::parse().command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) => {
            eprintln!("error: {:#}", f.error);
            ExitCode::from(f.exit.code())
        }
    }
}

/// Ctrl-C and SIGTERM, caught: the first sets `flag` (the command ends at its next frame or
/// run and says so), a second ends the process at once.
struct Interrupt {
    flag: std::sync::Arc<std::sync::atomic::AtomicBool>,
    signal: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

impl Interrupt {
    fn catch() -> Result<Interrupt, Failure> {
        let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let signal = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, flag.clone()).runtime()?;
            signal_hook::flag::register(sig, flag.clone()).runtime()?;
            signal_hook::flag::register_usize(sig, signal.clone(), sig as usize).runtime()?;
        }
        Ok(Interrupt { flag, signal })
    }

    fn caught(&self) -> bool {
        self.flag.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The failure an interrupted command ends with: `what` happened, exit 128 + signal.
    fn failure(&self, what: &str) -> Failure {
        let sig = self.signal.load(std::sync::atomic::Ordering::Relaxed) as i32;
        let name = if sig == signal_hook::consts::SIGTERM { "SIGTERM" } else { "SIGINT" };
        Failure { exit: Exit::Interrupted(sig), error: anyhow::anyhow!("interrupted by {name} {what}") }
    }
}

fn dispatch(command: Command) -> Result<(), Failure> {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    match command {
        Command::Run { scene: path, out, no_record, backend, segmenter, threads, sequential, profile, system } => {
            let mut scene = Scene::from_file(&path).bad_input()?;
            if let Some(p) = profile {
                scene.record.profile = p;
            }
            let out = (!no_record).then(|| out.unwrap_or_else(|| default_recording(&path)));
            let opts = system.apply(RunOptions {
                record: out,
                backend,
                segmenter,
                threads: Some(threads),
                sequential,
                ..Default::default()
            });
            opts.segmenter_for(&scene).map_err(|e| format!("{}: {e}", path.display())).bad_input()?;
            opts.clients_for(&scene).map_err(|e| format!("{}: {e}", path.display())).bad_input()?;
            // Ctrl-C or SIGTERM end the run at the next frame and finish its recording.
            let interrupt = Interrupt::catch()?;
            let record = opts.record.clone();
            let s = run(&scene, RunOptions { stop: Some(interrupt.flag.clone()), ..opts })?;
            match s.outcome {
                Outcome::Interrupted { time, .. } => {
                    let kept = record.map_or(String::new(), |p| format!("; {} holds the run up to there", p.display()));
                    Err(interrupt.failure(&format!("at t = {time:.3} s{kept}")))
                }
                _ => Ok(()),
            }
        }
        Command::Explain { target, plan, seed, segmenter, jobs, json, backend, system } => {
            let opts = system.apply(RunOptions { backend, segmenter, ..Default::default() });
            explain(&target, plan.as_deref(), seed, opts, jobs.unwrap_or(cores), json.as_deref())
        }
        Command::Falsify {
            target,
            budget,
            out,
            vary,
            set,
            seed,
            method,
            stop_at_first,
            failures,
            boundary_steps,
            no_explain,
            segmenter,
            jobs,
            force,
            shard,
            shards,
            merge,
            backend,
            system,
        } => {
            use parallax_eval::falsify::Split;
            use parallax_eval::sweep::Shard;
            let island = match shard {
                Some(s) => Some(Shard::parse(&s)?),
                None if merge.is_none() => Shard::from_env(|k| std::env::var(k).ok(), shards)?,
                None => None,
            };
            let split = match (island, merge) {
                (Some(s), _) => Split::Island(s),
                (None, Some(n)) => Split::Merge(n),
                (None, None) => Split::None,
            };
            let jobs = jobs.unwrap_or(cores);
            let run = system.apply(RunOptions {
                backend,
                segmenter,
                threads: Some((cores / jobs).max(1)),
                ..Default::default()
            });
            let opts = parallax_eval::falsify::Options {
                budget,
                seed,
                method,
                stop_at_first,
                failures,
                boundary_steps,
                explain: !no_explain,
                jobs,
                run,
                force,
                split,
            };
            falsify(&target, &vary, &set, &opts, &out)
        }
        Command::Snapshot { scene, out, backend } => snapshot(&Scene::from_file(&scene).bad_input()?, &out, backend),
        Command::CalibShots { scene, poses, out, backend } => {
            calib_shots(&Scene::from_file(&scene).bad_input()?, poses as usize, &out, backend)
        }
        Command::Dataset { out, count, seed, min_objects, max_objects, max_distance, world, backend } => {
            let family =
                parallax_dataset::Family { min_objects, max_objects, max_distance, world, ..Default::default() };
            ensure(min_objects <= max_objects && max_distance > 1.2, Exit::BadInput, || {
                "need --min-objects <= --max-objects and --max-distance > 1.2".into()
            })?;
            let bar = ProgressBar::new(count);
            let r = parallax_dataset::export(&out, &family, count, seed, backend, |n| bar.set_position(n));
            bar.finish_and_clear();
            println!("wrote {count} images and {}", r.runtime()?.display());
            Ok(())
        }
        Command::PanopticEval { seed, count, segmenter, classes, export, world, backend } => {
            let family = parallax_dataset::Family { world, ..Default::default() };
            panoptic_eval(&family, seed, count, &segmenter.with_classes(classes), export.as_deref(), backend)
        }
        Command::Check { files, map, draws } => {
            check(&files)?;
            match (map, files.as_slice()) {
                (None, _) => Ok(()),
                (Some(out), [file]) => draw_map(file, &out, draws),
                (Some(_), _) => Err(Failure {
                    exit: Exit::BadInput,
                    error: anyhow::anyhow!("--map draws one scene: give one file"),
                }),
            }
        }
        Command::Test { paths, junit, jobs, segmenter, backend, system } => {
            let paths = if paths.is_empty() { vec![PathBuf::from("scenes")] } else { paths };
            let jobs = jobs.unwrap_or(cores);
            // Share the cores between parallel runs rather than oversubscribing them.
            let threads = Some((cores / jobs).max(1));
            let opts = system.apply(RunOptions { record: None, backend, segmenter, threads, ..Default::default() });
            let passed = suite(&paths, junit.as_deref(), jobs, opts)?;
            ensure(passed, Exit::CheckFailed, || "the suite did not pass (see the table above)".into())
        }
        Command::Replay { recording, segmenter, min_identical } => {
            let r = replay(&recording, segmenter)?;
            ensure((r.identical_frames as f64) >= min_identical * r.frames as f64, Exit::CheckFailed, || {
                format!(
                    "replay differs from the recording (fewer than {:.0} % identical frames)",
                    min_identical * 100.0
                )
            })
        }
        Command::Stereo { pair, out, window, max_disparity, mask, threshold, repeat, prefilter_cap, gt } => {
            let matcher = (window, max_disparity, prefilter_cap);
            stereo(&pair, &out, matcher, mask.as_deref(), threshold, repeat, gt.as_deref())
        }
        Command::Detect { pair, segmentation, segmenter, classes, out, threshold, window, max_disparity } => {
            let segmenter = segmenter.map(|s| s.with_classes(classes));
            detect(&pair, segmentation.as_deref(), segmenter, &out, threshold, window, max_disparity)
        }
        Command::Eval {
            action: Some(EvalAction::Merge { dirs, out, plan, allow_partial, any_plan, fail_unless_safe }),
            ..
        } => {
            let flags = MergeFlags { allow_partial, any_plan, fail_unless_safe };
            eval_merge(&dirs, &out, plan.as_deref(), flags)
        }
        Command::Eval { action: Some(EvalAction::Report { dir }), .. } => eval_report(&dir),
        Command::Eval {
            action: None,
            plan: Some(plan),
            out: Some(out),
            shard,
            shards,
            jobs,
            force,
            fail_unless_safe,
            explain,
            backend,
            system,
        } => eval(&plan, &out, shard.as_deref(), shards, jobs, force, fail_unless_safe, explain, system, backend),
        Command::Eval { .. } => Err(Failure {
            exit: Exit::BadInput,
            error: anyhow::anyhow!(
                "usage: parallax eval PLAN.toml --out DIR  |  parallax eval merge DIR... --out DIR  |  parallax eval report DIR"
            ),
        }),
        Command::Schema => {
            println!("{}", serde_json::to_string_pretty(&parallax_scene::schema()).expect("schemas serialise"));
            Ok(())
        }
        Command::Bench { frames, backend, only } => {
            Ok(parallax_bench::run(frames, backend, &only, &mut std::io::stdout())?)
        }
    }
}

/// A share from 0 to 1 (`--min-identical 0.95`).
fn fraction(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if (0.0..=1.0).contains(&v) => Ok(v),
        Ok(v) => Err(format!("must be a share from 0 to 1 (0.95 for 95 %), got {v}")),
        Err(e) => Err(e.to_string()),
    }
}

/// A finite number > 0 (a distance, a threshold).
fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(v) => Err(format!("must be a finite number > 0, got {v}")),
        Err(e) => Err(e.to_string()),
    }
}

/// `parallax check`: every file, every error with its caret; exit 2 if any is bad.
fn check(files: &[PathBuf]) -> Result<(), Failure> {
    let mut bad = 0;
    for f in files {
        match Scene::from_file(f) {
            Ok(s) => println!(
                "{}: ok ({} obstacles{})",
                f.display(),
                s.obstacles.len(),
                if s.expect.is_some() { ", has [expect]" } else { "" }
            ),
            Err(e) => {
                bad += 1;
                eprintln!("error: {e}");
                if let Some(snippet) = e.snippet() {
                    eprintln!("{snippet}");
                }
            }
        }
    }
    ensure(bad == 0, Exit::BadInput, || format!("{bad} of {} scene files have errors", files.len()))
}

/// `parallax check --map`: the scene from above, with `draws` further seeds of its distributions.
fn draw_map(file: &Path, out: &Path, draws: u64) -> Result<(), Failure> {
    let scene = Scene::from_file(file).bad_input()?;
    let seed = scene.seed;
    let others: Vec<Scene> = (1..=draws)
        .map(|k| Scene::from_file_seeded(file, seed.wrapping_add(k)))
        .collect::<Result<_, _>>()
        .bad_input()?;
    // A scene without distributions draws the same every time: nothing faint to show.
    let others: Vec<Scene> = others.into_iter().filter(|s| s.obstacles != scene.obstacles).collect();
    let svg = parallax_scene::map::map_svg(&scene, &others);
    std::fs::write(out, svg).with_context(|| format!("writing {}", out.display()))?;
    println!("map        {} ({} further draws)", out.display(), others.len());
    Ok(())
}

/// `parallax test`: runs the suite with a progress bar, prints the table; Ok(all passed).
fn suite(paths: &[PathBuf], junit: Option<&Path>, jobs: usize, opts: RunOptions) -> Result<bool, Failure> {
    // A JUnit path that cannot be written fails now, not after the whole suite.
    if let Some(dir) = junit.and_then(Path::parent).filter(|d| !d.as_os_str().is_empty()) {
        ensure(dir.is_dir(), Exit::BadInput, || format!("--junit: folder {} does not exist", dir.display()))?;
    }
    let clock = parallax_eval::SuiteClock::start();
    let files = parallax_eval::discover(paths)?;
    ensure(!files.is_empty(), Exit::BadInput, || {
        format!(
            "no scene with [expect] under {}",
            paths.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
        )
    })?;
    let progress = Progress::new(
        files.len() as u64,
        "{spinner} [{bar:30}] {pos}/{len} scenes ({elapsed}, ETA {eta}) {msg}",
        std::time::Duration::ZERO,
    );
    let done = std::sync::atomic::AtomicUsize::new(0);
    // Ctrl-C or SIGTERM: the scenes running end at their next frame, the rest do not start.
    let interrupt = Interrupt::catch()?;
    let opts = RunOptions { stop: Some(interrupt.flag.clone()), ..opts };
    let results = parallax_eval::run_suite(&files, jobs, &opts, |r| {
        let label = r.status().label();
        progress.bar.set_message(format!("{label} {}", r.path.display()));
        progress.bar.inc(1);
        let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
        progress.line(true, || {
            format!("test       [{n}/{}] {label} {} ({:.1} s)", files.len(), r.path.display(), r.wall.as_secs_f64())
        });
    })?;
    progress.bar.finish_and_clear();
    print!("{}", parallax_eval::table(&results));
    if interrupt.caught() {
        let finished = results.iter().filter(|r| r.finished()).count();
        let junit = junit.map_or(String::new(), |p| format!("; {} not written", p.display()));
        return Err(interrupt.failure(&format!("after {finished} of {} scenes ran to their end{junit}", results.len())));
    }
    if let Some(p) = junit {
        std::fs::write(p, parallax_eval::junit(&results, &clock.stop()))
            .with_context(|| format!("writing {}", p.display()))?;
        println!("junit      {}", p.display());
    }
    Ok(results.iter().all(|r| r.passed()))
}

/// `parallax replay`: prints the comparison.
fn replay(path: &Path, segmenter: Option<SegmenterChoice>) -> Result<parallax_eval::Replay, Failure> {
    let rec = parallax_record::read::Recording::open(path).bad_input()?;
    let segmenter = RunOptions { segmenter, ..Default::default() }.segmenter_for(&rec.scene).bad_input()?;
    let r = parallax_eval::replay(&rec, &segmenter)?;
    let pr = |label: &str, m: &parallax_detect::PrecisionRecall| {
        println!("{label:28} precision {:>7}  recall {:>7}", percent(m.precision()), percent(m.recall()))
    };
    println!("recording  {} (scene `{}`, {} frames)", path.display(), rec.scene.name, r.frames);
    if rec.unfinished {
        println!("unfinished recording (the run was killed before it ended): {} frames recovered", r.frames);
    }
    pr("replayed vs ground truth", &r.replayed);
    pr("recorded vs ground truth", &r.recorded);
    println!(
        "replayed vs recorded       {} of {} frames identical, {} pixels differ",
        r.identical_frames, r.frames, r.differing_pixels
    );
    Ok(r)
}

/// `parallax stereo`: the dense baseline on a pair of image files.
fn stereo(
    pair: &PairArgs,
    out: &Path,
    (window, max_disparity, prefilter_cap): (usize, Option<usize>, u8),
    mask: Option<&Path>,
    threshold: f64,
    repeat: u32,
    gt: Option<&Path>,
) -> Result<(), Failure> {
    use parallax_detect::dense::{DenseConfig, disparity_map, obstacle_mask};
    use parallax_detect::stereo::Grey;
    use parallax_eval::middlebury;
    ensure(parallax_scene::valid_window(window as u32), Exit::BadInput, || {
        format!("--window must be {} (got {window})", parallax_scene::window_rule())
    })?;
    let parallax_eval::middlebury::Pair { left: l, right: r, width: w, height: h, calib: c } = pair.read()?;
    let (l, r) = (l.grey, r.grey);
    let max_disparity = max_disparity.or(c.ndisp).unwrap_or(64);
    let prefilter_cap = (prefilter_cap > 0).then_some(prefilter_cap);
    let cfg = DenseConfig { window, max_disparity, prefilter_cap, ..Default::default() };
    let (w, h) = (w as usize, h as usize);
    // The ground truth is read (and its size checked) before the matching, not after.
    let truth = gt
        .map(|p| {
            let (gw, gh, d) = middlebury::read_pfm(p)?;
            match (gw, gh) == (w, h) {
                true => Ok(d),
                false => Err(parallax_eval::EvalError::Input(format!(
                    "{}: the ground truth is {gw}×{gh}, the pair {w}×{h}",
                    p.display()
                ))),
            }
        })
        .transpose()?;
    let mut times = Vec::new();
    let mut disp = Vec::new();
    for _ in 0..repeat {
        let t = std::time::Instant::now();
        disp = disparity_map(Grey { data: &l, width: w, height: h }, Grey { data: &r, width: w, height: h }, &cfg);
        times.push(t.elapsed().as_secs_f64());
    }
    let took = parallax_sim::median(&mut times);
    middlebury::write_pfm(out, w, h, &disp).with_context(|| format!("writing {}", out.display()))?;
    let valid = disp.iter().filter(|d| !d.is_nan()).count();
    println!(
        "disparity  {}×{h}, window {window}, {} disparities: {:.1} % valid, {:.2} ms{}, {} thread(s)",
        w,
        cfg.max_disparity,
        100.0 * valid as f64 / disp.len() as f64,
        took * 1e3,
        if repeat > 1 { format!(" (median of {repeat})") } else { String::new() },
        rayon::current_num_threads()
    );
    println!("wrote      {}", out.display());
    if let Some(truth) = truth {
        let score = |t| middlebury::bad_pixels(&disp, &truth, t);
        let pct = |v: Option<f64>| v.map_or("n/a".into(), |v| format!("{v:.1} %"));
        let s2 = score(2.0);
        println!(
            "vs truth   bad-1.0 {}, bad-2.0 {}, bad-4.0 {} of the {} pixels with ground truth (missing counted as bad); {} of them matched",
            pct(score(1.0).bad_percent()),
            pct(s2.bad_percent()),
            pct(score(4.0).bad_percent()),
            s2.scored,
            pct(s2.density_percent())
        );
    }
    if let Some(p) = mask {
        let m = obstacle_mask(&disp, c.focal_px as f32, c.baseline_m as f32, c.doffs as f32, threshold as f32);
        image::save_buffer(p, &m, w as u32, h as u32, image::ColorType::L8)
            .with_context(|| format!("writing {}", p.display()))?;
        println!(
            "mask       {} ({} obstacle pixels within {threshold} m)",
            p.display(),
            m.iter().filter(|&&v| v > 0).count()
        );
    }
    Ok(())
}

/// `parallax detect`: the object-level detector on a pair of image files.
fn detect(
    pair: &PairArgs,
    segmentation: Option<&Path>,
    segmenter: Option<SegmenterChoice>,
    out: &Path,
    threshold: f64,
    window: u32,
    max_disparity: Option<u32>,
) -> Result<(), Failure> {
    use parallax_detect::Detector;
    ensure(parallax_scene::valid_window(window), Exit::BadInput, || {
        format!("--window must be {} (got {window})", parallax_scene::window_rule())
    })?;
    let pair = pair.read()?;
    let (w, h, c) = (pair.width, pair.height, pair.calib);
    let frame = pair.into_frame();
    let seg = match (segmentation, segmenter) {
        (Some(p), _) => parallax_eval::middlebury::read_labels(p, w, h)?,
        (None, Some(SegmenterChoice::Gt)) => {
            return Err(Failure {
                exit: Exit::BadInput,
                error: anyhow::anyhow!(
                    "--segmenter gt needs the renderer's ground truth, which image files do not have: give --segmentation LABELS.png or --segmenter learned|MODEL.onnx"
                ),
            });
        }
        (None, Some(s)) => s.build()?.segment(&frame).runtime()?,
        (None, None) => {
            return Err(Failure {
                exit: Exit::BadInput,
                error: anyhow::anyhow!("give --segmentation LABELS.png or --segmenter learned|MODEL.onnx"),
            });
        }
    };
    let config = parallax_scene::DetectorSettings {
        threshold_m: threshold,
        window,
        max_disparity: max_disparity.or(c.ndisp.map(|n| n as u32)).unwrap_or(128),
        ..Default::default()
    };
    let t = std::time::Instant::now();
    let dets = Detector::new(config).detect(&frame, &seg);
    let took = t.elapsed().as_secs_f64();
    image::save_buffer(out, &dets.mask.data, w, h, image::ColorType::L8)
        .with_context(|| format!("writing {}", out.display()))?;
    dets.objects.iter().for_each(print_object);
    println!(
        "detector   {} objects in {:.2} ms (stereo stage); mask {}",
        dets.objects.len(),
        took * 1e3,
        out.display()
    );
    Ok(())
}

/// `parallax eval PLAN --out DIR`.
#[expect(clippy::too_many_arguments, reason = "the command's flags, one each")]
fn eval(
    plan_path: &Path,
    out: &Path,
    shard: Option<&str>,
    shards: Option<u64>,
    jobs: Option<usize>,
    force: bool,
    fail_unless_safe: bool,
    explain: bool,
    system: SystemArgs,
    backend: Backend,
) -> Result<(), Failure> {
    use parallax_eval::sweep::{Plan, Shard, claim_output, run_plan};
    let plan = Plan {
        explain,
        allow_commands: system.allow_commands,
        detector_cmd: system.detector_cmd.map(|c| c.0),
        controller_cmd: system.controller_cmd.map(|c| c.0),
        ..Plan::from_file(plan_path)?
    };
    let shard = match shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_env(|k| std::env::var(k).ok(), shards)?.unwrap_or(Shard::ALL),
    };
    ensure(!fail_unless_safe || shard == Shard::ALL, Exit::BadInput, || {
        format!(
            "--fail-unless-safe needs every run, shard {}/{} has a share: pass it to `parallax eval merge DIR... --out DIR --plan {}`",
            shard.k,
            shard.n,
            plan_path.display()
        )
    })?;
    claim_output(&plan, out, force)?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = jobs.unwrap_or(cores);
    let threads = (cores / jobs).max(1);
    let total = plan.runs().len();
    let progress = Progress::new(0, "{spinner} [{bar:30}] {pos}/{len} runs ({elapsed}, ETA {eta}) {msg}", PLAIN_EVERY);
    progress.bar.set_message(format!("plan `{}`, shard {}/{}", plan.name, shard.k, shard.n));
    let interrupt = Interrupt::catch()?;
    let stats = run_plan(&plan, out, shard, jobs, threads, backend, Some(interrupt.flag.clone()), |done, of| {
        progress.bar.set_length(of);
        progress.bar.set_position(done);
        progress.line(done == of, || format!("eval       {done}/{of} runs of shard {}/{} done", shard.k, shard.n));
    })?;
    progress.bar.finish_and_clear();
    if interrupt.caught() {
        let have = parallax_eval::sweep::read_records(&shard.results_file(out)).map_or(0, |r| r.len());
        return Err(interrupt.failure(&format!(
            "with {have} of {} runs done in {}: the same command carries on from there (no report written)",
            stats.runs,
            out.display()
        )));
    }
    let ran = stats.runs - stats.skipped;
    println!(
        "eval       plan `{}`: {} runs in the plan, {} in shard {}/{} ({} already done), {ran} run in {:.1} s = {:.0} runs/hour on {jobs} jobs",
        plan.name,
        total,
        stats.runs,
        shard.k,
        shard.n,
        stats.skipped,
        stats.wall_s,
        ran as f64 / stats.wall_s.max(1e-9) * 3600.0
    );
    if let (Some(a), Some(b)) = (stats.rss_start_kb, stats.rss_end_kb) {
        let mb = |kb: u64| kb as f64 / 1024.0;
        let warm = stats.rss_warm_kb.map_or(String::new(), |w| {
            let change = (b as f64 / w as f64 - 1.0) * 100.0;
            format!(", {:.1} MB after the first {} runs ({change:+.1} % from there to the end)", mb(w), stats.warm_runs)
        });
        println!("memory     resident {:.1} MB at the start{warm}, {:.1} MB at the end", mb(a), mb(b));
    }
    println!("results    {}", shard.results_file(out).display());
    if shard == Shard::ALL {
        write_report(
            &plan,
            out,
            &format!("{ran} runs in {:.0} s on {jobs} jobs ({} were already done).", stats.wall_s, stats.skipped),
        )?;
        print_verdicts(plan.target_rate, out, fail_unless_safe)?;
    } else {
        println!("report     after all shards: parallax eval merge DIR... --out DIR --plan {}", plan_path.display());
    }
    Ok(())
}

/// `parallax eval merge`.
/// `eval merge`'s switches.
struct MergeFlags {
    allow_partial: bool,
    any_plan: bool,
    fail_unless_safe: bool,
}

fn eval_merge(dirs: &[PathBuf], out: &Path, plan: Option<&Path>, flags: MergeFlags) -> Result<(), Failure> {
    let MergeFlags { allow_partial, any_plan, fail_unless_safe } = flags;
    ensure(plan.is_some() || !fail_unless_safe, Exit::BadInput, || {
        "--fail-unless-safe needs the plan (--plan PLAN.toml): its target_rate and its runs".to_owned()
    })?;
    ensure(!(fail_unless_safe && allow_partial), Exit::BadInput, || {
        "--fail-unless-safe cannot decide on a partial set: drop --allow-partial".to_owned()
    })?;
    let plan = plan.map(parallax_eval::sweep::Plan::from_file).transpose()?;
    let merged = parallax_eval::sweep::merged(dirs, plan.as_ref().filter(|_| !any_plan))?;
    let write = |records: &[parallax_eval::sweep::RunRecord]| -> Result<(), Failure> {
        let path = parallax_eval::sweep::write_results(out, records, dirs)?;
        println!("merged     {} runs from {} folders into {}", records.len(), dirs.len(), path.display());
        Ok(())
    };
    let Some(plan) = plan else { return write(&merged) };
    let missing = parallax_eval::sweep::missing(&plan, &merged);
    let total = plan.runs().len();
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(5).map(|r| r.id.as_str()).collect();
        let more = if missing.len() > 5 { format!(" and {} more", missing.len() - 5) } else { String::new() };
        let what = format!(
            "{} of {total} runs of plan `{}` are missing: {}{more}",
            missing.len(),
            plan.name,
            shown.join(", ")
        );
        // Which shards to run again, when the folders say how the plan was split.
        let rerun = match parallax_eval::sweep::shard_count(dirs) {
            Some(n) => {
                let dealt = parallax_eval::sweep::deal(&plan.runs(), n);
                let mut shards: Vec<u64> = missing.iter().map(|r| dealt[r.index as usize]).collect();
                shards.sort_unstable();
                shards.dedup();
                let list: Vec<String> = shards.iter().map(|k| format!("--shard {k}/{n}")).collect();
                format!("rerun {} of plan `{}`", list.join(", "), plan.name)
            }
            None => "rerun the shards that hold them".to_owned(),
        };
        ensure(allow_partial, Exit::CheckFailed, || format!("{what}; {rerun}, or pass --allow-partial"))?;
        eprintln!("warning: {what}; the report covers the rest");
    }
    write(&merged)?;
    let partial = if missing.is_empty() {
        String::new()
    } else {
        format!(" PARTIAL: {} of {total} runs missing.", missing.len())
    };
    write_report(&plan, out, &format!("Merged from {} shard folders.{partial}", dirs.len()))?;
    print_verdicts(plan.target_rate, out, fail_unless_safe)
}

/// `parallax eval report DIR`.
fn eval_report(dir: &Path) -> Result<(), Failure> {
    let [md, html] = parallax_eval::report::write(dir)?;
    println!("report     {} and {}", md.display(), html.display());
    print_verdicts(parallax_eval::results::Header::read(dir)?.target_rate, dir, false)
}

/// One line per cell of the safety verdict; with `fail_unless_safe`, exit 1 unless each is safe.
fn print_verdicts(target_rate: f64, out: &Path, fail_unless_safe: bool) -> Result<(), Failure> {
    use parallax_eval::report::Finding;
    let verdicts = parallax_eval::report::verdicts(&parallax_eval::results::report_records(out)?, target_rate);
    let (mut cells, mut safe) = (0, 0);
    for v in &verdicts {
        for (p, line) in v.policies.iter().zip(v.lines(target_rate)) {
            cells += 1;
            safe += (p.finding == Finding::Safe) as usize;
            println!("verdict    {line}");
        }
    }
    println!(
        "safe       {safe} of {cells} cells keep the collision rate below {:.0} % (95 % upper bound) with no nuisance stop",
        100.0 * target_rate
    );
    ensure(!fail_unless_safe || safe == cells, Exit::CheckFailed, || {
        format!(
            "--fail-unless-safe: {} of {cells} cells are not shown safe (see the verdict lines above)",
            cells - safe
        )
    })
}

/// report.md and report.html of the results in `out`.
fn write_report(plan: &parallax_eval::sweep::Plan, out: &Path, notes: &str) -> anyhow::Result<()> {
    let [md, html] = parallax_eval::sweep::write_report(plan, out, notes).map_err(anyhow::Error::msg)?;
    println!("report     {} and {}", md.display(), html.display());
    Ok(())
}

fn default_recording(scene: &Path) -> PathBuf {
    let stem = scene.file_stem().map_or_else(|| "run".into(), |s| s.to_string_lossy().into_owned());
    PathBuf::from("recordings").join(format!("{stem}.mcap"))
}

/// Without a terminal, a plain progress line at most this often.
const PLAIN_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

fn run(scene: &Scene, opts: RunOptions) -> Result<RunSummary, Failure> {
    let progress = Progress::new(
        (scene.duration_s * 1000.0) as u64,
        "{spinner} {msg} [{bar:30}] {pos}/{len} ms simulated ({elapsed})",
        PLAIN_EVERY,
    );
    progress.bar.set_message(scene.name.clone());
    let summary = parallax_sim::run(scene, &opts, |t| {
        progress.bar.set_position((t * 1000.0) as u64);
        progress.line(false, || format!("run        `{}`: {t:.2} of {} s simulated", scene.name, scene.duration_s));
    });
    progress.bar.finish_and_clear();
    // An external process that ended the run is the run's error (exit 4), not an outcome.
    let summary = summary?.failed()?;
    print_summary(scene, &summary);
    Ok(summary)
}

fn print_summary(scene: &Scene, s: &RunSummary) {
    let perception = if s.segmenter.starts_with("external:") { "detector" } else { "segmenter" };
    println!("scene      {} ({perception} {}, renderer {})", s.scene, s.segmenter, s.adapter);
    match s.outcome {
        Outcome::Collided { time, impact_speed, obstacle } => println!(
            "outcome    COLLIDED at t = {time:.3} s with {} at {impact_speed:.2} m/s",
            scene.obstacle_name(obstacle)
        ),
        Outcome::Stopped { time, clearance } => {
            println!("outcome    STOPPED at t = {time:.3} s, {clearance:.3} m short of the nearest obstacle")
        }
        Outcome::TimedOut { time, clearance } => {
            let drove_on = match s.brake_events.last() {
                Some(e) if !e.brake => format!(", after braking and releasing at t = {:.3} s", e.decided_s),
                Some(_) => ", braking".into(),
                None => String::new(),
            };
            println!("outcome    no collision, still moving at t = {time:.3} s{drove_on} (clearance {clearance:.3} m)")
        }
        Outcome::Interrupted { time, clearance } => {
            println!(
                "outcome    INTERRUPTED at t = {time:.3} s (clearance {clearance:.3} m): the run was stopped from outside"
            )
        }
    }
    // The policy, and what it reaches at cruise for an obstacle that stands.
    let v = scene.robot.speed;
    let need = parallax_sim::stopping_need(scene, v);
    let decel = parallax_world::World::braking_deceleration(scene);
    let hold = match scene.controller.hold_s {
        0.0 => String::new(),
        h => format!("; brakes held {h:.2} s after the path clears"),
    };
    match scene.controller.policy {
        _ if s.controller.starts_with("external:") => {
            println!("policy     {}: an external controller (docs/protocol.md)", s.controller)
        }
        parallax_scene::BrakePolicy::Threshold => println!(
            "policy     threshold: brakes for an in-path object the detector flags within {:.2} m{hold}",
            scene.detector.threshold_m
        ),
        parallax_scene::BrakePolicy::StoppingDistance => println!(
            "policy     stopping-distance: brakes for an in-path object within the stopping distance, what it closes \
             meanwhile and {:.2} m (reach {:.2} m at {v:.1} m/s for a standing one){hold}",
            scene.controller.margin_m,
            parallax_sim::policy(scene).reach(v as f32, 0.0, scene.controller.latency_s)
        ),
    }
    // Every change of the decision: what braked, read how far, against what reach.
    let end = s.sim_time_s;
    for (i, e) in s.brake_events.iter().enumerate() {
        let head = if i == 0 { "braking   " } else { "          " };
        let takes = if e.effective_s <= end + 1e-9 {
            format!("{} at t = {:.3} s", if e.brake { "on" } else { "off" }, e.effective_s)
        } else {
            "never reached the brakes (the run ended first)".into()
        };
        if e.brake {
            let what = e.obstacle.map_or("a segment no obstacle covers".into(), |o| scene.obstacle_name(o));
            let read = e.depth_m.map_or(", its depth unknown".into(), |d| format!(" read at {d:.2} m"));
            let reach = match (e.reach_m, e.closing_speed) {
                (Some(r), Some(u)) if u > 0.0 => format!(" (reach {r:.2} m, closing at {u:.1} m/s)"),
                (Some(r), _) => format!(" (reach {r:.2} m)"),
                (None, _) => format!(" (threshold {:.2} m)", scene.detector.threshold_m),
            };
            println!("{head} t = {:.3} s at {:.2} m/s: brake for {what}{read}{reach}; {takes}", e.decided_s, e.speed);
        } else {
            println!(
                "{head} t = {:.3} s at {:.2} m/s: release, nothing in the path on this frame; {takes}",
                e.decided_s, e.speed
            );
        }
    }
    if s.brake_events.is_empty() {
        println!("braking    never");
    }
    if let Some(d) = &s.cause {
        println!(
            "cause      {} ({}) at t = {:.3} s: {}",
            d.cause.name(),
            if d.avoidable { "avoidable" } else { "unavoidable" },
            d.time,
            d.detail
        );
    }
    // The physics the paper's threshold ignores: what stopping from cruise actually needs.
    println!(
        "physics    stopping from {v:.1} m/s needs {:.2} m ({:.2} m over latency + one frame, {:.2} m braking at {:.2} g) for a standing obstacle",
        need.total(),
        need.response_m,
        need.braking_m,
        decel / scene.physics.gravity,
    );
    println!(
        "frames     {} in {:.2} s simulated, {:.2} s wall: {:.1}x real time ({:.1} frames/s; start-up {:.2} s more: renderer, segmenter)",
        s.frames,
        s.sim_time_s,
        s.wall_time_s,
        s.realtime_factor,
        s.frames as f64 / s.wall_time_s,
        s.startup_s
    );
    println!(
        "stages     per frame, medians: render {:.2} ms, segmentation {:.2} ms, stereo {:.3} ms; recording cost the loop {:.2} ms",
        s.median.render_s * 1e3,
        s.median.segment_s * 1e3,
        s.median.stereo_s * 1e3,
        s.median.record_s * 1e3
    );
    println!("clearance  min {:.3} m", s.min_clearance_m);
    if let Some(p) = &s.recording {
        let mb = s.recording_bytes.unwrap_or(0) as f64 / 1e6;
        println!("recording  {} ({mb:.1} MB, {:.1} MB per simulated second)", p.display(), mb / s.sim_time_s.max(1e-9));
    }
}

/// Writes what the rig sees at t = 0: both images, the GT depth (grey, near = white), the
/// GT classes and the detector's obstacle mask, as PNGs.
/// `parallax explain`.
fn explain(
    target: &str,
    plan: Option<&Path>,
    seed: Option<u64>,
    opts: RunOptions,
    jobs: usize,
    json: Option<&Path>,
) -> Result<(), Failure> {
    let (scene, opts) = match plan {
        Some(plan) => parallax_eval::sweep::run_of(&parallax_eval::sweep::Plan::from_file(plan)?, target, opts)?,
        None => {
            let scene = match seed {
                Some(seed) => Scene::from_file_seeded(target, seed),
                None => Scene::from_file(target),
            };
            (scene.bad_input()?, opts)
        }
    };
    opts.segmenter_for(&scene).map_err(|e| format!("{target}: {e}")).bad_input()?;
    opts.clients_for(&scene).map_err(|e| format!("{target}: {e}")).bad_input()?;
    let e = parallax_eval::explain::explain(&scene, &opts, jobs)?;
    let cause = e.cause.map_or(String::new(), |c| format!("; cause from ground truth: {}", c.name()));
    println!("explain    `{}` (seed {}): {}{cause}", e.scene, e.seed, e.ending.words);
    for i in &e.already_ideal {
        println!("ideal      already: {}", i.words());
    }
    for t in &e.trials {
        let with = t.ideals.iter().map(|i| i.words()).collect::<Vec<_>>().join(" + ");
        let mark = if t.ending.failed { "still fails" } else { "FIXED" };
        println!("with       {with}: {} — {mark}", t.ending.words);
    }
    println!("verdict    {}", e.verdict());
    if let Some(p) = json {
        std::fs::write(p, serde_json::to_string_pretty(&e).expect("explanations serialise") + "\n")
            .with_context(|| format!("writing {}", p.display()))?;
        println!("json       {}", p.display());
    }
    Ok(())
}

/// `parallax falsify`.
fn falsify(
    target: &str,
    vary: &[parallax_eval::falsify::Vary],
    set: &[parallax_eval::falsify::Setting],
    opts: &parallax_eval::falsify::Options,
    out: &Path,
) -> Result<(), Failure> {
    use parallax_eval::falsify::{Target, falsify};
    let t = Target::open(target, vary, set)?;
    let nominal = t.scene(&t.nominal(), "nominal", &out.join("nominal.toml"))?.0;
    opts.run.segmenter_for(&nominal).map_err(|e| format!("{target}: {e}")).bad_input()?;
    opts.run.clients_for(&nominal).map_err(|e| format!("{target}: {e}")).bad_input()?;
    println!("falsify    {target}: {} dimensions, budget {} runs", t.dims.len(), opts.budget);
    for d in &t.dims {
        println!("space      {} from {}", d.key, d.from);
    }
    let progress = Progress::new(0, "{spinner} {pos} runs ({elapsed}) {msg}", PLAIN_EVERY);
    progress.bar.set_message("searching, then shrinking and bisecting");
    let f = falsify(&t, opts, out, &|n| {
        progress.bar.set_position(n);
        progress.line(false, || format!("falsify    {n} runs made"));
    })?;
    progress.bar.finish_and_clear();
    let r = f.runs;
    println!(
        "runs       {} search, {} shrinking, {} boundaries, {} replays, {} explaining",
        r.search, r.shrink, r.boundaries, r.replays, r.explain
    );
    for line in f.lines() {
        println!("found      {line}");
    }
    if let parallax_eval::falsify::Split::Island(s) = opts.split {
        println!(
            "island     {}: merge every island with the same arguments and --merge {}",
            out.join(format!("island-{}-of-{}.json", s.k, s.n)).display(),
            s.n
        );
        return Ok(());
    }
    println!("report     {}", out.join("report.html").display());
    println!("json       {}", out.join("falsify.json").display());
    Ok(())
}

fn snapshot(scene: &Scene, dir: &Path, backend: Backend) -> Result<(), Failure> {
    let first = parallax_sim::first_frame(scene, backend).runtime()?;
    let (frame, dets, raw) = (&first.rectified, &first.detections, &first.raw);
    let (w, h) = (frame.intrinsics.width, frame.intrinsics.height);
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let save = |name: &str, color: image::ColorType, data: &[u8]| -> anyhow::Result<()> {
        let p = dir.join(name);
        image::save_buffer(&p, data, w, h, color).with_context(|| format!("writing {}", p.display()))?;
        println!("{}", p.display());
        Ok(())
    };
    save("left.png", image::ColorType::Rgb8, &frame.left.rgb)?;
    save("right.png", image::ColorType::Rgb8, &frame.right.rgb)?;
    save("left_raw.png", image::ColorType::Rgb8, &raw.left.rgb)?;
    save("right_raw.png", image::ColorType::Rgb8, &raw.right.rgb)?;
    let calibration = dir.join("calibration.yaml");
    // What the frame is stamped with: the calibrated rig.
    let yaml = parallax_record::calibration::opencv_yaml(&parallax_types::Rig::from_scene(scene));
    std::fs::write(&calibration, yaml).with_context(|| format!("writing {}", calibration.display()))?;
    println!("{}", calibration.display());
    let depth: Vec<u8> = frame.left.depth.iter().map(|d| (255.0 * (1.0 - (d / 20.0).min(1.0))) as u8).collect();
    save("depth_gt.png", image::ColorType::L8, &depth)?;
    let class: Vec<u8> = frame.left.class.iter().map(|c| c.saturating_mul(40)).collect();
    save("class_gt.png", image::ColorType::L8, &class)?;
    save("obstacle_mask.png", image::ColorType::L8, &dets.mask.data)?;
    dets.objects.iter().for_each(print_object);
    Ok(())
}

/// Writes `n` calibration shots of `scene`'s rig and its configured calibration into `dir`.
fn calib_shots(scene: &Scene, n: usize, dir: &Path, backend: Backend) -> Result<(), Failure> {
    let shots = parallax_sim::calib::shots(scene, n, backend).runtime()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // What a calibration should recover: the rig as it physically is.
    let rig = parallax_types::Rig::physical(scene);
    let k = rig.intrinsics;
    for (i, shot) in shots.iter().enumerate() {
        for (eye, image) in [("left", &shot.left), ("right", &shot.right)] {
            let p = dir.join(format!("{eye}_{i:02}.png"));
            image::save_buffer(&p, &image.rgb, k.width, k.height, image::ColorType::Rgb8)
                .with_context(|| format!("writing {}", p.display()))?;
        }
    }
    let calibration = dir.join("calibration.yaml");
    let yaml = parallax_record::calibration::opencv_yaml(&rig);
    std::fs::write(&calibration, yaml).with_context(|| format!("writing {}", calibration.display()))?;
    println!(
        "{n} shots of a {}×{}-corner board of {} mm squares in {} (the calibration: {})",
        parallax_scene::TARGET_SQUARES[0] - 1,
        parallax_scene::TARGET_SQUARES[1] - 1,
        parallax_sim::calib::SQUARE_M * 1000.0,
        dir.display(),
        calibration.display()
    );
    Ok(())
}

/// One line per detected object: label, class, area, depth and the verdict.
fn print_object(o: &parallax_types::ObjectDetection) {
    println!(
        "object {:5} {:8} area {:7} px  depth {:>9}  {}",
        o.label,
        parallax_scene::class::name(o.class),
        o.area,
        o.depth.map_or("none".into(), |d| format!("{d:.3} m")),
        if o.obstacle { "OBSTACLE" } else { "" }
    );
}

fn panoptic_eval(
    family: &parallax_dataset::Family,
    seed: u64,
    count: u64,
    segmenter: &SegmenterChoice,
    export: Option<&Path>,
    backend: Backend,
) -> Result<(), Failure> {
    let mut seg = segmenter.build()?;
    let bar = ProgressBar::new(count);
    let detector = parallax_scene::DetectorSettings::default();
    let e = parallax_dataset::evaluate(family, seed, count, seg.as_mut(), &detector, backend, export, |n| {
        bar.set_position(n)
    })
    .runtime()?;
    bar.finish_and_clear();
    println!("segmenter {} on {count} held-out scenes (family seed {seed})", seg.name());
    println!("{:10} {:>6} {:>6} {:>6} {:>5} {:>5} {:>5}", "class", "PQ", "SQ", "RQ", "TP", "FP", "FN");
    let mut cats: Vec<_> = e.pq.per_category.iter().collect();
    cats.sort_by_key(|(c, _)| **c);
    for (c, n) in cats {
        let q = n.quality();
        let name = parallax_scene::class::name(*c);
        println!("{name:10} {:6.3} {:6.3} {:6.3} {:5} {:5} {:5}", q.pq, q.sq, q.rq, n.tp, n.fp, n.fn_);
    }
    let q = e.pq.overall();
    println!("{:10} {:6.3} {:6.3} {:6.3}", "overall", q.pq, q.sq, q.rq);
    let pr = |label: &str, m: &parallax_detect::PrecisionRecall| {
        println!("obstacle mask, {label:22} precision {:>7}  recall {:>7}", percent(m.precision()), percent(m.recall()))
    };
    pr(&format!("{} segmenter", seg.name()), &e.mask_segmenter);
    pr("gt segmenter", &e.mask_gt);
    println!("segmentation per frame (median): {:.2} ms", e.segment_s * 1e3);
    Ok(())
}
