"""Tracking alone against keyframe latency: how late may a keyframe arrive before frames are lost?

The frame tracker (`runtime.live.tracking.FrameTracker`) runs over a rendered flight with a
keyframe every `--every` frames from the scenes oracle (its pointmap, exact pose), each handed to
the tracker `D` frames after its capture — the anchor latency of the live loop without anything
else of it (no keyframe process, no pose graph, no CPU load). Printed per latency: frames
tracked and the Sim(3)-aligned ATE of the tracked poses; D = 0 is the baseline of the same run.

Usage: .venv/bin/python benchmarks/tracking_latency.py [--flight loop2] [--every 18] [--latencies 0,6,12,18]
"""

from __future__ import annotations

import argparse

import numpy as np
from live import flight_sequence

FRAME_NS = 33_333_333


def run(folder: str, every: int, latency: int) -> tuple[float, float]:
    """(tracked fraction, ATE m) of one pass over the flight."""
    from oracle import OracleFrontend
    from oracle_frontend import EDGE_TRIM

    from runtime.live.anchor import KeyframeAnchor
    from runtime.live.tracking import FrameTracker
    from vista_edge.evaluation import umeyama
    from vista_edge.preprocess import crop_resize, grey

    oracle = OracleFrontend(folder, seed=0, edge=EDGE_TRIM)
    tracker, waiting, estimated, truth = FrameTracker(), [], [], []
    count = len(oracle.seq)
    for k in range(count):
        view = grey(crop_resize(oracle.seq.rgb(k)))
        if k % every == 0 and k + 1 < count:
            out = oracle(k, k + 1)
            pose = oracle.seq.pose(k).copy()
            pose[:3, :3] /= float(out["gt"]["scale"])  # the pass's units -> metres
            depth = out["pts3d_i"][..., 2].astype(np.float32)
            waiting.append((k + latency, KeyframeAnchor(k, view, depth, out["conf_i"], out["K"], pose, k * FRAME_NS)))
        result = tracker.track(view, k * FRAME_NS)
        ready = [anchor for due, anchor in waiting if due <= k]
        for anchor in ready:
            if anchor.keyframe_id not in tracker.anchors:
                tracker.add_anchor(anchor)
        for anchor in reversed(ready):
            switched = tracker.hand_over(anchor.keyframe_id, view)
            if switched is not None:
                result = switched
                waiting = [(due, a) for due, a in waiting if a.keyframe_id > anchor.keyframe_id]
                break
        if result.lost and tracker.anchors and k % 3 == 0:
            result = tracker.relocalise(view, k * FRAME_NS)
        if not result.lost:
            estimated.append(result.world_T_cam[:3, 3])
            truth.append(oracle.seq.pose(k)[:3, 3])
    estimated, truth = np.array(estimated), np.array(truth)
    alignment = umeyama(estimated, truth, with_scale=True)
    ate = float(np.sqrt(np.mean(np.sum((alignment.apply(estimated) - truth) ** 2, axis=1))))
    return len(estimated) / count, ate


def track_survival(folder: str, span: int, corners: int = 220) -> list[int]:
    """Of `corners` LK tracks started every `span` frames, how many live `span` frames (forward-backward checked)."""
    import cv2
    from seqio import Sequence

    from vista_edge.preprocess import crop_resize, grey

    sequence = Sequence(folder)
    views = [grey(crop_resize(sequence.rgb(k))) for k in range(len(sequence))]
    lk = {"winSize": (21, 21), "maxLevel": 3}
    alive_counts = []
    for start in range(0, len(views) - span, span):
        uv = cv2.goodFeaturesToTrack(views[start], corners, 0.005, 7).reshape(-1, 2).astype(np.float32)
        alive = np.ones(len(uv), bool)
        for k in range(start + 1, start + span + 1):
            forward, ok, _ = cv2.calcOpticalFlowPyrLK(views[k - 1], views[k], uv.reshape(-1, 1, 2), None, **lk)
            back, ok_back, _ = cv2.calcOpticalFlowPyrLK(views[k], views[k - 1], forward, None, **lk)
            forward = forward.reshape(-1, 2)
            error = np.linalg.norm(back.reshape(-1, 2) - uv, axis=1)
            inside = np.all((forward >= 0) & (forward <= views[k].shape[0] - 1), axis=1)
            alive &= (ok.ravel() == 1) & (ok_back.ravel() == 1) & (error < 2.0) & inside
            uv = forward
        alive_counts.append(int(alive.sum()))
    return alive_counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flight", default="loop2")
    parser.add_argument("--every", type=int, default=18, help="frames between keyframes")
    parser.add_argument("--latencies", default="0,6,12,18", help="anchor latencies in frames (30 Hz)")
    args = parser.parse_args()
    folder = flight_sequence(args.flight)
    survival = track_survival(str(folder), max(int(v) for v in args.latencies.split(",")))
    print(
        f"{args.flight}: of 220 LK tracks, {min(survival)}-{max(survival)} (median {int(np.median(survival))}) "
        f"live {max(int(v) for v in args.latencies.split(','))} frames"
    )
    print(f"{args.flight}: a keyframe every {args.every} frames, exact poses; tracker alone")
    print("| anchor latency (frames / ms) | tracked | ATE m |")
    print("|---:|---:|---:|")
    for latency in (int(v) for v in args.latencies.split(",")):
        tracked, ate = run(str(folder), args.every, latency)
        print(f"| {latency} / {latency * 1000 / 30:.0f} | {100 * tracked:.1f} % | {ate:.3f} |", flush=True)


if __name__ == "__main__":
    main()
