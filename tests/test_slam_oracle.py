"""Accuracy of the real pipeline with the oracle frontend on the rendered `loop2` (two laps).

The paper's ablation: PGO + loop closure must at least halve the ATE of chained relative
poses (0.105 -> 0.055 in the paper); we assert ATE(PGO + loops) <= 0.55 x ATE(chained).
Keyframes are chosen on the rendered images (stride 3, the tumrgbd preset), loops are
found by vocabulary-free token retrieval and verified by the oracle's pose confidence.
"""

from __future__ import annotations

import pytest
from oracle_frontend import OracleAdapter, render_sequence

from vista_edge.config import load_config
from vista_edge.evaluation import evaluate_ate
from vista_edge.formats.tum import read_tum
from vista_edge.sequence import SequenceRun
from vista_edge.trajectory import Trajectory

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def loop2():
    return render_sequence("loop2")


def _ate(folder, **overrides) -> tuple[float, object]:
    frontend = OracleAdapter(folder, seed=0)
    config = load_config("tumrgbd", overrides)
    slam = SequenceRun(frontend, config, frontend.frames, total_frames=len(frontend.sequence)).run()
    timestamps, poses = slam.trajectory()
    result = evaluate_ate(Trajectory(timestamps, poses), read_tum(folder / "groundtruth.txt"))
    return result.rmse, slam.stats()


def test_pgo_and_loops_at_least_halve_the_chained_ate(loop2) -> None:
    chained, chained_stats = _ate(loop2, pgo=False, loop_closure=False)
    full, stats = _ate(loop2)
    assert chained_stats.keyframes == stats.keyframes == 200
    assert chained_stats.pgo_runs == 0 and stats.pgo_runs >= 1
    assert stats.loops_accepted >= 5  # the second lap closes loops on the first
    assert full <= 0.55 * chained, (full, chained)
