"""Live loop: pose rate and capture-to-send latency with a realtime camera source, tiny and full-size model.

Each run replays a rendered room flight (scenes tool, `loop2`, 320x240, 30 Hz; its PNG frames
rather than a lossy video, because the oracle recognises frames by their pixels) as a paced
camera through the real live loop (`runtime.live.app.run_live`: keyframe process, per-frame tracking,
pose stream, a UDP JSON link). The keyframes' pointmaps and poses come from the scenes tool's
oracle (so tracking has real geometry to work on), while the keyframe process also runs the ONNX
model's encoder and decoder passes back to back (see `CostedOracle`): the tiny or the full-size
model's keyframe cost runs in parallel with the frame loop. The baseline, measured in the same run, is the oracle
alone; the camera's 30 Hz is the reference for rates. Target: >= 20 Hz pose output with the
full-size model's keyframe cost in parallel.

Usage: .venv/bin/python benchmarks/live.py [--full-model DIR] [--duration 20]
A full-size model with random weights (timing only) can be made with:
    .venv/bin/python benchmarks/live.py --make-full-model /tmp/vista-full
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CAMERA_HZ = 30.0
TARGET_HZ = 20.0


def flight_sequence() -> Path:
    """The rendered `loop2` flight (TUM layout, 30 Hz), rendered once into .cache (~2 min)."""
    sys.path.insert(0, str(REPO / "tests"))
    from oracle_frontend import render_sequence

    return render_sequence("loop2")


class CostedOracle:
    """The oracle's answers at once, while a real model runs keyframe passes without pause beside it.

    Waiting for the full-size model (~10 s per keyframe with one thread here) would leave
    keyframes seconds apart, far beyond what LK can bridge on this fast flight; the question
    measured is what its CPU load does to the frame loop. So its encoder + decoder passes
    run back to back in a thread of the keyframe process, on the latest keyframe image.
    """

    def __init__(self, oracle: object, model: object | None) -> None:
        self.oracle = oracle
        self.model = model
        self._latest = None
        if model is not None:
            threading.Thread(target=self._load, daemon=True).start()

    def _load(self) -> None:
        while True:
            image = self._latest
            if image is None:
                time.sleep(0.01)
                continue
            tokens = self.model.encode(image)
            self.model.associate(tokens, tokens)

    def encode(self, image_rgb_u8):
        self._latest = image_rgb_u8
        return self.oracle.encode(image_rgb_u8)

    def associate(self, view_i, view_j, *, min_pose_conf=None):
        return self.oracle.associate(view_i, view_j, min_pose_conf=min_pose_conf)


class LazyCostedOracle:
    """Built in the keyframe process on first use: ONNX sessions must not cross the fork."""

    def __init__(self, folder: Path, model_dir: Path | None) -> None:
        self.folder, self.model_dir = folder, model_dir
        self._inner: CostedOracle | None = None

    def _get(self) -> CostedOracle:
        if self._inner is None:
            from oracle_frontend import OracleAdapter

            from runtime.frontend import OnnxFrontend
            from runtime.live.app import keyframe_threads

            model = None
            if self.model_dir is not None:
                model = OnnxFrontend(self.model_dir, threads=keyframe_threads(), check_hashes=False)
            self._inner = CostedOracle(OracleAdapter(self.folder), model)
        return self._inner

    def encode(self, image_rgb_u8):
        return self._get().encode(image_rgb_u8)

    def associate(self, view_i, view_j, *, min_pose_conf=None):
        return self._get().associate(view_i, view_j, min_pose_conf=min_pose_conf)


def run_live(sequence: Path, model: Path | None, duration: float, out: Path) -> dict:
    from runtime.cli_run import build_parser
    from runtime.live import app

    argv = ["--tum", str(sequence), "--realtime", "--udp-json", "127.0.0.1:9", "--duration", str(duration)]
    args = build_parser().parse_args([*argv, "-q", "-o", str(out)])
    app.run_live(args, frontend=LazyCostedOracle(sequence, model))
    return json.loads((out / "live_summary.json").read_text())


def report(name: str, summary: dict) -> None:
    link = summary["links"]["udp_json"]
    rate = summary["pose_rate_hz"]
    print(
        f"{name:>10}: pose rate {rate:5.1f} Hz ({rate / CAMERA_HZ:.2f} x camera), latency median "
        f"{link['latency_ms_median']:6.1f} ms p99 {link['latency_ms_p99']:6.1f} ms, frame step median "
        f"{summary['frame_step_ms_median']:.1f} ms, dropped {summary['frames_dropped_by_source']}/"
        f"{summary['frames'] + summary['frames_dropped_by_source']}, tracked "
        f"{1 - summary['lost'] / max(summary['poses'], 1):.0%}, keyframes taken "
        f"{summary['keyframe_switches']}, frames offered while busy {summary['frames_skipped_by_keyframe_worker']}"
    )


def make_full_model(folder: Path) -> None:
    """Random full-size STA weights exported with vista-export (for timing; the poses mean nothing)."""
    import torch

    from export.config import STAConfig
    from export.model import STA

    folder.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(0)
    checkpoint = folder / "full_random.pth"
    torch.save({"model": STA(STAConfig()).state_dict()}, checkpoint)
    subprocess.run(
        [sys.executable, "-m", "export.cli", str(checkpoint), "-o", str(folder / "model"), "--no-verify", "--force"],
        cwd=REPO,
        check=True,
    )
    checkpoint.unlink()
    print(f"full-size model: {folder / 'model'}  (pass it as --full-model)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full-model", type=Path, help="export folder of the full-size model")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per run (default 20)")
    parser.add_argument("--make-full-model", type=Path, metavar="DIR", help="export random full-size weights and exit")
    args = parser.parse_args()
    if args.make_full_model:
        make_full_model(args.make_full_model)
        return
    sequence = flight_sequence()
    print(f"camera: {sequence.name}, 320x240 at {CAMERA_HZ:g} Hz, {args.duration:g} s per run")
    runs = {"oracle": None, "tiny": REPO / "models" / "tiny"}
    if args.full_model is not None:
        runs["full-size"] = args.full_model
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, model in runs.items():
            results[name] = run_live(sequence, model, args.duration, Path(tmp) / name)
            report(name, results[name])
    base = results["oracle"]
    for name in runs:
        if name != "oracle":
            latency = results[name]["links"]["udp_json"]["latency_ms_median"]
            ratio = latency / base["links"]["udp_json"]["latency_ms_median"]
            rate_ratio = results[name]["pose_rate_hz"] / base["pose_rate_hz"]
            print(f"{name} / oracle: latency {ratio:.2f} x, pose rate {rate_ratio:.2f} x")
    if args.full_model is None:
        print("full-size: skipped (give --full-model DIR; make one with --make-full-model DIR)")
        return
    rate = results["full-size"]["pose_rate_hz"]
    verdict = "meets" if rate >= TARGET_HZ else "MISSES"
    print(f"full-size pose rate {rate:.1f} Hz {verdict} the {TARGET_HZ:g} Hz target")


if __name__ == "__main__":
    main()
