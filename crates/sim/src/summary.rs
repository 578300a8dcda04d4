//! What a run leaves: its [`RunSummary`] (outcome, clearances, brake events, depth
//! readings, masks, timings, the cause of a failure) and the types it is made of, written and
//! read as JSON and as the recording's metadata.

use crate::SimError;
use crate::cause::Diagnosis;
use parallax_detect::{ObjectPrecision, ObjectRecall, PrecisionRecall};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One obstacle on one frame: the mean true depth of its pixels and the object depth the
/// detector gave its segment (None: segmented, but no depth).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DepthReading {
    pub true_m: f32,
    pub depth_m: Option<f32>,
}

/// A clearance is infinite in a scene without obstacles; JSON has no infinity, so it is
/// written `null` and read back as infinite (a plain f32 would write `null` and fail to read).
mod clearance {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f32, s: S) -> Result<S::Ok, S::Error> {
        match v.is_finite() {
            true => s.serialize_f32(*v),
            false => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f32, D::Error> {
        Ok(Option::<f32>::deserialize(d)?.unwrap_or(f32::INFINITY))
    }
}

/// How the run ended.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Outcome {
    /// The robot hit an obstacle.
    Collided { time: f64, impact_speed: f32, obstacle: usize },
    /// The robot braked to a standstill.
    Stopped {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
    /// `duration_s` elapsed first.
    TimedOut {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
    /// Stopped from outside ([`RunOptions::stop`]) before any of the above.
    Interrupted {
        time: f64,
        #[serde(with = "clearance")]
        clearance: f32,
    },
}

/// Median wall-clock seconds per frame of each stage.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StageTimes {
    pub render_s: f64,
    pub segment_s: f64,
    pub stereo_s: f64,
    /// Segmentation + stereo stage: the detector's time per frame.
    pub detector_s: f64,
    /// What recording a frame cost the loop itself: the whole write when recording inline,
    /// the hand-over to the recording thread when pipelined (0 without a recording).
    #[serde(default)]
    pub record_s: f64,
}

/// The pixel-level baseline's scores over a run (every n-th frame).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BaselineScore {
    pub frames: u64,
    /// Its masks, and the object-level detector's on the same frames, against the truth.
    pub mask: PrecisionRecall,
    pub detector_mask: PrecisionRecall,
    /// The same two masks scored without the drivable ground's pixels (the baseline, which
    /// knows no classes, flags near ground as obstacle).
    #[serde(default)]
    pub mask_no_ground: PrecisionRecall,
    #[serde(default)]
    pub detector_mask_no_ground: PrecisionRecall,
    pub objects: ObjectRecall,
    pub detector_objects: ObjectRecall,
    /// The detector's object-level precision on the same frames (the baseline has no objects).
    #[serde(default)]
    pub detector_object_precision: ObjectPrecision,
    /// Median seconds per frame of dense matching + mask, and of the detector.
    pub time_s: f64,
    pub detector_time_s: f64,
}

/// The controller's decision changed: the brakes go on, or off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BrakeEvent {
    /// Capture time of the frame whose decision changed (s).
    pub decided_s: f64,
    /// When the change reaches the brakes, after the response latency (s); later than the
    /// run's end when it never did.
    pub effective_s: f64,
    /// On (true) or released (false).
    pub brake: bool,
    /// The robot's speed on that frame (m/s).
    pub speed: f32,
    /// Braking for: the obstacle its segment covers (scene index, ground truth), if one does.
    pub obstacle: Option<usize>,
    /// Braking for: the depth the detector gave that segment (m).
    pub depth_m: Option<f32>,
    /// Braking for: the stopping-distance policy's reach for it, its closing speed and the
    /// latch included (m; None under the threshold policy).
    pub reach_m: Option<f32>,
    /// Braking for: the closing speed the controller took for it (m/s).
    pub closing_speed: Option<f32>,
}

/// The result of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub scene: String,
    pub segmenter: String,
    pub adapter: String,
    pub outcome: Outcome,
    pub frames: u64,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Simulated seconds per wall-clock second.
    pub realtime_factor: f64,
    /// Smallest ground-truth clearance over every physics step (m).
    #[serde(with = "clearance")]
    pub min_clearance_m: f32,
    /// Time the brakes first engaged (s).
    pub brake_onset_s: Option<f64>,
    /// Robot speed at brake onset (m/s).
    pub brake_onset_speed: Option<f32>,
    /// Time the controller first decided to brake (capture time of that frame, s).
    pub first_detection_s: Option<f64>,
    /// Largest deceleration of the robot over the run, impact excluded (m/s²).
    pub max_deceleration: f32,
    /// Frames the sensor dropped (`sensor.frame_drop_rate`): never seen by the detector.
    pub dropped_frames: u64,
    /// Every change of the controller's decision, in order: each brake and each release.
    #[serde(default)]
    pub brake_events: Vec<BrakeEvent>,
    /// The obstacle masks of every processed frame against the true obstacle masks.
    pub mask: PrecisionRecall,
    /// Object-level recall of those masks (true obstacle objects touched by the mask).
    pub objects: ObjectRecall,
    /// Distance driven from brake onset to standstill (m), when the robot stopped.
    pub stopping_distance_m: Option<f32>,
    /// Ground-truth clearance / speed at brake onset (s).
    pub ttc_at_brake_s: Option<f32>,
    /// The brakes engaged while no obstacle lay in the robot's path (ground truth).
    pub nuisance_brake: bool,
    /// Why the run collided or stopped for nothing (None when it did neither), from ground
    /// truth, with the decisive frame's time: [`cause`].
    pub cause: Option<Diagnosis>,
    /// When the run ended an obstacle still lay ahead in the robot's path (ground truth): a
    /// run that timed out so never reached it, and says nothing about avoiding it.
    pub obstacle_ahead_at_end: bool,
    /// The pixel-level baseline on the same frames, when asked for.
    pub baseline: Option<BaselineScore>,
    /// Depth fidelity: every visible, segmented obstacle in the path or entering it (the ones
    /// a decision rests on) on every processed frame, its true depth against the detector's
    /// object depth.
    #[serde(default)]
    pub depth_readings: Vec<DepthReading>,
    pub median: StageTimes,
    /// Wall-clock seconds spent building the renderer and the segmenter before the loop (0
    /// when they were reused from an earlier run); `wall_time_s` is the loop alone.
    #[serde(default)]
    pub startup_s: f64,
    pub recording: Option<PathBuf>,
    /// Size of the finished recording (bytes).
    #[serde(default)]
    pub recording_bytes: Option<u64>,
    /// The controller that ran: `threshold`, `stopping-distance` or `external:NAME` (the
    /// detector is `segmenter`: a segmenter's name, or `external:NAME`).
    #[serde(default)]
    pub controller: String,
    /// Why the run ended before its outcome: an external process failed (one line naming
    /// the frame; the outcome is `interrupted` there). None: it did not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The run's signals on every processed frame (`parallax_scene::stl::SIGNALS`), kept when
    /// its scene states requirements over them (`[expect] require`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<parallax_scene::stl::Trace>,
}

impl RunSummary {
    /// The run's result as an error when an external process ended it (see `error`).
    pub fn failed(self) -> Result<RunSummary, SimError> {
        match self.error {
            Some(why) => Err(SimError::External(why)),
            None => Ok(self),
        }
    }
}

/// The summary as MCAP metadata (string → string; nested values as JSON).
pub(crate) fn summary_metadata(s: &RunSummary) -> BTreeMap<String, String> {
    let v = serde_json::to_value(s).expect("summaries serialise");
    v.as_object()
        .expect("summary is an object")
        .iter()
        .filter(|(k, _)| k.as_str() != "recording")
        .map(|(k, v)| (k.clone(), v.as_str().map_or_else(|| v.to_string(), str::to_owned)))
        .collect()
}
