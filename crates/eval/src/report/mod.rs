//! What a sweep's runs say, in three layers: the statistics (collision rates with Wilson
//! intervals per sweep cell, the paper's Table 1 — object-level vs pixel-level, per segmenter —,
//! depth fidelity, the safety verdict per speed, the failures by cause); the [`Report`] model,
//! computed from a results folder alone (records, [`Header`], the pictures the runs kept) as
//! titled sections of typed blocks; and its renderers, [`markdown`] and [`html`] (a
//! self-contained page with SVG plots, [`plots`]), each drawn from the model, never from the
//! other. Nothing here simulates, renders a scene or runs a model: a report is re-written
//! from a results folder alone (`parallax eval report DIR`).

mod html;
pub(crate) use html::esc;
mod markdown;
mod plots;

pub use html::html;
pub use markdown::markdown;

use crate::results::{Header, RunRecord, policy_name};
use parallax_detect::{OBJECT_OVERLAP, ObjectPrecision, ObjectRecall, PrecisionRecall, percent};
use parallax_sim::Outcome;
use parallax_sim::cause::Cause;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// At most this many failed runs get their decisive frame drawn in the HTML report.
pub const GALLERY: usize = 12;

/// The two-sided 95 % normal quantile, of every interval and count of runs here.
const Z95: f64 = 1.959964;

/// 95 % Wilson score interval of `k` successes in `n` trials.
pub fn wilson(k: u64, n: u64) -> (f64, f64) {
    if n == 0 {
        return (0.0, 1.0);
    }
    let (n, p, z) = (n as f64, k as f64 / n as f64, Z95);
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    // Rounding aside, the interval holds the observed rate (at k = n the upper bound is 1).
    ((centre - half).clamp(0.0, p), (centre + half).clamp(p, 1.0))
}

/// What the report reads of one stored run.
struct Run<'a> {
    r: &'a RunRecord,
    collided: bool,
    impact_speed: Option<f64>,
    /// Timed out with the obstacle still ahead: the run never reached it.
    inconclusive: bool,
}

fn parse(r: &RunRecord) -> Run<'_> {
    let impact_speed = match r.summary.outcome {
        Outcome::Collided { impact_speed, .. } => Some(impact_speed as f64),
        _ => None,
    };
    // A run cut short (its duration, or an interruption) before it could reach the obstacle.
    let inconclusive = matches!(r.summary.outcome, Outcome::Interrupted { .. })
        || matches!(r.summary.outcome, Outcome::TimedOut { .. }) && r.summary.obstacle_ahead_at_end;
    Run { r, collided: impact_speed.is_some(), impact_speed, inconclusive }
}

/// Aggregates of one sweep cell (family × parameters, over seeds).
#[derive(Debug, Clone, Default)]
pub struct CellStats {
    pub family: String,
    pub speed: f64,
    pub policy: String,
    pub threshold_m: f64,
    pub segmenter: String,
    pub runs: u64,
    /// Runs that never reached the obstacle (timed out with it still ahead, or interrupted).
    pub inconclusive: u64,
    pub collisions: u64,
    /// 95 % Wilson interval of the collision rate over the conclusive runs.
    pub interval: (f64, f64),
    pub mean_impact_speed: Option<f64>,
    pub min_clearance: f64,
    pub mean_stopping: Option<f64>,
    pub mean_ttc: Option<f64>,
    pub nuisance: u64,
    pub mask: PrecisionRecall,
    pub objects: ObjectRecall,
    pub detector_ms: Vec<f64>,
    /// Failed runs per cause (collisions and nuisance stops).
    pub causes: BTreeMap<Cause, u64>,
}

/// What a run used beyond the policy: ` + tracking`, ` + hold 1 s`, ` + LR check`,
/// ` + unmeasured = obstacle`.
pub fn stack_suffix(r: &RunRecord) -> String {
    let mut s = String::new();
    if r.tracking {
        s += " + tracking";
    }
    if r.hold_s > 0.0 {
        s += &format!(" + hold {} s", r.hold_s);
    }
    if r.lr_check {
        s += " + LR check";
    }
    if r.unmeasured == parallax_scene::Unmeasured::Obstacle {
        s += " + unmeasured = obstacle";
    }
    s
}

/// The one name of what a run braked by — `threshold 2.5 m` or `stopping-distance` — with
/// what it used beyond it ([`stack_suffix`]): the label of cells, verdicts and plot series.
pub fn policy_label(r: &RunRecord) -> String {
    let base = match r.policy {
        parallax_scene::BrakePolicy::Threshold => format!("threshold {} m", r.threshold_m),
        p => policy_name(p).to_owned(),
    };
    base + &stack_suffix(r)
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// One row per sweep cell, in plan order.
pub fn cells(records: &[RunRecord]) -> Vec<CellStats> {
    let mut groups: BTreeMap<String, Vec<Run>> = BTreeMap::new();
    let mut order = vec![];
    for r in records {
        let key = r.id.rsplit_once("/seed=").map_or(r.id.clone(), |(k, _)| k.to_owned());
        if !groups.contains_key(&key) {
            order.push(key.clone());
        }
        groups.entry(key).or_default().push(parse(r));
    }
    order
        .iter()
        .map(|k| {
            let runs = &groups[k];
            let first = runs[0].r;
            let collisions = runs.iter().filter(|r| r.collided).count() as u64;
            let inconclusive = runs.iter().filter(|r| r.inconclusive).count() as u64;
            let mut c = CellStats {
                family: first.family.clone(),
                speed: first.speed,
                policy: policy_label(first),
                threshold_m: first.threshold_m,
                segmenter: first.summary.segmenter.clone(),
                runs: runs.len() as u64,
                inconclusive,
                collisions,
                interval: wilson(collisions, runs.len() as u64 - inconclusive),
                mean_impact_speed: mean(&runs.iter().filter_map(|r| r.impact_speed).collect::<Vec<_>>()),
                min_clearance: runs.iter().map(|r| r.r.summary.min_clearance_m as f64).fold(f64::INFINITY, f64::min),
                mean_stopping: mean(
                    &runs
                        .iter()
                        .filter(|r| !r.collided)
                        .filter_map(|r| r.r.summary.stopping_distance_m.map(f64::from))
                        .collect::<Vec<_>>(),
                ),
                mean_ttc: mean(
                    &runs.iter().filter_map(|r| r.r.summary.ttc_at_brake_s.map(f64::from)).collect::<Vec<_>>(),
                ),
                nuisance: runs.iter().filter(|r| r.r.summary.nuisance_brake).count() as u64,
                detector_ms: runs.iter().map(|r| r.r.summary.median.detector_s * 1e3).collect(),
                ..Default::default()
            };
            for r in runs {
                c.mask.merge(&r.r.summary.mask);
                c.objects.merge(&r.r.summary.objects);
                if let Some(d) = &r.r.summary.cause {
                    *c.causes.entry(d.cause).or_default() += 1;
                }
            }
            c
        })
        .collect()
}

/// The paper's Table 1 per segmenter: object-level (this detector) vs pixel-level baseline,
/// on the same frames (those the baseline ran on).
#[derive(Debug, Clone, Default)]
pub struct Table1Row {
    pub segmenter: String,
    pub frames: u64,
    pub object: Table1Method,
    pub pixel: Table1Method,
}

/// One method's scores in [`Table1Row`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Table1Method {
    pub mask: PrecisionRecall,
    /// The mask without the drivable ground's pixels.
    pub mask_no_ground: PrecisionRecall,
    pub objects: ObjectRecall,
    /// Object-level precision; None for the baseline, which has no objects.
    pub object_precision: Option<ObjectPrecision>,
    /// Median ms per frame of each run.
    pub times_ms: Vec<f64>,
}

pub fn table1(records: &[RunRecord]) -> Vec<Table1Row> {
    let mut rows: BTreeMap<String, Table1Row> = BTreeMap::new();
    for r in records {
        let Some(b) = &r.summary.baseline else { continue };
        if b.frames == 0 {
            continue;
        }
        let segmenter = &r.summary.segmenter;
        let row = rows
            .entry(segmenter.clone())
            .or_insert_with(|| Table1Row { segmenter: segmenter.clone(), ..Default::default() });
        row.frames += b.frames;
        row.object.mask.merge(&b.detector_mask);
        row.object.mask_no_ground.merge(&b.detector_mask_no_ground);
        row.object.objects.merge(&b.detector_objects);
        row.object.object_precision.get_or_insert_default().merge(&b.detector_object_precision);
        row.object.times_ms.push(b.detector_time_s * 1e3);
        row.pixel.mask.merge(&b.mask);
        row.pixel.mask_no_ground.merge(&b.mask_no_ground);
        row.pixel.objects.merge(&b.objects);
        row.pixel.times_ms.push(b.time_s * 1e3);
    }
    rows.into_values().collect()
}

fn median(v: &[f64]) -> f64 {
    parallax_sim::median(&mut v.to_vec())
}

/// The `q`-quantile of sorted values (nearest rank, the upper middle for the median); None
/// for no values.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    let i = ((q * sorted.len() as f64).floor() as usize).min(sorted.len().checked_sub(1)?);
    Some(sorted[i])
}

/// Far edges (m) of the depth-fidelity range bins; the first starts at 0, the last is open.
const DEPTH_BIN_EDGES: [f64; 8] = [2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 15.0, 20.0];
/// The bins of [`DEPTH_BIN_EDGES`] as table headings.
const DEPTH_BIN_LABELS: [&str; 9] =
    ["0–2 m", "2–4 m", "4–6 m", "6–8 m", "8–10 m", "10–12 m", "12–15 m", "15–20 m", "≥ 20 m"];

/// The disparity error the theoretical depth resolution assumes (px): the sub-pixel fit of
/// block matching on a textured surface is good to about a quarter pixel.
pub const DISPARITY_ERROR_PX: f64 = 0.25;

/// The depth resolution of a rig with focal length × baseline `fb` (px·m) at range `z` (m)
/// for a disparity error of `DISPARITY_ERROR_PX`: `ΔZ = Z²·δd/(f·B)`.
pub fn resolution(z: f64, fb: f64) -> f64 {
    z * z * DISPARITY_ERROR_PX / fb
}

/// The detector's depth against ground truth in one range bin `[lo, hi)`.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthBin {
    pub lo: f64,
    /// `f64::INFINITY` for the last bin.
    pub hi: f64,
    /// Readings whose true depth falls in the bin.
    pub readings: usize,
    /// Of those, segmented objects without any depth.
    pub no_depth: usize,
    /// Median and 90th percentile of |object depth − true depth| (m).
    pub p50: Option<f64>,
    pub p90: Option<f64>,
    /// [`resolution`] at the bin's far edge (its middle for the open last bin).
    pub theory: Option<f64>,
}

/// Focal length × baseline (px·m) of the records' rig (their median, if several).
fn rig_fb(records: &[RunRecord]) -> Option<f64> {
    let mut fb: Vec<f64> = records.iter().map(|r| r.focal_px * r.baseline_m).filter(|v| *v > 0.0).collect();
    fb.sort_by(f64::total_cmp);
    quantile(&fb, 0.5)
}

/// Depth error against range over every depth reading of `records`.
pub fn depth_fidelity(records: &[RunRecord]) -> Vec<DepthBin> {
    let fb = rig_fb(records);
    let mut lo = 0.0;
    let mut bins = vec![];
    for hi in DEPTH_BIN_EDGES.iter().copied().chain([f64::INFINITY]) {
        let mut err = vec![];
        let mut readings = 0;
        for d in records.iter().flat_map(|r| &r.summary.depth_readings) {
            if (lo..hi).contains(&(d.true_m as f64)) {
                readings += 1;
                err.extend(d.depth_m.map(|z| (z as f64 - d.true_m as f64).abs()));
            }
        }
        err.sort_by(f64::total_cmp);
        let edge = if hi.is_finite() { hi } else { lo * 1.25 };
        let theory = fb.map(|fb| resolution(edge, fb));
        let (p50, p90) = (quantile(&err, 0.5), quantile(&err, 0.9));
        bins.push(DepthBin { lo, hi, readings, no_depth: readings - err.len(), p50, p90, theory });
        lo = hi;
    }
    bins
}

/// Whether the rig's depth is good enough at one speed: the error where braking must begin.
#[derive(Debug, Clone, PartialEq)]
pub struct Adequacy {
    pub speed: f64,
    /// What stopping from `speed` needs ([`parallax_control::stopping_distance`]).
    pub need_m: f64,
    /// The stopping-distance policy's margin: the depth error braking can absorb.
    pub margin_m: f64,
    /// The range bin holding `need_m`, if it has readings with depth.
    pub at_need: Option<DepthBin>,
    /// Every bin with depths up to this range (m) has its 90th percentile within the margin
    /// (0: not even the nearest).
    pub good_to_m: f64,
}

impl Adequacy {
    /// The rig is adequate at this speed when its depth is within the margin (90th
    /// percentile) at every range from the robot out to the stopping distance: where braking
    /// must begin, and nearer, where it must be kept up. One definition: adequate exactly
    /// when `good_to_m` reaches past the need.
    pub fn adequate(&self) -> bool {
        self.at_need.is_some() && self.good_to_m > self.need_m
    }
}

/// [`Adequacy`] at each speed of `records`.
pub fn adequacy(records: &[RunRecord], bins: &[DepthBin]) -> Vec<Adequacy> {
    let mut speeds: Vec<&RunRecord> = vec![];
    for r in records {
        if !speeds.iter().any(|s| s.speed == r.speed) {
            speeds.push(r);
        }
    }
    speeds.sort_by(|a, b| a.speed.total_cmp(&b.speed));
    speeds
        .into_iter()
        .map(|r| {
            let need_m = parallax_control::stopping_distance(r.speed, r.latency_s, r.frame_period_s, r.decel).total();
            let margin_m = r.margin_m;
            let at_need = bins.iter().find(|b| (b.lo..b.hi).contains(&need_m)).filter(|b| b.p90.is_some()).cloned();
            let good_to_m = bins
                .iter()
                .filter(|b| b.p90.is_some())
                .take_while(|b| b.p90.is_some_and(|p| p <= margin_m))
                .last()
                .map_or(0.0, |b| b.hi);
            Adequacy { speed: r.speed, need_m, margin_m, at_need, good_to_m }
        })
        .collect()
}

/// Depth fidelity and adequacy of the runs through one camera model (`[sensor]`'s real-camera
/// effects, [`RunRecord::camera`]).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraDepth {
    /// [`parallax_scene::Sensor::camera`]; "ideal rig" for none.
    pub camera: String,
    pub depth: Vec<DepthBin>,
    pub adequacy: Vec<Adequacy>,
}

/// [`CameraDepth`] per camera model of `records`, in order of first appearance; empty when
/// every run had the same cameras (the whole report is then about them).
pub fn by_camera(records: &[RunRecord]) -> Vec<CameraDepth> {
    let mut cameras: Vec<&str> = vec![];
    for r in records {
        if !cameras.contains(&r.camera.as_str()) {
            cameras.push(&r.camera);
        }
    }
    if cameras.len() < 2 {
        return vec![];
    }
    cameras
        .into_iter()
        .map(|camera| {
            let runs: Vec<RunRecord> = records.iter().filter(|r| r.camera == camera).cloned().collect();
            let depth = depth_fidelity(&runs);
            let adequacy = adequacy(&runs, &depth);
            let camera = if camera.is_empty() { "ideal rig".to_owned() } else { camera.to_owned() };
            CameraDepth { camera, depth, adequacy }
        })
        .collect()
}

/// The rig-adequacy statement at one speed, after `lead` (which cameras it is about).
fn adequacy_sentence(a: &Adequacy, lead: &str) -> Text {
    let at = match &a.at_need {
        Some(b) => format!(
            "readings at {}–{} m have a 90th-percentile error of {:.2} m, {} the {} m margin",
            b.lo,
            if b.hi.is_finite() { b.hi.to_string() } else { "∞".into() },
            b.p90.unwrap_or(0.0),
            if b.p90.is_some_and(|p| p <= a.margin_m) { "within" } else { "more than" },
            a.margin_m
        ),
        None => "no readings with depth at that range".into(),
    };
    Text::default()
        .plain(format!("{lead}At {} m/s stopping needs {:.2} m: {at} — the rig is ", a.speed, a.need_m))
        .strong(if a.adequate() { "adequate" } else { "not adequate" })
        .plain(format!(" at this speed. Its depth stays within the margin (90th percentile) up to {} m.", a.good_to_m))
}

/// What the runs of one policy (and segmenter) at one speed show.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finding {
    /// A collision happened: the policy does not keep the rate at 0.
    Collides,
    /// No collision, but the brakes engaged with nothing in the path.
    NuisanceStops,
    /// No collision and no nuisance stop, but too few conclusive runs to put the 95 % upper
    /// bound below the target: `more` further clean runs would.
    TooFewRuns { more: u64 },
    /// Every run ended before the robot could reach the obstacle.
    Inconclusive,
    /// No collision, no nuisance stop, and the 95 % upper bound is below the target.
    Safe,
}

/// One policy (and segmenter) at one speed of one family.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyVerdict {
    /// `threshold 2.5 m` or `stopping-distance`.
    pub policy: String,
    pub segmenter: String,
    pub runs: u64,
    /// Runs that ended before the robot could reach the obstacle: counted in no rate.
    pub inconclusive: u64,
    pub collisions: u64,
    pub nuisance: u64,
    /// 95 % Wilson interval of the collision rate over the conclusive runs.
    pub interval: (f64, f64),
    pub finding: Finding,
}

impl PolicyVerdict {
    /// The verdict's line against `target` (`threshold 2.5 m (gt): 3/3 collided (100 %, 95 %
    /// CI 44–100 %), 0 nuisance stops — collides`), the finding in bold where it is safe.
    pub fn line(&self, target: f64) -> Text {
        let inconclusive =
            if self.inconclusive > 0 { format!(", {} inconclusive", self.inconclusive) } else { String::new() };
        let text = Text::default().plain(format!(
            "{} ({}): {}/{} collided ({}){inconclusive}, {} nuisance stops — ",
            self.policy,
            self.segmenter,
            self.collisions,
            self.conclusive(),
            self.rate(),
            self.nuisance
        ));
        let words = self.finding.words(target);
        if self.finding == Finding::Safe { text.strong(words) } else { text.plain(words) }
    }

    /// Conclusive runs: those the rate is over.
    pub fn conclusive(&self) -> u64 {
        self.runs - self.inconclusive
    }

    /// The collision rate with its 95 % interval, in words (`no rate` without a conclusive run).
    pub fn rate(&self) -> String {
        match self.conclusive() {
            0 => "no rate".into(),
            n => format!(
                "{:.0} %, 95 % CI {:.0}–{:.0} %",
                100.0 * self.collisions as f64 / n as f64,
                100.0 * self.interval.0,
                100.0 * self.interval.1
            ),
        }
    }
}

impl SpeedVerdict {
    /// One line per policy (and segmenter) at this speed, for a terminal or a CI log:
    /// `box-ahead 10 m/s, threshold 2.5 m (gt): 3/3 collided (100 %, 95 % CI 44–100 %), 0 nuisance stops — collides`.
    pub fn lines(&self, target: f64) -> Vec<String> {
        self.policies
            .iter()
            .map(|p| format!("{} {} m/s, {}", self.family, self.speed, p.line(target).words()))
            .collect()
    }
}

/// The verdicts of one family at one speed.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedVerdict {
    pub family: String,
    pub speed: f64,
    /// What stopping from this speed needs ([`parallax_control::stopping_distance`]).
    pub need: parallax_control::StoppingDistance,
    pub latency_s: f64,
    pub frame_period_s: f64,
    pub decel: f64,
    pub policies: Vec<PolicyVerdict>,
    /// With a threshold sweep: the smallest swept threshold whose runs were all collision
    /// free (`Some(None)`: none was).
    pub smallest_safe_threshold: Option<Option<f64>>,
}

/// The distinct items of `items`, in the order they first appear (families in plan order).
fn first_seen<'a>(items: impl Iterator<Item = &'a str>) -> Vec<&'a str> {
    let mut seen = std::collections::BTreeSet::new();
    items.filter(|f| seen.insert(*f)).collect()
}

/// Clean runs needed in all for the 95 % upper bound of 0 collisions to fall below `target`.
pub fn runs_needed(target: f64) -> u64 {
    // Wilson's upper bound for k = 0 is z²/(n + z²): below `target` once n > z²(1 − t)/t.
    let z2 = Z95 * Z95;
    (z2 * (1.0 - target) / target).floor() as u64 + 1
}

/// The safety verdict per family and speed: for each policy (and threshold, segmenter),
/// collisions over the conclusive runs with their interval, nuisance stops, and what that
/// shows against `target` (the collision rate a safe policy stays below, 95 % upper bound).
pub fn verdicts(records: &[RunRecord], target: f64) -> Vec<SpeedVerdict> {
    let mut out: Vec<SpeedVerdict> = vec![];
    for fam in first_seen(records.iter().map(|r| r.family.as_str())) {
        let mine: Vec<&RunRecord> = records.iter().filter(|r| r.family == fam).collect();
        let mut speeds: Vec<f64> = mine.iter().map(|r| r.speed).collect();
        speeds.sort_by(f64::total_cmp);
        speeds.dedup();
        for v in speeds {
            let here: Vec<&RunRecord> = mine.iter().copied().filter(|r| r.speed == v).collect();
            let r0 = here[0];
            let mut by_policy: BTreeMap<(String, String), Vec<&RunRecord>> = BTreeMap::new();
            for r in &here {
                by_policy.entry((policy_label(r), r.summary.segmenter.clone())).or_default().push(r);
            }
            let policies = by_policy
                .into_iter()
                .map(|((policy, segmenter), runs)| {
                    let parsed: Vec<Run> = runs.iter().map(|r| parse(r)).collect();
                    let count = |f: &dyn Fn(&Run) -> bool| parsed.iter().filter(|r| f(r)).count() as u64;
                    let inconclusive = count(&|r| r.inconclusive);
                    let collisions = count(&|r| r.collided);
                    let nuisance = count(&|r| r.r.summary.nuisance_brake);
                    let conclusive = runs.len() as u64 - inconclusive;
                    let interval = wilson(collisions, conclusive);
                    let finding = if collisions > 0 {
                        Finding::Collides
                    } else if nuisance > 0 {
                        Finding::NuisanceStops
                    } else if conclusive == 0 {
                        Finding::Inconclusive
                    } else if interval.1 >= target {
                        Finding::TooFewRuns { more: runs_needed(target).saturating_sub(conclusive) }
                    } else {
                        Finding::Safe
                    };
                    PolicyVerdict {
                        policy,
                        segmenter,
                        runs: runs.len() as u64,
                        inconclusive,
                        collisions,
                        nuisance,
                        interval,
                        finding,
                    }
                })
                .collect();
            let swept: Vec<&RunRecord> =
                here.iter().copied().filter(|r| r.policy == parallax_scene::BrakePolicy::Threshold).collect();
            let smallest_safe_threshold = (!swept.is_empty()).then(|| {
                let mut thresholds: Vec<f64> = swept.iter().map(|r| r.threshold_m).collect();
                thresholds.sort_by(f64::total_cmp);
                thresholds.dedup();
                thresholds.into_iter().find(|t| {
                    let at: Vec<Run> = swept.iter().filter(|r| r.threshold_m == *t).map(|r| parse(r)).collect();
                    at.iter().all(|r| !r.collided) && at.iter().any(|r| !r.inconclusive)
                })
            });
            out.push(SpeedVerdict {
                family: fam.to_owned(),
                speed: v,
                need: parallax_control::stopping_distance(v, r0.latency_s, r0.frame_period_s, r0.decel),
                latency_s: r0.latency_s,
                frame_period_s: r0.frame_period_s,
                decel: r0.decel,
                policies,
                smallest_safe_threshold,
            });
        }
    }
    out
}

impl Finding {
    /// The finding in words, for a `target` rate.
    pub fn words(&self, target: f64) -> String {
        let pct = 100.0 * target;
        match *self {
            Finding::Collides => "collides".into(),
            Finding::NuisanceStops => "no collision, but stops for nothing: not safe to deploy".into(),
            Finding::TooFewRuns { more } => {
                format!("no collision yet, not shown below {pct:.0} %: needs {more} more clean runs")
            }
            Finding::Inconclusive => "inconclusive: no run reached the obstacle".into(),
            Finding::Safe => format!("keeps the collision rate below {pct:.0} % (95 % upper bound)"),
        }
    }
}

/// Writes `report.md` and `report.html` of the results folder `dir` (its header, its records
/// and the pictures they kept) and returns their paths. Reads the folder, nothing else: no
/// renderer, no model, no GPU.
pub fn write(dir: &Path) -> Result<[PathBuf; 2], crate::EvalError> {
    use crate::EvalError;
    let header = Header::read(dir)?;
    let records = crate::results::report_records(dir)?;
    let report = Report::new(header, &records, |file| std::fs::read(dir.join(file)).ok());
    let (md, html) = (dir.join("report.md"), dir.join("report.html"));
    std::fs::write(&md, markdown(&report)).map_err(EvalError::write(&md))?;
    std::fs::write(&html, self::html(&report)).map_err(EvalError::write(&html))?;
    Ok([md, html])
}

// ---- The report model: what a results folder says, computed from it alone ----

/// A run of inline text in the report: each renderer gives it its own markup and escape.
#[derive(Debug, Clone, PartialEq)]
pub enum Span {
    Plain(String),
    /// Bold: the finding that matters.
    Strong(String),
    /// Italic: a term being defined.
    Em(String),
    /// A name from the input or the code.
    Code(String),
}

/// Inline text: spans one after the other.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Text(pub Vec<Span>);

impl Text {
    pub fn plain(self, s: impl Into<String>) -> Text {
        self.with(Span::Plain(s.into()))
    }
    pub fn strong(self, s: impl Into<String>) -> Text {
        self.with(Span::Strong(s.into()))
    }
    pub fn em(self, s: impl Into<String>) -> Text {
        self.with(Span::Em(s.into()))
    }
    pub fn code(self, s: impl Into<String>) -> Text {
        self.with(Span::Code(s.into()))
    }
    /// The text without markup.
    pub fn words(&self) -> String {
        self.0
            .iter()
            .map(|s| match s {
                Span::Plain(s) | Span::Strong(s) | Span::Em(s) | Span::Code(s) => s.as_str(),
            })
            .collect()
    }
    fn with(mut self, span: Span) -> Text {
        self.0.push(span);
        self
    }
}

impl From<&str> for Text {
    fn from(s: &str) -> Text {
        Text::default().plain(s)
    }
}

impl From<String> for Text {
    fn from(s: String) -> Text {
        Text::default().plain(s)
    }
}

/// A table: its column heads and rows of plain cells.
#[derive(Debug, Clone, PartialEq)]
pub struct Table {
    pub head: Vec<&'static str>,
    pub rows: Vec<Vec<String>>,
}

/// One block of a section.
#[derive(Debug, Clone, PartialEq)]
pub enum Block {
    Paragraph(Text),
    /// A heading inside a section.
    Subheading(Text),
    /// Items with their nesting depth (0: top level).
    List(Vec<(usize, Text)>),
    Table(Table),
    /// The safety verdict ([`Report::verdicts`]): a list per family in Markdown, a
    /// colour-coded matrix in HTML.
    Verdict,
}

/// A titled part of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    pub title: Text,
    pub blocks: Vec<Block>,
}

/// A picture a run kept, with what it shows.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    pub caption: String,
    pub png: Vec<u8>,
}

/// A failed run (collision or nuisance stop) with its cause.
#[derive(Debug, Clone, PartialEq)]
pub struct FailedRun {
    pub id: String,
    /// The impact speed of a collision (m/s); None: a nuisance stop.
    pub impact_speed: Option<f64>,
    pub diagnosis: parallax_sim::cause::Diagnosis,
    /// Which stage fixes it, when the sweep was asked to explain (`--explain`).
    pub fixed_by: Option<String>,
}

/// Everything a report says, computed from a results folder alone (its [`Header`], its run
/// records and the pictures the runs kept): no simulator, renderer or model. The renderers
/// (`markdown`, `html`) draw it; neither reads the other.
#[derive(Debug, Clone)]
pub struct Report {
    pub header: Header,
    pub runs: usize,
    pub verdicts: Vec<SpeedVerdict>,
    pub table1: Vec<Table1Row>,
    pub depth: Vec<DepthBin>,
    pub adequacy: Vec<Adequacy>,
    /// The same per camera model, when the runs had more than one.
    pub cameras: Vec<CameraDepth>,
    /// Focal length × baseline (px·m) of the rig, when the records know it.
    pub fb: Option<f64>,
    pub cells: Vec<CellStats>,
    pub failures: Vec<FailedRun>,
    /// One sample per family: its first seed-0 run's first frame.
    pub samples: Vec<Figure>,
    /// The decisive frames of failed runs: every cause once before any twice, at most
    /// [`GALLERY`].
    pub gallery: Vec<Figure>,
}

impl Report {
    /// The report on `records` under `header`, its pictures read by `picture` (a file name in
    /// the results folder → its PNG; None where the run kept none).
    pub fn new(header: Header, records: &[RunRecord], picture: impl Fn(&str) -> Option<Vec<u8>>) -> Report {
        let depth = depth_fidelity(records);
        let mut samples: Vec<(&str, Figure)> = vec![];
        for r in records.iter().filter(|r| r.seed == 0) {
            if samples.iter().any(|(f, _)| *f == r.family) {
                continue;
            }
            if let Some(png) = r.first_frame.as_ref().and_then(|s| picture(&s.file)) {
                samples.push((&r.family, Figure { caption: format!("{} (seed 0, {})", r.family, r.id), png }));
            }
        }
        Report {
            runs: records.len(),
            verdicts: verdicts(records, header.target_rate),
            table1: table1(records),
            adequacy: adequacy(records, &depth),
            cameras: by_camera(records),
            depth,
            fb: rig_fb(records),
            cells: cells(records),
            failures: records
                .iter()
                .filter_map(|r| {
                    let impact_speed = parse(r).impact_speed;
                    let fixed_by = r.explained.as_ref().map(|e| e.verdict());
                    Some(FailedRun { id: r.id.clone(), impact_speed, diagnosis: r.summary.cause.clone()?, fixed_by })
                })
                .collect(),
            samples: samples.into_iter().map(|(_, f)| f).collect(),
            gallery: gallery(records, picture),
            header,
        }
    }

    /// The report as titled sections, in order: the verdict, Table 1, depth fidelity, the
    /// sweep cells, the failures.
    pub fn sections(&self) -> Vec<Section> {
        vec![
            Section { title: "Safety verdict".into(), blocks: vec![Block::Verdict] },
            self.table1_section(),
            self.depth_section(),
            self.cells_section(),
            self.failures_section(),
        ]
    }

    /// The report's title.
    pub fn title(&self) -> Text {
        Text::default().plain("Evaluation ").code(&self.header.plan).plain(format!(": {} runs", self.runs))
    }

    fn table1_section(&self) -> Section {
        let mut blocks = vec![];
        if self.table1.is_empty() {
            blocks.push(Block::Paragraph(
                Text::default()
                    .plain("No run scored the pixel-level baseline: set ")
                    .code("baseline_every = N")
                    .plain(" in the plan to run it on every Nth frame."),
            ));
        } else {
            let mut rows = vec![];
            for t in &self.table1 {
                for (name, m) in [("object-level", &t.object), ("pixel-level (dense BM)", &t.pixel)] {
                    let touched = ObjectRecall { found: m.objects.touched, ..m.objects };
                    rows.push(vec![
                        t.segmenter.clone(),
                        name.into(),
                        t.frames.to_string(),
                        percent(m.mask.recall()),
                        percent(m.mask.precision()),
                        format!("{} / {}", percent(m.mask_no_ground.recall()), percent(m.mask_no_ground.precision())),
                        percent(m.objects.recall()),
                        percent(touched.recall()),
                        m.object_precision.map_or("– (no objects)".into(), |p| percent(p.precision())),
                        format!("{:.2} ms", median(&m.times_ms)),
                    ]);
                }
            }
            blocks.push(Block::Table(Table {
                head: vec![
                    "segmenter",
                    "method",
                    "frames",
                    "pixel recall",
                    "pixel precision",
                    "without ground: recall / precision",
                    "object recall",
                    "objects touched",
                    "object precision",
                    "time per frame (median)",
                ],
                rows,
            }));
        }
        let overlap = format!("{:.0} %", 100.0 * OBJECT_OVERLAP);
        blocks.push(Block::Paragraph(
            Text::default()
                .plain("Definitions: pixel recall and precision over every pixel of the left image against the true obstacle mask (obstacle pixels within the threshold); ")
                .em("without ground")
                .plain(" leaves out the drivable ground's pixels, which the class-blind baseline flags when they are near; ")
                .em("object recall")
                .plain(": true obstacle objects (instances with at least ")
                .code("min_area_px")
                .plain(format!(" true obstacle pixels) of which the mask covers at least {overlap}; "))
                .em("objects touched")
                .plain(": of which it covers one pixel; ")
                .em("object precision")
                .plain(format!(": segments the detector flagged of which at least {overlap} of the pixels are true obstacle pixels.")),
        ));
        blocks.push(Block::Paragraph("Paper's Table 1 (Middlebury): object-level 91 % recall, 85 % precision, 180 ms; pixel-level 81 %, 56 %, 300 ms. Here the object-level time is segmentation + stereo on this machine; the pixel-level mask thresholds depth on every pixel, ground included — the baseline as the paper describes it.".into()));
        Section {
            title: "Table 1: object-level (the paper's method) vs pixel-level baseline, same frames".into(),
            blocks,
        }
    }

    fn depth_section(&self) -> Section {
        let title = "Depth fidelity: the detector's object depth against ground truth".into();
        let n: usize = self.depth.iter().map(|b| b.readings).sum();
        if n == 0 {
            return Section { title, blocks: vec![Block::Paragraph("No depth readings in these results.".into())] };
        }
        let fb = self.fb.map_or("unknown".into(), |fb| format!("{fb:.1} px·m"));
        let intro = format!(
            "Every visible, segmented obstacle in the robot's path, or entering it before a robot braking then would stop, on every processed frame ({n} readings; obstacles beside the path, which no decision rests on, are left out): |object depth − true depth|, the object depth being the detector's aggregate of its keypoints and the true depth the mean over its pixels, per range bin; beside it the rig's theoretical resolution ΔZ = Z²·δd/(f·B) at the bin's far edge for δd = {DISPARITY_ERROR_PX} px (f·B = {fb})."
        );
        let m = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.2} m"));
        let rows = self
            .depth
            .iter()
            .map(|b| {
                let range = if b.hi.is_finite() { format!("{}–{} m", b.lo, b.hi) } else { format!("≥ {} m", b.lo) };
                vec![range, b.readings.to_string(), b.no_depth.to_string(), m(b.p50), m(b.p90), m(b.theory)]
            })
            .collect();
        let head = vec!["true range", "readings", "no depth", "median error", "90th percentile", "theory (0.25 px)"];
        let mut blocks = vec![Block::Paragraph(intro.into()), Block::Table(Table { head, rows })];
        if self.cameras.is_empty() {
            blocks.push(Block::List(self.adequacy.iter().map(|a| (0, adequacy_sentence(a, ""))).collect()));
        } else {
            blocks.push(Block::Paragraph(
                "The runs imaged through more than one camera model (`[sensor]`'s lens, rolling shutter, exposure and eye skew): the 90th-percentile error per range bin of each, and whether the rig is adequate through it.".into(),
            ));
            let mut head = vec!["camera"];
            head.extend(DEPTH_BIN_LABELS);
            let rows = self
                .cameras
                .iter()
                .map(|c| std::iter::once(c.camera.clone()).chain(c.depth.iter().map(|b| m(b.p90))).collect())
                .collect();
            blocks.push(Block::Table(Table { head, rows }));
            let sentences = self
                .cameras
                .iter()
                .flat_map(|c| {
                    c.adequacy.iter().map(move |a| (0, adequacy_sentence(a, &format!("Through the {}: ", c.camera))))
                })
                .collect();
            blocks.push(Block::List(sentences));
        }
        Section { title, blocks }
    }

    fn cells_section(&self) -> Section {
        let opt = |v: Option<f64>, unit: &str| v.map_or("–".into(), |v| format!("{v:.2} {unit}"));
        let rows = self
            .cells
            .iter()
            .map(|c| {
                vec![
                    c.family.clone(),
                    format!("{} m/s", c.speed),
                    c.policy.clone(),
                    format!("{} m", c.threshold_m),
                    c.segmenter.clone(),
                    c.runs.to_string(),
                    c.collisions.to_string(),
                    format!(
                        "{:.0} % ({:.0}–{:.0} %)",
                        100.0 * c.collisions as f64 / (c.runs - c.inconclusive).max(1) as f64,
                        100.0 * c.interval.0,
                        100.0 * c.interval.1
                    ),
                    opt(c.mean_impact_speed, "m/s"),
                    format!("{:.2} m", c.min_clearance),
                    opt(c.mean_stopping, "m"),
                    opt(c.mean_ttc, "s"),
                    c.nuisance.to_string(),
                    format!("{} / {}", percent(c.mask.precision()), percent(c.mask.recall())),
                    percent(c.objects.recall()),
                    causes(&c.causes),
                ]
            })
            .collect();
        let head = vec![
            "family",
            "speed",
            "policy",
            "threshold",
            "segmenter",
            "runs",
            "collisions",
            "rate (95 % CI)",
            "impact speed",
            "min clearance",
            "braking distance",
            "TTC at brake",
            "nuisance stops",
            "pixel P / R",
            "object recall",
            "causes",
        ];
        let note = Text::default()
            .em("Stopping distance")
            .plain(" (the verdict, the depth section, the causes): what stopping from a speed needs for a standing obstacle, v·(latency + frame period) + v²/2a (")
            .code("parallax_control::stopping_distance")
            .plain("); an obstacle closing on the robot adds what it closes meanwhile. ")
            .em("Braking distance")
            .plain(" (this table): the distance a run drove from brake onset to standstill, measured, mean over the runs that stopped.");
        Section {
            title: "Sweep cells".into(),
            blocks: vec![Block::Table(Table { head, rows }), Block::Paragraph(note)],
        }
    }

    fn failures_section(&self) -> Section {
        let mut blocks = vec![Block::Paragraph("Causes (docs/causes.md): computed from ground truth at the decisive frame — the last frame on which braking could still have stopped the robot, or the frame that decided a nuisance stop.".into())];
        if !self.failures.is_empty() {
            // With `--explain`, a column of which stage fixes each failure.
            let explained = self.failures.iter().any(|f| f.fixed_by.is_some());
            let rows = self
                .failures
                .iter()
                .map(|f| {
                    let d = &f.diagnosis;
                    let mut row = vec![
                        f.id.clone(),
                        f.impact_speed.map_or("nuisance stop".into(), |v| format!("collided at {v:.2} m/s")),
                        d.cause.name().into(),
                        if d.avoidable { "yes" } else { "no" }.into(),
                        format!("{:.2} s", d.time),
                        d.detail.clone(),
                    ];
                    if explained {
                        row.push(f.fixed_by.clone().unwrap_or_else(|| "–".into()));
                    }
                    row
                })
                .collect();
            let mut head = vec!["run", "outcome", "cause", "avoidable", "decisive frame", "detail"];
            if explained {
                head.push("which stage fixes it (explain)");
            }
            blocks.push(Block::Table(Table { head, rows }));
        }
        Section { title: format!("Failures: {} runs, each with its cause", self.failures.len()).into(), blocks }
    }
}

impl SpeedVerdict {
    /// The verdict at this speed as a list item: the speed and what stopping from it needs.
    pub fn heading(&self) -> Text {
        Text::default().strong(format!("{} m/s", self.speed)).plain(format!(
            " — stopping needs {:.2} m (v·(latency {:.2} s + frame {:.2} s) + v²/2a at a = {:.2} m/s²):",
            self.need.total(),
            self.latency_s,
            self.frame_period_s,
            self.decel
        ))
    }

    /// What the threshold sweep at this speed shows, when there was one.
    pub fn threshold_line(&self) -> Option<Text> {
        let safe = self.smallest_safe_threshold?;
        Some(Text::from(format!(
            "threshold policy: {} (analytic need ≥ {:.2} m)",
            match safe {
                Some(t) => format!("{t} m is the smallest swept threshold without collisions"),
                None => "no swept threshold avoided collisions".into(),
            },
            self.need.total()
        )))
    }
}

/// `policy ×3, brake-released ×1`, or `–`.
fn causes(counts: &BTreeMap<Cause, u64>) -> String {
    if counts.is_empty() {
        return "–".into();
    }
    counts.iter().map(|(c, n)| format!("{} ×{n}", c.name())).collect::<Vec<_>>().join(", ")
}

/// The decisive frames the failed runs kept, every cause once before any twice, at most
/// [`GALLERY`], each with its caption.
fn gallery(records: &[RunRecord], picture: impl Fn(&str) -> Option<Vec<u8>>) -> Vec<Figure> {
    let mut failed: Vec<(usize, &RunRecord)> = vec![];
    let mut seen = BTreeMap::new();
    for r in records {
        if let Some(d) = &r.summary.cause {
            let n = seen.entry(d.cause).or_insert(0usize);
            failed.push((*n, r));
            *n += 1;
        }
    }
    failed.sort_by_key(|&(rank, r)| (rank, r.index));
    failed
        .into_iter()
        .filter_map(|(_, r)| {
            let d = r.summary.cause.as_ref()?;
            let shot = r.decisive_frame.as_ref()?;
            let png = picture(&shot.file)?;
            // A decisive frame the sensor dropped (cause `dropped-frame`) has no picture: the
            // next frame it did not drop is shown, and said so.
            let shown = if (shot.time - d.time).abs() > 1e-6 {
                format!(" (dropped by the sensor; shown: the next frame, t = {:.2} s)", shot.time)
            } else {
                String::new()
            };
            let caption = format!(
                "{}: {} ({}) at t = {:.2} s{shown}, decision: {}. {}",
                r.id,
                d.cause.name(),
                if d.avoidable { "avoidable" } else { "unavoidable" },
                d.time,
                if shot.brake { "brake" } else { "no brake" },
                d.detail
            );
            Some(Figure { caption, png })
        })
        .take(GALLERY)
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::Cell;
    use crate::testing::summary;
    use parallax_scene::BrakePolicy;

    /// The report on hand-made records, without pictures.
    fn report(rs: &[RunRecord], target: f64) -> Report {
        let header = Header { plan: "t".into(), target_rate: target, notes: String::new() };
        Report::new(header, rs, |_| None)
    }

    fn markdown_of(name: &str, target: f64, rs: &[RunRecord], notes: &str) -> String {
        let header = Header { plan: name.into(), target_rate: target, notes: notes.into() };
        markdown(&Report::new(header, rs, |_| None))
    }

    /// The Markdown section headed `## {title}…`, its heading included.
    fn section(rs: &[RunRecord], target: f64, title: &str) -> String {
        let md = markdown(&report(rs, target));
        let at = md.find(&format!("## {title}")).unwrap_or_else(|| panic!("no section {title}: {md}"));
        let rest = &md[at..];
        rest[..rest[3..].find("\n## ").map_or(rest.len(), |i| i + 4)].to_owned()
    }

    /// The verdict section's body.
    fn verdict(rs: &[RunRecord], target: f64) -> String {
        section(rs, target, "Safety verdict").trim_start_matches("## Safety verdict\n\n").to_owned()
    }

    fn failures(rs: &[RunRecord]) -> String {
        section(rs, 0.05, "Failures")
    }

    fn depth_section(rs: &[RunRecord]) -> String {
        section(rs, 0.05, "Depth fidelity")
    }

    /// What one hand-made run came to.
    #[derive(Clone, Copy)]
    enum End {
        Collided,
        Stopped,
        /// Braked with nothing in the path, then drove on.
        Nuisance,
        /// Timed out with the obstacle still ahead.
        NeverReached,
        /// Timed out having driven past (a beside-path family).
        DroveOn,
    }

    fn record(index: u64, speed: f64, policy: BrakePolicy, threshold_m: f64, seed: u64, end: End) -> RunRecord {
        let mut s = summary(match end {
            End::Collided => Outcome::Collided { time: 1.0, impact_speed: 3.0, obstacle: 0 },
            End::Stopped => Outcome::Stopped { time: 2.0, clearance: 0.5 },
            _ => Outcome::TimedOut { time: 6.0, clearance: 1.0 },
        });
        s.nuisance_brake = matches!(end, End::Nuisance);
        s.obstacle_ahead_at_end = matches!(end, End::NeverReached);
        let p = policy_name(policy);
        RunRecord {
            index,
            id: format!("fam/speed={speed}/policy={p}/threshold_m={threshold_m}/seed={seed}"),
            family: "fam".into(),
            seed,
            cell: Cell {
                speed: Some(speed),
                policy: Some(policy),
                threshold_m: Some(threshold_m),
                ..Default::default()
            },
            speed,
            policy,
            threshold_m,
            latency_s: 0.25,
            tracking: false,
            hold_s: 0.0,
            lr_check: false,
            unmeasured: parallax_scene::Unmeasured::Free,
            focal_px: 554.0,
            baseline_m: 0.12,
            margin_m: 0.5,
            camera: String::new(),
            decel: 0.8 * 9.81,
            frame_period_s: 0.05,
            summary: s,
            first_frame: None,
            decisive_frame: None,
            explained: None,
        }
    }

    /// `n` runs of one cell, `ends` cycled over the seeds.
    fn cell(first: u64, speed: f64, policy: BrakePolicy, threshold_m: f64, ends: &[End], n: u64) -> Vec<RunRecord> {
        (0..n).map(|i| record(first + i, speed, policy, threshold_m, i, ends[i as usize % ends.len()])).collect()
    }

    #[test]
    fn depth_fidelity_bins_errors_by_true_range_beside_the_theory() {
        use parallax_sim::DepthReading;
        let reading = |true_m: f32, depth_m: Option<f32>| DepthReading { true_m, depth_m };
        let mut slow = record(0, 5.0, BrakePolicy::StoppingDistance, 2.5, 0, End::Stopped);
        // 1–2 m: errors 0.1, 0.2, 0.3 and one without depth; 8–10 m: errors 0.2 … 2.0.
        slow.summary.depth_readings =
            vec![reading(1.0, Some(1.1)), reading(1.5, Some(1.3)), reading(1.8, Some(2.1)), reading(1.2, None)];
        let mut fast = record(1, 10.0, BrakePolicy::StoppingDistance, 2.5, 0, End::Stopped);
        fast.summary.depth_readings = (1..=10).map(|i| reading(9.0, Some(9.0 + 0.2 * i as f32))).collect();
        let records = [slow, fast];
        let bins = depth_fidelity(&records);
        assert_eq!(bins.len(), 9);
        let near = &bins[0];
        assert_eq!((near.lo, near.hi, near.readings, near.no_depth), (0.0, 2.0, 4, 1));
        assert!((near.p50.unwrap() - 0.2).abs() < 1e-6 && (near.p90.unwrap() - 0.3).abs() < 1e-6, "{near:?}");
        // ΔZ = Z²·δd/(f·B) at the far edge: 4 · 0.25 / (554 · 0.12).
        assert!((near.theory.unwrap() - 4.0 * 0.25 / 66.48).abs() < 1e-9);
        let far = &bins[4];
        assert_eq!((far.lo, far.hi, far.readings, far.no_depth), (8.0, 10.0, 10, 0));
        assert!((far.p50.unwrap() - 1.2).abs() < 1e-5 && (far.p90.unwrap() - 2.0).abs() < 1e-5, "{far:?}");
        assert!(bins[1].p50.is_none() && bins[8].hi.is_infinite());
        // 5 m/s needs 1.5 + 1.59 = 3.09 m: no readings there. 10 m/s needs 9.37 m: p90 2.0 m
        // against the 0.5 m margin — not adequate; the depth is within the margin up to 2 m.
        let a = adequacy(&records, &bins);
        assert_eq!(a.len(), 2);
        assert!((a[1].need_m - 9.371).abs() < 0.01 && !a[1].adequate() && a[1].good_to_m == 2.0, "{:?}", a[1]);
        assert!(a[0].at_need.is_none() && !a[0].adequate());
        let md = depth_section(&records);
        assert!(md.contains("| 8–10 m | 10 | 0 | 1.20 m | 2.00 m | 0.38 m |"), "{md}");
        assert!(md.contains("At 10 m/s stopping needs 9.37 m: readings at 8–10 m have a 90th-percentile error of 2.00 m, more than the 0.5 m margin — the rig is **not adequate** at this speed."), "{md}");
        assert!(md.contains("At 5 m/s stopping needs 3.09 m: no readings with depth at that range"), "{md}");
    }

    #[test]
    fn the_rig_is_adequate_where_the_error_at_the_stopping_distance_is_within_the_margin() {
        use parallax_sim::DepthReading;
        let reading = |true_m: f32, depth_m: Option<f32>| DepthReading { true_m, depth_m };
        let mut r = record(0, 5.0, BrakePolicy::StoppingDistance, 2.5, 0, End::Stopped);
        // 5 m/s needs 3.09 m: the 2–4 m bin's errors are 0.1 and 0.2 m, inside the 0.5 m margin.
        r.summary.depth_readings = vec![reading(3.0, Some(3.1)), reading(3.5, Some(3.3)), reading(25.0, Some(26.0))];
        let records = [r];
        let bins = depth_fidelity(&records);
        let a = adequacy(&records, &bins);
        assert!(a[0].adequate() && a[0].good_to_m == 4.0, "{:?}", a[0]);
        // A bad reading nearer than the need (1.5 m read at 2.5 m): not adequate, and the
        // sentence's range says why — the two never contradict each other.
        let mut near = records[0].clone();
        near.summary.depth_readings.push(reading(1.5, Some(2.5)));
        let near_bins = depth_fidelity(std::slice::from_ref(&near));
        let b = adequacy(std::slice::from_ref(&near), &near_bins);
        assert!(b[0].at_need.as_ref().is_some_and(|bin| bin.p90.unwrap() <= 0.5), "{:?}", b[0]);
        assert!(!b[0].adequate() && b[0].good_to_m == 0.0, "{:?}", b[0]);
        // The open last bin (from 20 m) has its theory at 1.25 × its near edge.
        assert!((bins[8].theory.unwrap() - resolution(25.0, 554.0 * 0.12)).abs() < 1e-9, "{:?}", bins[8]);
        // Records without a rig (f·B = 0) do not count towards the rig's f·B.
        let mut unknown = records[0].clone();
        unknown.focal_px = 0.0;
        let fb = rig_fb(&[unknown.clone(), unknown, records[0].clone()]).unwrap();
        assert!((fb - 554.0 * 0.12).abs() < 1e-9, "{fb}");
    }

    #[test]
    fn runs_through_several_camera_models_get_a_depth_table_and_a_verdict_each() {
        use parallax_sim::DepthReading;
        let reading = |true_m: f32, depth_m: Option<f32>| DepthReading { true_m, depth_m };
        let mut ideal = record(0, 5.0, BrakePolicy::StoppingDistance, 2.5, 0, End::Stopped);
        ideal.summary.depth_readings = vec![reading(3.0, Some(3.1)), reading(3.5, Some(3.4))];
        let mut wrong = record(1, 5.0, BrakePolicy::StoppingDistance, 2.5, 0, End::Stopped);
        wrong.camera = "k1 -0.30 lens, calibrated as no distortion".into();
        wrong.summary.depth_readings = vec![reading(3.0, Some(3.9)), reading(3.5, Some(4.3))];
        assert!(by_camera(std::slice::from_ref(&ideal)).is_empty(), "one camera: the report is about it");
        let records = [ideal, wrong];
        let cameras = by_camera(&records);
        assert_eq!(
            cameras.iter().map(|c| c.camera.as_str()).collect::<Vec<_>>(),
            ["ideal rig", records[1].camera.as_str()]
        );
        assert!(cameras[0].adequacy[0].adequate() && !cameras[1].adequacy[0].adequate());
        let md = depth_section(&records);
        assert!(md.contains("| camera | 0–2 m | 2–4 m |"), "{md}");
        assert!(md.contains("| k1 -0.30 lens, calibrated as no distortion | – | 0.90 m |"), "{md}");
        assert!(md.contains("Through the ideal rig: At 5 m/s stopping needs 3.09 m"), "{md}");
        assert!(md.contains("Through the k1 -0.30 lens, calibrated as no distortion: At 5 m/s"), "{md}");
        // The headings name the bins the edges make.
        let bins = depth_fidelity(&records);
        for (b, label) in bins.iter().zip(DEPTH_BIN_LABELS) {
            let want = if b.hi.is_finite() { format!("{}–{} m", b.lo, b.hi) } else { format!("≥ {} m", b.lo) };
            assert_eq!(label, want);
        }
    }

    #[test]
    fn runs_needed_puts_the_upper_bound_below_the_target() {
        for target in [0.05, 0.01, 0.2] {
            let n = runs_needed(target);
            assert!(wilson(0, n).1 < target, "{n} runs at {target}");
            assert!(wilson(0, n - 1).1 >= target, "{} runs at {target} already suffice", n - 1);
        }
        assert_eq!(runs_needed(0.05), 73);
    }

    #[test]
    fn verdict_counts_intervals_and_findings() {
        use BrakePolicy::{StoppingDistance as Sd, Threshold as Th};
        let mut rs = vec![];
        rs.extend(cell(0, 10.0, Th, 2.5, &[End::Collided, End::Collided, End::Stopped], 6)); // 4/6 collide
        rs.extend(cell(100, 10.0, Sd, 2.5, &[End::Stopped], 80)); // 0/80: safe at 5 %
        rs.extend(cell(200, 5.0, Sd, 2.5, &[End::Stopped], 3)); // 0/3: too few
        rs.extend(cell(300, 5.0, Th, 2.5, &[End::Stopped, End::Nuisance], 4)); // nuisance
        rs.extend(cell(400, 2.0, Sd, 2.5, &[End::NeverReached], 5)); // all inconclusive
        rs.extend(cell(500, 2.0, Th, 2.5, &[End::NeverReached, End::Stopped], 4)); // 2 count
        let v = verdicts(&rs, 0.05);
        assert_eq!(v.iter().map(|s| s.speed).collect::<Vec<_>>(), [2.0, 5.0, 10.0]);
        let find = |speed: f64, policy: &str| {
            v.iter().find(|s| s.speed == speed).unwrap().policies.iter().find(|p| p.policy == policy).unwrap().clone()
        };
        let p = find(10.0, "threshold 2.5 m");
        assert_eq!((p.collisions, p.runs, p.inconclusive, p.finding), (4, 6, 0, Finding::Collides));
        assert_eq!(p.interval, wilson(4, 6));
        let p = find(10.0, "stopping-distance");
        assert_eq!((p.collisions, p.runs, p.finding), (0, 80, Finding::Safe));
        assert!(p.interval.1 < 0.05);
        let p = find(5.0, "stopping-distance");
        assert_eq!(p.finding, Finding::TooFewRuns { more: 70 }, "73 clean runs in all are needed");
        let p = find(5.0, "threshold 2.5 m");
        assert_eq!((p.collisions, p.nuisance, p.finding), (0, 2, Finding::NuisanceStops));
        let p = find(2.0, "stopping-distance");
        assert_eq!((p.inconclusive, p.conclusive(), p.finding), (5, 0, Finding::Inconclusive));
        let p = find(2.0, "threshold 2.5 m");
        assert_eq!((p.inconclusive, p.conclusive(), p.finding), (2, 2, Finding::TooFewRuns { more: 71 }));
        // The one stopping-distance formula: 10·(0.25 + 0.05) + 100/(2·7.848).
        let s10 = v.iter().find(|s| s.speed == 10.0).unwrap();
        assert!((s10.need.total() - (3.0 + 100.0 / (2.0 * 0.8 * 9.81))).abs() < 1e-9);

        let md = verdict(&rs, 0.05);
        assert!(
            md.contains("  - threshold 2.5 m (gt): 4/6 collided (67 %, 95 % CI 30–90 %), 0 nuisance stops — collides"),
            "{md}"
        );
        assert!(md.contains("0/80 collided (0 %, 95 % CI 0–5 %), 0 nuisance stops — **keeps the collision rate below 5 % (95 % upper bound)**"), "{md}");
        assert!(md.contains("0/3 collided (0 %, 95 % CI 0–56 %), 0 nuisance stops — no collision yet, not shown below 5 %: needs 70 more clean runs"), "{md}");
        assert!(
            md.contains("0/4 collided (0 %, 95 % CI 0–49 %), 2 nuisance stops — no collision, but stops for nothing"),
            "{md}"
        );
        assert!(md.contains("0/0 collided (no rate), 5 inconclusive, 0 nuisance stops — inconclusive"), "{md}");
        assert_eq!(md.matches("keeps the collision rate").count(), 1, "only the 80-run cell is called safe: {md}");
    }

    #[test]
    fn the_verdict_heads_each_family_once() {
        use BrakePolicy::StoppingDistance as Sd;
        let mut rs = cell(0, 5.0, Sd, 2.5, &[End::Stopped], 3);
        rs.extend(cell(10, 10.0, Sd, 2.5, &[End::Stopped], 3));
        let mut beside = cell(20, 5.0, Sd, 2.5, &[End::DroveOn], 3);
        beside.iter_mut().for_each(|r| r.family = "beside".into());
        rs.extend(beside);
        let md = verdict(&rs, 0.05);
        // Two speeds of `fam` under one heading, then `beside`'s, after a blank line.
        assert!(md.starts_with("### Family `fam`\n\n- **5 m/s**"), "{md}");
        assert_eq!((md.matches("### Family `fam`").count(), md.matches("### Family `beside`").count()), (1, 1), "{md}");
        assert!(md.contains("clean runs\n\n### Family `beside`\n\n- **5 m/s**"), "{md}");
    }

    #[test]
    fn failures_list_each_failed_run_with_its_cause_and_the_html_escapes_names() {
        use BrakePolicy::StoppingDistance as Sd;
        use parallax_sim::cause::{Cause, Diagnosis};
        let mut rs = cell(0, 10.0, Sd, 2.5, &[End::Collided, End::Stopped], 2);
        rs[0].summary.cause = Some(Diagnosis {
            cause: Cause::Late,
            avoidable: true,
            time: 0.65,
            obstacle: Some(0),
            detail: "first read within reach at 9.19 m | late".into(),
        });
        let md = failures(&rs);
        assert!(md.contains("## Failures: 1 runs, each with its cause"), "{md}");
        let row = format!(
            "| {} | collided at 3.00 m/s | late | yes | 0.65 s | first read within reach at 9.19 m / late |",
            rs[0].id
        );
        assert!(md.contains(&row), "{md}");
        assert!(!md.contains(&rs[1].id), "the run that stopped is no failure: {md}");
        // Without baseline frames, Table 1 says how to get them instead of an empty table.
        let md = markdown_of("p", 0.05, &rs, "");
        assert!(md.contains("No run scored the pixel-level baseline: set `baseline_every"), "{md}");
        assert!(!md.contains("| segmenter | method |"), "{md}");
        // A family name is the user's text: escaped in the HTML verdict.
        rs.iter_mut().for_each(|r| r.family = "a<b>&c".into());
        let html = html(&report(&rs, 0.05));
        assert!(html.contains("a&lt;b&gt;&amp;c") && !html.contains("a<b>"), "{html}");
    }

    #[test]
    fn smallest_safe_threshold_is_the_smallest_swept_one_without_collisions() {
        use BrakePolicy::Threshold as Th;
        let mut rs = vec![];
        rs.extend(cell(0, 10.0, Th, 2.5, &[End::Collided], 3));
        rs.extend(cell(10, 10.0, Th, 6.0, &[End::Collided, End::Stopped], 3));
        rs.extend(cell(20, 10.0, Th, 9.0, &[End::Stopped], 3));
        rs.extend(cell(30, 10.0, Th, 12.0, &[End::Stopped], 3));
        rs.extend(cell(40, 5.0, Th, 2.5, &[End::Collided], 3));
        let v = verdicts(&rs, 0.05);
        assert_eq!(v.iter().find(|s| s.speed == 10.0).unwrap().smallest_safe_threshold, Some(Some(9.0)));
        assert_eq!(v.iter().find(|s| s.speed == 5.0).unwrap().smallest_safe_threshold, Some(None));
        let md = verdict(&rs, 0.05);
        assert!(md.contains("9 m is the smallest swept threshold without collisions"), "{md}");
        assert!(md.contains("no swept threshold avoided collisions"), "{md}");
        // A threshold whose runs all ended before reaching the obstacle avoided nothing.
        let mut rs = cell(0, 10.0, Th, 2.5, &[End::NeverReached], 3);
        rs.extend(cell(10, 10.0, Th, 9.0, &[End::Stopped], 3));
        let v = verdicts(&rs, 0.05);
        assert_eq!(v[0].smallest_safe_threshold, Some(Some(9.0)));
    }

    #[test]
    fn a_run_that_stopped_for_nothing_and_then_collided_counts_as_both() {
        let mut rs = cell(0, 10.0, BrakePolicy::StoppingDistance, 2.5, &[End::Collided], 3);
        rs[0].summary.nuisance_brake = true;
        let p = &verdicts(&rs, 0.05)[0].policies[0];
        assert_eq!((p.collisions, p.nuisance, p.finding), (3, 1, Finding::Collides));
    }

    #[test]
    fn cells_average_what_the_runs_measured() {
        use BrakePolicy::StoppingDistance as Sd;
        let mut rs = cell(0, 5.0, Sd, 2.5, &[End::Stopped, End::Stopped, End::Collided], 3);
        (rs[0].summary.stopping_distance_m, rs[0].summary.ttc_at_brake_s, rs[0].summary.min_clearance_m) =
            (Some(1.0), Some(2.0), 0.7);
        (rs[1].summary.stopping_distance_m, rs[1].summary.ttc_at_brake_s, rs[1].summary.min_clearance_m) =
            (Some(2.0), Some(1.0), 0.5);
        // A collided run's stopping distance is no stopping distance.
        (rs[2].summary.stopping_distance_m, rs[2].summary.ttc_at_brake_s, rs[2].summary.min_clearance_m) =
            (Some(9.0), Some(0.5), 0.3);
        for (r, ms) in rs.iter_mut().zip([10.0, 30.0, 20.0]) {
            r.summary.median.detector_s = ms / 1e3;
        }
        let c = &cells(&rs)[0];
        assert_eq!(c.mean_stopping, Some(1.5));
        assert_eq!(c.mean_ttc, Some(3.5 / 3.0));
        assert_eq!(c.min_clearance, 0.3_f32 as f64);
        assert_eq!(c.segmenter, "gt");
        assert_eq!(c.detector_ms, [10.0, 30.0, 20.0]);
        assert_eq!(
            (c.family.as_str(), c.speed, c.policy.as_str(), c.threshold_m),
            ("fam", 5.0, "stopping-distance", 2.5)
        );
        assert_eq!(c.causes, BTreeMap::new(), "hand-made runs carry no cause");
    }

    #[test]
    fn table1_sums_the_baseline_frames_per_segmenter() {
        use BrakePolicy::Threshold as Th;
        let mut rs = cell(0, 5.0, Th, 2.5, &[End::Stopped], 3);
        let score = |frames, tp, ms| parallax_sim::BaselineScore {
            frames,
            mask: PrecisionRecall { tp, fp: 10, fn_: 0 },
            detector_mask: PrecisionRecall { tp: 2 * tp, fp: 0, fn_: 5 },
            mask_no_ground: PrecisionRecall { tp, fp: 1, fn_: 0 },
            detector_mask_no_ground: PrecisionRecall { tp: 2 * tp, fp: 0, fn_: 5 },
            objects: ObjectRecall { found: 1, touched: 2, total: 2 },
            detector_objects: ObjectRecall { found: 2, touched: 2, total: 2 },
            detector_object_precision: ObjectPrecision { correct: 3, flagged: 4 },
            time_s: ms / 1e3,
            detector_time_s: ms / 2e3,
        };
        rs[0].summary.baseline = Some(score(4, 30, 6.0));
        rs[1].summary.baseline = Some(score(2, 10, 8.0));
        rs[2].summary.baseline = Some(score(0, 99, 99.0)); // no frame: not counted
        let t = table1(&rs);
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].segmenter.as_str(), t[0].frames), ("gt", 6));
        assert_eq!(t[0].pixel.mask, PrecisionRecall { tp: 40, fp: 20, fn_: 0 });
        assert_eq!(t[0].object.mask, PrecisionRecall { tp: 80, fp: 0, fn_: 10 });
        assert_eq!(t[0].pixel.mask_no_ground, PrecisionRecall { tp: 40, fp: 2, fn_: 0 });
        assert_eq!(
            (t[0].pixel.objects, t[0].object.objects),
            (ObjectRecall { found: 2, touched: 4, total: 4 }, ObjectRecall { found: 4, touched: 4, total: 4 })
        );
        assert_eq!(
            (t[0].pixel.object_precision, t[0].object.object_precision),
            (None, Some(ObjectPrecision { correct: 6, flagged: 8 }))
        );
        assert_eq!((t[0].pixel.times_ms.clone(), t[0].object.times_ms.clone()), (vec![6.0, 8.0], vec![3.0, 4.0]));
        let md = markdown_of("t", 0.05, &rs, "");
        assert!(
            md.contains("| gt | pixel-level (dense BM) | 6 | 100.0 % | 66.7 % | 100.0 % / 95.2 % | 50.0 % | 100.0 % | – (no objects) | 8.00 ms |"),
            "{md}"
        );
        assert!(
            md.contains(
                "| gt | object-level | 6 | 88.9 % | 100.0 % | 88.9 % / 100.0 % | 100.0 % | 100.0 % | 75.0 % | 4.00 ms |"
            ),
            "{md}"
        );
        assert!(md.contains("covers at least 50 %"), "the definitions are written: {md}");
    }

    #[test]
    fn tracking_and_hold_name_their_own_rows() {
        use BrakePolicy::StoppingDistance as Sd;
        let mut rs = cell(0, 5.0, Sd, 2.5, &[End::Stopped], 2);
        let mut held = cell(10, 5.0, Sd, 2.5, &[End::Collided], 2);
        for r in &mut held {
            (r.tracking, r.hold_s) = (true, 1.0);
            r.id = r.id.replace("/seed=", ",tracking=true,hold=1/seed=");
        }
        rs.extend(held);
        let v = verdicts(&rs, 0.05);
        let labels: Vec<&str> = v[0].policies.iter().map(|p| p.policy.as_str()).collect();
        assert_eq!(labels, ["stopping-distance", "stopping-distance + tracking + hold 1 s"]);
        assert_eq!((v[0].policies[0].collisions, v[0].policies[1].collisions), (0, 2));
        assert_eq!(cells(&rs)[1].policy, "stopping-distance + tracking + hold 1 s");
        assert_eq!(stack_suffix(&rs[0]), "");
        // Thresholds with tracking: one series per threshold in the plot, as in the cells.
        let mut th = cell(20, 5.0, BrakePolicy::Threshold, 2.5, &[End::Stopped], 2);
        th.extend(cell(30, 5.0, BrakePolicy::Threshold, 6.0, &[End::Collided], 2));
        for r in &mut th {
            r.tracking = true;
            r.id = r.id.replace("/seed=", ",tracking=true/seed=");
        }
        let labels: Vec<String> = cells(&th).iter().map(|c| c.policy.clone()).collect();
        assert_eq!(labels, ["threshold 2.5 m + tracking", "threshold 6 m + tracking"]);
        let svg = plots::collisions(&cells(&th));
        assert!(svg.contains("threshold 2.5 m + tracking") && svg.contains("threshold 6 m + tracking"), "two series");
    }

    #[test]
    fn a_cell_s_rate_is_over_its_conclusive_runs() {
        let mut rs = cell(0, 5.0, BrakePolicy::StoppingDistance, 2.5, &[End::Collided, End::NeverReached], 4);
        rs.extend(cell(4, 5.0, BrakePolicy::StoppingDistance, 2.5, &[End::Stopped], 2));
        let c = &cells(&rs)[0];
        assert_eq!((c.runs, c.inconclusive, c.collisions), (6, 2, 2));
        assert_eq!(c.interval, wilson(2, 4));
    }

    #[test]
    fn cells_count_what_the_records_hold() {
        use BrakePolicy::StoppingDistance as Sd;
        let mut rs = cell(0, 5.0, Sd, 2.5, &[End::Collided, End::Stopped, End::Nuisance, End::DroveOn], 8);
        rs[0].summary.mask = PrecisionRecall { tp: 10, fp: 5, fn_: 5 };
        let because = |cause| {
            Some(parallax_sim::cause::Diagnosis {
                cause,
                avoidable: true,
                time: 1.0,
                obstacle: None,
                detail: String::new(),
            })
        };
        rs[0].summary.cause = because(Cause::Policy);
        rs[4].summary.cause = because(Cause::Policy);
        rs[2].summary.cause = because(Cause::FalseMatch);
        let c = cells(&rs);
        assert_eq!(c[0].causes, BTreeMap::from([(Cause::Policy, 2), (Cause::FalseMatch, 1)]));
        assert!(markdown_of("t", 0.05, &rs, "").contains("| policy ×2, false-match ×1 |"), "the cell's causes column");
        assert_eq!(c.len(), 1);
        assert_eq!((c[0].runs, c[0].collisions, c[0].nuisance), (8, 2, 2));
        assert_eq!(c[0].interval, wilson(2, 8));
        assert_eq!(c[0].mean_impact_speed, Some(3.0));
        assert_eq!(c[0].mask.tp, 90 * 7 + 10, "masks are summed over the runs");
    }

    #[test]
    fn wilson_interval_matches_the_formula() {
        let (lo, hi) = wilson(0, 10);
        assert!(lo == 0.0 && (hi - 0.2775).abs() < 1e-3, "{hi}");
        let (lo, hi) = wilson(5, 10);
        assert!((lo - 0.2366).abs() < 1e-3 && (hi - 0.7634).abs() < 1e-3, "{lo} {hi}");
        assert_eq!(wilson(0, 0), (0.0, 1.0));
        // A bound, never past 0 or 1, around the observed rate.
        for n in 1..=400 {
            for k in [0, 1, n / 2, n - 1, n] {
                let (lo, hi) = wilson(k, n);
                let p = k as f64 / n as f64;
                assert!((0.0..=p).contains(&lo) && (p..=1.0).contains(&hi), "{k}/{n}: {lo} {hi}");
            }
        }
    }
    /// A run of one cell (`fam`, 10 m/s, stopping-distance) from a code: 0 collided, 1
    /// stopped, 2 nuisance, 3 never reached (inconclusive), 4 drove on.
    fn coded(index: u64, code: u8) -> RunRecord {
        let end = [End::Collided, End::Stopped, End::Nuisance, End::NeverReached, End::DroveOn][code as usize % 5];
        record(index, 10.0, BrakePolicy::StoppingDistance, 2.5, index, end)
    }

    fn the_verdict(codes: &[u8], target: f64) -> PolicyVerdict {
        let records: Vec<RunRecord> = codes.iter().enumerate().map(|(i, &c)| coded(i as u64, c)).collect();
        verdicts(&records, target)[0].policies[0].clone()
    }

    #[test]
    fn one_nuisance_stop_is_enough_and_a_bound_at_the_target_is_not_below_it() {
        // 80 clean runs and a single nuisance stop: not safe to deploy.
        let mut codes = vec![1u8; 80];
        codes[40] = 2;
        assert_eq!(the_verdict(&codes, 0.05).finding, Finding::NuisanceStops);
        // Five clean runs against a target equal to their upper bound: not below it.
        let bound = wilson(0, 5).1;
        assert_eq!(the_verdict(&[1; 5], bound).finding, Finding::TooFewRuns { more: runs_needed(bound) - 5 });
        assert_eq!(the_verdict(&[1; 5], bound + 1e-9).finding, Finding::Safe);
    }

    proptest::proptest! {
        #[test]
        fn the_interval_is_over_the_conclusive_runs_only(codes in proptest::collection::vec(0u8..5, 1..60)) {
            let v = the_verdict(&codes, 0.05);
            let inconclusive = codes.iter().filter(|&&c| c == 3).count() as u64;
            let collisions = codes.iter().filter(|&&c| c == 0).count() as u64;
            proptest::prop_assert_eq!(v.inconclusive, inconclusive);
            proptest::prop_assert_eq!(v.conclusive(), codes.len() as u64 - inconclusive);
            proptest::prop_assert_eq!(v.interval, wilson(collisions, codes.len() as u64 - inconclusive));
        }

        #[test]
        fn one_more_clean_conclusive_run_never_raises_the_upper_bound(k in 0u64..50, n in 0u64..200) {
            let n = n.max(k);
            proptest::prop_assert!(wilson(k, n + 1).1 <= wilson(k, n).1 + 1e-12);
        }

        #[test]
        fn an_inconclusive_run_never_moves_a_verdict_toward_safe(
            codes in proptest::collection::vec(0u8..5, 0..90),
            at in 0usize..90,
            target in 0.01f64..0.5,
        ) {
            let mut more = codes.clone();
            more.insert(at.min(codes.len()), 3);
            let after = the_verdict(&more, target);
            if codes.is_empty() {
                proptest::prop_assert_eq!(after.finding, Finding::Inconclusive);
            } else {
                let before = the_verdict(&codes, target);
                proptest::prop_assert_eq!(after.finding, before.finding);
                proptest::prop_assert_eq!(after.interval, before.interval);
            }
        }

        #[test]
        fn safe_only_with_no_collision_no_nuisance_and_enough_clean_conclusive_runs(
            codes in proptest::collection::vec(0u8..5, 1..120),
            target in 0.02f64..0.5,
        ) {
            let v = the_verdict(&codes, target);
            let clean = codes.iter().filter(|&&c| c == 1 || c == 4).count() as u64;
            let safe = !codes.contains(&0) && !codes.contains(&2) && clean >= runs_needed(target);
            proptest::prop_assert_eq!(v.finding == Finding::Safe, safe, "{:?}", v);
        }
    }
}
