"""Retired keyframes live on disk: a spilled run gives the same keyframes and outputs, streamed PLY is identical."""

from __future__ import annotations

import dataclasses
import io

import numpy as np
from test_slam_graph import ExactFrontend, frames

from vista_edge.outputs import collect_results
from vista_edge.pointcloud import keyframe_points, write_keyframes_ply, write_ply
from vista_edge.slam import SchedulingPolicy, Slam
from vista_edge.spill import Spill, Spilled, resolve


def run(spill: Spill | None) -> Slam:
    config = {"keyframe_detection": "stride", "stride": 1, "loop_closure": False, "pgo_every": 4}
    policy = dataclasses.replace(SchedulingPolicy.live(), active_views=5)
    slam = Slam(ExactFrontend(24), config, policy, spill=spill)
    for rgb, stamp in frames(24):
        slam.step(rgb, stamp)
        while slam.deferred_units:
            slam.run_deferred()
    slam.finish()
    return slam


def test_a_spilled_run_keeps_every_keyframe_and_output(tmp_path):
    spill = Spill(tmp_path, ".out.vista-staging-keyframes-")
    spilled, in_ram = run(spill), run(None)
    assert isinstance(spilled.keyframes[0].image_rgb, Spilled) and isinstance(spilled.graph.views[0].first, Spilled)
    assert not isinstance(spilled.keyframes[-1].image_rgb, Spilled)  # the active window stays in RAM
    for view in range(spilled.keyframe_count):
        a, b = spilled.keyframe(view), in_ram.keyframe(view)
        assert np.array_equal(a.image_rgb, b.image_rgb) and np.array_equal(a.depth, b.depth)
        assert np.allclose(a.world_T_cam_sim3, b.world_T_cam_sim3)
    ours = collect_results(spilled, [], {}, allocate=spill.scratch)
    theirs = collect_results(in_ram, [], {})
    assert isinstance(ours.depths, np.memmap)
    assert np.array_equal(ours.depths, theirs.depths) and np.array_equal(ours.images_rgb, theirs.images_rgb)
    spill.close()
    assert not spill.folder.exists()


def test_spill_round_trip_and_resolve(tmp_path):
    spill = Spill(tmp_path, "s-")
    value = {"tokens": np.arange(12.0).reshape(3, 4)}
    handle = spill.keep(value)
    assert spill.keep(handle) is handle
    assert np.array_equal(resolve(handle)["tokens"], value["tokens"]) and resolve(value) is value


def test_streamed_ply_is_the_same_file():
    rng = np.random.default_rng(0)
    n = 3
    depths = rng.uniform(1, 3, (n, 224, 224)).astype(np.float32)
    confs = rng.uniform(1, 8, (n, 224, 224)).astype(np.float32)
    images = rng.integers(0, 255, (n, 224, 224, 3), dtype=np.uint8)
    K = np.tile(np.array([[200.0, 0, 112], [0, 200.0, 112], [0, 0, 1]]), (n, 1, 1))
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, 3] = rng.normal(size=(n, 3))
    scales = rng.uniform(0.5, 2, (n, 1))
    whole, streamed = io.BytesIO(), io.BytesIO()
    parts = [keyframe_points(*keyframe, 4.2) for keyframe in zip(depths, scales, K, poses, confs, images, strict=True)]
    write_ply(whole, np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
    write_keyframes_ply(streamed, depths, scales, K, poses, confs, images, 4.2)
    assert whole.getvalue() == streamed.getvalue() and len(whole.getvalue()) > 1000


def test_a_full_disk_keeps_values_in_memory(tmp_path, monkeypatch, caplog):
    """A failed spill write must not stop the flight: the value stays in RAM, and so do later ones."""
    spill = Spill(tmp_path, "s-")
    real_open = open

    def full(path, mode="r", *args, **kwargs):
        if "w" in mode and str(path).startswith(str(spill.folder)):
            raise OSError(27, "File too large")
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr("builtins.open", full)
    monkeypatch.setattr(np.lib.format, "open_memmap", lambda *a, **k: (_ for _ in ()).throw(OSError(28, "No space")))
    value = np.arange(5)
    assert spill.keep(value) is value and spill.full
    assert spill.keep(value + 1)[0] == 1  # no further write tried
    scratch = spill.scratch((2, 3), np.float32)
    assert scratch.shape == (2, 3) and not isinstance(scratch, np.memmap)
    assert "cannot retire keyframes" in caplog.text and not list(spill.folder.iterdir())
    spill.close()
