"""Pipeline overhead per keyframe, everything except network inference (target <= 3 ms).

Runs `Slam` with a zero-cost frontend (precomputed pass outputs) over the bundled sample
cycled to 450+ frames, flow keyframing, token loop retrieval, graph construction and the
final PGO, and prints the per-keyframe overhead with two ratios: against the 3 ms target,
and against a baseline measured in the same run (the bare preprocessing of the same
frames, the floor any pipeline pays). Wall-clock stage times on a shared machine are noisy;
the process CPU time is printed too.

    .venv/bin/python benchmarks/pipeline.py [--laps 3]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from runtime.sources.recorded import open_tum  # noqa: E402
from vista_edge.frontend import EncodedView, PairResult  # noqa: E402
from vista_edge.preprocess import crop_resize, grey  # noqa: E402
from vista_edge.slam import Slam  # noqa: E402

TARGET_MS = 3.0


@dataclass(frozen=True)
class CountedView(EncodedView):
    index: int = 0


class ZeroCostFrontend:
    """Answers every pass with one of a few precomputed, plausible outputs (confidences differ,
    so later nodes sometimes become their view's best node, as with a real network)."""

    def __init__(self, variants: int = 8) -> None:
        rng = np.random.default_rng(0)
        v, u = np.mgrid[0:224, 0:224].astype(np.float32)
        pose = np.eye(4, dtype=np.float32)
        pose[0, 3] = 0.05
        self.pairs = []
        for _ in range(variants):
            depth = 2.0 + 0.1 * rng.random((224, 224), dtype=np.float32)
            pts = np.stack([(u - 112) / 200 * depth, (v - 112) / 200 * depth, depth], -1).astype(np.float32)
            conf_i, conf_j = (1.0 + 5.0 * rng.random((2, 224, 224))).astype(np.float32)
            self.pairs.append(PairResult(pose, 0.9, np.linalg.inv(pose), 0.9, pts, conf_i, pts, conf_j))
        self.rng = rng
        self.count = 0

    def encode(self, image_rgb_u8: np.ndarray) -> CountedView:
        self.count += 1
        return CountedView(tokens=self.rng.standard_normal((1, 196, 64)).astype(np.float32), index=self.count)

    def associate(self, view_i, view_j, *, min_pose_conf=None) -> PairResult:
        return self.pairs[(view_i.index * 7 + view_j.index) % len(self.pairs)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laps", type=int, default=3, help="times the 150-frame sample is cycled")
    args = parser.parse_args()
    frames = [frame.rgb for frame in open_tum(REPO / "samples" / "loop2_short")] * args.laps

    start = time.perf_counter()
    for rgb in frames:
        grey(crop_resize(rgb))
    baseline = time.perf_counter() - start

    config = {"keyframe_detection": "flow", "max_view_num": 10_000, "pgo_every": 500}
    slam = Slam(ZeroCostFrontend(), config)
    start, start_cpu = time.perf_counter(), time.process_time()
    for k, rgb in enumerate(frames):
        slam.step(rgb, k / 30)
    slam.finish()
    total, total_cpu = time.perf_counter() - start, time.process_time() - start_cpu
    stats = slam.stats()
    per_keyframe_ms = 1e3 * total / stats.keyframes
    print(
        f"frames {stats.frames}, keyframes {stats.keyframes}, loops {stats.loops_accepted}, pgo runs {stats.pgo_runs}"
    )
    for stage, seconds in stats.stage_seconds.items():
        print(f"  {stage:15s} {1e3 * seconds / stats.keyframes:7.3f} ms/keyframe")
    print(
        f"pipeline overhead: {per_keyframe_ms:.3f} ms/keyframe (target {TARGET_MS} ms): "
        f"ratio to target {per_keyframe_ms / TARGET_MS:.2f}"
    )
    print(f"process CPU time: {1e3 * total_cpu / stats.keyframes:.3f} ms/keyframe (less sensitive to a busy machine)")
    print(
        f"baseline (preprocessing only): {1e3 * baseline / stats.keyframes:.3f} ms/keyframe: "
        f"pipeline / baseline = {total / baseline:.2f}"
    )
    return 0 if per_keyframe_ms <= TARGET_MS else 1


if __name__ == "__main__":
    sys.exit(main())
