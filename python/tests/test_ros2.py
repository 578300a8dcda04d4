"""A ros2-profile recording is a rosbag2 file: every message deserialises with ROS 2 readers."""
from __future__ import annotations

import subprocess

import numpy as np
from conftest import parallax_bin

SCENE = "scenes/box_ahead_2ms.toml"
TOPICS = {
    "/camera/left/image_rect": "sensor_msgs/msg/Image",
    "/camera/right/image_rect": "sensor_msgs/msg/Image",
    "/camera/left/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/right/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/left/depth_gt": "sensor_msgs/msg/Image",
    "/detector/obstacle_mask": "sensor_msgs/msg/Image",
    "/detector/markers": "visualization_msgs/msg/MarkerArray",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/odom": "nav_msgs/msg/Odometry",
    "/scene/markers": "visualization_msgs/msg/MarkerArray",
    "/controller/brake": "std_msgs/msg/Bool",
}


def record(tmp_path):
    out = tmp_path / "run.mcap"
    r = subprocess.run([parallax_bin(), "run", SCENE, "--segmenter", "gt", "--profile", "ros2", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return out


def test_rosbags_deserialises_every_message(tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    counts: dict[str, int] = {}
    with Reader(record(tmp_path)) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        for conn, stamp, data in reader.messages():
            msg = store.deserialize_cdr(data, conn.msgtype)
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/camera/left/image_rect":
                assert (msg.encoding, msg.step) == ("rgb8", msg.width * 3) and len(msg.data) == msg.step * msg.height
                assert msg.header.frame_id == "camera_left_optical_frame"
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
            if conn.topic == "/camera/right/camera_info":
                fx = msg.k[0]
                assert msg.p[3] < 0 and abs(-msg.p[3] / fx - 0.12) < 1e-6, "P's Tx = -fx·B"
            if conn.topic == "/camera/left/depth_gt":
                depth = np.frombuffer(bytes(msg.data), "<f4").reshape(msg.height, msg.width)
                assert msg.encoding == "32FC1" and np.isfinite(depth).any()
            if conn.topic == "/tf_static":
                assert {t.child_frame_id for t in msg.transforms} == {"camera_left_optical_frame", "camera_right_optical_frame"}
            if conn.topic == "/odom":
                assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    assert counts["/tf_static"] == 1
    frames = counts["/camera/left/image_rect"]
    assert frames > 40 and all(counts[t] == frames for t in TOPICS if t != "/tf_static")


def test_mcap_ros2_support_decodes_every_message(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(record(tmp_path), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        n = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert schema.name == TOPICS[channel.topic]
            n += 1
        assert n > 500
