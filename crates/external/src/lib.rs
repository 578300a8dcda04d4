//! # parallax-external — the system under test as another program
//!
//! Owns Parallax's side of the external-process protocol (`docs/protocol.md`, version
//! [`wire::VERSION`]): [`wire`] (every message's bytes, encoded and decoded, no I/O),
//! `process` (a client started once per run, spoken to over its stdin and stdout, each answer
//! awaited at most `timeout_s`), and the two blocks that speak it: [`ExternalDetector`] (a
//! [`Perceiver`]: each frame's rectified pair out, detections in) and [`ExternalController`]
//! (a [`BrakeControl`]: robot state and detections out, a brake command in).
//!
//! What a detector gives is made into the loop's own types: its regions (a label image, or
//! boxes) become the frame's [`Segmentation`], its objects [`ObjectDetection`]s — with the
//! paper's five keypoints placed on each region at the object's depth when it gives none
//! ([`ObjectDetection::keypoints_placed`]) — and its obstacle mask (or the mask of its
//! obstacle objects) the frame's [`ObstacleMask`]; so the evidence, causes, recording and
//! evaluation work as for the built-in detector.
//!
//! Must not: start a program the command line did not allow (the caller checks
//! `--allow-commands`), read the clock into the run except where `latency = "measured"` asks
//! (then the measured response time is the latency), or trust a byte a client sends.

mod process;
pub mod wire;

use parallax_control::Latency;
use parallax_types::{
    BlockError, BrakeCommand, BrakeControl, ControlInput, Decision, Detections, Intrinsics, KINDS, Keypoint,
    MatchFailure, ObjectDetection, ObstacleMask, Perceiver, Percept, Rig, Segment, Segmentation, StereoFrame,
};
use process::Process;
use std::time::Duration;
use wire::{Format, Kind, Ready, Role, State, StateObject, WireDetections, WireObject};

/// What a client is told about the run in HELLO, besides its role (`docs/protocol.md`).
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    pub seed: u64,
    /// The calibrated rig (what the frames are stamped with): size, intrinsics, baseline.
    pub rig: Rig,
    pub frame_period_s: f64,
    /// The scene's response latency (s).
    pub latency_s: f64,
    /// The detector's obstacle threshold (m).
    pub threshold_m: f32,
    /// Half-width of the path corridor (m).
    pub corridor_half_width: f32,
    /// The deceleration the brakes give (m/s²).
    pub decel: f32,
    /// The left camera's optical centre above the ground (m).
    pub camera_height_m: f32,
    /// How far the rig is pitched down (rad).
    pub pitch_rad: f32,
    /// From the robot's body centre forward to its front (m): where a collision happens.
    pub front_m: f32,
    pub scene: String,
}

/// How a client is started and waited for.
#[derive(Debug, Clone, PartialEq)]
pub struct ClientSpec {
    /// Program and arguments.
    pub command: Vec<String>,
    /// The longest wait for any one answer (the handshake's included).
    pub timeout_s: f64,
    /// Charge each decision the measured response time (`latency = "measured"`).
    pub measured_latency: bool,
}

/// Starts the client and shakes hands: the READY it answered.
fn start(spec: &ClientSpec, role: Role, info: &RunInfo) -> Result<(Process, Ready), BlockError> {
    let name = match role {
        Role::Detector => "detector",
        Role::Controller => "controller",
    };
    let mut p =
        Process::spawn(&spec.command, name, Duration::from_secs_f64(spec.timeout_s)).map_err(BlockError::External)?;
    let at = "handshake";
    p.send(&wire::hello(role, info), at).map_err(BlockError::External)?;
    let (body, _) = p.receive(Kind::Ready, at).map_err(BlockError::External)?;
    let ready = Ready::decode(&body).map_err(|e| {
        BlockError::External(format!("{at}: the {name} `{}` answered garbage where READY was expected: {e}", p.program))
    })?;
    if ready.version != wire::VERSION {
        return Err(BlockError::External(format!(
            "{at}: the {name} `{}` speaks protocol version {}; this Parallax speaks version {}",
            p.program,
            ready.version,
            wire::VERSION
        )));
    }
    Ok((p, ready))
}

/// "frame 12 (t = 0.600 s)".
fn at(frame: u64, time: f64) -> String {
    format!("frame {frame} (t = {time:.3} s)")
}

/// A detector in another process.
pub struct ExternalDetector {
    process: Process,
    format: Format,
    name: String,
    frames: u64,
}

impl ExternalDetector {
    /// Starts the client and shakes hands.
    pub fn start(spec: &ClientSpec, info: &RunInfo) -> Result<ExternalDetector, BlockError> {
        let (process, ready) = start(spec, Role::Detector, info)?;
        if ready.format == Format::None {
            return Err(BlockError::External(format!(
                "handshake: the detector `{}` asked for no images (format 0); a detector takes grey (1) or rgb (2)",
                process.program
            )));
        }
        let name = format!("external:{}", if ready.name.is_empty() { &process.program } else { &ready.name });
        Ok(ExternalDetector { process, format: ready.format, name, frames: 0 })
    }
}

impl Perceiver for ExternalDetector {
    fn name(&self) -> &str {
        &self.name
    }

    fn perceive(&mut self, frame: &StereoFrame, speed: f32) -> Result<Percept, BlockError> {
        let (index, where_) = (self.frames, at(self.frames, frame.time));
        self.frames += 1;
        let mut w = wire::frame_head(index, frame.time, speed, self.format);
        match self.format {
            Format::Rgb => w.bytes(&frame.left.rgb).bytes(&frame.right.rgb),
            _ => w.bytes(&frame.left.grey).bytes(&frame.right.grey),
        };
        let p = &mut self.process;
        p.send(&w.finish(Kind::Frame), &where_).map_err(BlockError::External)?;
        let (body, _) = p.receive(Kind::Detections, &where_).map_err(BlockError::External)?;
        let k = frame.intrinsics;
        let garbage = |e: String| {
            BlockError::External(format!(
                "{where_}: the detector `{}` answered garbage where DETECTIONS was expected: {e}",
                p.program
            ))
        };
        let d = WireDetections::decode(&body, (k.width * k.height) as usize).map_err(|e| garbage(e.to_string()))?;
        if d.frame != index {
            return Err(garbage(format!("DETECTIONS for frame {}", d.frame)));
        }
        percept(d, &k, frame.baseline).map_err(garbage)
    }
}

/// A detector's answer as the loop's types (see the crate's doc).
pub fn percept(d: WireDetections, k: &Intrinsics, baseline: f32) -> Result<Percept, String> {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut objects = d.objects;
    // The labels the objects name (0: no object).
    let mut named = vec![false; u16::MAX as usize + 1];
    named[0] = true;
    for o in &objects {
        if o.label == 0 {
            return Err("an object with label 0 (0 is \"no object\")".into());
        }
        if std::mem::replace(&mut named[o.label as usize], true) {
            return Err(format!("two objects with label {}", o.label));
        }
        if let Some([x0, y0, x1, y1]) = o.bbox
            && !(x0 < x1 && y0 < y1 && x1 as usize <= w && y1 as usize <= h)
        {
            return Err(format!(
                "object {}: box [{x0}, {y0}, {x1}, {y1}] is empty or leaves the {w}×{h} image",
                o.label
            ));
        }
    }
    // Nothing seen: no pass over the image at all.
    if objects.is_empty() && d.labels.is_none() && d.mask.as_ref().is_none_or(|m| m.iter().all(|&v| v == 0)) {
        let n = w * h;
        let segmentation = Segmentation { width: k.width, height: k.height, labels: vec![0; n], segments: vec![] };
        let mask = ObstacleMask { width: k.width, height: k.height, data: vec![0; n] };
        return Ok(Percept { segmentation, detections: Detections { objects: vec![], mask }, segment_s: 0.0 });
    }
    let labels = match d.labels {
        Some(l) => l,
        None => {
            let mut l = vec![0u16; w * h];
            match (&d.mask, objects.is_empty()) {
                // A mask alone (a pixel-level detector): one obstacle of unknown depth.
                (Some(mask), true) if mask.iter().any(|&m| m != 0) => {
                    for (l, &m) in l.iter_mut().zip(mask) {
                        *l = u16::from(m != 0);
                    }
                    named[1] = true;
                    objects.push(WireObject {
                        label: 1,
                        class: 0,
                        obstacle: true,
                        depth: None,
                        closing_speed: None,
                        bbox: None,
                        keypoints: None,
                    });
                }
                _ => {
                    for o in &objects {
                        let Some([x0, y0, x1, y1]) = o.bbox else {
                            return Err(format!("object {}: no box, and no label image to find it in", o.label));
                        };
                        for y in y0 as usize..y1 as usize {
                            l[y * w + x0 as usize..y * w + x1 as usize].fill(o.label);
                        }
                    }
                }
            }
            l
        }
    };
    // Pixels per label, and a label no object names, in one pass.
    let mut area = vec![0u32; u16::MAX as usize + 1];
    let mut stray = None;
    for &l in &labels {
        area[l as usize] += 1;
        if !named[l as usize] {
            stray = Some(l);
        }
    }
    if let Some(stray) = stray {
        return Err(format!("the label image holds label {stray}, which no object names"));
    }
    let fb = k.fx * baseline;
    let ray = |x: f32, y: f32| [(x - k.cx) / k.fx, (y - k.cy) / k.fy, 1.0];
    let point = |kind, x: f32, y: f32, depth: Option<f32>| Keypoint {
        kind,
        x,
        y,
        disparity: depth.map_or(Err(MatchFailure::Unreported), |z| Ok(fb / z - k.doffs)),
        depth,
        nearer_than: None,
        ray: ray(x, y),
        camera: depth.map(|z| ray(x, y).map(|r| r * z)),
    };
    // Objects without pixels are left out; the rest are the frame's segments.
    objects.retain(|o| area[o.label as usize] > 0);
    let segments = objects.iter().map(|o| Segment { label: o.label, class: o.class, area: area[o.label as usize] });
    let segmentation = Segmentation { width: k.width, height: k.height, labels, segments: segments.collect() };
    // The regions whose keypoints Parallax places, and their row spans.
    let placing: Vec<bool> = objects.iter().map(|o| o.keypoints.is_none()).collect();
    let mut spans = parallax_detect::gather_where(&segmentation, |s| {
        objects.iter().zip(&placing).any(|(o, &p)| p && o.label == s.label)
    })
    .into_iter();
    let labels = &segmentation.labels;
    let detected: Vec<ObjectDetection> = objects
        .iter()
        .map(|o| {
            let (keypoints, placed) = match o.keypoints {
                Some(given) => (std::array::from_fn(|i| point(KINDS[i], given[i].0, given[i].1, given[i].2)), false),
                None => {
                    let spans = spans.next().expect("one gathered region per object to place").spans;
                    let inside = |x: i32, y: i32| {
                        x >= 0
                            && y >= 0
                            && (x as usize) < w
                            && (y as usize) < h
                            && labels[y as usize * w + x as usize] == o.label
                    };
                    let pts =
                        parallax_detect::keypoints::keypoints(&spans, parallax_scene::KeypointMode::Paper, 1, inside);
                    (std::array::from_fn(|i| point(KINDS[i], pts[i].0, pts[i].1, o.depth)), true)
                }
            };
            let depth =
                o.depth.or_else(|| parallax_detect::aggregate(&keypoints, parallax_scene::DepthAggregate::Mean));
            ObjectDetection {
                label: o.label,
                class: o.class,
                area: area[o.label as usize],
                keypoints,
                depth,
                unmeasured: o.obstacle && depth.is_none(),
                obstacle: o.obstacle,
                closing_speed: o.closing_speed,
                keypoints_placed: placed,
            }
        })
        .collect();
    let mask = match d.mask {
        Some(m) => ObstacleMask {
            width: k.width,
            height: k.height,
            data: m.iter().map(|&v| if v != 0 { 255 } else { 0 }).collect(),
        },
        None => parallax_detect::obstacle_mask(&segmentation, &detected),
    };
    Ok(Percept { segmentation, detections: Detections { objects: detected, mask }, segment_s: 0.0 })
}

/// A braking controller in another process.
pub struct ExternalController {
    process: Process,
    name: String,
    frames: u64,
    /// robot ← left optical frame: where the detections' camera points are.
    left_camera: glam::Affine3A,
    latency_s: f64,
    measured: bool,
    brakes: Latency,
}

impl ExternalController {
    /// Starts the client and shakes hands.
    pub fn start(spec: &ClientSpec, info: &RunInfo) -> Result<ExternalController, BlockError> {
        let (process, ready) = start(spec, Role::Controller, info)?;
        if ready.format != Format::None {
            return Err(BlockError::External(format!(
                "handshake: the controller `{}` asked for images (format {}); a controller takes none in protocol {}",
                process.program,
                ready.format as u8,
                wire::VERSION
            )));
        }
        let name = format!("external:{}", if ready.name.is_empty() { &process.program } else { &ready.name });
        Ok(ExternalController {
            process,
            name,
            frames: 0,
            left_camera: info.rig.eye_mounts()[0],
            latency_s: info.latency_s,
            measured: spec.measured_latency,
            brakes: Latency::default(),
        })
    }
}

impl BrakeControl for ExternalController {
    fn name(&self) -> &str {
        &self.name
    }

    fn decide(&mut self, input: &ControlInput) -> Result<Decision, BlockError> {
        let (index, where_) = (self.frames, at(self.frames, input.time));
        self.frames += 1;
        let (_, rotation, translation) = input.pose.to_scale_rotation_translation();
        let yaw = {
            let f = rotation * glam::Vec3::X;
            f.y.atan2(f.x)
        };
        let objects = input
            .detections
            .objects
            .iter()
            .map(|o| StateObject {
                label: o.label,
                class: o.class,
                obstacle: o.obstacle,
                unmeasured: o.unmeasured,
                depth: o.depth,
                closing_speed: o.closing_speed,
                points: o.keypoints.map(|k| k.camera.map(|c| self.left_camera.transform_point3(c.into()).to_array())),
            })
            .collect();
        let state = State {
            frame: index,
            time: input.time,
            speed: input.speed,
            pose: [translation.x, translation.y, yaw],
            objects,
        };
        let p = &mut self.process;
        p.send(&wire::message(Kind::State, &state.encode_head().0), &where_).map_err(BlockError::External)?;
        let (body, response_s) = p.receive(Kind::Command, &where_).map_err(BlockError::External)?;
        let (frame, brake, cause) = wire::decode_command(&body).map_err(|e| {
            BlockError::External(format!(
                "{where_}: the controller `{}` answered garbage where COMMAND was expected: {e}",
                p.program
            ))
        })?;
        if frame != index {
            return Err(BlockError::External(format!(
                "{where_}: the controller `{}` answered garbage where COMMAND was expected: COMMAND for frame {frame}",
                p.program
            )));
        }
        let object = input.detections.objects.iter().find(|o| cause != 0 && o.label == cause);
        let latency = if self.measured { input.perception_s + response_s } else { self.latency_s };
        let d = Decision {
            time: input.time,
            effective: input.time + latency,
            brake,
            held: false,
            cause: object.map(|o| o.label),
            cause_depth: object.and_then(|o| o.depth),
            reach: None,
            closing_speed: object.and_then(|o| o.closing_speed),
        };
        self.brakes.push(d);
        Ok(d)
    }

    fn command(&mut self, time: f64) -> BrakeCommand {
        self.brakes.command(time)
    }
}
