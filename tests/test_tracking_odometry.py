"""The visual odometry on real rendered frames: it starts, tracks and recovers by itself; anchors only correct it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import REPO
from oracle_frontend import EDGE_TRIM, render_sequence  # also puts the scenes tool on the path

from runtime.tracking.anchor import KeyframeAnchor
from runtime.tracking.live_tracker import LiveTracker
from runtime.tracking.odometry import Odometry
from vista_edge.evaluation import umeyama
from vista_edge.formats.tum import read_tum
from vista_edge.preprocess import crop_resize, grey

SAMPLE = REPO / "samples" / "loop2_short"  # 150 rendered frames, one lap in 5 s (twice loop2's speed)
K_SAMPLE = np.array([[262.5, 0.0, 159.5], [0.0, 262.5, 119.5], [0.0, 0.0, 1.0]])  # its intrinsics.txt
FRAME_NS = 33_333_333


def sample_frames() -> list[tuple[int, np.ndarray]]:
    rows = [line.split() for line in (SAMPLE / "rgb.txt").read_text().splitlines() if not line.startswith("#")]
    return [(round(float(t) * 1e9), cv2.imread(str(SAMPLE / name), cv2.IMREAD_GRAYSCALE)) for t, name in rows]


def sample_truth() -> dict[int, np.ndarray]:
    truth = read_tum(SAMPLE / "groundtruth.txt")
    return {round(t * 1e9): xyz for t, xyz in zip(truth.timestamps, truth.positions_xyz, strict=True)}


def ate(estimated: dict[int, np.ndarray], truth: dict[int, np.ndarray]) -> float:
    stamps = sorted(estimated)
    a, b = np.array([estimated[t] for t in stamps]), np.array([truth[t] for t in stamps])
    fit = umeyama(a, b, with_scale=True)
    return float(np.sqrt(np.mean(np.sum((fit.apply(a) - b) ** 2, axis=1))))


def run_odometry(blackout: range = range(0)) -> tuple[Odometry, dict[int, np.ndarray], list[int]]:
    odometry, centres, lost = Odometry(), {}, []
    odometry.K = K_SAMPLE
    for k, (stamp, image) in enumerate(sample_frames()):
        frame = odometry.step(np.zeros_like(image) if k in blackout else image, stamp)
        if frame.cam_T_world is None:
            lost.append(k)
        else:
            assert np.all(np.isfinite(frame.cam_T_world))  # a pose is a pose, never NaN
            centres[stamp] = -frame.cam_T_world[:3, :3].T @ frame.cam_T_world[:3, 3]
    return odometry, centres, lost


def test_the_odometry_starts_from_the_images_alone_and_tracks_a_fast_loop() -> None:
    odometry, centres, lost = run_odometry()
    assert max(lost) < 10  # a two-view start within the first third of a second, no anchor needed
    assert len(centres) >= 140 and odometry.restarts == 0
    assert odometry.keyframes_made >= 10  # its own keyframes: the window moves with the camera
    assert ate(centres, sample_truth()) < 0.05  # one Sim(3) over the whole lap, in metres


def test_a_blackout_ends_in_tracking_again_not_in_a_spiral_of_losses() -> None:
    """Five black frames: every track dies (the old tracker then waited for an anchor forever)."""
    odometry, _, lost = run_odometry(blackout=range(60, 65))
    assert set(range(60, 65)) <= set(lost)
    back = min(k for k in range(65, 150) if k not in lost)
    assert back <= 75  # tracking again within a third of a second of the images' return
    assert not [k for k in lost if k > back + 2]  # and it stays tracked
    assert odometry.restarts + odometry.bridged + odometry.relocalisations >= 1


@pytest.mark.slow
@pytest.mark.parametrize("flight", ["loop2", "pans"])
def test_late_anchors_correct_the_odometry_in_metres(flight: str) -> None:
    """Exact keyframes 24 frames late (an int8 anchor's latency): tracked from the first anchor on, in metres."""
    from oracle import OracleFrontend

    folder = render_sequence(flight) if flight == "loop2" else rendered(flight)
    oracle = OracleFrontend(str(folder), seed=0, edge=EDGE_TRIM)
    tracker, waiting, estimated, truth = LiveTracker(), [], {}, {}
    count = min(len(oracle.seq), 300)
    for k in range(count):
        rgb = oracle.seq.rgb(k)
        if k % 18 == 0:
            waiting.append((k + 24, anchor(oracle, k, rgb)))
        for due, late in list(waiting):
            if due <= k:
                tracker.add_anchor(late)
                waiting.remove((due, late))
        result = tracker.track(rgb, k * FRAME_NS)
        if not result.lost:
            estimated[k], truth[k] = result.world_T_cam[:3, 3], oracle.seq.pose(k)[:3, 3]
    assert min(estimated) <= 26 and len(estimated) >= count - 30  # from the first anchor on, every frame
    positions = np.array([estimated[k] for k in sorted(estimated)])
    reference = np.array([truth[k] for k in sorted(estimated)])
    assert np.sqrt(np.mean(np.sum((positions - reference) ** 2, axis=1))) < 0.08  # no fit: the anchors' metres


@pytest.mark.slow
def test_weak_passes_do_not_correct_and_never_wipe_the_map() -> None:
    """Anchors whose pass is weak (pose confidence 0.2) give no correction; the odometry goes on regardless."""
    from oracle import OracleFrontend

    oracle = OracleFrontend(str(render_sequence("loop2")), seed=0, edge=EDGE_TRIM)
    tracker, tracked = LiveTracker(), 0
    for k in range(200):
        rgb = oracle.seq.rgb(k)
        if k == 24:
            tracker.add_anchor(anchor(oracle, 0, oracle.seq.rgb(0)))
        elif k > 24 and k % 6 == 0:  # many anchors, none trusted (the old tracker wiped its map after 4)
            tracker.add_anchor(anchor(oracle, k - 5, oracle.seq.rgb(k - 5), pose_conf=0.2, shift_m=0.5))
        tracked += int(not tracker.track(rgb, k * FRAME_NS).lost)
    assert tracker.untrusted >= 25 and tracked >= 170
    assert tracker.odometry.restarts == 0 and len(tracker.alignment._samples) == 1


def anchor(oracle, k: int, rgb: np.ndarray, pose_conf: float = 0.95, shift_m: float = 0.0) -> KeyframeAnchor:
    out = oracle(k, k + 1)
    pose = oracle.seq.pose(k).copy()
    pose[:3, :3] /= float(out["gt"]["scale"])  # the pass's units -> metres
    pose[:3, 3] += shift_m  # a wrong place: it must not matter when the pass is weak
    depth = out["pts3d_i"][..., 2].astype(np.float32)
    return KeyframeAnchor(
        k, grey(crop_resize(rgb)), depth, out["conf_i"], out["K"], pose, k * FRAME_NS, pose_conf=pose_conf
    )


def rendered(name: str) -> Path:
    """A benchmark flight (rendered into the scenes cache on first use, ~3-6 min)."""
    import sys

    sys.path.insert(0, str(REPO / "benchmarks"))
    from live import flight_sequence

    return flight_sequence(name)
