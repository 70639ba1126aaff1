"""Benchmark: one window bundle adjustment of the tracker's size, on one thread.

A tracker window: 7 keyframes stepping sideways and forward with a little yaw, 400 points that
each stay in view for ~5 consecutive keyframes (~2000 observations), 0.5 px noise, 5 % gross
outliers, free poses perturbed by ~1 cm / 0.6 deg and points by ~2 %. The two oldest poses are
fixed (gauge and scale). Each solve runs `--iterations` LM iterations (convergence test off, the
worst case) plus the final information matrix; a second row runs the defaults, which stop once
converged. Printed: ms per solve, median and p99 over `--repeats`, both wall clock and this
process's CPU time (the machine is shared: CPU time is what one core spends, though a loaded
machine inflates it too), and as a baseline measured in the same run, one step solved on the
dense (6F + 3P) normal equations without the Schur complement.

Usage: .venv/bin/python benchmarks/bundle_adjustment.py [--repeats 200] [--iterations 6] [--keyframe-every 5]
"""

from __future__ import annotations

import os

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"

import argparse
import time

import numpy as np
import scipy.linalg

from runtime.tracking import bundle_adjustment as ba
from runtime.tracking.bundle_adjustment import BundleParams, BundleProblem, bundle_adjust, retract
from vista_edge.geometry import so3

K = np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]])
FRAME_BUDGET_MS = 33.3


def tracker_window(rng: np.random.Generator, keyframes: int = 7, points: int = 400, span: int = 5) -> BundleProblem:
    """A perturbed window whose truth is a sideways-forward flight past a 4-8 m deep scene."""
    poses = np.tile(np.eye(4), (keyframes, 1, 1))
    for k in range(keyframes):
        poses[k, :3, :3] = so3.exp(np.array([0.0, 0.03 * k, 0.0]))
        centre = np.array([0.25 * k, 0.0, 0.1 * k])
        poses[k, :3, 3] = -poses[k, :3, :3] @ centre
    first = rng.integers(0, keyframes - span + 1, points)  # each point tracked over `span` keyframes
    cam = (first[:, None] + np.arange(span)).ravel()
    point = np.repeat(np.arange(points), span)
    # Place each point in front of its middle keyframe: pixel uniform in the image, depth 4-8.
    middle = first + span // 2
    uv = rng.uniform([20, 20], [620, 460], (points, 2))
    depth = rng.uniform(4.0, 8.0, points)
    ray = np.linalg.solve(K, np.concatenate([uv, np.ones((points, 1))], 1).T).T * depth[:, None]
    R_mid, t_mid = poses[middle, :3, :3], poses[middle, :3, 3]
    world = np.einsum("nji,nj->ni", R_mid, ray - t_mid)
    p_cam, _ = ba.camera_points(poses, world.T, cam, point)
    pixels = np.stack([K[0, 0] * p_cam[0] / p_cam[2] + K[0, 2], K[1, 1] * p_cam[1] / p_cam[2] + K[1, 2]], 1)
    pixels += 0.5 * rng.standard_normal(pixels.shape)
    outlier = rng.random(len(pixels)) < 0.05
    pixels[outlier] += rng.uniform(-40, 40, (int(outlier.sum()), 2))
    fixed = np.zeros(keyframes, bool)
    fixed[:2] = True
    delta = np.concatenate([0.01 * rng.standard_normal((keyframes, 3)), 0.01 * rng.standard_normal((keyframes, 3))], 1)
    start = poses.copy()
    start[~fixed] = retract(poses[~fixed], delta[~fixed])
    return BundleProblem(start, world * (1 + 0.02 * rng.standard_normal((points, 1))), cam, point, pixels, K, fixed)


def dense_step_ms(problem: BundleProblem, params: BundleParams) -> float:
    """CPU ms of one damped step on the full normal equations (no Schur): the baseline."""
    layout = ba._layout(problem, params)
    lin = ba._linearise(layout, problem.cam_T_world, problem.points.T.copy(), problem.K, params.min_depth)
    n_c, n_p = len(lin.g_c), lin.g_p.size
    H = np.zeros((n_c + n_p, n_c + n_p))
    H[:n_c, :n_c] = ba._block_diag(lin.H_cc)
    H[:n_c, n_c:], H[n_c:, :n_c] = lin.H_pc.T, lin.H_pc
    H[n_c:, n_c:] = scipy.linalg.block_diag(*lin.H_pp)
    H[np.diag_indices_from(H)] *= 1.0 + params.damping_initial
    H[np.diag_indices_from(H)] += 1e-9
    g = np.concatenate([lin.g_c, lin.g_p.ravel()])
    start = time.process_time()
    scipy.linalg.cho_solve(scipy.linalg.cho_factor(H), -g)
    return 1e3 * (time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--iterations", type=int, default=6)
    parser.add_argument("--keyframe-every", type=int, default=5, help="camera frames per tracker keyframe")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    problems = [tracker_window(rng) for _ in range(10)]
    params = BundleParams(iterations=args.iterations, function_tolerance=1e-15)
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores shared)")
    p = problems[0]
    print(
        f"window: {p.num_cameras} keyframes ({int(p.fixed.sum())} fixed), {p.num_points} points, "
        f"{len(p.cam_index)} observations, {args.iterations} LM iterations per solve"
    )
    bundle_adjust(problems[0], params)  # warm caches and imports
    rows = {}
    forced = f"{args.iterations} iterations, forced"
    for name, run_params in [(forced, params), ("defaults, early stop", BundleParams())]:
        cpu, wall, rms, iterations = [], [], [], []
        for i in range(args.repeats):
            problem = problems[i % len(problems)]
            w0, c0 = time.perf_counter(), time.process_time()
            result = bundle_adjust(problem, run_params)
            cpu.append(1e3 * (time.process_time() - c0))
            wall.append(1e3 * (time.perf_counter() - w0))
            iterations.append(result.iterations)
            inlier = result.residual_px < 3.0
            rms.append(float(np.sqrt(np.mean(result.residual_px[inlier] ** 2))))
        rows[name] = cpu
        print(
            f"{name}: CPU ms median {np.median(cpu):.2f} p99 {np.percentile(cpu, 99):.2f} | "
            f"wall ms median {np.median(wall):.2f} p99 {np.percentile(wall, 99):.2f} | "
            f"iterations {np.median(iterations):.0f} | inlier RMS {np.median(rms):.2f} px"
        )
    cpu = rows[forced]
    dense = float(np.median([dense_step_ms(problems[i % len(problems)], params) for i in range(5)]))
    per_iteration = np.median(cpu) / (args.iterations + 1)  # each iteration plus the final linearisation
    print(
        f"amortised over a keyframe every {args.keyframe_every} frames: "
        f"{np.median(cpu) / args.keyframe_every:.2f} ms CPU per frame of a {FRAME_BUDGET_MS} ms budget"
    )
    print(
        f"baseline, one step on the dense normal equations: {dense:.1f} ms CPU; "
        f"a Schur iteration ~{per_iteration:.2f} ms ({dense / per_iteration:.0f}x less)"
    )
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
