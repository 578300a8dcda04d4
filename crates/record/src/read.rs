//! Reading a run's recording back: the scene it ran, its stereo frames with ground truth and
//! the detector's obstacle masks (for `parallax replay`), and a digest of its content (for
//! determinism checks).

use crate::{RecordError, topics};
use foxglove::Decode;
use foxglove::messages::{CameraCalibration, RawImage};
use parallax_scene::Scene;
use parallax_types::{CameraImage, Intrinsics, StereoFrame};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A recording loaded into memory (the file is compressed; frames are decoded one at a time).
pub struct Recording {
    path: PathBuf,
    bytes: Vec<u8>,
    /// The resolved scene the run used.
    pub scene: Scene,
    /// The file has no summary section: the run was killed before it finished (a
    /// `.partial.mcap`). Its messages are read in order up to the torn end.
    pub unfinished: bool,
}

/// One recorded camera frame: what the detector saw, and what it said.
pub struct RecordedFrame {
    /// Both images (grey levels derived from the recorded RGB), left-camera ground truth
    /// (depth, instance, class; the right camera's is not recorded) and the calibration.
    pub frame: StereoFrame,
    /// The obstacle mask the detector published for this frame.
    pub mask: Vec<u8>,
    /// The robot's odometry speed when it was taken (m/s): what a tracker is fed.
    pub speed: f32,
}

/// Reading options for a file without its end: the torn tail is expected.
fn tolerant() -> enumset::EnumSet<mcap::read::Options> {
    mcap::read::Options::IgnoreEndMagic.into()
}

/// Topics that make up one frame for replay.
const REPLAY_TOPICS: [&str; 8] = [
    topics::ROBOT,
    topics::LEFT_IMAGE,
    topics::RIGHT_IMAGE,
    topics::RIGHT_CALIBRATION,
    topics::LEFT_DEPTH,
    topics::LEFT_INSTANCE,
    topics::LEFT_CLASS,
    topics::OBSTACLE_MASK,
];

impl Recording {
    /// Reads a finished recording through its summary, or an unfinished one (no summary:
    /// the process was killed) sequentially from its start.
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        let err = |what: String| RecordError::Read { path: path.to_owned(), message: what };
        let bytes = std::fs::read(path).map_err(|e| err(format!("cannot read recording: {e}")))?;
        let (meta, unfinished) = match mcap::Summary::read(&bytes) {
            Ok(Some(summary)) => {
                let index = summary
                    .metadata_indexes
                    .iter()
                    .find(|m| m.name == "scene")
                    .ok_or_else(|| err("has no `scene` metadata: not a Parallax recording".into()))?;
                (mcap::read::metadata(&bytes, index).map_err(|e| err(format!("bad scene metadata: {e}")))?, false)
            }
            Err(e) if !bytes.starts_with(mcap::MAGIC) => return Err(err(format!("not a readable MCAP file ({e})"))),
            Ok(None) | Err(_) => {
                // No summary: read records in order until the scene metadata (written first).
                let records = mcap::read::ChunkFlattener::new_with_options(&bytes, tolerant())
                    .map_err(|e| err(format!("not a readable MCAP file ({e})")))?;
                let meta = records
                    .map_while(Result::ok)
                    .find_map(|r| match r {
                        mcap::records::Record::Metadata(m) if m.name == "scene" => Some(m),
                        _ => None,
                    })
                    .ok_or_else(|| err("unfinished and without `scene` metadata: not a Parallax recording".into()))?;
                (meta, true)
            }
        };
        let json = meta.metadata.get("scene_json").ok_or_else(|| err("scene metadata lacks scene_json".into()))?;
        let scene: Scene =
            serde_json::from_str(json).map_err(|e| err(format!("recorded scene does not parse: {e}")))?;
        Ok(Recording { path: path.to_owned(), bytes, scene, unfinished })
    }

    /// Every message in file order; an unfinished file's torn end ends it quietly.
    fn messages(&self) -> Result<impl Iterator<Item = Result<mcap::Message<'_>, RecordError>>, RecordError> {
        let err = |what: String| RecordError::Read { path: self.path.clone(), message: what };
        let opts = if self.unfinished { tolerant() } else { Default::default() };
        let stream = mcap::MessageStream::new_with_options(&self.bytes, opts).map_err(|e| err(e.to_string()))?;
        let unfinished = self.unfinished;
        Ok(stream.map_while(move |m| match m {
            Ok(m) => Some(Ok(m)),
            Err(_) if unfinished => None,
            Err(e) => Some(Err(err(e.to_string()))),
        }))
    }

    /// Calls `each` with every complete recorded frame, in time order.
    pub fn for_each_frame(&self, mut each: impl FnMut(RecordedFrame)) -> Result<(), RecordError> {
        let err = |what: String| RecordError::Read { path: self.path.clone(), message: what };
        let mut pending: BTreeMap<u64, BTreeMap<String, Vec<u8>>> = BTreeMap::new();
        for m in self.messages()? {
            let m = m?;
            if !REPLAY_TOPICS.contains(&m.channel.topic.as_str()) {
                continue;
            }
            let parts = pending.entry(m.log_time).or_default();
            parts.insert(m.channel.topic.clone(), m.data.into_owned());
            if parts.len() == REPLAY_TOPICS.len() {
                let parts = pending.remove(&m.log_time).expect("just inserted");
                each(self.decode(m.log_time, parts).map_err(err)?);
            }
        }
        Ok(())
    }

    fn decode(&self, log_time: u64, parts: BTreeMap<String, Vec<u8>>) -> Result<RecordedFrame, String> {
        let image = |topic: &str| -> Result<RawImage, String> {
            RawImage::decode(&parts[topic][..]).map_err(|e| format!("{topic}: {e}"))
        };
        let calib = CameraCalibration::decode(&parts[topics::RIGHT_CALIBRATION][..])
            .map_err(|e| format!("{}: {e}", topics::RIGHT_CALIBRATION))?;
        let (w, h) = (calib.width, calib.height);
        let intrinsics = Intrinsics {
            width: w,
            height: h,
            fx: calib.p[0] as f32,
            fy: calib.p[5] as f32,
            cx: calib.p[2] as f32,
            cy: calib.p[6] as f32,
            doffs: 0.0,
        };
        let camera = |rgb: Vec<u8>| CameraImage {
            grey: rgb.chunks_exact(3).map(parallax_types::luma).collect(),
            rgb,
            ..Default::default()
        };
        let mut left = camera(image(topics::LEFT_IMAGE)?.data.to_vec());
        let right = camera(image(topics::RIGHT_IMAGE)?.data.to_vec());
        let depth = image(topics::LEFT_DEPTH)?.data;
        left.depth = depth.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        let inst = image(topics::LEFT_INSTANCE)?.data;
        left.instance = inst.chunks_exact(2).map(|b| u16::from_le_bytes([b[0], b[1]])).collect();
        left.class = image(topics::LEFT_CLASS)?.data.to_vec();
        let n = (w * h) as usize;
        if [left.rgb.len(), right.rgb.len()] != [3 * n; 2] || left.depth.len() != n || left.class.len() != n {
            return Err(format!("frame at {log_time} ns: image sizes do not match the {w}×{h} calibration"));
        }
        let robot: crate::messages::Robot = serde_json::from_slice(&parts[topics::ROBOT])
            .map_err(|e| format!("{} at {log_time} ns: {e}", topics::ROBOT))?;
        let frame = StereoFrame {
            // The simulation clock's own value (the log time is it rounded to nanoseconds).
            time: robot.time,
            intrinsics,
            baseline: (-calib.p[3] / calib.p[0]) as f32,
            left_pose: glam::Affine3A::IDENTITY,
            lens: Default::default(),
            left,
            right,
        };
        Ok(RecordedFrame { frame, mask: image(topics::OBSTACLE_MASK)?.data.to_vec(), speed: robot.speed })
    }

    /// SHA-256 over every message's topic, log time and data, in file order — except the
    /// wall-clock fields (`segment_s`, `stereo_s` of the detector records), which measure the
    /// machine, not the run. Two runs of the same scene and seed must give the same digest.
    pub fn content_digest(&self) -> Result<String, RecordError> {
        let err = |what: String| RecordError::Read { path: self.path.clone(), message: what };
        let mut hash = Sha256::new();
        for m in self.messages()? {
            let m = m?;
            hash.update(m.channel.topic.as_bytes());
            hash.update(m.log_time.to_le_bytes());
            if m.channel.topic == topics::DETECTIONS {
                let mut v: serde_json::Value = serde_json::from_slice(&m.data).map_err(|e| err(e.to_string()))?;
                let obj = v.as_object_mut().ok_or_else(|| err("detector record is not an object".into()))?;
                obj.remove("segment_s");
                obj.remove("stereo_s");
                hash.update(serde_json::to_vec(&v).expect("JSON values serialise"));
            } else {
                hash.update(&m.data);
            }
        }
        Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }
}
