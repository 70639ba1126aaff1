"""Tracking alone against keyframe latency: the odometry with anchors handed over late, or never.

The live tracker (`runtime.tracking.live_tracker.LiveTracker`: the visual odometry and its
alignment) runs over a rendered flight at the camera's resolution with a keyframe every
`--every` frames from the scenes oracle (its pointmap and exact pose), each handed to the
tracker `D` frames after its capture — the anchor latency of the live loop without anything
else of it (no keyframe process, no pose graph, no CPU load). Printed per latency: frames
tracked, the Sim(3)-aligned ATE of the tracked poses, and the tracker's CPU ms per frame
(median / p99, and per stage: thread time, so a loaded machine inflates it less than wall
time). `--alone S`: only the first anchor, then S seconds of odometry by itself; the scale
drift is the fitted Sim(3)'s scale against the first anchor's.

Usage: .venv/bin/python benchmarks/tracking_latency.py [--flight loop2] [--every 18] [--latencies 0,6,12,18,24,30]
       .venv/bin/python benchmarks/tracking_latency.py --alone 10
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
from live import flight_sequence

FRAME_NS = 33_333_333
STAGES = ("lk", "pnp", "keyframe", "bundle")  # keyframe includes bundle


def run(folder: str, every: int, latency: int, frames: int | None = None) -> dict:
    """One pass over the flight: tracked share, ATE, scale of the fit, tracker ms."""
    import cv2
    from oracle import OracleFrontend
    from oracle_frontend import EDGE_TRIM

    from runtime.tracking.anchor import KeyframeAnchor
    from runtime.tracking.live_tracker import LiveTracker
    from vista_edge.evaluation import umeyama
    from vista_edge.preprocess import crop_resize, grey

    cv2.setNumThreads(1)
    oracle = OracleFrontend(folder, seed=0, edge=EDGE_TRIM)
    tracker, waiting, estimated, truth, times = LiveTracker(clock=time.thread_time), [], [], [], []
    count = len(oracle.seq) if frames is None else min(frames, len(oracle.seq))
    for k in range(count):
        rgb = oracle.seq.rgb(k)
        if k % every == 0 and k + 1 < len(oracle.seq) and (frames is None or k == 0):
            out = oracle(k, k + 1)
            pose = oracle.seq.pose(k).copy()
            pose[:3, :3] /= float(out["gt"]["scale"])  # the pass's units -> metres
            depth = out["pts3d_i"][..., 2].astype(np.float32)
            view = grey(crop_resize(rgb))
            waiting.append((k + latency, KeyframeAnchor(k, view, depth, out["conf_i"], out["K"], pose, k * FRAME_NS)))
        start = time.thread_time()  # CPU time: what one core owes this frame, whatever else runs
        for _, anchor in [w for w in waiting if w[0] <= k]:
            tracker.add_anchor(anchor)
        waiting = [w for w in waiting if w[0] > k]
        result = tracker.track(rgb, k * FRAME_NS)
        times.append(time.thread_time() - start)
        if not result.lost:
            estimated.append(result.world_T_cam[:3, 3])
            truth.append(oracle.seq.pose(k)[:3, 3])
    estimated, truth = np.array(estimated), np.array(truth)
    fit = umeyama(estimated, truth, with_scale=True) if len(estimated) > 3 else None
    ate = float(np.sqrt(np.mean(np.sum((fit.apply(estimated) - truth) ** 2, axis=1)))) if fit else float("nan")
    ms = np.array(times) * 1e3
    return {
        "tracked": len(estimated) / count,
        "ate": ate,
        "scale": float(fit.scale) if fit else float("nan"),
        "ms": (float(np.median(ms)), float(np.percentile(ms, 99))),
        "restarts": tracker.odometry.restarts,
        "keyframes": tracker.odometry.keyframes_made,
        "stages_ms": {name: 1e3 * tracker.odometry.timer.seconds(name) / count for name in STAGES},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flight", default="loop2")
    parser.add_argument("--every", type=int, default=18, help="frames between keyframes")
    parser.add_argument("--latencies", default="0,6,12,18,24,30", help="anchor latencies in frames (30 Hz)")
    parser.add_argument("--alone", type=float, metavar="S", help="only the first anchor, then S s of odometry alone")
    args = parser.parse_args()
    folder = str(flight_sequence(args.flight))
    if args.alone:
        frames = int(args.alone * 30)
        result = run(folder, args.every, 24, frames)
        print(
            f"{args.flight}: first anchor only (24 frames late), {args.alone:.0f} s: {100 * result['tracked']:.1f} % "
            f"tracked, ATE {result['ate']:.3f} m, scale drift {100 * (result['scale'] - 1):+.1f} %, "
            f"restarts {result['restarts']}"
        )
        return
    print(f"{args.flight}: a keyframe every {args.every} frames, exact poses; tracker alone")
    print(
        "| anchor latency (frames / ms) | tracked | ATE m | tracker CPU ms (median / p99) | restarts | "
        "odometry keyframes | CPU ms per frame: LK / PnP / keyframe / of it BA |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    for latency in (int(v) for v in args.latencies.split(",")):
        r = run(folder, args.every, latency)
        print(
            f"| {latency} / {latency * 1000 / 30:.0f} | {100 * r['tracked']:.1f} % | {r['ate']:.3f} | "
            f"{r['ms'][0]:.1f} / {r['ms'][1]:.1f} | {r['restarts']} | {r['keyframes']} | "
            + " / ".join(f"{r['stages_ms'][name]:.1f}" for name in STAGES)
            + " |",
            flush=True,
        )


if __name__ == "__main__":
    main()
