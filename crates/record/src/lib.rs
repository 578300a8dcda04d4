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
//! Also the rig's calibration as OpenCV's `calibration.yaml` ([`calibration`]), which
//! `parallax snapshot` and `calib-shots` write beside their images.
//!
//! Must not: change or decide anything in the loop; it only writes what it is handed.

pub mod calibration;
pub mod read;
pub mod ros2;

use foxglove::Encode;
use foxglove::messages as fg;
use glam::{Affine3A, Quat, Vec3};
use parallax_scene::{Scene, Shape};
use parallax_types::Decision;
use parallax_types::Detections;
use parallax_types::{Clearance, Collision, ObstaclePose, RobotState};
use parallax_types::{Rig, StereoFrame};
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
    /// The rig's transforms (base_link → both optical frames), written once at t = 0.
    pub const TF_STATIC: &str = "/tf_static";
    /// The robot's pose in the world frame (`foxglove.PoseInFrame`).
    pub const ROBOT_POSE: &str = "/robot/pose";
    pub const SCENE: &str = "/scene/obstacles";
    pub const ROBOT: &str = "/robot/state";
    pub const DECISION: &str = "/controller/decision";
    pub const COLLISION: &str = "/events/collision";
    /// Why the run failed, stamped with the decisive frame's time.
    pub const CAUSE: &str = "/events/cause";
    /// Every topic that a frame writes once (collisions are written per event).
    pub const PER_FRAME: [&str; 14] = [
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
        ROBOT_POSE,
        DECISION,
    ];
}

/// The JSON messages of the recording, typed: each channel carries its JSON Schema
/// (generated from these types), so readers know every field and its unit.
pub mod messages {
    use parallax_types::ObjectDetection;
    use schemars::JsonSchema;
    use serde::Serialize;

    /// `/detector/objects`: what the detector said about one frame.
    #[derive(Debug, Serialize, JsonSchema)]
    pub struct Detector<'a> {
        /// Capture time (s, simulation clock).
        pub time: f64,
        pub segmenter: &'a str,
        /// Wall-clock seconds the segmentation and the stereo stage took on this machine.
        pub segment_s: f64,
        pub stereo_s: f64,
        /// The obstacle threshold (m).
        pub threshold_m: f64,
        pub objects: &'a [ObjectDetection],
    }

    /// `/robot/state`: odometry and ground-truth clearance.
    #[derive(Debug, Serialize, serde::Deserialize, JsonSchema)]
    pub struct Robot {
        /// Simulation time (s).
        pub time: f64,
        /// Body centre in the world frame (m).
        pub position: [f32; 3],
        /// Forward speed (m/s).
        pub speed: f32,
        /// Wheels locked.
        pub braking: bool,
        /// Ground-truth distance to the nearest obstacle (m); none without obstacles.
        pub clearance_m: Option<f32>,
        /// Its index in the scene's obstacles.
        pub nearest_obstacle: Option<usize>,
    }

    /// `/events/collision`: the robot touched an obstacle.
    #[derive(Debug, Serialize, JsonSchema)]
    pub struct Collision<'a> {
        /// Simulation time of the physics step where contact began (s).
        pub time: f64,
        pub obstacle: usize,
        pub obstacle_name: &'a str,
        /// Robot speed relative to the obstacle just before contact (m/s).
        pub impact_speed: f32,
    }

    /// `/events/cause`: why the run failed, at the decisive frame (see docs/causes.md).
    #[derive(Debug, Serialize, JsonSchema)]
    pub struct Cause<'a> {
        /// Simulation time of the decisive frame (s).
        pub time: f64,
        pub cause: &'a str,
        pub avoidable: bool,
        pub detail: &'a str,
    }
}

/// Frames between flushes of the MCAP chunk (at 20 Hz: every half second).
pub const FLUSH_EVERY: u64 = 10;

/// Frame ids of the transform tree `world → base_link → camera_{left,right}_optical_frame`,
/// named as ROS does (REP 103/105): the optical frames are x right, y down, z forward.
pub const WORLD: &str = "world";
pub const ROBOT_FRAME: &str = "base_link";
pub const LEFT_FRAME: &str = "camera_left_optical_frame";
pub const RIGHT_FRAME: &str = "camera_right_optical_frame";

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
    scene: Scene,
    buf: Vec<u8>,
    /// The `ros2` profile ([`ros2`]) instead of Foxglove's schemas.
    ros2: bool,
}

/// Where the recording of `path` is written until it is finished: `NAME.partial.mcap` for
/// `NAME.mcap` (else `PATH.partial.mcap`).
pub fn partial_path(path: &Path) -> PathBuf {
    match path.extension().filter(|e| *e == "mcap") {
        Some(_) => path.with_extension("partial.mcap"),
        None => PathBuf::from(format!("{}.partial.mcap", path.display())),
    }
}

/// The JSON Schema of a JSON topic's messages.
fn json_schema(topic: &str) -> Vec<u8> {
    use schemars::schema_for;
    let schema = match topic {
        topics::DETECTIONS => schema_for!(messages::Detector),
        topics::ROBOT => schema_for!(messages::Robot),
        topics::DECISION => schema_for!(parallax_types::Decision),
        topics::COLLISION => schema_for!(messages::Collision),
        topics::CAUSE => schema_for!(messages::Cause),
        other => unreachable!("{other} is not a JSON topic"),
    };
    serde_json::to_vec(&schema).expect("schemas serialise")
}

/// Multi-byte pixels little-endian (what readers of RawImage assume): the buffer as it is on
/// a little-endian machine, else swapped pixel by pixel.
fn le_bytes(words: &[u8], size: usize) -> std::borrow::Cow<'_, [u8]> {
    if cfg!(target_endian = "little") {
        words.into()
    } else {
        words.chunks_exact(size).flat_map(|w| w.iter().rev().copied()).collect::<Vec<u8>>().into()
    }
}

/// Encodes into `buf` (cleared) the `foxglove.RawImage` that is `header` with `data` as its
/// pixels, straight from the caller's buffer: the bytes prost gives the whole message
/// (tested). Prost writes fields in tag order, and the last two are `data` (6) and
/// `frame_id` (7): `header` without them as prost encodes it, then both with prost's field encoders.
fn encode_raw_image(header: &fg::RawImage, data: &[u8], buf: &mut Vec<u8>) {
    use prost::encoding::{WireType, encode_key, encode_varint};
    debug_assert!(header.data.is_empty(), "the pixels come from `data`");
    buf.clear();
    fg::RawImage { frame_id: String::new(), ..header.clone() }.encode(buf).expect("Vec<u8> grows as needed");
    // Length-delimited fields; proto3 leaves empty ones out.
    for (tag, bytes) in [(6, data), (7, header.frame_id.as_bytes())] {
        if !bytes.is_empty() {
            encode_key(tag, WireType::LengthDelimited, buf);
            encode_varint(bytes.len() as u64, buf);
            buf.extend_from_slice(bytes);
        }
    }
}

/// The 3-D scene at `t`: the robot's body locked to `base_link`, each obstacle as its
/// Foxglove primitive in the world frame (a mesh as its triangles; a capsule as its bounding
/// cylinder), in the obstacle's own colour.
fn scene_update(scene: &Scene, t: f64, poses: &[ObstaclePose]) -> fg::SceneUpdate {
    // The robot's body, locked to base_link.
    let [l, w, h] = scene.robot.size;
    let robot = fg::SceneEntity {
        timestamp: Some(stamp(t)),
        frame_id: ROBOT_FRAME.into(),
        id: "robot".into(),
        frame_locked: true,
        cubes: vec![fg::CubePrimitive {
            pose: Some(pose(Vec3::ZERO, Quat::IDENTITY)),
            size: Some(fg::Vector3 { x: l, y: w, z: h }),
            color: Some(fg::Color { r: 0.2, g: 0.4, b: 0.9, a: 0.9 }),
        }],
        ..Default::default()
    };
    let entities = std::iter::once(robot)
        .chain(poses.iter().map(|p| {
            let o = &scene.obstacles[p.index];
            let m = o.material.color;
            let color = Some(fg::Color { r: m[0], g: m[1], b: m[2], a: 0.8 });
            let pz = Some(pose(p.position, p.rotation));
            let mut e = fg::SceneEntity {
                timestamp: Some(stamp(t)),
                frame_id: WORLD.into(),
                id: scene.obstacle_name(p.index),
                // Not frame-locked (the default): an obstacle stays where it is in the world.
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
        }))
        .collect();
    fg::SceneUpdate { deletions: vec![], entities }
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
        let ros2 = scene.record.profile == parallax_scene::RecordProfile::Ros2;
        let werr = |source| RecordError::Write { path: partial.clone(), source };
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .chunk_size(Some(4 << 20))
            .profile(if ros2 { "ros2" } else { "" })
            .create(BufWriter::new(file))
            .map_err(werr)?;
        let mut by_topic = BTreeMap::new();
        if ros2 {
            for (topic, ty, def) in ros2::CHANNELS.iter().chain([&ros2::BRAKE]) {
                let schema_id = writer.add_schema(ty, "ros2msg", def.as_bytes()).map_err(werr)?;
                by_topic.insert(*topic, writer.add_channel(schema_id, topic, "cdr", &BTreeMap::new()).map_err(werr)?);
            }
        }
        {
            let mut add = |topic: &'static str,
                           schema: Option<foxglove::Schema>,
                           encoding: &str|
             -> Result<(), mcap::McapError> {
                let schema_id = writer.add_schema(
                    &schema.as_ref().map_or(format!("parallax{}", topic.replace('/', ".")), |s| s.name.clone()),
                    schema.as_ref().map_or("jsonschema", |s| s.encoding.as_ref()),
                    &schema.as_ref().map_or_else(|| json_schema(topic), |s| s.data.to_vec()),
                )?;
                by_topic.insert(topic, writer.add_channel(schema_id, topic, encoding, &BTreeMap::new())?);
                Ok(())
            };
            if !ros2 {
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
                add(topics::TF_STATIC, fg::FrameTransforms::get_schema(), "protobuf").map_err(werr)?;
                add(topics::ROBOT_POSE, fg::PoseInFrame::get_schema(), "protobuf").map_err(werr)?;
                add(topics::SCENE, fg::SceneUpdate::get_schema(), "protobuf").map_err(werr)?;
                for t in [topics::DETECTIONS, topics::ROBOT, topics::DECISION, topics::COLLISION, topics::CAUSE] {
                    add(t, None, "json").map_err(werr)?;
                }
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
        let mut recorder = Recorder {
            writer,
            channels: Channels { by_topic },
            sequence: 0,
            frames: 0,
            partial,
            path: path.to_owned(),
            scene: scene.clone(),
            buf: Vec::new(),
            ros2,
        };
        // The rig is rigid: its transforms once, as ROS tools expect them on /tf_static.
        let [left, right] = rig.eye_mounts();
        if ros2 {
            recorder.put(topics::TF_STATIC, 0.0, &ros2::rig_tf([left, right]))?;
            return Ok(recorder);
        }
        let rig_tf = fg::FrameTransforms {
            transforms: vec![
                transform(0.0, ROBOT_FRAME, LEFT_FRAME, left),
                transform(0.0, ROBOT_FRAME, RIGHT_FRAME, right),
            ],
        };
        recorder.put_proto(topics::TF_STATIC, 0.0, &rig_tf)?;
        Ok(recorder)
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

    /// A `foxglove.RawImage` whose pixels are `data` ([`encode_raw_image`]: no copy of the
    /// pixels into the message first).
    fn put_raw_image(&mut self, topic: &str, t: f64, header: &fg::RawImage, data: &[u8]) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        encode_raw_image(header, data, &mut buf);
        let r = self.put(topic, t, &buf);
        self.buf = buf;
        r
    }

    fn put_json(&mut self, topic: &str, t: f64, value: &impl serde::Serialize) -> Result<(), RecordError> {
        let bytes = serde_json::to_vec(value).expect("messages serialise");
        self.put(topic, t, &bytes)
    }

    /// Writes one camera frame: images, ground truth, calibration, transforms, scene,
    /// detections, robot state and the controller's decision.
    pub fn frame(&mut self, r: &FrameRecord) -> Result<(), RecordError> {
        if self.ros2 {
            return self.ros2_frame(r);
        }
        let f = r.frame;
        let t = f.time;
        let (w, h) = (f.intrinsics.width, f.intrinsics.height);
        let mut image = |topic: &str, frame_id: &str, encoding: &str, bpp: u32, data: &[u8]| {
            let header = fg::RawImage {
                timestamp: Some(stamp(t)),
                frame_id: frame_id.into(),
                width: w,
                height: h,
                encoding: encoding.into(),
                step: w * bpp,
                data: Default::default(),
            };
            self.put_raw_image(topic, t, &header, data)
        };
        image(topics::LEFT_IMAGE, LEFT_FRAME, "rgb8", 3, &f.left.rgb)?;
        image(topics::RIGHT_IMAGE, RIGHT_FRAME, "rgb8", 3, &f.right.rgb)?;
        image(topics::LEFT_DEPTH, LEFT_FRAME, "32FC1", 4, &le_bytes(bytemuck::cast_slice(&f.left.depth), 4))?;
        image(topics::LEFT_INSTANCE, LEFT_FRAME, "16UC1", 2, &le_bytes(bytemuck::cast_slice(&f.left.instance), 2))?;
        image(topics::LEFT_CLASS, LEFT_FRAME, "mono8", 1, &f.left.class)?;
        image(topics::OBSTACLE_MASK, LEFT_FRAME, "mono8", 1, &r.detections.mask.data)?;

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
        let tf = fg::FrameTransforms { transforms: vec![transform(t, WORLD, ROBOT_FRAME, robot)] };
        self.put_proto(topics::TF, t, &tf)?;
        let robot_pose = fg::PoseInFrame {
            timestamp: Some(stamp(t)),
            frame_id: WORLD.into(),
            pose: Some(pose(r.robot.position, r.robot.rotation)),
        };
        self.put_proto(topics::ROBOT_POSE, t, &robot_pose)?;
        let scene = scene_update(&self.scene, t, r.obstacles);
        self.put_proto(topics::SCENE, t, &scene)?;

        let dets = messages::Detector {
            time: t,
            segmenter: r.report.segmenter,
            segment_s: r.report.segment_s,
            stereo_s: r.report.stereo_s,
            threshold_m: self.scene.detector.threshold_m,
            objects: &r.detections.objects,
        };
        self.put_json(topics::DETECTIONS, t, &dets)?;
        let p = r.robot.position;
        let robot_json = messages::Robot {
            time: t,
            position: [p.x, p.y, p.z],
            speed: r.robot.speed,
            braking: r.robot.braking,
            clearance_m: r.clearance.distance.is_finite().then_some(r.clearance.distance),
            nearest_obstacle: r.clearance.obstacle,
        };
        self.put_json(topics::ROBOT, t, &robot_json)?;
        self.put_json(topics::DECISION, t, r.decision)?;

        self.frames += 1;
        if self.frames.is_multiple_of(FLUSH_EVERY) {
            self.writer.flush().map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// [`Recorder::frame`] in the `ros2` profile.
    fn ros2_frame(&mut self, r: &FrameRecord) -> Result<(), RecordError> {
        let f = r.frame;
        let t = f.time;
        let (w, h) = (f.intrinsics.width, f.intrinsics.height);
        self.put("/camera/left/image_rect", t, &ros2::image(t, LEFT_FRAME, w, h, "rgb8", 3, &f.left.rgb))?;
        self.put("/camera/right/image_rect", t, &ros2::image(t, RIGHT_FRAME, w, h, "rgb8", 3, &f.right.rgb))?;
        let depth = le_bytes(bytemuck::cast_slice(&f.left.depth), 4);
        self.put("/camera/left/depth_gt", t, &ros2::image(t, LEFT_FRAME, w, h, "32FC1", 4, &depth))?;
        let mask = ros2::image(t, LEFT_FRAME, w, h, "mono8", 1, &r.detections.mask.data);
        self.put("/detector/obstacle_mask", t, &mask)?;
        let k = f.intrinsics;
        let (fx, fy, cx, cy) = (k.fx as f64, k.fy as f64, k.cx as f64, k.cy as f64);
        let tx = -fx * self.scene.rig.baseline;
        self.put("/camera/left/camera_info", t, &ros2::camera_info(t, LEFT_FRAME, w, h, fx, fy, cx, cy, 0.0))?;
        self.put("/camera/right/camera_info", t, &ros2::camera_info(t, RIGHT_FRAME, w, h, fx, fy, cx, cy, tx))?;
        let robot = Affine3A::from_rotation_translation(r.robot.rotation, r.robot.position);
        self.put(topics::TF, t, &ros2::tf(t, &[(ros2::ODOM, ROBOT_FRAME, robot)]))?;
        self.put("/odom", t, &ros2::odometry(t, r.robot))?;
        self.put("/scene/markers", t, &ros2::scene_markers(&self.scene, t, r.obstacles))?;
        self.put("/detector/markers", t, &ros2::detection_markers(t, r.detections))?;
        self.put(ros2::BRAKE.0, t, &ros2::bool_msg(r.decision.brake))?;
        self.frames += 1;
        if self.frames.is_multiple_of(FLUSH_EVERY) {
            self.writer.flush().map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// Writes a collision event (not in the `ros2` profile: the run summary has it).
    pub fn collision(&mut self, c: &Collision) -> Result<(), RecordError> {
        if self.ros2 {
            return Ok(());
        }
        let name = self.scene.obstacle_name(c.obstacle);
        let v = messages::Collision {
            time: c.time,
            obstacle: c.obstacle,
            obstacle_name: &name,
            impact_speed: c.impact_speed,
        };
        self.put_json(topics::COLLISION, c.time, &v)
    }

    /// Writes why the run failed at the decisive frame's time `t`, so that it can be found
    /// on the timeline.
    pub fn cause(&mut self, t: f64, cause: &str, avoidable: bool, detail: &str) -> Result<(), RecordError> {
        if self.ros2 {
            return Ok(()); // the run summary has it
        }
        self.put_json(topics::CAUSE, t, &messages::Cause { time: t, cause, avoidable, detail })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scene_shows_each_obstacle_as_its_primitive_where_it_is() {
        let text = r#"
            name = "shapes"
            [robot]
            size = [0.6, 0.4, 0.3]
            [[obstacle]]
            name = "crate"
            shape = "box"
            size = [0.6, 0.8, 1.0]
            at = [5.0, 1.0]
            material = { color = [0.1, 0.2, 0.3] }
            [[obstacle]]
            shape = "wall"
            size = [4.0, 0.2, 1.5]
            at = [9.0, -2.0]
            material = { color = [0.4, 0.5, 0.6] }
            [[obstacle]]
            name = "pole"
            shape = "cylinder"
            radius = 0.1
            height = 2.0
            at = [6.0, 0.0]
            [[obstacle]]
            name = "walker"
            shape = "capsule"
            radius = 0.25
            height = 1.7
            at = [7.0, 0.5]
            [[obstacle]]
            name = "ball"
            shape = "sphere"
            radius = 0.3
            at = [8.0, -0.5]
        "#;
        let scene = Scene::from_str_named(text, std::path::Path::new("shapes.toml")).unwrap();
        let at = |index: usize, x: f32, y: f32, z: f32, yaw: f32| ObstaclePose {
            index,
            position: Vec3::new(x, y, z),
            rotation: Quat::from_rotation_z(yaw),
            schedule: Default::default(),
        };
        let poses = [at(0, 5.0, 1.0, 0.5, 0.3), at(1, 9.0, -2.0, 0.75, 0.0), at(2, 6.0, 0.0, 1.0, 0.0)]
            .into_iter()
            .chain([at(3, 7.0, 0.5, 0.85, 0.0), at(4, 8.0, -0.5, 0.3, 0.0)])
            .collect::<Vec<_>>();
        let update = scene_update(&scene, 1.25, &poses);
        assert!(update.deletions.is_empty());
        let ids: Vec<_> = update.entities.iter().map(|e| e.id.as_str()).collect();
        assert_eq!(ids, ["robot", "crate", "wall#1", "pole", "walker", "ball"]);
        for e in &update.entities {
            assert_eq!(e.timestamp, Some(stamp(1.25)), "{}", e.id);
            let shapes = e.cubes.len() + e.cylinders.len() + e.spheres.len() + e.triangles.len();
            assert_eq!(shapes, 1, "{}: one primitive", e.id);
        }
        let v = |x: f64, y: f64, z: f64| Some(fg::Vector3 { x, y, z });
        let colour = |r: f64, g: f64, b: f64, a: f64| Some(fg::Color { r, g, b, a });

        // The robot rides with base_link, at its origin, in its own blue.
        let robot = &update.entities[0];
        assert_eq!((robot.frame_id.as_str(), robot.frame_locked), (ROBOT_FRAME, true));
        let body = &robot.cubes[0];
        assert_eq!(body.size, v(0.6, 0.4, 0.3));
        assert_eq!(body.pose, Some(pose(Vec3::ZERO, Quat::IDENTITY)));
        assert_eq!(body.color, colour(0.2, 0.4, 0.9, 0.9));

        // Obstacles stand in the world where their poses say, in their material's colour.
        for e in &update.entities[1..] {
            assert_eq!((e.frame_id.as_str(), e.frame_locked), (WORLD, false), "{}", e.id);
        }
        let crate_ = &update.entities[1].cubes[0];
        assert_eq!(crate_.size, v(0.6, 0.8, 1.0));
        assert_eq!(crate_.pose, Some(pose(Vec3::new(5.0, 1.0, 0.5), Quat::from_rotation_z(0.3))));
        assert_eq!(crate_.color, colour(0.1, 0.2, 0.3, 0.8));
        let wall = &update.entities[2].cubes[0];
        assert_eq!((wall.size, wall.color), (v(4.0, 0.2, 1.5), colour(0.4, 0.5, 0.6, 0.8)));
        let pole = &update.entities[3].cylinders[0];
        assert_eq!(pole.size, v(0.2, 0.2, 2.0));
        assert_eq!((pole.bottom_scale, pole.top_scale), (1.0, 1.0), "straight, not a cone");
        assert_eq!(pole.pose, Some(pose(Vec3::new(6.0, 0.0, 1.0), Quat::IDENTITY)));
        let walker = &update.entities[4].cylinders[0];
        assert_eq!(walker.size, v(0.5, 0.5, 1.7), "a capsule as its bounding cylinder");
        let ball = &update.entities[5].spheres[0];
        assert_eq!(ball.size, v(0.6, 0.6, 0.6));
        assert_eq!(ball.pose, Some(pose(Vec3::new(8.0, -0.5, 0.3), Quat::IDENTITY)));
    }

    #[test]
    fn a_mesh_obstacle_is_shown_as_its_own_triangles() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scenes");
        let scene = Scene::from_file(dir.join("traffic_cone.toml")).unwrap();
        let mesh = scene.obstacles[0].trimesh.as_ref().expect("the cone's mesh");
        let update = scene_update(
            &scene,
            0.0,
            &[ObstaclePose {
                index: 0,
                position: Vec3::new(7.0, 0.0, 0.35),
                rotation: Quat::IDENTITY,
                schedule: Default::default(),
            }],
        );
        let cone = &update.entities[1];
        assert_eq!(cone.id, "cone");
        let tris = &cone.triangles[0];
        assert_eq!(tris.points.len(), 3 * mesh.triangles.len(), "a point per corner, no index buffer");
        assert!(tris.indices.is_empty() && tris.colors.is_empty());
        let corner = |k: u32| {
            let p = mesh.vertices[k as usize];
            fg::Point3 { x: p[0] as f64, y: p[1] as f64, z: p[2] as f64 }
        };
        let expected: Vec<_> = mesh.triangles.iter().flatten().map(|&k| corner(k)).collect();
        assert_eq!(tris.points, expected);
        assert_eq!(tris.color, Some(fg::Color { r: 0.9, g: 0.4, b: 0.1, a: 0.8 }));
        assert_eq!(tris.pose, Some(pose(Vec3::new(7.0, 0.0, 0.35), Quat::IDENTITY)));
    }

    #[test]
    fn a_raw_image_encoded_from_its_buffer_is_what_prost_writes() {
        for (len, frame_id) in
            [0usize, 1, 127, 128, 300, 16_384, 640 * 480 * 3].into_iter().zip([LEFT_FRAME, ""].into_iter().cycle())
        {
            let data: Vec<u8> = (0..len).map(|i| (i * 7 % 251) as u8).collect();
            let header = fg::RawImage {
                timestamp: Some(stamp(1.25)),
                frame_id: frame_id.into(),
                width: 640,
                height: 480,
                encoding: "rgb8".into(),
                step: 1920,
                data: Default::default(),
            };
            let mut ours = Vec::new();
            encode_raw_image(&header, &data, &mut ours);
            let mut prost = Vec::new();
            fg::RawImage { data: data.clone().into(), ..header }.encode(&mut prost).unwrap();
            assert_eq!(ours, prost, "{len} bytes of pixels");
        }
    }
}
