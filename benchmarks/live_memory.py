"""Live loop memory over a long flight: keyframe-worker and frame-loop RSS stay flat, no keyframe cap.

Replays the rendered `loop2` flight cycled end to end (a TUM folder listing its frames again and
again with increasing timestamps) through the real live loop for `--minutes` (default 30), with
the scenes oracle as a fast frontend (`--cost-ms` per network call). A sampler reads the resident
memory of this process (the frame loop) and of the spawned keyframe process every few seconds.
Printed: RSS of both after the first `--settle` minutes (default 5) and at the end, the ratio, the
maximum, keyframes made, and whether the output folder is complete. Target: within ±10 % of the
value after the first 5 minutes.

Usage: .venv/bin/python benchmarks/live_memory.py [--minutes 30] [--settle 5] [--cost-ms 30]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from live import flight_sequence
from live_frontends import NetworkCost, costed_oracle

OUTPUTS = ("trajectory_tum.txt", "summary.json", "depths.npy", "confs.npz", "pointcloud.ply", "live_poses.tum")


def cycled_folder(sequence: Path, laps: int, folder: Path) -> Path:
    """A TUM folder whose rgb.txt / groundtruth.txt repeat `sequence` `laps` times, 30 Hz throughout."""
    lines = [ln for ln in (sequence / "rgb.txt").read_text().splitlines() if ln and not ln.startswith("#")]
    truth = [ln for ln in (sequence / "groundtruth.txt").read_text().splitlines() if ln and not ln.startswith("#")]
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rgb").symlink_to(sequence / "rgb")
    start, step = float(lines[0].split()[0]), 1.0 / 30.0
    rgb, gt = ["# cycled " + sequence.name], ["# cycled " + sequence.name]
    for lap in range(laps):
        for k, (line, pose) in enumerate(zip(lines, truth, strict=True)):
            stamp = f"{start + (lap * len(lines) + k) * step:.6f}"
            rgb.append(f"{stamp} {line.split()[1]}")
            gt.append(f"{stamp} {' '.join(pose.split()[1:])}")
    (folder / "rgb.txt").write_text("\n".join(rgb) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(gt) + "\n")
    return folder


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


class Sampler(threading.Thread):
    """(seconds since start, frame-loop RSS MB, keyframe-process RSS MB) every `every_s`."""

    def __init__(self, every_s: float = 5.0) -> None:
        super().__init__(daemon=True)
        self.every_s, self.samples, self.stop = every_s, [], threading.Event()
        self.start_time = time.monotonic()

    def run(self) -> None:
        me = os.getpid()
        while not self.stop.wait(self.every_s):
            kids = [rss_mb(pid) or 0.0 for pid in children(me)]
            self.samples.append((time.monotonic() - self.start_time, rss_mb(me) or 0.0, max(kids, default=0.0)))


def at(samples: list[tuple[float, float, float]], seconds: float) -> tuple[float, float, float]:
    return min(samples, key=lambda s: abs(s[0] - seconds))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--settle", type=float, default=5.0, help="minutes after which RSS is the baseline")
    parser.add_argument("--cost-ms", type=float, default=30.0, help="per network call (encoder, decoder, point head)")
    args = parser.parse_args()
    from runtime.cli.live_config import live_run_config
    from runtime.cli.run import build_parser
    from runtime.live import app

    sequence = flight_sequence("loop2")
    cost = NetworkCost(f"oracle at {args.cost_ms:g} ms per call", *(3 * [args.cost_ms / 1e3]))
    laps = int(args.minutes * 60 * 30 / 600) + 1
    with tempfile.TemporaryDirectory(dir=Path.home()) as tmp:
        folder = cycled_folder(sequence, laps, Path(tmp) / "loop2_cycled")
        out = Path(tmp) / "out"
        argv = ["--tum", str(folder), "--realtime", "--udp-json", "127.0.0.1:9", "-q", "-o", str(out)]
        argv += ["--duration", str(args.minutes * 60)]
        sampler = Sampler()
        sampler.start()
        factory = functools.partial(costed_oracle, str(sequence), cost)
        app.run_live(live_run_config(build_parser().parse_args(argv), frontend_factory=factory))
        sampler.stop.set()
        summary = json.loads((out / "live_summary.json").read_text())
        complete = all((out / name).is_file() and (out / name).stat().st_size > 0 for name in OUTPUTS)
    samples = sampler.samples
    settle, end = at(samples, args.settle * 60), at(samples, args.minutes * 60)  # end: the flight's, not the write's
    peak_loop, peak_worker = max(s[1] for s in samples), max(s[2] for s in samples)
    print(
        f"{args.minutes:g} min of cycled loop2, {cost.name}: {summary['frames']} frames, "
        f"{summary['keyframes']} keyframes, tracked {100 * (summary['tracked_fraction'] or 0):.1f} %, "
        f"output folder complete: {complete}"
    )
    print("| process | RSS MB after settle | RSS MB at flight end | end / settle | max MB (final write included) |")
    print("|---|---:|---:|---:|---:|")
    print(f"| frame loop | {settle[1]:.0f} | {end[1]:.0f} | {end[1] / settle[1]:.3f} | {peak_loop:.0f} |")
    print(
        f"| keyframe worker | {settle[2]:.0f} | {end[2]:.0f} | {end[2] / max(settle[2], 1e-9):.3f} | "
        f"{peak_worker:.0f} |"
    )
    print(
        "samples (s, frame loop MB, worker MB):",
        [(round(t), round(a), round(b)) for t, a, b in samples[:: max(1, len(samples) // 12)]],
    )


if __name__ == "__main__":
    sys.exit(main())
