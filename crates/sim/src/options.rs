//! What a run is asked to do beyond its scene: the segmenter that feeds the detector (the
//! one place that decides it, [`RunOptions::segmenter_for`]) and the run's options.

use crate::SimError;
use parallax_detect::GtSegmenter;
use parallax_panoptic::LearnedSegmenter;
use parallax_render::Backend;
use parallax_scene::Scene;
use parallax_scene::class::Classes;
use parallax_types::Segmenter;
use std::path::PathBuf;

/// Which segmenter feeds the detector.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum SegmenterChoice {
    /// The oracle: segments from the renderer's ground-truth ids.
    #[default]
    Gt,
    /// A Panoptic-DeepLab ONNX model run by ONNX Runtime with `threads` intra-op threads,
    /// its semantic channels meaning the classes of `classes`.
    Learned { model: Model, threads: usize, classes: Classes },
}

/// The learned segmenter's model.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Model {
    /// Built into the binary (`PARALLAX_MODEL` replaces it).
    Shipped(parallax_panoptic::Shipped),
    File(PathBuf),
}

impl std::str::FromStr for SegmenterChoice {
    type Err = String;
    /// `gt`, `learned` (the shipped model, built in, 2 threads), `learned-float` /
    /// `learned-int8` (either shipped variant) or a path to an `.onnx` file.
    fn from_str(s: &str) -> Result<Self, String> {
        use parallax_panoptic::Shipped;
        let learned = |model| SegmenterChoice::Learned { model, threads: 2, classes: Classes::Parallax };
        Ok(match s {
            "gt" => SegmenterChoice::Gt,
            "learned" => learned(Model::Shipped(Shipped::default())),
            "learned-float" => learned(Model::Shipped(Shipped::Float)),
            "learned-int8" => learned(Model::Shipped(Shipped::Int8)),
            path if path.ends_with(".onnx") => learned(Model::File(path.into())),
            other => {
                return Err(format!(
                    "unknown segmenter `{other}`: use gt, learned, learned-float, learned-int8 or a path to a .onnx model"
                ));
            }
        })
    }
}

impl SegmenterChoice {
    /// The choice as `detector.segmenter` spells it (what [`SegmenterChoice::from_str`]
    /// reads back): `gt`, `learned-float`, `learned-int8` or the model's path.
    pub fn spec(&self) -> String {
        use parallax_panoptic::Shipped;
        match self {
            SegmenterChoice::Gt => "gt".into(),
            SegmenterChoice::Learned { model: Model::Shipped(Shipped::Float), .. } => "learned-float".into(),
            SegmenterChoice::Learned { model: Model::Shipped(Shipped::Int8), .. } => "learned-int8".into(),
            SegmenterChoice::Learned { model: Model::File(path), .. } => path.display().to_string(),
        }
    }

    /// The same choice with its model's semantic channels meaning `classes` (if learned).
    pub fn with_classes(self, classes: Classes) -> SegmenterChoice {
        match self {
            SegmenterChoice::Learned { model, threads, .. } => SegmenterChoice::Learned { model, threads, classes },
            gt => gt,
        }
    }

    /// The same choice with `threads` ONNX Runtime threads (if learned).
    pub fn with_threads(self, threads: usize) -> SegmenterChoice {
        match self {
            SegmenterChoice::Learned { model, classes, .. } => SegmenterChoice::Learned { model, threads, classes },
            gt => gt,
        }
    }

    /// Gt or learned, for expectations that differ between them.
    pub fn kind(&self) -> parallax_scene::SegmenterKind {
        match self {
            SegmenterChoice::Gt => parallax_scene::SegmenterKind::Gt,
            SegmenterChoice::Learned { .. } => parallax_scene::SegmenterKind::Learned,
        }
    }

    /// Builds the segmenter.
    pub fn build(&self) -> Result<Box<dyn Segmenter>, SimError> {
        Ok(match self {
            SegmenterChoice::Gt => Box::new(GtSegmenter),
            SegmenterChoice::Learned { model: Model::File(path), threads, classes } => {
                Box::new(LearnedSegmenter::from_file(path, *threads, *classes)?)
            }
            SegmenterChoice::Learned { model: Model::Shipped(which), threads, classes } => {
                Box::new(LearnedSegmenter::shipped(*which, *threads, *classes)?)
            }
        })
    }
}

/// How to run a scene.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Write the MCAP recording here.
    pub record: Option<PathBuf>,
    pub backend: Backend,
    /// Overrides the scene's `detector.segmenter`.
    pub segmenter: Option<SegmenterChoice>,
    /// Also run the pixel-level baseline (dense block matching) on every n-th processed
    /// frame, scored like the detector: the paper's Table 1 comparison on the same frames.
    pub baseline_every: Option<u32>,
    /// Set from outside (Ctrl-C, SIGTERM) to end the run at the next frame: the outcome is
    /// [`Outcome::Interrupted`] and the recording is finished properly up to there.
    pub stop: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Run every block on this thread, one after the other, even where the loop could detect
    /// a frame while it renders the next ([`can_pipeline`]): the reference the pipelined loop
    /// is tested against (same run, same recording content).
    pub sequential: bool,
    /// ONNX Runtime intra-op threads for a learned segmenter, whichever chose it (None: 2).
    pub threads: Option<usize>,
    /// Overrides the scene's `detector.classes`: what a learned model's channels mean.
    pub classes: Option<Classes>,
    /// An external detector in place of the scene's (`--detector-cmd`): program and arguments.
    pub detector_cmd: Option<Vec<String>>,
    /// An external controller in place of the scene's (`--controller-cmd`).
    pub controller_cmd: Option<Vec<String>>,
    /// Start the programs a scene's `[detector] command` / `[controller] command` names
    /// (`--allow-commands`); without it such a scene is refused. A command given here, on
    /// the command line, is the user's own and needs no allowing.
    pub allow_commands: bool,
}

/// The external processes a run wires in, where the system under test is not built in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Clients {
    pub detector: Option<parallax_external::ClientSpec>,
    pub controller: Option<parallax_external::ClientSpec>,
}

impl RunOptions {
    /// The external detector and controller a run of `scene` starts: the command line's, else
    /// the scene's when [`RunOptions::allow_commands`] allows it (else a bad-input error that
    /// says how to allow it). The one place that decides it.
    pub fn clients_for(&self, scene: &Scene) -> Result<Clients, SimError> {
        let measured = scene.controller.latency == parallax_scene::LatencyMode::Measured;
        let pick = |given: &Option<Vec<String>>, table: &str, command: &[String], timeout_s: f64| {
            let command = match given {
                Some(c) => c.clone(),
                None if command.is_empty() => return Ok(None),
                None if !self.allow_commands => {
                    return Err(SimError::Config(format!(
                        "scene `{}` asks to start `{}` ([{table}] command); a scene file is data and starts no \
                         program unless the command line says --allow-commands",
                        scene.name,
                        command.join(" ")
                    )));
                }
                None => command.to_vec(),
            };
            if command.is_empty() {
                return Err(SimError::Config(format!("the {table} command is empty")));
            }
            Ok(Some(parallax_external::ClientSpec { command, timeout_s, measured_latency: measured }))
        };
        Ok(Clients {
            detector: pick(&self.detector_cmd, "detector", &scene.detector.command, scene.detector.timeout_s)?,
            controller: pick(
                &self.controller_cmd,
                "controller",
                &scene.controller.command,
                scene.controller.timeout_s,
            )?,
        })
    }

    /// The segmenter a run of `scene` uses: the override, else the scene's
    /// `detector.segmenter`; with [`RunOptions::threads`], and the class table of
    /// [`RunOptions::classes`], else the scene's `detector.classes`. The one place that decides it.
    pub fn segmenter_for(&self, scene: &Scene) -> Result<SegmenterChoice, SimError> {
        let choice = match &self.segmenter {
            Some(s) => s.clone(),
            None => {
                scene.detector.segmenter.parse().map_err(|e| SimError::Config(format!("detector.segmenter: {e}")))?
            }
        };
        let choice = choice.with_classes(self.classes.unwrap_or(scene.detector.classes));
        Ok(match self.threads {
            Some(t) => choice.with_threads(t),
            None => choice,
        })
    }
}
