"""The ROS options of a run: `--rosbag` input (declared with the other inputs), its topics, `--ros2-bag` output.

Parsing imports nothing of `rosbags`; `check_ros_options` runs before anything starts and gives
one-line errors naming the fix (exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from vista_edge.errors import ConfigError


def add_ros_arguments(parser: argparse.ArgumentParser, inputs: argparse._MutuallyExclusiveGroup) -> None:
    inputs.add_argument(
        "--rosbag", metavar="PATH", help="a ROS 1 .bag file or a ROS 2 bag folder (sqlite3 or MCAP; the ros extra)"
    )
    ros = parser.add_argument_group("ROS (no ROS install needed: the ros extra, rosbags)")
    ros.add_argument("--image-topic", metavar="TOPIC", help="--rosbag: the sensor_msgs/Image or CompressedImage topic")
    ros.add_argument(
        "--groundtruth-topic",
        metavar="TOPIC",
        help="--rosbag: PoseStamped, Odometry or tf (/tf:CHILD) ground truth for the live summary's ATE",
    )
    ros.add_argument(
        "--ros2-bag",
        metavar="OUT",
        help="also write a ROS 2 bag (MCAP): odometry, tf, keyframe clouds, optimised poses (for Foxglove, RViz)",
    )


def check_ros_options(args: argparse.Namespace) -> None:
    """Topic options without a bag are one line; the bag target is checked by `check_bag_target`."""
    for option in ("image_topic", "groundtruth_topic"):
        if getattr(args, option, None) and not getattr(args, "rosbag", None):
            flag = "--" + option.replace("_", "-")
            raise ConfigError(f"{flag} names a topic of a bag: give the bag with --rosbag PATH")
    out = getattr(args, "ros2_bag", None)
    if out and getattr(args, "rosbag", None) and Path(out).resolve() == Path(args.rosbag).resolve():
        raise ConfigError("--ros2-bag is the input bag: write the results to another path")
