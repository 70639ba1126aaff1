"""`--ros2-bag OUT` read back with `rosbags`: recorded runs (as they go, after SIGINT) and a live replay.

Counts, stamps, frame names and covariances of every topic; the last pose array equals the output
folder's trajectory and the final map's points equal the folder's confident pixels, thinned.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, write_short_tum
from ros_bags import GROUNDTRUTH_TOPIC, listing, write_bag
from rosbags.highlevel import AnyReader
from scipy.spatial.transform import Rotation

from runtime.cli import main
from runtime.outputs.keyframe_cloud import CLOUD_STEP
from runtime.outputs.ros_messages import TOPIC_TYPES
from runtime.sources.rosbag import RosbagSource
from runtime.stream.frames import BODY_R_CAM_FORWARD

FRAMES = 30
FLU = np.diag([1.0, -1.0, -1.0])


@pytest.fixture(scope="module")
def bag(tmp_path_factory) -> Path:
    folder = write_short_tum(tmp_path_factory.mktemp("tum"), FRAMES)
    return write_bag(tmp_path_factory.mktemp("bag") / "in", folder, "mcap", compressed=True)


@pytest.fixture(scope="module")
def config(tmp_path_factory) -> Path:
    """Stride keyframes with a windowed PGO every 4 keyframes, so pose arrays come during the run too."""
    path = tmp_path_factory.mktemp("config") / "ros.yaml"
    path.write_text("keyframe_detection: stride\nstride: 3\npgo_every: 4\n")
    return path


def read_bag(path: Path) -> dict[str, list]:
    """Every topic's messages (deserialised) with their log times."""
    with AnyReader([path]) as reader:
        assert {name: info.msgtype for name, info in reader.topics.items()} == TOPIC_TYPES
        found: dict[str, list] = {name: [] for name in TOPIC_TYPES}
        for connection, log_ns, raw in reader.messages():
            found[connection.topic].append((log_ns, reader.deserialize(raw, connection.msgtype)))
    return found


def stamp(message) -> int:
    return message.header.stamp.sec * 1_000_000_000 + message.header.stamp.nanosec


def matrix(pose) -> np.ndarray:
    q, p = pose.orientation, pose.position
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q.x, q.y, q.z, q.w]).as_matrix()
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def base_of(world_T_cam: np.ndarray) -> np.ndarray:
    """A camera pose -> the forward-mounted body's pose (FLU), in the SLAM world."""
    cam_T_base = np.eye(4)
    cam_T_base[:3, :3] = BODY_R_CAM_FORWARD.T @ FLU.T
    return world_T_cam @ cam_T_base


def check_frames(found: dict[str, list]) -> None:
    for _, odometry in found["/vista/odometry"]:
        assert (odometry.header.frame_id, odometry.child_frame_id) == ("odom", "base_link")
        covariance = odometry.pose.covariance.reshape(6, 6)
        assert np.all(np.diag(covariance) > 0) and np.array_equal(covariance, np.diag(np.diag(covariance)))
    for (_, tf), (_, odometry) in zip(found["/tf"], found["/vista/odometry"], strict=True):
        links = [(t.header.frame_id, t.child_frame_id) for t in tf.transforms]
        assert links == [("map", "odom"), ("odom", "base_link")]
        assert stamp(tf.transforms[1]) == stamp(odometry)
        moved = tf.transforms[1].transform
        assert [moved.translation.x, moved.translation.y] == [
            odometry.pose.pose.position.x,
            odometry.pose.pose.position.y,
        ]
    ((_, static),) = found["/tf_static"]
    (mount,) = static.transforms
    assert (mount.header.frame_id, mount.child_frame_id) == ("base_link", "camera_optical_frame")
    r = mount.transform.rotation
    assert np.allclose(Rotation.from_quat([r.x, r.y, r.z, r.w]).as_matrix(), FLU @ BODY_R_CAM_FORWARD)
    for _, cloud in found["/vista/keyframes/cloud"] + found["/vista/map/cloud"]:
        assert cloud.header.frame_id == "map" and [f.name for f in cloud.fields] == ["x", "y", "z", "rgb"]
        assert len(cloud.data) == cloud.width * cloud.point_step == cloud.row_step


def folder_points(out: Path) -> np.ndarray:
    """The output folder's confident pixels on the view's thinned grid, as world points (K^-1 [u, v, 1] z s)."""
    depths, confs = np.load(out / "depths.npy"), np.load(out / "confs.npz")
    K, poses, scales = np.load(out / "intrinsics.npy"), np.load(out / "trajectory.npy"), np.load(out / "scales.npy")
    points = []
    for depth, conf, k, pose, scale in zip(depths, confs["confs"], K, poses, scales[:, 0], strict=True):
        v, u = np.mgrid[0:224:CLOUD_STEP, 0:224:CLOUD_STEP]
        z = depth[::CLOUD_STEP, ::CLOUD_STEP].astype(np.float64)
        keep = (conf[::CLOUD_STEP, ::CLOUD_STEP] > float(confs["thres"])) & np.isfinite(z) & (z > 0)
        z = z[keep] * scale
        cam = np.stack([(u[keep] - k[0, 2]) / k[0, 0] * z, (v[keep] - k[1, 2]) / k[1, 1] * z, z], axis=1)
        points.append(cam @ pose[:3, :3].T.astype(np.float64) + pose[:3, 3])
    return np.concatenate(points)


def test_a_recorded_run_writes_every_topic_as_the_output_folder_says(bag: Path, config: Path, tmp_path) -> None:
    out, ros = tmp_path / "out", tmp_path / "ros"
    assert main(["--rosbag", str(bag), "-o", str(out), "--config", str(config), "-q", "--ros2-bag", str(ros)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    found = read_bag(ros)
    keyframes = summary["keyframes"]
    assert keyframes == len(range(1, FRAMES, 3))
    assert len(found["/vista/odometry"]) == len(found["/tf"]) == len(found["/vista/keyframes/cloud"]) == keyframes
    assert len(found["/vista/keyframes/poses"]) == summary["pgo_runs"] >= 2  # windowed runs and the final one
    check_frames(found)
    # stamps: each keyframe's frame's header stamp in the input bag, to the nanosecond
    input_stamps = [frame.timestamp_ns for frame in RosbagSource(bag)]
    assert [stamp(m) for _, m in found["/vista/odometry"]] == input_stamps[1:FRAMES:3]
    assert [log for log, _ in found["/vista/odometry"]] == input_stamps[1:FRAMES:3]
    # the last pose array is the folder's trajectory (relative to keyframe 0: the map is its body)
    poses = np.load(out / "trajectory.npy").astype(np.float64)
    final = [matrix(p) for p in found["/vista/keyframes/poses"][-1][1].poses]
    assert len(final) == keyframes
    expected = [np.linalg.inv(base_of(poses[0])) @ base_of(pose) for pose in poses]
    got = [np.linalg.inv(final[0]) @ pose for pose in final]
    assert np.allclose(got, expected, atol=1e-5)
    # the final map: the folder's confident pixels, thinned, at the folder's poses
    ((_, cloud),) = found["/vista/map/cloud"]
    xyz = np.frombuffer(bytes(cloud.data), np.float32).reshape(-1, 4)[:, :3]
    world = folder_points(out)
    assert cloud.width == len(world) > 0
    map_T_world = final[0] @ np.linalg.inv(base_of(poses[0]))
    assert np.allclose(xyz, world @ map_T_world[:3, :3].T + map_T_world[:3, 3], atol=1e-3)
    # Foxglove's MCAP reader decodes the same messages from the schemas in the file
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: dict[str, int] = {}
    with open(ros / "ros.mcap", "rb") as handle:
        for schema, channel, _, decoded in make_reader(
            handle, decoder_factories=[DecoderFactory()]
        ).iter_decoded_messages():
            assert schema.encoding == "ros2msg" and schema.name == TOPIC_TYPES[channel.topic]
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/vista/odometry":
                assert decoded.child_frame_id == "base_link"
    assert counts == {topic: len(messages) for topic, messages in found.items()}


def test_sigint_mid_run_leaves_a_complete_bag(bag: Path, tmp_path, monkeypatch) -> None:
    frames = RosbagSource.__iter__

    def interrupted(self):
        for frame in frames(self):
            if frame.seq == 12:
                os.kill(os.getpid(), signal.SIGINT)
            yield frame

    monkeypatch.setattr(RosbagSource, "__iter__", interrupted)
    out, ros = tmp_path / "out", tmp_path / "ros"
    assert main(["--rosbag", str(bag), "-o", str(out), "--config", "tumrgbd", "-q", "--ros2-bag", str(ros)]) == 130
    summary = json.loads((out / "summary.json").read_text())
    found = read_bag(ros)
    assert summary["interrupted"] and summary["frames"] < FRAMES
    assert len(found["/vista/odometry"]) == summary["keyframes"] == len(found["/vista/keyframes/cloud"]) >= 3
    assert len(found["/vista/map/cloud"]) == 1 and found["/vista/map/cloud"][0][1].width == len(folder_points(out))


def test_the_bag_target_is_checked_before_anything_starts(bag: Path, tmp_path, capsys) -> None:
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    argv = ["--rosbag", str(bag), "-o", str(tmp_path / "out"), "-q", "--ros2-bag"]
    assert main([*argv, str(taken), "--overwrite"]) == 2
    assert "it is not a bag: choose another path" in capsys.readouterr().err and (taken / "notes.txt").is_file()
    (taken / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    assert main([*argv, str(taken)]) == 2
    assert f"--ros2-bag {taken} exists: --overwrite replaces it" in capsys.readouterr().err
    assert main([*argv, str(tmp_path / "no" / "bag")]) == 2
    assert "does not exist: create it first" in capsys.readouterr().err
    assert main([*argv, str(bag)]) == 2
    assert "--ros2-bag is the input bag" in capsys.readouterr().err
    assert not (tmp_path / "out" / "summary.json").exists()


@pytest.mark.slow
def test_a_live_replay_writes_odometry_per_tracked_frame_and_is_complete_after_sigint(tmp_path) -> None:
    """The rendered flight as a bag, replayed live with the scenes oracle; Ctrl-C once it tracks.

    A quarter of the recorded speed (7.5 Hz), which a loaded machine still keeps up with."""
    from oracle_frontend import render_sequence

    folder = render_sequence("loop2")
    source = write_bag(tmp_path / "flight", folder, "mcap", with_groundtruth=True)
    out, ros = tmp_path / "out", tmp_path / "ros"
    command = [sys.executable, "-m", "runtime.cli", "--rosbag", str(source), "--realtime", "--realtime-speed", "0.25"]
    command += ["-q", "-o", str(out)]
    command += ["--groundtruth-topic", GROUNDTRUTH_TOPIC, "--frontend-factory", "live_factories:loop2_oracle"]
    command += ["--ros2-bag", str(ros)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(REPO / "tests")])}
    process = subprocess.Popen(command, cwd=REPO, env=env, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    poses = out / "live_poses.tum"
    while time.monotonic() < deadline and process.poll() is None:
        if poses.is_file() and len(poses.read_text().splitlines()) > 150:  # ~50 keyframes: windowed PGOs merged
            break
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    summary = json.loads((out / "live_summary.json").read_text())
    found = read_bag(ros)
    check_frames({**found, "/vista/map/cloud": []})
    rows = np.loadtxt(poses)
    odometry = [m for _, m in found["/vista/odometry"]]
    assert len(odometry) == len(rows) == summary["tracked"] > 140  # a message per tracked frame, none for lost ones
    assert np.allclose([stamp(m) * 1e-9 for m in odometry], rows[:, 0], atol=2e-6, rtol=0)  # the recording's clock
    assert set(np.round(rows[:, 0], 4)) <= {round(s * 1e-9, 4) for s, _ in listing(folder)}
    positions = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in odometry])
    assert np.allclose(positions, rows[:, 1:4] @ FLU, atol=2e-6)  # the stream's FRD poses, as FLU
    assert len(found["/vista/keyframes/cloud"]) == summary["anchors_received"] > 5
    assert all(0 < m.width <= (224 // CLOUD_STEP) ** 2 for _, m in found["/vista/keyframes/cloud"])
    arrays = [m for _, m in found["/vista/keyframes/poses"]]
    assert 1 <= len(arrays) < summary["keyframe_process"]["pgo_runs"]  # merged PGOs only: the final one is not here
    assert all(10 <= len(m.poses) <= summary["keyframes"] for m in arrays)
    assert summary["accuracy"]["stream_pairs"] == len(rows)  # the live ATE against the bag's ground-truth topic
    assert summary["ros2_bag"]["messages"] == {topic: len(messages) for topic, messages in found.items()}
    assert summary["ros2_bag"]["dropped"] == 0 and summary["ros2_bag"]["error"] is None
