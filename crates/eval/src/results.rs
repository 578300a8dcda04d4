//! What a finished run leaves behind: its stored record (one JSON line of `results.jsonl`)
//! and the sweep cell it ran — the data both the sweep (which writes it) and the report
//! (which reads it) are about, so that neither has to reach into the other for it.

use parallax_scene::{BrakePolicy, DepthAggregate, Unmeasured};
use parallax_sim::RunSummary;
use serde::{Deserialize, Serialize};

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
    /// The deceleration braking really gives (m/s²): `World::braking_deceleration`.
    pub decel: f64,
    pub frame_period_s: f64,
    pub summary: RunSummary,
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
