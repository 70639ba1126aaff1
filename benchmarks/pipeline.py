"""Pipeline overhead per keyframe, everything except network inference (target <= 3 ms).

Runs `Slam` (default config, flow keyframing, token loop retrieval, graph construction, the
final full PGO) with a zero-cost frontend over the bundled sample cycled to 450 frames, and
prints CPU milliseconds per keyframe per stage, the total, and two ratios: to the 3 ms target
and to a baseline measured in the same run, the bare per-frame floor (official preprocessing
+ official flow keyframing of the same frames, the same code the pipeline calls).

The frontend costs nothing measurable: every token array and pass output is computed before
the clock starts. Tokens come from the frame's pixels (a fixed random projection of 16x16
patches), so loop retrieval sees the real revisits of the cycled sequence; passes answer with
one of a few plausible pointmaps whose confidences differ, so best nodes change as with a
network. Times are process CPU (`time.process_time`, all threads: OpenCV's LK runs two), the
median of `--repeats` interleaved runs; the load average is printed because a shared machine
still slows CPU-bound code through caches and memory bandwidth.

    .venv/bin/python benchmarks/pipeline.py [--laps 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from runtime.sources.recorded import open_tum  # noqa: E402
from vista_edge.config import coerce_config  # noqa: E402
from vista_edge.frontend import EncodedView, PairResult  # noqa: E402
from vista_edge.keyframes import FlowKeyframer  # noqa: E402
from vista_edge.preprocess import crop_resize, grey  # noqa: E402
from vista_edge.slam import Slam  # noqa: E402
from vista_edge.stage_timer import STAGES  # noqa: E402

TARGET_MS = 3.0
CONFIG = {"keyframe_detection": "flow", "max_view_num": 10_000}
PATCH, TOKEN_DIM = 16, 64
OVERLAP_FRAMES = 15


@dataclass(frozen=True)
class IndexedView(EncodedView):
    """Encoder output tagged with its frame, so passes can pick a precomputed answer."""

    frame_index: int = 0


class ZeroCostFrontend:
    """Answers from tables built before timing; `frame_index` is set by the driver before each step.

    Like the network, it is confident only about views that overlap: frames at most
    `OVERLAP_FRAMES` apart along the cycled lap. Other pairs (wrong loop candidates) get a pose
    confidence under `rel_pose_thres`, and the point head is skipped when the caller asks.
    """

    def __init__(self, views: list[np.ndarray], lap_frames: int, variants: int = 8) -> None:
        rng = np.random.default_rng(0)
        projection = rng.standard_normal((PATCH * PATCH, TOKEN_DIM)).astype(np.float32)
        self.views = [IndexedView(_patch_tokens(view, projection), frame_index=k) for k, view in enumerate(views)]
        v, u = np.mgrid[0:224, 0:224].astype(np.float32)
        pose = np.eye(4, dtype=np.float32)
        pose[0, 3] = 0.05
        self.pairs = []
        for _ in range(variants):
            depth = 2.0 + 0.1 * rng.random((224, 224), dtype=np.float32)
            pts = np.stack([(u - 112) / 200 * depth, (v - 112) / 200 * depth, depth], -1).astype(np.float32)
            conf_i, conf_j = (1.0 + 5.0 * rng.random((2, 224, 224))).astype(np.float32)
            self.pairs.append(PairResult(pose, 0.9, np.linalg.inv(pose), 0.9, pts, conf_i, pts, conf_j))
        self.unsure = PairResult(pose, 0.3, np.linalg.inv(pose), 0.3, pts, conf_i, pts, conf_j)
        self.unsure_skipped = PairResult(pose, 0.3, np.linalg.inv(pose), 0.3)
        self.lap_frames = lap_frames
        self.frame_index = 0

    def encode(self, image_rgb_u8: np.ndarray) -> IndexedView:
        return self.views[self.frame_index]

    def associate(self, view_i: IndexedView, view_j: IndexedView, *, min_pose_conf: float | None = None) -> PairResult:
        apart = (view_i.frame_index - view_j.frame_index) % self.lap_frames
        if min(apart, self.lap_frames - apart) > OVERLAP_FRAMES:
            skip = min_pose_conf is not None and self.unsure.conf_ij < min_pose_conf
            return self.unsure_skipped if skip else self.unsure
        return self.pairs[(view_i.frame_index * 7 + view_j.frame_index) % len(self.pairs)]


def _patch_tokens(view_rgb: np.ndarray, projection: np.ndarray) -> np.ndarray:
    """(1, 196, 64) tokens: each 16x16 grey patch, centred, through one fixed random projection."""
    patches = grey(view_rgb).astype(np.float32).reshape(14, PATCH, 14, PATCH).transpose(0, 2, 1, 3)
    patches = patches.reshape(196, PATCH * PATCH)
    return ((patches - patches.mean(axis=1, keepdims=True)) @ projection)[None] / 255.0


def time_floor(frames: list[np.ndarray]) -> dict[str, float]:
    """CPU seconds of the per-frame floor: official preprocessing, then official flow keyframing."""
    keyframer = FlowKeyframer(coerce_config(CONFIG).flow_thres)
    preprocess = keyframing = 0.0
    keyframes = 0
    for k, rgb in enumerate(frames):
        start = time.process_time()
        grey_view = grey(crop_resize(rgb))
        middle = time.process_time()
        keyframes += keyframer.is_keyframe(k, grey_view)
        preprocess += middle - start
        keyframing += time.process_time() - middle
    return {"preprocess": preprocess, "keyframing": keyframing, "keyframes": keyframes}


def time_pipeline(frames: list[np.ndarray], frontend: ZeroCostFrontend) -> tuple[dict[str, float], Slam]:
    """CPU seconds per stage of a whole run (steps and finish) and the finished pipeline."""
    slam = Slam(frontend, CONFIG)
    slam.timer.clock = time.process_time  # CPU seconds of this process: the machine is shared
    start = time.process_time()
    for k, rgb in enumerate(frames):
        frontend.frame_index = k
        slam.step(rgb, k / 30)
    slam.finish()
    seconds = {stage: slam.timer.seconds(stage) for stage in STAGES}
    seconds["total"] = time.process_time() - start
    return seconds, slam


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laps", type=int, default=3, help="times the 150-frame sample is cycled (default 3)")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved timed runs; medians reported")
    args = parser.parse_args()
    lap = [frame.rgb for frame in open_tum(REPO / "samples" / "loop2_short")]
    frames = lap * args.laps
    frontend = ZeroCostFrontend([crop_resize(rgb) for rgb in frames], lap_frames=len(lap))
    load_before = os.getloadavg()

    floors, runs = [], []
    for _ in range(args.repeats):
        floors.append(time_floor(frames))
        seconds, slam = time_pipeline(frames, frontend)
        runs.append(seconds)
    stats = slam.stats()
    keyframes = stats.keyframes
    if any(floor["keyframes"] != keyframes for floor in floors):
        raise SystemExit("the floor's keyframes differ from the pipeline's: the benchmark is broken")

    def median_ms(rows: list[dict[str, float]], key: str) -> float:
        return 1e3 * statistics.median(row[key] for row in rows) / keyframes

    print(
        f"{stats.frames} frames, {keyframes} keyframes, loop edges {stats.loops_accepted} accepted / "
        f"{stats.loops_rejected} rejected, {stats.pgo_runs} PGO runs; "
        f"median of {args.repeats} runs, process CPU ms per keyframe"
    )
    print(f"load average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after (2 cores shared)")
    print("pipeline stages:")
    for stage in STAGES:
        print(f"  {stage:15s} {median_ms(runs, stage):7.3f}")
    for run in runs:
        run["other"] = run["total"] - sum(run[stage] for stage in STAGES)
    total = median_ms(runs, "total")
    floor = median_ms(floors, "preprocess") + median_ms(floors, "keyframing")
    print(f"  {'other':15s} {median_ms(runs, 'other'):7.3f}  (step bookkeeping outside the stages)")
    print(f"  {'total':15s} {total:7.3f}  (all of step() and finish())")
    print("baseline, same frames, same run: the per-frame floor")
    print(f"  {'preprocess':15s} {median_ms(floors, 'preprocess'):7.3f}  (PIL Lanczos crop_resize + grey)")
    print(f"  {'keyframing':15s} {median_ms(floors, 'keyframing'):7.3f}  (official LK + corners)")
    print(f"  {'floor':15s} {floor:7.3f}")
    print(
        f"pipeline beyond the floor: {total - floor:.3f} ms/keyframe "
        f"({stats.frames / keyframes:.2f} frames per keyframe: the floor is paid per frame)"
    )
    print(f"total / target ({TARGET_MS} ms) = {total / TARGET_MS:.2f};  total / floor = {total / floor:.2f}")
    return 0 if total <= TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
