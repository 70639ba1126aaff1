"""Benchmark: wrong passes on rendered flights, robust pose graph on (the default) against off.

    .venv/bin/python benchmarks/robust.py                          # every flight, p_outlier 0 / 0.02 / 0.05
    .venv/bin/python benchmarks/robust.py --flights loop2 --p-outlier 0.05 --seeds 0 1

The recorded pipeline (`SequenceRun`, the `tumrgbd` preset: stride-3 keyframes, 3 neighbour passes,
token loop retrieval) runs on rendered room flights (scenes tool: two laps of a room loop, an orbit
round the room's centre, a dolly forward and back) with the scenes oracle as its frontend. The
oracle turns a share `p_outlier` of the overlapping pairs, neighbour or loop, into a confident wrong
pose (pose confidence 0.6-0.9) and says which ones it corrupted, so every pass the pipeline leaves
out or down-weights is a true rejection (a corrupted pass) or a false one (a good pass).

Rows: flight x p_outlier x seed, robust off (`robust: false`, the official graph) and on. Columns:
ATE (Sim(3)-aligned RMSE of the keyframes, m) and its ratio to the clean run of the same mode,
passes corrupted, rejected (consistency check or PGO weight < 0.1), true / false rejections,
down-weighted (PGO weight < 1), loops accepted, wall seconds. The headline lines check the issue's
targets: ATE(2 %) <= 1.3x clean, ATE(5 %) <= 1.6x clean (robust on), clean on <= 1.05x clean off,
clean loops accepted on >= 0.9x off.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# name: (trajectory kind, frames, seed, trajectory overrides, what)
FLIGHTS = {
    "loop2": ("loop2", 600, 11, None, "two laps of a room loop, 0.73 m/s"),
    "orbit": ("orbit", 450, 31, {}, "1.15 orbits round the room centre, looking in"),
    "dolly": ("forward_back", 450, 21, {}, "dolly forward 4.4 m and back"),
}
P_OUTLIER = (0.0, 0.02, 0.05)


def flight_sequence(name: str) -> Path:
    """The rendered flight (TUM layout, 320x240, 30 Hz), rendered into the scenes cache on first use (~2-5 min)."""
    sys.path.insert(0, str(REPO / "tests"))
    from oracle_frontend import SCENES_TOOL, render_sequence, scenes_cache

    if name == "loop2":
        return render_sequence("loop2")
    folder = scenes_cache() / name
    if (folder / "gt.npz").is_file():
        return folder
    sys.path.insert(0, str(SCENES_TOOL))
    import make_sequences

    kind, frames, seed, traj, _ = FLIGHTS[name]
    sequences = {name: {"scene": "A", "kind": kind, "n_frames": frames, "seed": seed, "traj": traj}}
    options = argparse.Namespace(
        out=str(scenes_cache()), only=[name], width=320, frames=None, first=None, workers=2, npz=False
    )
    make_sequences.run(options, sequences=sequences)
    return folder


class RecordingOracle:
    """The scenes oracle, remembering which (frame i, frame j) passes it corrupted."""

    def __init__(self, oracle) -> None:
        self.oracle = oracle
        self.corrupted: set[tuple[int, int]] = set()

    def __call__(self, i: int, j: int) -> dict:
        out = self.oracle(i, j)
        if out["gt"]["outlier"]:
            self.corrupted.add((i, j))
        return out


def run_once(folder: Path, seed: int, p_outlier: float, robust: bool) -> dict:
    """One recorded run; its ATE, rejections against the oracle's truth, loops and time."""
    from oracle_frontend import OracleAdapter, OracleNoise

    from vista_edge.config import load_config
    from vista_edge.evaluation import evaluate_ate
    from vista_edge.formats.tum import read_tum
    from vista_edge.sequence import SequenceRun
    from vista_edge.trajectory import Trajectory

    frontend = OracleAdapter(folder, seed=seed, noise=OracleNoise(p_outlier=p_outlier))
    recorder = frontend.oracle = RecordingOracle(frontend.oracle)
    config = load_config("tumrgbd", {"robust": robust, "vocab_path": None})
    start = time.perf_counter()
    slam = SequenceRun(frontend, config, frontend.frames, total_frames=len(frontend.sequence)).run()
    wall = time.perf_counter() - start
    timestamps, poses = slam.trajectory()
    ate = evaluate_ate(Trajectory(timestamps, poses), read_tum(folder / "groundtruth.txt")).rmse
    frame_of = [record.frame_index for record in slam.keyframes]  # view -> frame index
    corrupted = recorder.corrupted
    outcome = slam.pass_outcomes()
    rejected = {(frame_of[i], frame_of[j]) for i, j, weight in outcome if weight < 0.1}
    downweighted = {(frame_of[i], frame_of[j]) for i, j, weight in outcome if weight < 1.0}
    entered = {(frame_of[i], frame_of[j]) for i, j, _ in outcome}
    stats = slam.stats()
    return {
        "ate": ate,
        "corrupted": len(corrupted & entered),
        "rejected": len(rejected),
        "true_rejections": len(rejected & corrupted),
        "false_rejections": len(rejected - corrupted),
        "downweighted": len(downweighted),
        "loops": stats.loops_accepted,
        "wall": wall,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--flights", nargs="+", default=list(FLIGHTS), choices=list(FLIGHTS))
    parser.add_argument("--p-outlier", nargs="+", type=float, default=list(P_OUTLIER))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0])
    parser.add_argument("--modes", nargs="+", default=["off", "on"], choices=["off", "on"])
    args = parser.parse_args()
    if 0.0 not in args.p_outlier:
        args.p_outlier = [0.0, *args.p_outlier]  # the ratios need the clean run
    print(
        "| flight | p_outlier | seed | robust | ATE m | x clean | corrupted | rejected | true | false "
        "| down-weighted | loops | wall s |"
    )
    print("|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    results: dict[tuple, dict] = {}
    for name in args.flights:
        folder = flight_sequence(name)
        for seed in args.seeds:
            for p in sorted(args.p_outlier):
                for mode in args.modes:
                    row = run_once(folder, seed, p, mode == "on")
                    results[name, seed, p, mode] = row
                    clean = results[name, seed, 0.0, mode]["ate"]
                    print(
                        f"| {name} | {p:.2f} | {seed} | {mode} | {row['ate']:.4f} | {row['ate'] / clean:.2f} "
                        f"| {row['corrupted']} | {row['rejected']} | {row['true_rejections']} "
                        f"| {row['false_rejections']} | {row['downweighted']} | {row['loops']} | {row['wall']:.1f} |",
                        flush=True,
                    )
    _headline(results, args)


def _headline(results: dict, args: argparse.Namespace) -> None:
    """The issue's targets, per flight and seed, from the rows above."""
    if "on" not in args.modes:
        return
    print()
    for (name, seed, p, mode), row in results.items():
        if mode != "on" or p == 0.0:
            continue
        clean = results[name, seed, 0.0, "on"]["ate"]
        limit = 1.3 if p <= 0.02 else 1.6
        ratio = row["ate"] / clean
        print(
            f"{name} seed {seed} p={p:.2f}: ATE {ratio:.2f}x clean (target <= {limit}x): "
            f"{'met' if ratio <= limit else 'NOT met'}"
        )
    if "off" in args.modes:
        for name in args.flights:
            for seed in args.seeds:
                on, off = results[name, seed, 0.0, "on"], results[name, seed, 0.0, "off"]
                ratio = on["ate"] / off["ate"]
                loops = on["loops"] / max(off["loops"], 1)
                print(
                    f"{name} seed {seed} clean: ATE on/off {ratio:.3f} (target <= 1.05): "
                    f"{'met' if ratio <= 1.05 else 'NOT met'}; loops on/off {loops:.2f} (target >= 0.9): "
                    f"{'met' if loops >= 0.9 else 'NOT met'}"
                )


if __name__ == "__main__":
    main()
