#!/usr/bin/env python3
"""Writes crates/record/ros2/*.msg: the ROS 2 (Humble) message definitions a ros2-profile
recording embeds as its ros2msg schemas, each with its dependencies in rosbag2's concatenated
form, taken from the `rosbags` package's type store (pip install rosbags).

    python3 tools/ros2_msgdefs.py
"""
import pathlib

from rosbags.typesys import Stores, get_typestore

TYPES = [
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "tf2_msgs/msg/TFMessage",
    "nav_msgs/msg/Odometry",
    "visualization_msgs/msg/MarkerArray",
    "std_msgs/msg/Bool",
]

out = pathlib.Path(__file__).resolve().parents[1] / "crates" / "record" / "ros2"
store = get_typestore(Stores.ROS2_HUMBLE)
for t in TYPES:
    text, _ = store.generate_msgdef(t, ros_version=2)
    (out / (t.replace("/", "__") + ".msg")).write_text(text)
    print(out / (t.replace("/", "__") + ".msg"))
