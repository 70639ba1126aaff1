"""Live loop as a user counts it: frames tracked, tracked-pose rate, latency and ATE under a network's real cost.

Each run replays a rendered room flight (scenes tool, 320x240 PNG frames at 30 Hz, exact ground
truth) as a paced camera through the real live loop (`runtime.live.app.run_live`: spawned
keyframe process, local-map tracking, pose stream, a UDP JSON link). The keyframe process's
frontend is the scenes oracle wrapped in `live_frontends.CostedFrontend`: every answer is
released only after the export's per-call time, burning a core meanwhile. Rows: no cost (the
baseline of the same run), the bundled tiny model's measured cost, full-size fp32 and int8
(docs/benchmarks.md frontend table, or measured with --full-model DIR), on `loop2` at 1x, and int8 on
`loop2` at 0.5x and 1.5x and on a slow dolly flight.

Headline (issue "Live runtime v2"), int8, 30 Hz: loop2 >= 90 % tracked at 1x, >= 98 % at 0.5x,
tracked-pose rate >= 20 Hz, stream ATE <= 0.10 m and <= 1.5x the keyframe ATE.

`--viz-cost S` instead measures what `--viz save:FILE.rrd` costs the frame loop: the same flight
(loop2, tiny model's cost) for S seconds with the view off and on, alternating, twice each; the
frame-loop time is every `LiveLoop.step` plus the view's per-frame hook, summed, per frame.

Usage: .venv/bin/python benchmarks/live.py [--full-model DIR] [--only int8] [--flights loop2,dolly]
       .venv/bin/python benchmarks/live.py --viz-cost 20
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import tempfile
from pathlib import Path

from live_frontends import FREE, FULL_FP32, FULL_INT8, NetworkCost, costed_oracle, measure_cost

REPO = Path(__file__).resolve().parents[1]
CAMERA_HZ = 30.0
FLIGHTS = {  # name: (base sequence, frames (re-timed path), what); None = the sequence's own
    "loop2": ("loop2", None, "room loop, 0.73 m/s, 36 deg/s"),
    "loop2_x0.5": ("loop2", 1200, "room loop at 0.5x"),
    "loop2_x1.5": ("loop2", 400, "room loop at 1.5x"),
    "dolly": ("dolly", None, "slow dolly forward and back, ~0.3 m/s"),
    "orbit": ("orbit", None, "orbit around an object, 1.15 laps in 15 s"),
    "pans": ("pans", None, "standing still, large pans and tilts (> 1 full turn)"),
}
RENDERED = {  # flights of the scenes tool's kinds that its own list does not name
    "dolly": {"scene": "A", "kind": "forward_back", "n_frames": 450, "seed": 21, "traj": {}},
    "orbit": {"scene": "A", "kind": "orbit", "n_frames": 450, "seed": 31, "traj": {}},
    "pans": {"scene": "A", "kind": "rotation_heavy", "n_frames": 450, "seed": 41, "traj": {}},
}


def flight_sequence(name: str) -> Path:
    """A rendered flight folder (TUM layout, 30 Hz), rendered into the scenes cache on first use (~1-3 min)."""
    sys.path.insert(0, str(REPO / "tests"))
    from oracle_frontend import LEGACY_CACHE, SCENES_TOOL, render_sequence, scenes_cache

    base, frames, _ = FLIGHTS[name]
    if frames is None and base == "loop2":
        return render_sequence("loop2")
    for root in (scenes_cache(), LEGACY_CACHE):
        if (root / name / "gt.npz").is_file():
            return root / name
    sys.path.insert(0, str(SCENES_TOOL))
    import make_sequences

    sequences = {**make_sequences.SEQUENCES, **RENDERED}
    sequences[name] = sequences[base]
    options = argparse.Namespace(
        out=str(scenes_cache()), only=[name], width=320, frames=frames, first=None, workers=2, npz=False
    )
    make_sequences.run(options, sequences=sequences)
    return scenes_cache() / name


def run_live(sequence: Path, cost: NetworkCost, out: Path, duration: float | None, viz: object = None) -> dict:
    from runtime.cli.live_config import live_run_config
    from runtime.cli.run import build_parser
    from runtime.live import app

    argv = ["--tum", str(sequence), "--realtime", "--udp-json", "127.0.0.1:9", "-q", "-o", str(out)]
    if duration is not None:
        argv += ["--duration", str(duration)]
    factory = functools.partial(costed_oracle, str(sequence), cost)
    app.run_live(live_run_config(build_parser().parse_args(argv), frontend_factory=factory), viz=viz)
    return json.loads((out / "live_summary.json").read_text())


class FrameLoopClock:
    """Sums the time of every `LiveLoop.step`, the view's per-frame event included (benchmark instrumentation)."""

    def __init__(self) -> None:
        import time

        from runtime.live.loop import LiveLoop

        self.seconds, self.frames = 0.0, 0
        original = LiveLoop.step

        def timed(*a, **k):
            start = time.perf_counter()
            try:
                return original(*a, **k)
            finally:
                self.seconds += time.perf_counter() - start
                self.frames += 1

        LiveLoop.step = timed

    def take(self) -> float:
        """Milliseconds per frame since the last take."""
        ms = 1e3 * self.seconds / max(self.frames, 1)
        self.seconds, self.frames = 0.0, 0
        return ms


def viz_cost(seconds: float) -> None:
    """Frame-loop ms per frame with --viz off and on (save:FILE.rrd), alternating, same flight and cost."""
    from runtime.viz.logger import start_viz
    from runtime.viz.options import VizOptions, VizTarget

    sequence = flight_sequence("loop2")
    cost = measure_cost(REPO / "models" / "tiny", "tiny model (measured)")
    clock = FrameLoopClock()
    times: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as tmp:
        for index, on in enumerate((False, True, False, True)):
            out = Path(tmp) / f"run{index}"
            viz = start_viz(VizOptions((VizTarget("save", path=out / "live.rrd"),)), 4.2) if on else None
            summary = run_live(sequence, cost, out, seconds, viz)
            times[on].append(clock.take())
            size = (out / "live.rrd").stat().st_size / 2**20 if on else 0.0
            print(
                f"viz {'on ' if on else 'off'}: {summary['frames']} frames, {100 * summary['tracked_fraction']:.1f} % "
                f"tracked, frame loop {times[on][-1]:.2f} ms per frame" + (f", recording {size:.1f} MiB" if on else ""),
                flush=True,
            )
    off, on = sum(times[False]) / 2, sum(times[True]) / 2
    print(f"frame loop with --viz / without: {on:.2f} / {off:.2f} ms per frame = {on / off:.3f} x")


def fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def row(flight: str, cost: NetworkCost, s: dict) -> str:
    accuracy = s.get("accuracy") or {}
    stream, keyframes = accuracy.get("stream_ate_rmse_m"), accuracy.get("keyframes_ate_rmse_m")
    ratio = stream / keyframes if stream is not None and keyframes else None
    return (
        f"| {flight} | {cost.name} | {s['frames']} | {100 * (s['tracked_fraction'] or 0):.1f} % | "
        f"{s['tracked_pose_rate_hz']:.1f} | {fmt(s['tracked_latency_ms_median'], '.1f')} / "
        f"{fmt(s['tracked_latency_ms_p99'], '.1f')} | {fmt(s['anchor_latency_ms_median'], '.0f')} / "
        f"{fmt(s['anchor_latency_ms_p99'], '.0f')} | {fmt(stream, '.3f')} | {fmt(keyframes, '.3f')} | "
        f"{fmt(ratio, '.2f')} | {s['keyframes']} | {fmt(s['frame_step_ms_median'], '.1f')} / "
        f"{fmt(s['frame_step_ms_p99'], '.1f')} | "
        + " / ".join(f"{s['tracker_stage_ms_per_frame'][k]:.1f}" for k in ("lk", "pnp", "keyframe", "bundle"))
        + " |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--full-model", type=Path, help="measure fp32 costs on this export instead of the docs table")
    parser.add_argument("--full-int8", type=Path, help="measure int8 costs on this export instead of the docs table")
    parser.add_argument("--only", help="comma-separated cost names to run: free,tiny,fp32,int8")
    parser.add_argument("--flights", help="comma-separated flights for the int8 rows (default: all)")
    parser.add_argument("--duration", type=float, help="seconds per run (default: the whole flight)")
    parser.add_argument("--viz-cost", type=float, metavar="S", help="only: the frame-loop cost of --viz, S s per run")
    args = parser.parse_args()
    if args.viz_cost:
        viz_cost(args.viz_cost)
        return
    costs = {
        "free": FREE,
        "tiny": measure_cost(REPO / "models" / "tiny", "tiny model (measured)"),
        "fp32": measure_cost(args.full_model, "full-size fp32 (measured)") if args.full_model else FULL_FP32,
        "int8": measure_cost(args.full_int8, "full-size int8 (measured)") if args.full_int8 else FULL_INT8,
    }
    wanted = set(args.only.split(",")) if args.only else set(costs)
    flights = args.flights.split(",") if args.flights else ["loop2_x0.5", "loop2_x1.5", "dolly", "orbit", "pans"]
    runs = [("loop2", name) for name in ("free", "tiny", "fp32", "int8") if name in wanted]
    runs += [(flight, "int8") for flight in flights if "int8" in wanted and flight != "loop2"]
    for name in ("tiny", "fp32", "int8"):
        c = costs[name]
        print(
            f"{c.name}: encoder {c.encoder_s * 1e3:.0f} ms, decoder {c.decoder_s * 1e3:.0f} ms, "
            f"point head {c.point_head_s * 1e3:.0f} ms per call"
        )
    print(
        "| flight | network cost | frames | tracked | tracked Hz | tracked latency ms (median / p99) | "
        "anchor latency ms (median / p99) | stream ATE m | keyframe ATE m | stream / keyframe | keyframes | "
        "frame loop ms (median / p99) | tracker ms per frame: LK / PnP / keyframe / of it BA |"
    )
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for flight, name in runs:
            sequence = flight_sequence(flight)
            summary = run_live(sequence, costs[name], Path(tmp) / f"{flight}-{name}", args.duration)
            results[(flight, name)] = summary
            print(row(flight, costs[name], summary), flush=True)
    if ("loop2", "free") in results and ("loop2", "int8") in results:
        base, int8 = results[("loop2", "free")], results[("loop2", "int8")]
        print(
            f"loop2 int8 / no cost: tracked {int8['tracked_fraction'] / max(base['tracked_fraction'], 1e-9):.2f} x, "
            f"tracked rate {int8['tracked_pose_rate_hz'] / max(base['tracked_pose_rate_hz'], 1e-9):.2f} x"
        )


if __name__ == "__main__":
    main()
