//! # parallax-record — the run's MCAP recording
//!
//! Owns the MCAP file of one run: one writer per run (no global logging context, so runs
//! may go in parallel), chunked and zstd-compressed, every message stamped with simulation
//! time on one clock (never wall-clock). Images, calibration, transforms and the 3-D scene
//! use Foxglove's well-known protobuf schemas, so Foxglove, Lichtblick and Rerun open the
//! file; detector, robot, controller and collision records are JSON. See [`topics`].
//!
//! The file is written as `NAME.partial.mcap` ([`partial_path`]: tools that go by the
//! extension open it), flushed every [`FLUSH_EVERY`] frames so a killed run leaves a readable
//! prefix ([`read::Recording::open`] recovers it), and renamed to `NAME.mcap` only by
//! [`Recorder::finish`] — also after an interruption (Ctrl-C), with the run summary saying so.
//!
//! Must not: change or decide anything in the loop; it only writes what it is handed.

pub mod read;

use foxglove::Encode;
use foxglove::messages as fg;
use glam::{Affine3A, Quat, Vec3};
use parallax_types::Decision;
use parallax_types::Detections;
use parallax_types::{Rig, StereoFrame};
use parallax_scene::{Scene, Shape};
use parallax_types::{Clearance, Collision, ObstaclePose, RobotState};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

/// Topic names, in one place for writers, readers and tests.
pub mod topics {
    pub const LEFT_IMAGE: &str = "/camera/left/image_rect";
    pub const RIGHT_IMAGE: &str = "/camera/right/image_rect";
    pub const LEFT_CALIBRATION: &str = "/camera/left/calibration";
    pub const RIGHT_CALIBRATION: &str = "/camera/right/calibration";
    pub const LEFT_DEPTH: &str = "/camera/left/depth_gt";
    pub const LEFT_INSTANCE: &str = "/camera/left/instance_gt";
    pub const LEFT_CLASS: &str = "/camera/left/class_gt";
    pub const OBSTACLE_MASK: &str = "/detector/obstacle_mask";
    pub const DETECTIONS: &str = "/detector/objects";
    pub const TF: &str = "/tf";
    pub const SCENE: &str = "/scene/obstacles";
    pub const ROBOT: &str = "/robot/state";
    pub const DECISION: &str = "/controller/decision";
    pub const COLLISION: &str = "/events/collision";
    /// Why the run failed, stamped with the decisive frame's time.
    pub const CAUSE: &str = "/events/cause";
    /// Every topic that a frame writes once (collisions are written per event).
    pub const PER_FRAME: [&str; 13] = [
        LEFT_IMAGE,
        RIGHT_IMAGE,
        LEFT_CALIBRATION,
        RIGHT_CALIBRATION,
        LEFT_DEPTH,
        LEFT_INSTANCE,
        LEFT_CLASS,
        OBSTACLE_MASK,
        DETECTIONS,
        TF,
        SCENE,
        ROBOT,
        DECISION,
    ];
}

/// Frames between flushes of the MCAP chunk (at 20 Hz: every half second).
pub const FLUSH_EVERY: u64 = 10;

/// Frame ids of the transform tree `world → base_link → camera_{left,right}`.
pub const WORLD: &str = "world";
pub const ROBOT_FRAME: &str = "base_link";
pub const LEFT_FRAME: &str = "camera_left";
pub const RIGHT_FRAME: &str = "camera_right";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot create recording {path}: {source}")]
    Create { path: PathBuf, source: std::io::Error },
    #[error("writing recording {path}: {source}")]
    Write { path: PathBuf, source: mcap::McapError },
    #[error("finishing recording {path}: {source}")]
    Rename { path: PathBuf, source: std::io::Error },
    #[error("{}: {message}", path.display())]
    Read { path: PathBuf, message: String },
}

/// What the detector stage reports about its own run on a frame.
#[derive(Debug, Clone, serde::Serialize)]
pub struct DetectorReport<'a> {
    pub segmenter: &'a str,
    /// Wall-clock seconds spent segmenting / in the stereo stage (a measurement, not a stamp).
    pub segment_s: f64,
    pub stereo_s: f64,
}

/// Everything recorded for one camera frame.
pub struct FrameRecord<'a> {
    pub frame: &'a StereoFrame,
    pub robot: &'a RobotState,
    pub clearance: Clearance,
    pub obstacles: &'a [ObstaclePose],
    pub detections: &'a Detections,
    pub report: DetectorReport<'a>,
    pub decision: &'a Decision,
}

struct Channels {
    by_topic: BTreeMap<&'static str, u16>,
}

/// The MCAP writer of one run.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: Channels,
    sequence: u32,
    frames: u64,
    partial: PathBuf,
    path: PathBuf,
    rig: Rig,
    scene: Scene,
    buf: Vec<u8>,
}

/// Where the recording of `path` is written until it is finished: `NAME.partial.mcap` for
/// `NAME.mcap` (else `PATH.partial.mcap`).
pub fn partial_path(path: &Path) -> PathBuf {
    match path.extension().filter(|e| *e == "mcap") {
        Some(_) => path.with_extension("partial.mcap"),
        None => PathBuf::from(format!("{}.partial.mcap", path.display())),
    }
}

fn stamp(t: f64) -> fg::Timestamp {
    let ns = (t * 1e9).round() as u64;
    fg::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

fn vector3(v: Vec3) -> fg::Vector3 {
    fg::Vector3 { x: v.x as f64, y: v.y as f64, z: v.z as f64 }
}

fn quaternion(q: Quat) -> fg::Quaternion {
    fg::Quaternion { x: q.x as f64, y: q.y as f64, z: q.z as f64, w: q.w as f64 }
}

fn pose(p: Vec3, q: Quat) -> fg::Pose {
    fg::Pose { position: Some(vector3(p)), orientation: Some(quaternion(q)) }
}

fn transform(t: f64, parent: &str, child: &str, a: Affine3A) -> fg::FrameTransform {
    let (_, r, p) = a.to_scale_rotation_translation();
    fg::FrameTransform {
        timestamp: Some(stamp(t)),
        parent_frame_id: parent.into(),
        child_frame_id: child.into(),
        translation: Some(vector3(p)),
        rotation: Some(quaternion(r)),
    }
}

impl Recorder {
    /// Creates `path` (as [`partial_path`] until [`Recorder::finish`]) and writes the scene
    /// as metadata.
    pub fn create(path: &Path, scene: &Scene, rig: &Rig) -> Result<Recorder, RecordError> {
        let partial = partial_path(path);
        let create_err = |source| RecordError::Create { path: partial.clone(), source };
        if let Some(dir) = partial.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(create_err)?;
        }
        let file = File::create(&partial).map_err(create_err)?;
        let werr = |source| RecordError::Write { path: partial.clone(), source };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .chunk_size(Some(4 << 20))
            .profile("")
            .create(BufWriter::new(file))
            .map_err(werr)?;
        let mut by_topic = BTreeMap::new();
        {
            let mut add = |topic: &'static str,
                           schema: Option<foxglove::Schema>,
                           encoding: &str|
             -> Result<(), mcap::McapError> {
                let schema_id = match schema {
                    Some(s) => writer.add_schema(&s.name, &s.encoding, &s.data)?,
                    None => writer.add_schema(
                        &format!("parallax{}", topic.replace('/', ".")),
                        "jsonschema",
                        br#"{"type":"object"}"#,
                    )?,
                };
                by_topic.insert(topic, writer.add_channel(schema_id, topic, encoding, &BTreeMap::new())?);
                Ok(())
            };
            let image = fg::RawImage::get_schema;
            for t in [
                topics::LEFT_IMAGE,
                topics::RIGHT_IMAGE,
                topics::LEFT_DEPTH,
                topics::LEFT_INSTANCE,
                topics::LEFT_CLASS,
                topics::OBSTACLE_MASK,
            ] {
                add(t, image(), "protobuf").map_err(werr)?;
            }
            add(topics::LEFT_CALIBRATION, fg::CameraCalibration::get_schema(), "protobuf").map_err(werr)?;
            add(topics::RIGHT_CALIBRATION, fg::CameraCalibration::get_schema(), "protobuf").map_err(werr)?;
            add(topics::TF, fg::FrameTransforms::get_schema(), "protobuf").map_err(werr)?;
            add(topics::SCENE, fg::SceneUpdate::get_schema(), "protobuf").map_err(werr)?;
            for t in [topics::DETECTIONS, topics::ROBOT, topics::DECISION, topics::COLLISION, topics::CAUSE] {
                add(t, None, "json").map_err(werr)?;
            }
        }
        // The resolved scene (every default filled in): what the run actually used.
        let scene_json = serde_json::to_string_pretty(scene).expect("scenes serialise");
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "scene".into(),
                metadata: BTreeMap::from([("name".into(), scene.name.clone()), ("scene_json".into(), scene_json)]),
            })
            .map_err(werr)?;
        Ok(Recorder {
            writer,
            channels: Channels { by_topic },
            sequence: 0,
            frames: 0,
            partial,
            path: path.to_owned(),
            rig: *rig,
            scene: scene.clone(),
            buf: Vec::new(),
        })
    }

    fn err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Write { path: self.partial.clone(), source }
    }

    fn put(&mut self, topic: &str, t: f64, data: &[u8]) -> Result<(), RecordError> {
        let ns = (t * 1e9).round() as u64;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels.by_topic[topic],
            sequence: self.sequence,
            log_time: ns,
            publish_time: ns,
        };
        self.sequence += 1;
        self.writer.write_to_known_channel(&header, data).map_err(|e| self.err(e))
    }

    fn put_proto(&mut self, topic: &str, t: f64, msg: &impl Encode) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        msg.encode(&mut buf).expect("Vec<u8> grows as needed");
        let r = self.put(topic, t, &buf);
        self.buf = buf;
        r
    }

    fn put_json(&mut self, topic: &str, t: f64, value: &serde_json::Value) -> Result<(), RecordError> {
        let bytes = serde_json::to_vec(value).expect("JSON values serialise");
        self.put(topic, t, &bytes)
    }

    /// Writes one camera frame: images, ground truth, calibration, transforms, scene,
    /// detections, robot state and the controller's decision.
    pub fn frame(&mut self, r: &FrameRecord) -> Result<(), RecordError> {
        let f = r.frame;
        let t = f.time;
        let (w, h) = (f.intrinsics.width, f.intrinsics.height);
        let image = |frame_id: &str, encoding: &str, bpp: u32, data: Vec<u8>| fg::RawImage {
            timestamp: Some(stamp(t)),
            frame_id: frame_id.into(),
            width: w,
            height: h,
            encoding: encoding.into(),
            step: w * bpp,
            data: data.into(),
        };
        self.put_proto(topics::LEFT_IMAGE, t, &image(LEFT_FRAME, "rgb8", 3, f.left.rgb.clone()))?;
        self.put_proto(topics::RIGHT_IMAGE, t, &image(RIGHT_FRAME, "rgb8", 3, f.right.rgb.clone()))?;
        let depth: Vec<u8> = f.left.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.put_proto(topics::LEFT_DEPTH, t, &image(LEFT_FRAME, "32FC1", 4, depth))?;
        let inst: Vec<u8> = f.left.instance.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.put_proto(topics::LEFT_INSTANCE, t, &image(LEFT_FRAME, "16UC1", 2, inst))?;
        self.put_proto(topics::LEFT_CLASS, t, &image(LEFT_FRAME, "mono8", 1, f.left.class.clone()))?;
        self.put_proto(topics::OBSTACLE_MASK, t, &image(LEFT_FRAME, "mono8", 1, r.detections.mask.data.clone()))?;

        let k = f.intrinsics;
        let (fx, fy, cx, cy) = (k.fx as f64, k.fy as f64, k.cx as f64, k.cy as f64);
        let calib = |frame_id: &str, tx: f64| fg::CameraCalibration {
            timestamp: Some(stamp(t)),
            frame_id: frame_id.into(),
            width: w,
            height: h,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![fx, 0.0, cx, tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        self.put_proto(topics::LEFT_CALIBRATION, t, &calib(LEFT_FRAME, 0.0))?;
        self.put_proto(topics::RIGHT_CALIBRATION, t, &calib(RIGHT_FRAME, -fx * self.scene.rig.baseline))?;

        let robot = Affine3A::from_rotation_translation(r.robot.rotation, r.robot.position);
        let half = self.rig.baseline / 2.0;
        let eye = |x: f32| self.rig.mount * Affine3A::from_translation(Vec3::new(x, 0.0, 0.0));
        let tf = fg::FrameTransforms {
            transforms: vec![
                transform(t, WORLD, ROBOT_FRAME, robot),
                transform(t, ROBOT_FRAME, LEFT_FRAME, eye(-half)),
                transform(t, ROBOT_FRAME, RIGHT_FRAME, eye(half)),
            ],
        };
        self.put_proto(topics::TF, t, &tf)?;
        let scene = self.scene_update(t, r.obstacles);
        self.put_proto(topics::SCENE, t, &scene)?;

        let dets = serde_json::json!({
            "time": t,
            "segmenter": r.report.segmenter,
            "segment_s": r.report.segment_s,
            "stereo_s": r.report.stereo_s,
            "threshold_m": self.scene.detector.threshold_m,
            "objects": r.detections.objects,
        });
        self.put_json(topics::DETECTIONS, t, &dets)?;
        let p = r.robot.position;
        let robot_json = serde_json::json!({
            "time": t,
            "position": [p.x, p.y, p.z],
            "speed": r.robot.speed,
            "braking": r.robot.braking,
            "clearance_m": if r.clearance.distance.is_finite() { Some(r.clearance.distance) } else { None },
            "nearest_obstacle": r.clearance.obstacle,
        });
        self.put_json(topics::ROBOT, t, &robot_json)?;
        self.put_json(topics::DECISION, t, &serde_json::to_value(r.decision).expect("decision serialises"))?;

        self.frames += 1;
        if self.frames.is_multiple_of(FLUSH_EVERY) {
            self.writer.flush().map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    fn scene_update(&self, t: f64, poses: &[ObstaclePose]) -> fg::SceneUpdate {
        let entities = poses
            .iter()
            .map(|p| {
                let o = &self.scene.obstacles[p.index];
                let m = o.material.color;
                let color = Some(fg::Color { r: m[0], g: m[1], b: m[2], a: 0.8 });
                let pz = Some(pose(p.position, p.rotation));
                let mut e = fg::SceneEntity {
                    timestamp: Some(stamp(t)),
                    frame_id: WORLD.into(),
                    id: self.scene.obstacle_name(p.index),
                    frame_locked: false,
                    ..Default::default()
                };
                match o.geometry() {
                    Shape::Box { size } | Shape::Wall { size } => e.cubes.push(fg::CubePrimitive {
                        pose: pz,
                        size: Some(fg::Vector3 { x: size[0], y: size[1], z: size[2] }),
                        color,
                    }),
                    Shape::Mesh { .. } => e.triangles.push(fg::TriangleListPrimitive {
                        pose: pz,
                        points: o.trimesh.as_ref().map_or_else(Vec::new, |m| {
                            m.triangles
                                .iter()
                                .flatten()
                                .map(|&k| {
                                    let v = m.vertices[k as usize];
                                    fg::Point3 { x: v[0] as f64, y: v[1] as f64, z: v[2] as f64 }
                                })
                                .collect()
                        }),
                        color,
                        colors: vec![],
                        indices: vec![],
                    }),
                    // Foxglove has no capsule primitive: its bounding cylinder stands in.
                    Shape::Cylinder { radius, height } | Shape::Capsule { radius, height } => {
                        e.cylinders.push(fg::CylinderPrimitive {
                            pose: pz,
                            size: Some(fg::Vector3 { x: 2.0 * radius, y: 2.0 * radius, z: height }),
                            bottom_scale: 1.0,
                            top_scale: 1.0,
                            color,
                        })
                    }
                    Shape::Sphere { radius } => e.spheres.push(fg::SpherePrimitive {
                        pose: pz,
                        size: Some(fg::Vector3 { x: 2.0 * radius, y: 2.0 * radius, z: 2.0 * radius }),
                        color,
                    }),
                }
                e
            })
            .collect();
        fg::SceneUpdate { deletions: vec![], entities }
    }

    /// Writes a collision event.
    pub fn collision(&mut self, c: &Collision) -> Result<(), RecordError> {
        let v = serde_json::json!({
            "time": c.time,
            "obstacle": c.obstacle,
            "obstacle_name": self.scene.obstacle_name(c.obstacle),
            "impact_speed": c.impact_speed,
        });
        self.put_json(topics::COLLISION, c.time, &v)
    }

    /// Writes why the run failed at the decisive frame's time `t`, so that it can be found
    /// on the timeline.
    pub fn cause(&mut self, t: f64, cause: &str, avoidable: bool, detail: &str) -> Result<(), RecordError> {
        let v = serde_json::json!({ "time": t, "cause": cause, "avoidable": avoidable, "detail": detail });
        self.put_json(topics::CAUSE, t, &v)
    }

    /// Writes the run summary as metadata, closes the file and gives it its final name.
    pub fn finish(mut self, summary: BTreeMap<String, String>) -> Result<PathBuf, RecordError> {
        self.writer
            .write_metadata(&mcap::records::Metadata { name: "run_summary".into(), metadata: summary })
            .map_err(|e| self.err(e))?;
        self.writer.finish().map_err(|e| self.err(e))?;
        drop(self.writer);
        std::fs::rename(&self.partial, &self.path)
            .map_err(|source| RecordError::Rename { path: self.path.clone(), source })?;
        Ok(self.path)
    }
}
