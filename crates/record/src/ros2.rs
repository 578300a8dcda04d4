//! The `ros2` profile: the run as a rosbag2 MCAP file (`[record] profile = "ros2"`,
//! `parallax run --profile ros2`) that `ros2 bag play` feeds into a ROS 2 stack — every
//! message a ROS 2 Humble type (its `ros2msg` definition embedded, from `ros2/*.msg`, written
//! by `tools/ros2_msgdefs.py`), CDR-encoded, in REP-103/105 frames: `odom → base_link →
//! camera_{left,right}_optical_frame` (x right, y down, z forward).

use crate::{LEFT_FRAME, RIGHT_FRAME, ROBOT_FRAME};
use glam::{Affine3A, Quat, Vec3};
use parallax_scene::{Scene, Shape};
use parallax_types::{Detections, ObstaclePose, RobotState};

/// The world frame (REP 105): the odometry frame, which ground truth makes exact.
pub const ODOM: &str = "odom";

/// Topic, ROS 2 type and its `ros2msg` definition, per channel.
pub const CHANNELS: [(&str, &str, &str); 11] = [
    ("/camera/left/image_rect", "sensor_msgs/msg/Image", IMAGE),
    ("/camera/right/image_rect", "sensor_msgs/msg/Image", IMAGE),
    ("/camera/left/camera_info", "sensor_msgs/msg/CameraInfo", CAMERA_INFO),
    ("/camera/right/camera_info", "sensor_msgs/msg/CameraInfo", CAMERA_INFO),
    ("/camera/left/depth_gt", "sensor_msgs/msg/Image", IMAGE),
    ("/detector/obstacle_mask", "sensor_msgs/msg/Image", IMAGE),
    ("/detector/markers", "visualization_msgs/msg/MarkerArray", MARKER_ARRAY),
    ("/tf", "tf2_msgs/msg/TFMessage", TF),
    ("/tf_static", "tf2_msgs/msg/TFMessage", TF),
    ("/odom", "nav_msgs/msg/Odometry", ODOMETRY),
    ("/scene/markers", "visualization_msgs/msg/MarkerArray", MARKER_ARRAY),
];
/// The brake command in force after the frame's decision (`std_msgs/msg/Bool`).
pub const BRAKE: (&str, &str, &str) = ("/controller/brake", "std_msgs/msg/Bool", BOOL);

const IMAGE: &str = include_str!("../ros2/sensor_msgs__msg__Image.msg");
const CAMERA_INFO: &str = include_str!("../ros2/sensor_msgs__msg__CameraInfo.msg");
const TF: &str = include_str!("../ros2/tf2_msgs__msg__TFMessage.msg");
const ODOMETRY: &str = include_str!("../ros2/nav_msgs__msg__Odometry.msg");
const MARKER_ARRAY: &str = include_str!("../ros2/visualization_msgs__msg__MarkerArray.msg");
const BOOL: &str = include_str!("../ros2/std_msgs__msg__Bool.msg");

/// A CDR (little-endian, XCDR1) message body: the 4-byte encapsulation header, then fields
/// aligned to their size counted from after it.
pub struct Cdr(pub Vec<u8>);

impl Default for Cdr {
    fn default() -> Self {
        Cdr(vec![0, 1, 0, 0])
    }
}

impl Cdr {
    fn align(&mut self, n: usize) {
        while !(self.0.len() - 4).is_multiple_of(n) {
            self.0.push(0);
        }
    }
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.u8(v as u8)
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    pub fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.u8(0)
    }
    /// `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
        self
    }
    fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f64(x);
        }
        self
    }
    /// `std_msgs/Header`.
    fn header(&mut self, t: f64, frame: &str) -> &mut Self {
        let ns = (t * 1e9).round() as i64;
        self.i32((ns.div_euclid(1_000_000_000)) as i32).u32(ns.rem_euclid(1_000_000_000) as u32).str(frame)
    }
    fn vec3(&mut self, v: Vec3) -> &mut Self {
        self.f64(v.x as f64).f64(v.y as f64).f64(v.z as f64)
    }
    fn quat(&mut self, q: Quat) -> &mut Self {
        self.f64(q.x as f64).f64(q.y as f64).f64(q.z as f64).f64(q.w as f64)
    }
}

/// `sensor_msgs/msg/Image`.
pub fn image(t: f64, frame: &str, w: u32, h: u32, encoding: &str, bytes_per_px: u32, data: &[u8]) -> Vec<u8> {
    let mut c = Cdr(Vec::with_capacity(data.len() + 96));
    c.0.extend_from_slice(&[0, 1, 0, 0]);
    c.header(t, frame).u32(h).u32(w).str(encoding).u8(0).u32(w * bytes_per_px).bytes(data);
    c.0
}

/// `sensor_msgs/msg/CameraInfo` of a rectified camera: its projection `P` carries the
/// stereo offset `tx = −fx·B` for the right eye.
#[allow(clippy::too_many_arguments)]
pub fn camera_info(t: f64, frame: &str, w: u32, h: u32, fx: f64, fy: f64, cx: f64, cy: f64, tx: f64) -> Vec<u8> {
    let mut c = Cdr::default();
    c.header(t, frame).u32(h).u32(w).str("plumb_bob");
    c.u32(5).f64s(&[0.0; 5]);
    c.f64s(&[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]);
    c.f64s(&[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
    c.f64s(&[fx, 0.0, cx, tx, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]);
    // binning_x, binning_y; roi (x_offset, y_offset, height, width, do_rectify).
    c.u32(0).u32(0).u32(0).u32(0).u32(0).u32(0).bool(false);
    c.0
}

/// `tf2_msgs/msg/TFMessage` of `(parent, child, parent ← child)` transforms.
pub fn tf(t: f64, transforms: &[(&str, &str, Affine3A)]) -> Vec<u8> {
    let mut c = Cdr::default();
    c.u32(transforms.len() as u32);
    for (parent, child, a) in transforms {
        let (_, r, p) = a.to_scale_rotation_translation();
        c.header(t, parent).str(child).vec3(p).quat(r);
    }
    c.0
}

/// `nav_msgs/msg/Odometry` of the robot (ground truth: zero covariance), twist in base_link.
pub fn odometry(t: f64, robot: &RobotState) -> Vec<u8> {
    let mut c = Cdr::default();
    c.header(t, ODOM).str(ROBOT_FRAME).vec3(robot.position).quat(robot.rotation).f64s(&[0.0; 36]);
    c.vec3(robot.rotation.inverse() * robot.velocity).vec3(Vec3::ZERO).f64s(&[0.0; 36]);
    c.0
}

/// `std_msgs/msg/Bool`.
pub fn bool_msg(v: bool) -> Vec<u8> {
    let mut c = Cdr::default();
    c.bool(v);
    c.0
}

/// One `visualization_msgs/Marker` (ADD, never expiring), `points` for list types.
#[allow(clippy::too_many_arguments)]
fn marker(
    c: &mut Cdr,
    t: f64,
    frame: &str,
    ns: &str,
    id: i32,
    kind: i32,
    pose: (Vec3, Quat),
    scale: Vec3,
    color: [f32; 4],
    points: &[Vec3],
    text: &str,
) {
    c.header(t, frame).str(ns).i32(id).i32(kind).i32(0);
    c.vec3(pose.0).quat(pose.1).vec3(scale);
    for v in color {
        c.f32(v);
    }
    c.i32(0).u32(0).bool(false); // lifetime, frame_locked
    c.u32(points.len() as u32);
    for &p in points {
        c.vec3(p);
    }
    c.u32(0); // colors
    c.str(""); // texture_resource
    c.header(t, "").str("").bytes(&[]); // texture (sensor_msgs/CompressedImage)
    c.u32(0); // uv_coordinates
    c.str(text).str(""); // text, mesh_resource
    c.str("").bytes(&[]); // mesh_file
    c.bool(false); // mesh_use_embedded_materials
}

/// The obstacles as they stand, in the world frame (`visualization_msgs/msg/MarkerArray`).
pub fn scene_markers(scene: &Scene, t: f64, poses: &[ObstaclePose]) -> Vec<u8> {
    let mut c = Cdr::default();
    c.u32(poses.len() as u32);
    for p in poses {
        let o = &scene.obstacles[p.index];
        let m = o.material.color;
        let color = [m[0] as f32, m[1] as f32, m[2] as f32, 0.8];
        let (kind, scale, points) = match o.geometry() {
            Shape::Box { size } | Shape::Wall { size } => {
                (1, Vec3::new(size[0] as f32, size[1] as f32, size[2] as f32), vec![])
            }
            Shape::Cylinder { radius, height } | Shape::Capsule { radius, height } => {
                (3, Vec3::new(2.0 * radius as f32, 2.0 * radius as f32, height as f32), vec![])
            }
            Shape::Sphere { radius } => (2, Vec3::splat(2.0 * radius as f32), vec![]),
            Shape::Mesh { .. } => {
                let pts = o.trimesh.as_ref().map_or_else(Vec::new, |m| {
                    m.triangles.iter().flatten().map(|&k| Vec3::from(m.vertices[k as usize])).collect()
                });
                (11, Vec3::ONE, pts)
            }
        };
        let name = scene.obstacle_name(p.index);
        marker(
            &mut c,
            t,
            ODOM,
            "obstacles",
            p.index as i32,
            kind,
            (p.position, p.rotation),
            scale,
            color,
            &points,
            &name,
        );
    }
    c.0
}

/// The detector's objects: each a sphere list of its keypoints' 3-D points in the left optical
/// frame, red when it is an obstacle (`visualization_msgs/msg/MarkerArray`).
pub fn detection_markers(t: f64, detections: &Detections) -> Vec<u8> {
    let mut c = Cdr::default();
    c.u32(detections.objects.len() as u32);
    for o in &detections.objects {
        let points: Vec<Vec3> = o.keypoints.iter().filter_map(|k| k.camera.map(Vec3::from)).collect();
        let color = if o.obstacle { [1.0, 0.1, 0.1, 1.0] } else { [0.1, 0.8, 0.2, 1.0] };
        let text = o.depth.map_or("no depth".into(), |d| format!("{d:.2} m"));
        let id = o.label as i32;
        marker(
            &mut c,
            t,
            LEFT_FRAME,
            "detections",
            id,
            7,
            (Vec3::ZERO, Quat::IDENTITY),
            Vec3::splat(0.05),
            color,
            &points,
            &text,
        );
    }
    c.0
}

/// The rig's transforms once: base_link → both optical frames.
pub fn rig_tf(eyes: [Affine3A; 2]) -> Vec<u8> {
    tf(0.0, &[(ROBOT_FRAME, LEFT_FRAME, eyes[0]), (ROBOT_FRAME, RIGHT_FRAME, eyes[1])])
}
