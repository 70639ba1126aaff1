"""`--rosbag` end to end: bags written by `rosbags` from the sample give the `--tum` run's results exactly.

ROS 1, ROS 2 sqlite3 and ROS 2 MCAP bags, raw (`rgb8`) and compressed (the sample's JPEG bytes),
through the real `vista-edge` entry point; `bag info`; ground truth for `eval`; and every bad bag
as one line with exit 2 — a bag that breaks off mid-run keeps the folder of what was computed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SAMPLE, write_short_tum
from ros_bags import (
    COMPRESSED_TOPIC,
    GROUNDTRUTH_TOPIC,
    IMAGE_TOPIC,
    KINDS,
    BagWriter,
    image_message,
    listing,
    write_bag,
)

from runtime.cli import main

FRAMES = 15
RUN = ["--config", "tumrgbd", "-q"]
SAME_FILES = ("trajectory.npy", "scales.npy", "depths.npy", "intrinsics.npy")


@pytest.fixture(scope="module")
def short_tum(tmp_path_factory) -> Path:
    folder = write_short_tum(tmp_path_factory.mktemp("tum"), FRAMES)
    (folder / "groundtruth.txt").write_text((SAMPLE / "groundtruth.txt").read_text())
    return folder


@pytest.fixture(scope="module")
def tum_run(short_tum: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tum_run") / "out"
    assert main(["--tum", str(short_tum), "-o", str(out), *RUN]) == 0
    return out


@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "compressed"])
@pytest.mark.parametrize("kind", KINDS)
def test_a_bag_run_equals_the_tum_run(kind: str, compressed: bool, short_tum: Path, tum_run: Path, tmp_path) -> None:
    bag = write_bag(tmp_path / "bag", short_tum, kind, compressed=compressed)
    topic = COMPRESSED_TOPIC if compressed else IMAGE_TOPIC
    out = tmp_path / "out"
    assert main(["--rosbag", str(bag), "--image-topic", topic, "-o", str(out), *RUN]) == 0
    keyframes = json.loads((tum_run / "summary.json").read_text())["keyframes"]
    assert keyframes == len(range(1, FRAMES, 3)) == json.loads((out / "summary.json").read_text())["keyframes"]
    for name in SAME_FILES:
        assert np.array_equal(np.load(out / name), np.load(tum_run / name)), name
    assert np.array_equal(np.load(out / "confs.npz")["confs"], np.load(tum_run / "confs.npz")["confs"])
    assert (out / "trajectory_tum.txt").read_text() == (tum_run / "trajectory_tum.txt").read_text()
    assert (out / "pointcloud.ply").read_bytes() == (tum_run / "pointcloud.ply").read_bytes()


def test_the_only_image_topic_needs_no_name_and_view_names_are_stamps(short_tum: Path, tmp_path) -> None:
    bag = write_bag(tmp_path / "bag", short_tum, "mcap")
    assert main(["--rosbag", str(bag), "-o", str(tmp_path / "out"), *RUN]) == 0
    names = list(np.load(tmp_path / "out" / "view_graph.npz", allow_pickle=True)["view_names"])
    stamps = [stamp for stamp, _ in listing(short_tum)[1:FRAMES:3]]
    assert names == [f"{s // 1_000_000_000}.{s % 1_000_000_000:09d}" for s in stamps]


@pytest.mark.parametrize("kind", KINDS)
def test_bag_info_lists_topics_counts_and_rates(kind: str, short_tum: Path, tmp_path, capsys) -> None:
    bag = write_bag(tmp_path / "bag", short_tum, kind, compressed=True, with_groundtruth=True)
    assert main(["bag", "info", str(bag)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{bag}: {'ROS 1' if kind == 'ros1' else 'ROS 2'}, {FRAMES + 150} messages")
    image = next(line for line in lines if COMPRESSED_TOPIC in line).split()
    truth = next(line for line in lines if GROUNDTRUTH_TOPIC in line).split()
    assert image[1:6] == ["sensor_msgs/msg/CompressedImage", str(FRAMES), "30.00", "Hz", "--image-topic"]
    assert truth[1:6] == ["geometry_msgs/msg/PoseStamped", "150", "30.00", "Hz", "--groundtruth-topic"]


def test_eval_against_a_bags_groundtruth_topic_equals_the_tum_file(short_tum: Path, tum_run: Path, tmp_path, capsys):
    bag = write_bag(tmp_path / "bag", short_tum, "sqlite3", with_groundtruth=True)
    estimate = str(tum_run / "trajectory_tum.txt")
    assert main(["eval", str(short_tum / "groundtruth.txt"), estimate, "--json"]) == 0
    from_file = json.loads(capsys.readouterr().out)
    assert main(["eval", str(bag), estimate, "--groundtruth-topic", GROUNDTRUTH_TOPIC, "--json"]) == 0
    from_bag = json.loads(capsys.readouterr().out)
    assert from_bag["pairs"] == from_file["pairs"] == 5
    assert from_bag["ate_rmse"] == pytest.approx(from_file["ate_rmse"], rel=1e-9, abs=1e-12)


def test_tf_and_odometry_groundtruth_topics(short_tum: Path, tmp_path) -> None:
    """The same poses as tf (two child frames: named with /tf:CHILD) and as Odometry read back alike."""
    from runtime.sources.ros_groundtruth import read_groundtruth

    path = tmp_path / "gt"
    bag = BagWriter(path, "mcap")
    bag.add("/tf", "tf2_msgs/msg/TFMessage")
    bag.add("/odom", "nav_msgs/msg/Odometry")
    types = bag.types()
    poses = [
        (1_700_000_000_000_000_000 + k * 10_000_000, [0.1 * k, 0.2, -0.3 * k, 0.0, 0.0, 0.6, 0.8]) for k in range(4)
    ]
    for stamp, (x, y, z, qx, qy, qz, qw) in poses:
        rotation = types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
        links = [
            types["geometry_msgs/msg/TransformStamped"](
                header=bag.header(stamp, "world"),
                child_frame_id=child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](x=x + offset, y=y, z=z), rotation=rotation
                ),
            )
            for child, offset in (("body", 0.0), ("other", 5.0))
        ]
        bag.write("/tf", stamp, types["tf2_msgs/msg/TFMessage"](transforms=links))
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z), orientation=rotation
        )
        covariance = types["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36))
        twist = types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](
                linear=types["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
                angular=types["geometry_msgs/msg/Vector3"](x=0, y=0, z=0),
            ),
            covariance=np.zeros(36),
        )
        odometry = types["nav_msgs/msg/Odometry"](
            header=bag.header(stamp, "world"), child_frame_id="body", pose=covariance, twist=twist
        )
        bag.write("/odom", stamp, odometry)
    bag.close()
    from_tf = read_groundtruth(path, "/tf:body")
    from_odometry = read_groundtruth(path, "/odom")
    assert np.array_equal(from_tf.timestamps, from_odometry.timestamps) and len(from_tf.timestamps) == 4
    assert np.allclose(from_tf.world_T_cam, from_odometry.world_T_cam)
    assert np.allclose(from_tf.world_T_cam[:, :3, 3], [p[:3] for _, p in poses])
    with pytest.raises(Exception, match=r"/tf:CHILD \(child frames: body, other\)"):
        read_groundtruth(path, "/tf")


def broken_bag(tmp_path: Path, short_tum: Path) -> Path:
    """Five good frames, then one whose data is too short for its size."""
    bag = write_bag(tmp_path / "broken", short_tum, "sqlite3", frames=lambda rows: rows[:12])
    writer = BagWriter(tmp_path / "rewritten", "sqlite3")
    writer.add(IMAGE_TOPIC, "sensor_msgs/msg/Image")
    from runtime.sources.rosbag import RosbagSource

    for k, frame in enumerate(RosbagSource(bag)):
        message = image_message(writer, frame.timestamp_ns, frame.rgb)
        if k == 10:
            message.data = message.data[:100]
        writer.write(IMAGE_TOPIC, frame.timestamp_ns, message)
    writer.close()
    return tmp_path / "rewritten"


def test_a_bag_that_breaks_off_keeps_what_was_computed(short_tum: Path, tmp_path, capsys) -> None:
    bag = broken_bag(tmp_path, short_tum)
    out = tmp_path / "out"
    assert main(["--rosbag", str(bag), "-o", str(out), *RUN]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "frame 10" in err[-1] and "malformed" in err[-1] and len(err[-1].splitlines()) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == 10 and summary["keyframes"] == len(range(1, 10, 3))
    assert np.load(out / "trajectory.npy").shape == (summary["keyframes"], 4, 4)


def truncated(bag: Path) -> Path:
    files = [bag] if bag.is_file() else [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    for path in files:
        path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    return bag


def empty_bag(tmp_path: Path) -> Path:
    writer = BagWriter(tmp_path / "empty", "mcap")
    writer.add(IMAGE_TOPIC, "sensor_msgs/msg/Image")
    writer.close()
    return tmp_path / "empty"


def odd_encoding_bag(tmp_path: Path, short_tum: Path) -> Path:
    writer = BagWriter(tmp_path / "odd", "mcap")
    writer.add(IMAGE_TOPIC, "sensor_msgs/msg/Image")
    message = image_message(writer, 1_700_000_000_000_000_000, np.zeros((8, 8, 3), np.uint8))
    message.encoding = "yuv422"
    writer.write(IMAGE_TOPIC, 1_700_000_000_000_000_000, message)
    writer.close()
    return tmp_path / "odd"


@pytest.mark.parametrize(
    ("make", "extra", "fragment"),
    [
        (lambda t, s: write_bag(t / "b", s, "ros1"), ["--image-topic", "/nope"], "/nope: not in"),
        (lambda t, s: write_bag(t / "b", s, "mcap"), ["--image-topic", "/nope"], "its image topics: /camera/image_raw"),
        (
            lambda t, s: write_bag(t / "b", s, "mcap", with_groundtruth=True),
            ["--image-topic", GROUNDTRUTH_TOPIC],
            "is geometry_msgs/msg/PoseStamped, not",
        ),
        (lambda t, s: write_bag(t / "b", s, "mcap"), ["--groundtruth-topic", "/gt"], "--groundtruth-topic /gt: not"),
        (lambda t, s: odd_encoding_bag(t, s), [], "'yuv422' is not supported"),
        (lambda t, s: truncated(write_bag(t / "b", s, "ros1")), [], "damaged or truncated"),
        (lambda t, s: truncated(write_bag(t / "b", s, "mcap")), [], "damaged or truncated"),
        (lambda t, s: truncated(write_bag(t / "b", s, "sqlite3")), [], "damaged or truncated"),
        (lambda t, s: empty_bag(t), [], "holds no messages"),
        (lambda t, s: t / "missing", [], "no such file or folder"),
    ],
    ids=[
        "topic-ros1",
        "topic-mcap",
        "not-an-image",
        "gt-topic",
        "encoding",
        "trunc-ros1",
        "trunc-mcap",
        "trunc-sqlite",
        "empty",
        "missing",
    ],
)
def test_bad_bags_are_one_line_and_exit_2(make, extra, fragment, short_tum: Path, tmp_path, capsys) -> None:
    bag = make(tmp_path, short_tum)
    out = tmp_path / "out"
    assert main(["--rosbag", str(bag), *extra, "-o", str(out), *RUN]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert fragment in err[-1] and err[-1].startswith("vista-edge: error:")
    assert not (out / "summary.json").exists()  # refused before the model loaded


def test_bag_info_of_a_missing_or_damaged_bag_is_one_line(short_tum: Path, tmp_path, capsys) -> None:
    assert main(["bag", "info", str(tmp_path / "none")]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    assert main(["bag", "info", str(truncated(write_bag(tmp_path / "b", short_tum, "mcap")))]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged or truncated" in err[0]


def test_topic_options_need_a_bag(capsys) -> None:
    assert main(["--tum", "x", "--image-topic", "/a", *RUN]) == 2
    assert "give the bag with --rosbag" in capsys.readouterr().err


def test_without_the_ros_extra_both_options_name_the_install(short_tum: Path, tmp_path, monkeypatch, capsys) -> None:
    bag = write_bag(tmp_path / "bag", short_tum, "mcap")
    for name in ("rosbags", "rosbags.highlevel", "rosbags.rosbag2", "rosbags.typesys"):
        monkeypatch.setitem(sys.modules, name, None)  # as if not installed: importing it raises ImportError
    assert main(["--rosbag", str(bag), "-o", str(tmp_path / "a"), *RUN]) == 2
    assert "needs the ros extra: pip install 'vista-edge[ros]'" in capsys.readouterr().err
    assert main(["--tum", str(short_tum), "-o", str(tmp_path / "b"), "--ros2-bag", str(tmp_path / "r"), *RUN]) == 2
    assert "--ros2-bag needs the ros extra: pip install 'vista-edge[ros]'" in capsys.readouterr().err


def test_a_frame_whose_stamp_does_not_grow_is_skipped_and_counted(short_tum: Path, tmp_path, capsys) -> None:
    from runtime.sources.rosbag import RosbagSource

    bag = write_bag(tmp_path / "bag", short_tum, "sqlite3", frames=lambda rows: [*rows[:5], rows[4], *rows[5:8]])
    source = RosbagSource(bag)
    stamps = [frame.timestamp_ns for frame in source]
    assert stamps == [stamp for stamp, _ in listing(short_tum)[:8]] and source.skipped_stamps == 1
    assert main(["--rosbag", str(bag), "-o", str(tmp_path / "out"), "--config", "tumrgbd"]) == 0
    assert "warning: 1 frames skipped: their header stamp did not grow" in capsys.readouterr().err
