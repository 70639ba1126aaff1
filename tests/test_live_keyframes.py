"""SlamBackend in live mode: anchors first, deferred work after, versioned snapshots, no keyframe cap."""

from __future__ import annotations

import numpy as np
import pytest
from test_slam_graph import ExactFrontend, frames

from runtime.keyframes.backend import SlamBackend
from runtime.keyframes.job import live_config
from runtime.sources.base import Frame
from vista_edge.geometry import sim3
from vista_edge.slam import SchedulingPolicy, Slam


def live_backend(count: int, max_queued: int = 3, **overrides) -> SlamBackend:
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, **overrides}
    return SlamBackend(Slam(ExactFrontend(count), config, SchedulingPolicy.live()), max_queued=max_queued)


def as_frames(count: int) -> list[Frame]:
    return [Frame(rgb=rgb, timestamp_ns=int(stamp * 1e9), seq=k) for k, (rgb, stamp) in enumerate(frames(count))]


def test_a_keyframe_is_published_after_its_first_pass_and_the_rest_waits():
    backend = live_backend(6)
    snapshots = [backend.take_frame(frame) for frame in as_frames(5)]
    anchors = [s.anchor for s in snapshots if s is not None and s.anchor is not None]
    assert [a.keyframe_id for a in anchors] == [1, 2, 3]  # view 0 gets its pointmap with view 1's pass
    assert backend.backlog == 1 + 2  # the older neighbour passes of views 2 and 3 (neighbor_edge_num 3)
    generations = [s.generation for s in snapshots if s is not None]
    assert generations == sorted(generations) and len(set(generations)) == len(generations)
    while backend.backlog:
        backend.run_deferred()
    assert backend.slam.keyframe_count == 4


def test_anchor_poses_are_sim3_and_the_snapshot_carries_the_newest_keyframes():
    backend = live_backend(12)
    last = None
    for frame in as_frames(12):
        last = backend.take_frame(frame) or last
    scale = sim3.scale(last.anchor.world_T_cam)
    assert last.anchor.world_T_cam.shape == (4, 4) and scale > 0
    assert sorted(last.world_T_keyframes) == list(range(3, 11))  # the newest 8


def test_live_mode_has_no_keyframe_cap(caplog):
    """Past max_view_num a live run keeps making keyframes (the official cap stops a recorded run)."""
    backend = live_backend(30, max_view_num=10)
    anchors = 0
    for frame in as_frames(30):
        snapshot = backend.take_frame(frame)
        anchors += int(snapshot is not None and snapshot.anchor is not None)
        while backend.backlog:
            backend.run_deferred()
    assert anchors == 28 and backend.slam.keyframe_count == 29
    assert "max_view_num" not in caplog.text and "stride mode" not in caplog.text


def test_a_user_yaml_starts_from_the_live_preset(tmp_path):
    yaml = tmp_path / "mine.yaml"
    yaml.write_text("stride: 7\n", encoding="utf-8")
    config = live_config(str(yaml))
    assert config.stride == 7 and config.keyframe_detection == "flow" and config.pgo_every == 100


def test_under_load_extra_neighbour_passes_give_way():
    backend = live_backend(12, max_queued=3)
    for frame in as_frames(12):
        backend.take_frame(frame)
    assert backend.backlog <= 3 and backend.slam.stats().passes_shed > 0


@pytest.mark.slow
def test_a_still_camera_gets_its_first_anchor_and_is_tracked():
    """A drone on its pad: the flow rule alone never makes a second keyframe; live mode does after 0.5 s."""
    from oracle_frontend import OracleAdapter, render_sequence

    from runtime.tracking.live_tracker import LiveTracker

    oracle = OracleAdapter(render_sequence("loop2"))
    backend = SlamBackend(Slam(oracle, live_config(None), SchedulingPolicy.live()))
    still, _ = next(oracle.frames())
    tracker, anchor_at, tracked = LiveTracker(), None, 0
    for k in range(45):  # 1.5 s at 30 Hz
        frame = Frame(rgb=still, timestamp_ns=k * 33_333_333, seq=k)
        snapshot = backend.take_frame(frame)
        result = tracker.track(still, frame.timestamp_ns)
        if snapshot is not None and snapshot.anchor is not None and anchor_at is None:
            anchor_at = k
            tracker.add_anchor(snapshot.anchor)  # starts the odometry from its depth: the next frame is tracked
        tracked += int(not result.lost)
    assert anchor_at is not None and anchor_at <= 16
    assert tracked >= 45 - anchor_at - 2
    assert np.allclose(result.world_T_cam[:3, 3], snapshot_pose(backend), atol=0.05)


def snapshot_pose(backend: SlamBackend) -> np.ndarray:
    from vista_edge.mapping import split_sim3

    return split_sim3(backend.slam.first_node_pose(backend.slam.graph.view_count - 1))[0][:3, 3]
