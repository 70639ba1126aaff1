"""ATE evaluation: parity with evo on its own test trajectories, and Umeyama properties."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from vista_edge.errors import InputError
from vista_edge.evaluation import associate, evaluate_ate, match_timestamps, umeyama
from vista_edge.formats import read_tum
from vista_edge.trajectory import Trajectory

DATA = Path(__file__).parent / "data"
GT = DATA / "freiburg1_xyz-groundtruth.txt"


def _evo_ape(est_path: Path, gt_path: Path, *, correct_scale: bool, align: bool = True) -> tuple[dict, int]:
    from evo import main_ape
    from evo.core import sync
    from evo.core.metrics import PoseRelation
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est)
    result = main_ape.ape(
        ref, est, pose_relation=PoseRelation.translation_part, align=align, correct_scale=correct_scale
    )
    return result.stats, ref.num_poses


@pytest.mark.parametrize(
    ("est_name", "align"),
    [
        ("freiburg1_xyz-ORB_kf_mono.txt", "sim3"),
        ("freiburg1_xyz-rgbdslam.txt", "sim3"),
        ("freiburg1_xyz-rgbdslam.txt", "se3"),
        ("freiburg1_xyz-rgbdslam.txt", "none"),
    ],
)
def test_matches_evo_ape_to_1e_6(est_name: str, align: str) -> None:
    stats, pairs = _evo_ape(DATA / est_name, GT, correct_scale=align == "sim3", align=align != "none")
    result = evaluate_ate(read_tum(DATA / est_name), read_tum(GT), align=align)
    assert result.pairs == pairs
    for ours, theirs in [("ate_rmse", "rmse"), ("ate_mean", "mean"), ("ate_median", "median"), ("ate_max", "max")]:
        assert abs(result.summary()[ours] - float(stats[theirs])) < 1e-6, ours
    assert result.summary()["ate_std"] == pytest.approx(float(stats["std"]), abs=1e-6)


def test_monocular_scale_is_recovered() -> None:
    result = evaluate_ate(read_tum(DATA / "freiburg1_xyz-ORB_kf_mono.txt"), read_tum(GT), align="sim3")
    assert result.alignment.scale != pytest.approx(1.0, abs=0.05)
    assert result.rmse < 0.02  # ORB-SLAM mono on fr1/xyz is ~1 cm after Sim(3) alignment


def test_association_matches_evo_indices() -> None:
    from evo.core import sync

    rng = np.random.default_rng(3)
    long_stamps = np.cumsum(rng.uniform(0.005, 0.03, size=300))
    short_stamps = np.sort(rng.uniform(-0.1, long_stamps[-1] + 0.1, size=80))
    ours = match_timestamps(short_stamps, long_stamps, 0.01)
    theirs = sync.matching_time_indices(short_stamps, long_stamps, 0.01)
    np.testing.assert_array_equal(ours[0], theirs[0])
    np.testing.assert_array_equal(ours[1], theirs[1])


def test_association_fails_clearly_when_clocks_differ() -> None:
    est = read_tum(DATA / "freiburg1_xyz-ORB_kf_mono.txt")
    shifted = Trajectory(est.timestamps + 1000.0, est.world_T_cam)
    with pytest.raises(InputError, match="--max-dt"):
        associate(shifted, read_tum(GT))


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(3, 60),
    log_scale=st.floats(-3, 3),
    near_identity=st.booleans(),
)
def test_umeyama_recovers_an_exact_similarity(seed: int, n: int, log_scale: float, near_identity: bool) -> None:
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(n, 3))
    rotvec = rng.normal(size=3) * (1e-7 if near_identity else 1.0)
    rotation = Rotation.from_rotvec(rotvec).as_matrix()
    scale, translation = float(np.exp(log_scale)), rng.normal(size=3) * 5
    dst = scale * src @ rotation.T + translation
    fitted = umeyama(src, dst, with_scale=True)
    assert np.all(np.isfinite(fitted.rotation))
    np.testing.assert_allclose(fitted.rotation, rotation, atol=1e-8)
    assert fitted.scale == pytest.approx(scale, rel=1e-8)
    np.testing.assert_allclose(fitted.apply(src), dst, atol=1e-8 * max(1.0, scale) * 10)
    rigid = umeyama(src, src @ rotation.T + translation, with_scale=False)
    assert rigid.scale == 1.0
    np.testing.assert_allclose(rigid.rotation, rotation, atol=1e-8)


def test_umeyama_never_returns_a_reflection() -> None:
    rng = np.random.default_rng(0)
    src = rng.normal(size=(20, 3))
    mirrored = src * np.array([1.0, 1.0, -1.0])
    fitted = umeyama(src, mirrored, with_scale=True)
    assert np.linalg.det(fitted.rotation) == pytest.approx(1.0)


def test_collinear_positions_cannot_be_aligned() -> None:
    line = np.outer(np.arange(10.0), [1.0, 0.0, 0.0])
    with pytest.raises(InputError, match="collinear"):
        umeyama(line, line, with_scale=True)


def test_unknown_alignment_is_a_typed_error() -> None:
    est = read_tum(DATA / "freiburg1_xyz-ORB_kf_mono.txt")
    with pytest.raises(InputError, match="sim3, se3, none"):
        evaluate_ate(est, est, align="sim7")  # type: ignore[arg-type]
