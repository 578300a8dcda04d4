//! Counterfactual diagnosis: which stage to fix. A failed run (a collision or a nuisance
//! stop) is run again with one stage at a time replaced by its ideal — ground-truth
//! segmentation, the true depth at the keypoints, a sensor without noise or errors, no
//! response latency, the stopping-distance policy — and then, if no single one removes the
//! failure, two at a time. The verdict names the smallest replacements that remove it
//! ("fixed by: ground-truth segmentation"; "by none alone; by segmentation + depth").
//!
//! The same run, frame for frame, but for the replacement: the loop is deterministic, so a
//! difference in the outcome is the replaced stage's doing. Calls the simulator; decides
//! nothing about the stages themselves.

use crate::{EvalError, StagePool};
use parallax_scene::{BrakePolicy, Scene, Sensor};
use parallax_sim::{Outcome, RunOptions, RunSummary, SegmenterChoice};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A stage replaced by its ideal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Ideal {
    /// Ground-truth segmentation in place of the learned segmenter (or an external detector).
    Segmentation,
    /// Every keypoint's true depth in place of block matching's (`oracle_depth`).
    Depth,
    /// A sensor without noise, exposure, calibration errors, misalignment or dropped frames.
    Sensor,
    /// A decision reaches the brakes the moment its frame is captured.
    Latency,
    /// The stopping-distance policy in place of the configured one.
    Policy,
}

impl Ideal {
    pub const ALL: [Ideal; 5] = [Ideal::Segmentation, Ideal::Depth, Ideal::Sensor, Ideal::Latency, Ideal::Policy];

    /// What it replaces with what, in words.
    pub fn words(self) -> &'static str {
        match self {
            Ideal::Segmentation => "ground-truth segmentation",
            Ideal::Depth => "ground-truth depth at the keypoints",
            Ideal::Sensor => "an ideal sensor",
            Ideal::Latency => "zero response latency",
            Ideal::Policy => "the stopping-distance policy",
        }
    }

    /// Whether `scene` run with `opts` has this stage at its ideal already (nothing to replace).
    fn already(self, scene: &Scene, opts: &RunOptions) -> Result<bool, EvalError> {
        Ok(match self {
            Ideal::Segmentation => {
                let external = opts.clients_for(scene).map_err(EvalError::sim(&scene.name))?.detector.is_some();
                !external && opts.segmenter_for(scene).map_err(EvalError::sim(&scene.name))? == SegmenterChoice::Gt
            }
            Ideal::Depth => scene.detector.oracle_depth,
            Ideal::Sensor => scene.sensor == Sensor::default(),
            Ideal::Latency => scene.controller.latency_s == 0.0,
            Ideal::Policy => scene.controller.policy == BrakePolicy::StoppingDistance,
        })
    }

    /// `scene` and `opts` with this stage at its ideal.
    fn apply(self, scene: &mut Scene, opts: &mut RunOptions) {
        match self {
            Ideal::Segmentation => {
                opts.segmenter = Some(SegmenterChoice::Gt);
                opts.detector_cmd = None;
                scene.detector.command.clear();
            }
            Ideal::Depth => scene.detector.oracle_depth = true,
            Ideal::Sensor => scene.sensor = Sensor::default(),
            Ideal::Latency => {
                scene.controller.latency_s = 0.0;
                scene.controller.latency = parallax_scene::LatencyMode::Fixed;
            }
            Ideal::Policy => {
                scene.controller.policy = BrakePolicy::StoppingDistance;
                opts.controller_cmd = None;
                scene.controller.command.clear();
            }
        }
    }
}

/// How one run ended, as far as the diagnosis cares.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ending {
    /// Collided or stopped for nothing: the failure to explain.
    pub failed: bool,
    /// `collided at 9.87 m/s`, `nuisance stop`, `stopped 1.74 m short`, …
    pub words: String,
}

impl Ending {
    pub(crate) fn of(s: &RunSummary) -> Ending {
        let words = match s.outcome {
            Outcome::Collided { impact_speed, .. } => format!("collided at {impact_speed:.2} m/s"),
            _ if s.nuisance_brake => "stopped for nothing in the path (nuisance stop)".into(),
            Outcome::Stopped { clearance, .. } => format!("stopped {clearance:.2} m short"),
            Outcome::TimedOut { .. } => "ran to its end without a collision".into(),
            Outcome::Interrupted { .. } => "interrupted".into(),
        };
        // Failed as the causes count it: collided, or stopped for nothing.
        Ending { failed: s.cause.is_some(), words }
    }
}

/// One re-run with some stages at their ideal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trial {
    pub ideals: Vec<Ideal>,
    pub ending: Ending,
}

/// The diagnosis of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Explanation {
    pub scene: String,
    pub seed: u64,
    /// The run as it is.
    pub ending: Ending,
    /// Its cause from ground truth (`docs/causes.md`), when it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cause: Option<parallax_sim::cause::Cause>,
    /// Stages already at their ideal in this run (nothing to replace).
    pub already_ideal: Vec<Ideal>,
    /// Every re-run, singles first.
    pub trials: Vec<Trial>,
    /// The smallest sets of replacements that remove the failure (singles, else pairs);
    /// empty: none of them does.
    pub fixed_by: Vec<Vec<Ideal>>,
}

impl Explanation {
    /// The verdict in one line: `fixed by: ground-truth segmentation`, `fixed by none alone;
    /// by ground-truth segmentation + ground-truth depth at the keypoints`, `fixed by none of
    /// the replacements, alone or in pairs`, or `nothing to explain`.
    pub fn verdict(&self) -> String {
        if !self.ending.failed {
            return format!("nothing to explain: it {}", self.ending.words);
        }
        let names = |set: &[Ideal]| set.iter().map(|i| i.words()).collect::<Vec<_>>().join(" + ");
        let sets: Vec<String> = self.fixed_by.iter().map(|s| names(s)).collect();
        match self.fixed_by.first().map(Vec::len) {
            None => "fixed by none of the replacements, alone or in pairs".into(),
            Some(1) => format!("fixed by: {}", sets.join("; or ")),
            Some(_) => format!("fixed by none alone; by {}", sets.join("; or by ")),
        }
    }
}

/// Diagnoses the run of `scene` with `opts` (its recording, if any, is not written again):
/// the run, then every replacement alone on `jobs` threads, then every pair of them if no
/// single one removed the failure.
pub fn explain(scene: &Scene, opts: &RunOptions, jobs: usize) -> Result<Explanation, EvalError> {
    let opts = RunOptions { record: None, ..opts.clone() };
    let stages = StagePool::default();
    let base = stages
        .run(scene, &opts)
        .and_then(RunSummary::failed)
        .map_err(EvalError::sim(format!("{}: the run to explain", scene.name)))?;
    explain_run(scene, &opts, &base, &stages, jobs)
}

/// [`explain`] of a run already made (`base`), on `stages`.
pub(crate) fn explain_run(
    scene: &Scene,
    opts: &RunOptions,
    base: &RunSummary,
    stages: &StagePool,
    jobs: usize,
) -> Result<Explanation, EvalError> {
    let opts = RunOptions { record: None, baseline_every: None, ..opts.clone() };
    let run = |ideals: &[Ideal]| -> Result<Trial, EvalError> {
        let (mut scene, mut opts) = (scene.clone(), opts.clone());
        for i in ideals {
            i.apply(&mut scene, &mut opts);
        }
        let context =
            format!("{} with {}", scene.name, ideals.iter().map(|i| i.words()).collect::<Vec<_>>().join(" + "));
        let summary = stages.run(&scene, &opts).and_then(RunSummary::failed).map_err(EvalError::sim(context))?;
        Ok(Trial { ideals: ideals.to_vec(), ending: Ending::of(&summary) })
    };
    let mut already = vec![];
    for i in Ideal::ALL {
        if i.already(scene, &opts)? {
            already.push(i);
        }
    }
    let mut out = Explanation {
        scene: scene.name.clone(),
        seed: scene.seed,
        cause: base.cause.as_ref().map(|d| d.cause),
        ending: Ending::of(base),
        already_ideal: already.clone(),
        trials: vec![],
        fixed_by: vec![],
    };
    if !out.ending.failed {
        return Ok(out);
    }
    let open: Vec<Ideal> = Ideal::ALL.into_iter().filter(|i| !already.contains(i)).collect();
    let singles: Vec<Vec<Ideal>> = open.iter().map(|&i| vec![i]).collect();
    let pairs: Vec<Vec<Ideal>> =
        open.iter().enumerate().flat_map(|(k, &a)| open[k + 1..].iter().map(move |&b| vec![a, b])).collect();
    for sets in [singles, pairs] {
        let trials: Vec<Trial> = match jobs {
            // Inside a sweep's worker: one after the other, on the worker's stages.
            1 => sets.iter().map(|s| run(s)).collect::<Result<_, _>>()?,
            _ => crate::on_joined_pool(jobs, || sets.par_iter().map(|s| run(s)).collect::<Result<Vec<Trial>, _>>())??,
        };
        out.fixed_by = trials.iter().filter(|t| !t.ending.failed).map(|t| t.ideals.clone()).collect();
        out.trials.extend(trials);
        if !out.fixed_by.is_empty() {
            break;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn explained(fixed_by: Vec<Vec<Ideal>>) -> Explanation {
        Explanation {
            scene: "s".into(),
            seed: 0,
            ending: Ending { failed: true, words: "collided at 9.87 m/s".into() },
            cause: None,
            already_ideal: vec![],
            trials: vec![],
            fixed_by,
        }
    }

    #[test]
    fn the_verdict_names_the_smallest_fixes() {
        use Ideal::*;
        assert_eq!(explained(vec![vec![Policy]]).verdict(), "fixed by: the stopping-distance policy");
        assert_eq!(
            explained(vec![vec![Segmentation], vec![Depth]]).verdict(),
            "fixed by: ground-truth segmentation; or ground-truth depth at the keypoints"
        );
        assert_eq!(
            explained(vec![vec![Segmentation, Depth]]).verdict(),
            "fixed by none alone; by ground-truth segmentation + ground-truth depth at the keypoints"
        );
        assert_eq!(explained(vec![]).verdict(), "fixed by none of the replacements, alone or in pairs");
        let mut fine = explained(vec![]);
        fine.ending = Ending { failed: false, words: "stopped 1.74 m short".into() };
        assert_eq!(fine.verdict(), "nothing to explain: it stopped 1.74 m short");
    }

    #[test]
    fn each_ideal_changes_only_its_stage() {
        let text = "[sensor]\nnoise_sd = 3.0\nframe_drop_rate = 0.1\n[detector]\nsegmenter = \"learned\"\n";
        let scene = Scene::from_str_named(text, std::path::Path::new("s.toml")).unwrap();
        let opts = RunOptions::default();
        for i in Ideal::ALL {
            assert!(!i.already(&scene, &opts).unwrap(), "{i:?}");
            let (mut s, mut o) = (scene.clone(), opts.clone());
            i.apply(&mut s, &mut o);
            assert!(i.already(&s, &o).unwrap(), "{i:?} applied is ideal");
            for other in Ideal::ALL.into_iter().filter(|&j| j != i) {
                assert!(!other.already(&s, &o).unwrap(), "{i:?} left {other:?} alone");
            }
        }
    }
}
