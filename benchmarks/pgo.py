"""Benchmark: vista-edge's sparse LM against GTSAM 4.3 on ViSTA-style Sim(3) pose graphs.

    .venv/bin/python benchmarks/pgo.py --quick              # 100 and 400 views, every family, once
    .venv/bin/python benchmarks/pgo.py                      # 100, 400, 1000, 3000 views x every family
    .venv/bin/python benchmarks/pgo.py --sizes 3000 --loops 35 --outliers 1 --gtsam-max 400

Graph families (`make_family_graph`): 5 / 15 / 35 % of all passes being loop passes, 0 / 1 % of
the loop passes confidently wrong. With outliers, robust rows follow: GTSAM and vista-edge with the
same Cauchy kernel on every pass edge (`noiseModel.Robust` on each BetweenFactor of a pass, scale
edges plain, `--kernel-k`), scored and compared with that robust cost (GTSAM's total error equals it:
its Cauchy constant is √2·k), and vista-edge's default data-driven outlier weighting
(`OutlierModel`), timed against GTSAM's Cauchy row and scored with the same robust cost.

Solve time is the optimiser alone, the median of `--repeats` runs (graph construction in Python is
shown apart, as build s); the load average of the shared machine is printed with the table.
Both solvers get the same graph (`vista_edge.posegraph.synthetic.make_graph`: room laps with
revisits, 3 neighbour passes per view, loop passes, per-pass scale jitter, a few outlier loops),
the same initial poses (chained as the official code) and the same gauge (node 0 fixed; a tight
prior in GTSAM). Each case runs in a fresh process, so peak memory (RSS growth during the solve)
is its own. Final estimates are scored with OUR cost Σ wᵀ r² and ATE (Sim(3)-aligned RMSE of the
views' first nodes) — GTSAM's Between error is the same Log(E·N_a⁻¹·N_b) up to tangent order,
so its weights are permuted to (phi, rho, sigma) and 1/σ² = 2w makes its ½‖e‖² equal our cost.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import time

import numpy as np

#: vista-edge at its defaults (relative cost decrease 1e-5, GTSAM's default), with a fixed Cauchy kernel
#: on every pass edge, and with the pipeline's data-driven outlier weighting.
VISTA_RUNS = ("vista-edge", "vista-edge cauchy", "vista-edge robust")
ROBUST_RUNS = ("gtsam cauchy", "vista-edge cauchy", "vista-edge robust")

#: GTSAM runs above this many views are timed once (3000 views take about a minute).
GTSAM_REPEAT_MAX_VIEWS = 1000


def _umeyama_ate(estimate: np.ndarray, truth: np.ndarray) -> float:
    """RMSE of positions after the best similarity alignment (Umeyama 1991)."""
    from vista_edge.evaluation import umeyama

    aligned = umeyama(estimate, truth, with_scale=True).apply(estimate)
    return float(np.sqrt(((aligned - truth) ** 2).sum(1).mean()))


def _our_cost(graph_arrays, poses: np.ndarray, kernel_k: float | None = None) -> float:
    """Σ wᵀr² — or, with `kernel_k`, the robust cost: Cauchy ρ(s) = k² log(1 + s/k²) on every pass edge."""
    from vista_edge.posegraph import RobustKernel, factors
    from vista_edge.posegraph.robust import kernel_mask

    s = factors.squared_norms(factors.residuals(poses, graph_arrays), graph_arrays.weight)
    if kernel_k is None:
        return float(s.sum())
    kernel = RobustKernel("cauchy", kernel_k, edges="pose")
    return float(np.where(kernel_mask(kernel, graph_arrays), kernel.rho(s), s).sum())


def _solve_vista(synthetic, kernel_k: float | None, data_driven: bool) -> tuple[np.ndarray, int, float, float, str]:
    """(poses, iterations, build s, solve s, linear solver)."""
    from vista_edge.posegraph import OutlierModel, RobustKernel

    start = time.perf_counter()
    graph = synthetic.build()
    built = time.perf_counter()
    if data_driven:
        report = graph.optimize(outliers=OutlierModel())
    else:
        robust = RobustKernel() if kernel_k is None else RobustKernel("cauchy", kernel_k, edges="pose")
        report = graph.optimize(robust=robust)
    solved = time.perf_counter()
    return graph.poses(), report.iterations, built - start, solved - built, report.linear_solver


def _solve_gtsam(synthetic, kernel_k: float | None = None) -> tuple[np.ndarray, int, float, float]:
    """(poses, iterations, build s, solve s); with `kernel_k` a Cauchy noiseModel.Robust on every pass edge."""
    import gtsam

    from vista_edge.geometry import sim3

    def to_gtsam(T: np.ndarray):
        s = float(sim3.scale(T))
        return gtsam.Similarity3(gtsam.Rot3(T[:3, :3] / s), T[:3, 3] / s, s)

    start = time.perf_counter()
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    for n, T in enumerate(synthetic.node_init):
        initial.insert(n, to_gtsam(T))
    graph.add(
        gtsam.PriorFactorSimilarity3(0, to_gtsam(synthetic.node_init[0]), gtsam.noiseModel.Isotropic.Sigma(7, 1e-6))
    )
    for a, b, kind, T, c in zip(
        synthetic.edge_a.tolist(),
        synthetic.edge_b.tolist(),
        synthetic.edge_kind.tolist(),
        synthetic.edge_transform,
        synthetic.edge_conf.tolist(),
        strict=True,
    ):
        w = np.full(7, c) if kind != "scale" else np.r_[np.full(6, 2.0), c]
        sigmas = 1.0 / np.sqrt(2.0 * np.r_[w[3:6], w[0:3], w[6]])  # GTSAM tangent order (phi, rho, sigma)
        noise = gtsam.noiseModel.Diagonal.Sigmas(sigmas)
        if kernel_k is not None and kind != "scale":
            # ‖e‖² = 2s, so Cauchy(c = √2 k): (c²/2) log(1 + ‖e‖²/c²) = k² log(1 + s/k²), our ρ(s)
            cauchy = gtsam.noiseModel.mEstimator.Cauchy.Create(np.sqrt(2) * kernel_k)
            noise = gtsam.noiseModel.Robust.Create(cauchy, noise)
        # Between error Log(measured⁻¹ · N_a⁻¹ · N_b) equals ours with measured = E⁻¹.
        graph.add(gtsam.BetweenFactorSimilarity3(a, b, to_gtsam(sim3.inverse(T)), noise))
    built = time.perf_counter()
    params = gtsam.LevenbergMarquardtParams()  # GTSAM defaults (relative/absolute error tol 1e-5)
    params.setMaxIterations(100)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, initial, params)
    result = optimizer.optimize()
    solved = time.perf_counter()
    poses = []
    for n in range(len(synthetic.node_init)):
        G = result.atSimilarity3(n).matrix()
        poses.append(G / G[3, 3])
    return np.array(poses), optimizer.iterations(), built - start, solved - built, "GTSAM LM"


def run_case(solver: str, family: tuple[int, float, float], seed: int, repeats: int, kernel_k: float) -> dict:
    """Generate the graph, solve it `repeats` times from the same start, score it (runs in a child process).

    Times are medians over the repeats (the machine is shared); peak memory is the first run's.
    """
    from vista_edge.posegraph.synthetic import make_family_graph

    num_views, loop_fraction, outlier_fraction = family
    synthetic = make_family_graph(num_views, loop_fraction, outlier_fraction, seed=seed)
    edges = synthetic.build().edges()
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    runs = []
    for _ in range(repeats):
        if solver.startswith("gtsam"):
            runs.append(_solve_gtsam(synthetic, kernel_k if solver == "gtsam cauchy" else None))
        else:
            k = kernel_k if solver == "vista-edge cauchy" else None
            runs.append(_solve_vista(synthetic, k, data_driven=solver == "vista-edge robust"))
        if len(runs) == 1:
            peak_mb = max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before) / 1024.0
    poses, iterations = runs[0][0], runs[0][1]
    build_s = float(np.median([run[2] for run in runs]))
    seconds = float(np.median([run[3] for run in runs]))
    first = synthetic.view_first_node
    return {
        "solver": solver,
        "views": num_views,
        "family": f"{loop_fraction:.0%} / {outlier_fraction:.0%}",
        "linear": runs[0][4],
        "nodes": len(synthetic.node_init),
        "edges": len(edges),
        "time_s": seconds,
        "build_s": build_s,
        "iterations": iterations,
        "cost_init": _our_cost(edges, synthetic.node_init),
        "cost": _our_cost(edges, poses, kernel_k if solver in ROBUST_RUNS else None),
        "ate_m": _umeyama_ate(poses[first, :3, 3], synthetic.view_gt[:, :3, 3]),
        "peak_mb": peak_mb,
    }


def _in_child(solver: str, family: tuple[int, float, float], seed: int, repeats: int, kernel_k: float) -> dict:
    with mp.get_context("spawn").Pool(1) as pool:
        return pool.apply(run_case, (solver, family, seed, repeats, kernel_k))


def _print_row(row: dict, baseline: dict) -> None:
    speedup = baseline["time_s"] / row["time_s"]
    cost_ratio = row["cost"] / baseline["cost"]
    print(
        f"| {row['views']} | {row['family']} | {row['nodes']} | {row['edges']} | {row['solver']} "
        f"| {row['linear']} | {row['time_s']:.3f} | {speedup:.1f}× | {row['iterations']} "
        f"| {row['cost']:.7g} | {cost_ratio:.6f} | {row['ate_m']:.4f} | {row['peak_mb']:.0f} |",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 400, 1000, 3000])
    parser.add_argument("--loops", type=float, nargs="+", default=[5, 15, 35], help="loop passes, %% of all passes")
    parser.add_argument("--outliers", type=float, nargs="+", default=[0, 1], help="wrong loop passes, %% of loops")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gtsam-max", type=int, default=3000, help="skip GTSAM above this many views")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per case (median reported)")
    parser.add_argument("--kernel-k", type=float, default=0.05, help="Cauchy threshold of the robust row")
    parser.add_argument("--quick", action="store_true", help="100 and 400 views, every family, one run each")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.repeats = [100, 400], 1
    print(f"<!-- load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} -->")
    columns = ["views", "loops / wrong", "nodes", "edges", "solver", "linear", "solve s", "speed-up", "iters"]
    columns += ["final cost", "cost / GTSAM", "ATE m", "peak MB"]
    print("| " + " | ".join(columns) + " |")
    print("|---:|---|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for num_views in args.sizes:
        for loops in args.loops:
            for outliers in args.outliers:
                family = (num_views, loops / 100.0, outliers / 100.0)
                solvers = VISTA_RUNS if outliers > 0 else VISTA_RUNS[:1]
                rows = [_in_child(solver, family, args.seed, args.repeats, args.kernel_k) for solver in solvers]
                baselines = {}
                if num_views <= args.gtsam_max:
                    gtsam_repeats = args.repeats if num_views <= GTSAM_REPEAT_MAX_VIEWS else 1
                    for solver in ("gtsam", "gtsam cauchy") if outliers > 0 else ("gtsam",):
                        baselines[solver] = _in_child(solver, family, args.seed, gtsam_repeats, args.kernel_k)
                # each row is timed and scored against GTSAM with the same cost (or the first vista row)
                groups = [[baselines.get("gtsam"), rows[0]], [baselines.get("gtsam cauchy"), *rows[1:]]]
                for group in groups:
                    members = [row for row in group if row is not None]
                    for row in members:
                        _print_row(row, members[0])
    print(f"<!-- load average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())} -->")


if __name__ == "__main__":
    main()
