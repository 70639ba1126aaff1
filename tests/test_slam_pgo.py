"""Node / edge bookkeeping against the real backend, PGO windows with loop nodes, background PGO."""

from __future__ import annotations

import numpy as np
import pytest
from test_slam_graph import ExactFrontend, frames

from vista_edge.posegraph import PoseGraph
from vista_edge.slam import SchedulingPolicy, Slam


class RecordingGraph(PoseGraph):
    """The real backend, remembering every edge and every optimise call."""

    def __init__(self) -> None:
        super().__init__()
        self.pose_edges: list[tuple[int, int, bool]] = []
        self.scale_edges: list[tuple[int, int]] = []
        self.optimize_calls: list[list[int] | None] = []

    def add_pose_edge(self, a, b, b_T_a, conf, loop=False):
        self.pose_edges.append((a, b, loop))
        return super().add_pose_edge(a, b, b_T_a, conf, loop)

    def add_scale_edge(self, a, b, scale, conf):
        self.scale_edges.append((a, b))
        return super().add_scale_edge(a, b, scale, conf)

    def optimize(self, free=None, params=None, **overrides):
        self.optimize_calls.append(None if free is None else sorted(free))
        return super().optimize(free, params, **overrides)


class FixedLoops:
    """A loop detector stand-in proposing fixed partners for chosen views."""

    def __init__(self, loops: dict[int, list[int]]) -> None:
        self.loops = loops

    def add_keyframe(self, view_id, grey_u8, encoded_view) -> None:
        pass

    def candidates(self, view_id: int) -> list[int]:
        return self.loops.get(view_id, [])


@pytest.fixture
def recording(monkeypatch) -> list[RecordingGraph]:
    made: list[RecordingGraph] = []

    def make() -> RecordingGraph:
        made.append(RecordingGraph())
        return made[-1]

    monkeypatch.setattr(Slam, "_make_backend", staticmethod(make))
    return made


def _run(count: int, loops: dict[int, list[int]] | None = None, **overrides) -> Slam:
    background = overrides.pop("bg", False)
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, **overrides}
    slam = Slam(ExactFrontend(count), config, SchedulingPolicy.recorded(background_pgo=background), total_frames=count)
    if loops:
        slam.loop_detector = FixedLoops(loops)
    for rgb, stamp in frames(count):
        slam.step(rgb, stamp)
    slam.finish()
    return slam


def test_nodes_and_edges_follow_the_official_order(recording) -> None:
    slam = _run(4, neighbor_edge_num=2)  # views 0, 1, 2
    graph = recording[0]
    # pass (1,0): node 0 = view 1, node 1 = view 0; pass (2,0): nodes 2 (view 2), 3 (view 0);
    # pass (2,1): nodes 4 (view 2), 5 (view 1)
    assert [graph.view(n) for n in range(graph.num_nodes)] == [1, 0, 2, 0, 2, 1]
    assert graph.pose_edges == [(0, 1, False), (2, 3, False), (4, 5, False)]
    assert graph.scale_edges == [(3, 1), (4, 2), (5, 0)]  # later node -> the view's first node
    assert np.allclose(graph.pose(1), np.eye(4), atol=1e-6)  # view 0 starts at identity
    assert slam.graph.views[2].nodes == [2, 4]


def test_windowed_pgo_keeps_loop_nodes_free(recording) -> None:
    slam = _run(12, loops={8: [1]}, neighbor_edge_num=1, pgo_every=3)
    graph = recording[0]
    # PGO at 3, 6, 9 views, then the final full one; at 9 views the window starts at view 3
    assert len(graph.optimize_calls) == 4 and graph.optimize_calls[-1] is None
    at_nine = set(graph.optimize_calls[2])
    existing = slam.graph.views[9].nodes[0]  # the first node made after that PGO
    window = {n for v in range(3, 9) for n in slam.graph.views[v].nodes if n < existing}
    loop_view_nodes = set(slam.graph.views[1].nodes)
    assert loop_view_nodes and not loop_view_nodes & window
    assert at_nine == window | loop_view_nodes
    assert any(loop for *_, loop in graph.pose_edges)
    assert slam.stats().loops_accepted == 1 and slam.loop_edges() == [(8, 1)]


def test_background_pgo_matches_the_synchronous_result(recording) -> None:
    sync = _run(14, pgo_every=4)
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, "pgo_every": 4}
    background = Slam(ExactFrontend(14), config, SchedulingPolicy.recorded(background_pgo=True), total_frames=14)
    for rgb, stamp in frames(14):
        background.step(rgb, stamp)
        background.pgo.wait()  # each windowed run is merged before the next frame
    assert background.stats().pgo_runs == 3  # runs during the sequence, not only the final full one
    background.finish()
    assert np.allclose(sync.trajectory()[1], background.trajectory()[1], atol=1e-6)


def test_a_refused_background_pgo_is_retried_and_counted_only_when_merged(recording, monkeypatch) -> None:
    """A PGO due while the worker is busy is not reported as done: it starts once the worker is free."""
    import threading

    from vista_edge.posegraph import async_optimizer

    release, submitted = threading.Event(), []

    def slow(snapshot, params):
        submitted.append(int(snapshot.free.sum()))
        release.wait(10.0)
        return async_optimizer.optimize_snapshot.__wrapped__(snapshot, params)

    slow.__wrapped__ = async_optimizer.optimize_snapshot
    monkeypatch.setattr(async_optimizer, "optimize_snapshot", slow)
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, "pgo_every": 2}
    slam = Slam(ExactFrontend(8), config, SchedulingPolicy.recorded(background_pgo=True), total_frames=8)
    slam.loop_detector = FixedLoops({})
    for rgb, stamp in list(frames(8))[:5]:  # runs due at views 2 and 4: the second finds the first still running
        slam.step(rgb, stamp)
    assert len(submitted) == 1 and slam.stats().pgo_runs == 0 and slam.stats().loops_merged == 0
    release.set()
    slam.pgo.wait()
    assert slam.stats().pgo_runs == 1
    rgb, stamp = list(frames(8))[5]
    slam.step(rgb, stamp)  # the refused run starts now
    slam.pgo.wait()
    assert len(submitted) == 2 and slam.stats().pgo_runs == 2
    slam.finish()


def test_loops_count_as_merged_only_with_the_pgo_result_that_covers_them(recording) -> None:
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, "pgo_every": 5}
    slam = Slam(ExactFrontend(12), config, SchedulingPolicy.recorded(background_pgo=True), total_frames=12)
    slam.loop_detector = FixedLoops({6: [1]})
    merged_after = []
    for rgb, stamp in frames(12):
        slam.step(rgb, stamp)
        slam.pgo.wait()
        merged_after.append(slam.stats().loops_merged)
    assert slam.stats().loops_accepted == 1
    # the loop (6, 1) is accepted at view 6 (frame 7); the PGO that covers it runs at view 9 (frame 10)
    assert merged_after == [0] * 10 + [1, 1]
    slam.finish()


def test_pgo_false_never_builds_a_backend(recording) -> None:
    slam = _run(6, pgo=False)
    assert recording == [] and slam.stats().pgo_runs == 0


def test_ctrl_c_inside_a_pass_keeps_the_finished_keyframes(recording) -> None:
    class InterruptingFrontend(ExactFrontend):
        def associate(self, view_i, view_j, *, min_pose_conf=None):
            if (view_i.index, view_j.index) == (6, 5):  # the last neighbour pass of view 5 (frame 6)
                raise KeyboardInterrupt
            return super().associate(view_i, view_j, min_pose_conf=min_pose_conf)

    slam = Slam(InterruptingFrontend(10), {"keyframe_detection": "stride", "stride": 1, "loop_closure": False})
    with pytest.raises(KeyboardInterrupt):
        for rgb, stamp in frames(10):
            slam.step(rgb, stamp)
    slam.finish()
    timestamps, poses = slam.trajectory()
    assert slam.keyframe_count == 5 and poses.shape == (5, 4, 4) and len(timestamps) == 5
    assert sorted(slam.view_graph()) == list(range(5))
    assert np.all(np.isfinite(poses))
