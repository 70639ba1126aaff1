"""`vista-edge eval` end to end through the real entry point."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from runtime.cli import main

DATA = Path(__file__).parent / "data"
GT = DATA / "freiburg1_xyz-groundtruth.txt"
EST = DATA / "freiburg1_xyz-ORB_kf_mono.txt"


def test_json_output_matches_evo_in_evos_argument_order(capsys: pytest.CaptureFixture[str]) -> None:
    from test_evaluation import _evo_ape

    assert main(["eval", str(GT), str(EST), "--json"]) == 0  # evo_ape tum GT EST
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert "warning" not in captured.err
    assert {"ate_rmse", "ate_mean", "ate_median", "ate_max", "pairs", "scale"} <= summary.keys()
    stats, pairs = _evo_ape(EST, GT, correct_scale=True)
    assert summary["pairs"] == pairs
    assert abs(summary["ate_rmse"] - float(stats["rmse"])) < 1e-6


def test_table_and_default_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    est = tmp_path / "est.txt"
    shutil.copy(EST, est)
    assert main(["eval", str(GT), str(est), "--align", "se3"]) == 0
    out = capsys.readouterr().out
    assert "ATE (se3 alignment)" in out and "ate_rmse" in out
    png = tmp_path / "est.ate.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_explicit_plot_with_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "aligned.png"
    assert main(["eval", str(GT), str(EST), "--json", "--plot", str(png)]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 32
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(
    ("make_args", "fragment"),
    [
        (lambda tmp: [str(GT), str(tmp / "missing.txt")], "does not exist"),
        (lambda tmp: [str(GT), str(_write(tmp / "bad.txt", "1 2 3\n"))], "expected 8"),
        (lambda tmp: [str(GT), str(EST), "--no-plot", "--max-dt", "-1"], "max time difference"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(make_args, fragment: str, tmp_path: Path, capsys) -> None:
    assert main(["eval", *make_args(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vista-edge: error:") and fragment in err and "\n" not in err


def test_the_order_changes_the_numbers(capsys: pytest.CaptureFixture[str]) -> None:
    """The Sim(3) fit scales the estimate onto the reference: the reversed call is another number."""
    from test_evaluation import _evo_ape

    assert main(["eval", str(EST), str(GT), "--json"]) == 0
    reversed_rmse = json.loads(capsys.readouterr().out)["ate_rmse"]
    stats, _ = _evo_ape(EST, GT, correct_scale=True)  # evo's reference is GT
    assert abs(reversed_rmse - float(stats["rmse"])) > 0.05 * float(stats["rmse"])  # 9.6 % here


@pytest.mark.parametrize("marker", ["summary.json", "live_summary.json"])
def test_an_output_folder_given_as_ground_truth_warns_once(marker: str, tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    run.mkdir()
    (run / marker).write_text("{}")
    estimate = shutil.copy(EST, run / "poses.txt")
    assert main(["eval", str(estimate), str(GT), "--json"]) == 0
    captured = capsys.readouterr()
    warning = captured.err.strip()
    assert warning.startswith("vista-edge eval: warning:") and "\n" not in warning
    assert marker in warning and "GROUNDTRUTH ESTIMATE" in warning and str(estimate) in warning
    assert json.loads(captured.out)["pairs"] > 0  # a warning, not a refusal


@pytest.mark.parametrize("name", ["trajectory_tum.txt", "live_poses.tum"])
def test_our_trajectory_files_given_as_ground_truth_warn(name: str, tmp_path: Path, capsys) -> None:
    estimate = shutil.copy(EST, tmp_path / name)
    assert main(["eval", str(estimate), str(GT), "--no-plot"]) == 0
    assert f"{name} is what a vista-edge run writes" in capsys.readouterr().err


def test_a_dataset_ground_truth_given_as_estimate_warns(tmp_path: Path, capsys) -> None:
    truth = shutil.copy(GT, tmp_path / "groundtruth.txt")
    assert main(["eval", str(EST), str(truth), "--no-plot"]) == 0
    assert "ESTIMATE argument" in capsys.readouterr().err


def test_the_sample_in_the_right_order_does_not_warn(tmp_path: Path, capsys) -> None:
    sequence = tmp_path / "seq"
    sequence.mkdir()
    (sequence / "rgb.txt").write_text("# rgb\n")
    truth = shutil.copy(GT, sequence / "groundtruth.txt")
    run = tmp_path / "out"
    run.mkdir()
    (run / "summary.json").write_text("{}")
    estimate = shutil.copy(EST, run / "trajectory_tum.txt")
    assert main(["eval", str(truth), str(estimate), "--no-plot"]) == 0
    assert capsys.readouterr().err == ""


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
