"""Tracking refuses a keyframe whose estimated intrinsics no camera has (a random or wrong model)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
from conftest import EUROC_MICRO, TINY_MODEL
from hypothesis import given
from hypothesis import strategies as st

from runtime.tracking.anchor import MAX_FOV_DEG, MIN_FOV_DEG, KeyframeAnchor, implausible_intrinsics
from runtime.tracking.live_tracker import LiveTracker
from vista_edge.frontend import IMAGE_SIZE


def K_of(fx: float, fy: float | None = None) -> np.ndarray:
    return np.array([[fx, 0, IMAGE_SIZE / 2], [0, fx if fy is None else fy, IMAGE_SIZE / 2], [0, 0, 1]])


def focal_for(fov_deg: float) -> float:
    return 0.5 * IMAGE_SIZE / math.tan(math.radians(fov_deg) / 2)


def anchor_with(K: np.ndarray, keyframe_id: int = 0) -> KeyframeAnchor:
    size = (IMAGE_SIZE, IMAGE_SIZE)
    return KeyframeAnchor(
        keyframe_id=keyframe_id,
        grey=np.zeros(size, np.uint8),
        depth=np.ones(size, np.float32),
        conf=np.full(size, 2.0, np.float32),
        K=K,
        world_T_cam=np.eye(4),
        capture_ns=0,
    )


@given(st.floats(MIN_FOV_DEG + 1, MAX_FOV_DEG - 1), st.floats(0.99, 1.01))
def test_every_camera_between_telephoto_and_fisheye_is_plausible(fov_deg, aspect):
    fx = focal_for(fov_deg)
    assert implausible_intrinsics(K_of(fx, fx * aspect)) is None


@given(st.floats(-1e4, 0.0))
def test_a_focal_length_of_zero_or_below_is_refused(fx):
    assert "focal length" in implausible_intrinsics(K_of(fx))


def test_fields_of_view_no_lens_has_are_refused():
    assert "field of view" in implausible_intrinsics(K_of(focal_for(MAX_FOV_DEG + 5)))
    assert "field of view" in implausible_intrinsics(K_of(focal_for(MIN_FOV_DEG - 5)))
    assert implausible_intrinsics(K_of(float("nan"))) is not None


def test_the_tracker_takes_nothing_from_a_refused_keyframe():
    tracker = LiveTracker()
    tracker.track(np.zeros((240, 320, 3), np.uint8), 0)
    tracker.add_anchor(anchor_with(K_of(-10.0), keyframe_id=3))
    assert 3 not in tracker.anchors and "focal length -10" in tracker.refused[3]
    assert tracker.odometry.K is None  # its intrinsics were not taken either
    tracker.add_anchor(anchor_with(K_of(focal_for(60.0)), keyframe_id=4))
    assert 4 in tracker.anchors and 4 not in tracker.refused and tracker.odometry.K is not None


def test_the_tiny_model_on_a_still_camera_streams_lost_frames_and_says_why(tmp_path):
    """Random weights moved a still camera's pose metres at quality 100 (issue 11, item 4): now none is good."""
    out = tmp_path / "out"
    command = [sys.executable, "-m", "runtime.cli", "--euroc", str(EUROC_MICRO), "--realtime"]
    command += ["--model", str(TINY_MODEL), "--udp-json", "127.0.0.1:9", "-o", str(out)]
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "live_summary.json").read_text())
    assert summary["tracked"] == 0 and summary["lost"] == summary["frames"] > 0
    assert summary["anchors_refused_intrinsics"] >= 1
    warnings = [line for line in done.stderr.splitlines() if "which no camera has" in line]
    assert len(warnings) == 1 and "export your trained one" in warnings[0]
