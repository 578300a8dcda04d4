//! What a finished run leaves behind: its stored record (one JSON line of `results.jsonl`)
//! and the sweep cell it ran — the data both the sweep (which writes it) and the report
//! (which reads it) are about, so that neither has to reach into the other for it.

use crate::EvalError;
use parallax_scene::{BrakePolicy, DepthAggregate, Unmeasured};
use parallax_sim::RunSummary;
use serde::{Deserialize, Serialize};
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// One cell of the sweep: the parameters a run uses (None: the scene's).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    pub speed: Option<f64>,
    pub policy: Option<BrakePolicy>,
    pub threshold_m: Option<f64>,
    pub latency_s: Option<f64>,
    pub segmenter: Option<String>,
    pub noise_sd: Option<f64>,
    pub baseline_error_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracking: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aggregate: Option<DepthAggregate>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lr_check: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unmeasured: Option<Unmeasured>,
    /// `paper`, or an external detector's command line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detector: Option<String>,
    /// `builtin`, or an external controller's command line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller: Option<String>,
}

/// One finished run, as stored (one JSON line).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunRecord {
    pub index: u64,
    pub id: String,
    pub family: String,
    pub seed: u64,
    pub cell: Cell,
    /// The parameters the run actually had (the cell applied to the scene).
    pub speed: f64,
    pub policy: BrakePolicy,
    pub threshold_m: f64,
    pub latency_s: f64,
    pub tracking: bool,
    pub hold_s: f64,
    #[serde(default)]
    pub lr_check: bool,
    #[serde(default = "paper_unmeasured")]
    pub unmeasured: Unmeasured,
    /// The calibrated rig: focal length (px) and baseline (m), for the depth resolution
    /// `Z²·δd/(f·B)`; 0 in records written before they were stored.
    #[serde(default)]
    pub focal_px: f64,
    #[serde(default)]
    pub baseline_m: f64,
    /// The stopping-distance policy's margin (m).
    #[serde(default)]
    pub margin_m: f64,
    /// The cameras as they were: the real-camera effects of `[sensor]`
    /// ([`parallax_scene::Sensor::camera`]);
    /// empty for the ideal rig and in records written before it was stored.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub camera: String,
    /// The deceleration braking really gives (m/s²): `World::braking_deceleration`.
    pub decel: f64,
    pub frame_period_s: f64,
    pub summary: RunSummary,
    /// The pictures the run kept in the results folder ([`PICTURES_DIR`]): its first frame
    /// (a seed-0 run: the report's sample of its family) and its decisive frame (a failed run:
    /// the failure gallery). Absent in records written before runs kept them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_frame: Option<Shot>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decisive_frame: Option<Shot>,
    /// Which stage fixes the failure (`parallax eval --explain`), for a failed run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub explained: Option<crate::explain::Explanation>,
}

/// The folder of a results folder that holds the runs' pictures.
pub const PICTURES_DIR: &str = "pictures";

/// A picture a run kept: a PNG in the results folder, and the frame it shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Shot {
    /// Its path in the results folder (`pictures/run-000012-decisive.png`).
    pub file: String,
    /// The frame's capture time (s).
    pub time: f64,
    /// The controller's decision on that frame.
    pub brake: bool,
}

impl Shot {
    /// Writes run `index`'s `picture` as `pictures/run-INDEX-ROLE.png` in `dir`.
    pub fn write(dir: &Path, index: u64, role: &str, picture: &parallax_sim::Picture) -> Result<Shot, EvalError> {
        Shot::save(dir, &format!("run-{index:06}-{role}"), picture)
    }

    /// Writes `picture` as `pictures/NAME.png` in `dir`.
    pub fn save(dir: &Path, name: &str, picture: &parallax_sim::Picture) -> Result<Shot, EvalError> {
        use image::ImageEncoder;
        let file = format!("{PICTURES_DIR}/{name}.png");
        let mut png = vec![];
        image::codecs::png::PngEncoder::new(&mut png)
            .write_image(&picture.rgb, picture.width, picture.height, image::ExtendedColorType::Rgb8)
            .map_err(|e| EvalError::Runtime(format!("encoding a frame as PNG: {e}")))?;
        let path = dir.join(&file);
        std::fs::create_dir_all(dir.join(PICTURES_DIR)).map_err(EvalError::write(dir))?;
        std::fs::write(&path, png).map_err(EvalError::write(&path))?;
        Ok(Shot { file, time: picture.time, brake: picture.brake })
    }
}

pub fn unmeasured_name(u: Unmeasured) -> &'static str {
    match u {
        Unmeasured::Free => "free",
        Unmeasured::Obstacle => "obstacle",
    }
}

pub fn policy_name(p: BrakePolicy) -> &'static str {
    match p {
        BrakePolicy::Threshold => "threshold",
        BrakePolicy::StoppingDistance => "stopping-distance",
    }
}

/// Records written before `unmeasured` existed ran the paper's rule.
fn paper_unmeasured() -> Unmeasured {
    Unmeasured::Free
}

/// Runs of `dir`'s result files already finished (any shard), by id.
pub fn finished(dir: &Path) -> Result<Vec<RunRecord>, EvalError> {
    let mut out = vec![];
    let Ok(entries) = std::fs::read_dir(dir) else { return Ok(out) };
    let mut files: Vec<PathBuf> =
        entries.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| is_results_file(p)).collect();
    files.sort();
    for f in files {
        out.extend(read_records(&f)?);
    }
    Ok(out)
}

/// The complete lines of a results file (a torn last line, from a killed run, is skipped).
pub fn read_records(path: &Path) -> Result<Vec<RunRecord>, EvalError> {
    let unreadable = |e: std::io::Error| EvalError::Input(format!("{}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(unreadable)?;
    let mut out = vec![];
    for line in std::io::BufReader::new(file).lines() {
        let line = line.map_err(unreadable)?;
        if let Ok(r) = serde_json::from_str::<RunRecord>(&line) {
            out.push(r);
        }
    }
    Ok(out)
}

/// `results.jsonl` or a shard's `results-K-of-N.jsonl`.
pub fn is_results_file(p: &Path) -> bool {
    p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("results") && n.ends_with(".jsonl"))
}

/// The finished runs in `dir`, each once, in plan order: what a report is over.
pub fn report_records(dir: &Path) -> Result<Vec<RunRecord>, EvalError> {
    let mut records = finished(dir)?;
    records.sort_by_key(|r| r.index);
    records.dedup_by(|a, b| a.id == b.id);
    Ok(records)
}

/// What the sweep that wrote a results folder says of it, beside its results
/// ([`HEADER_FILE`]): the plan's name and target rate, and how the runs were made. With the
/// results and the pictures, all a report needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub plan: String,
    /// The collision rate a safe policy stays below (95 % upper bound).
    pub target_rate: f64,
    /// How the runs were made (`8 runs in 2 s on 2 jobs`, `Merged from 4 shard folders.`).
    pub notes: String,
}

/// The file of a results folder holding its [`Header`].
pub const HEADER_FILE: &str = "sweep.json";

impl Header {
    /// Reads `dir`'s header.
    pub fn read(dir: &Path) -> Result<Header, EvalError> {
        let path = dir.join(HEADER_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            EvalError::Input(format!(
                "{}: {e}: not a results folder `parallax eval` has reported on (its `parallax eval PLAN --out {}` \
                 writes it, redoing no finished run)",
                path.display(),
                dir.display()
            ))
        })?;
        serde_json::from_str(&text).map_err(|e| EvalError::Input(format!("{}: {e}", path.display())))
    }

    /// Writes it into `dir`.
    pub fn write(&self, dir: &Path) -> Result<(), EvalError> {
        let path = dir.join(HEADER_FILE);
        std::fs::write(&path, serde_json::to_string_pretty(self).expect("headers serialise") + "\n")
            .map_err(EvalError::write(&path))
    }
}
