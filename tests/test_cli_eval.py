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


def test_json_output_matches_evo(capsys: pytest.CaptureFixture[str]) -> None:
    from test_evaluation import _evo_ape

    assert main(["eval", str(EST), str(GT), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {"ate_rmse", "ate_mean", "ate_median", "ate_max", "pairs", "scale"} <= summary.keys()
    stats, pairs = _evo_ape(EST, GT, correct_scale=True)
    assert summary["pairs"] == pairs
    assert abs(summary["ate_rmse"] - float(stats["rmse"])) < 1e-6


def test_table_and_default_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    est = tmp_path / "est.txt"
    shutil.copy(EST, est)
    assert main(["eval", str(est), str(GT), "--align", "se3"]) == 0
    out = capsys.readouterr().out
    assert "ATE (se3 alignment)" in out and "ate_rmse" in out
    png = tmp_path / "est.ate.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_explicit_plot_with_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "aligned.png"
    assert main(["eval", str(EST), str(GT), "--json", "--plot", str(png)]) == 0
    assert json.loads(capsys.readouterr().out)["pairs"] == 32
    assert png.stat().st_size > 1000


@pytest.mark.parametrize(
    ("make_args", "fragment"),
    [
        (lambda tmp: [str(tmp / "missing.txt"), str(GT)], "does not exist"),
        (lambda tmp: [str(_write(tmp / "bad.txt", "1 2 3\n")), str(GT)], "expected 8"),
        (lambda tmp: [str(EST), str(GT), "--no-plot", "--max-dt", "-1"], "max time difference"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(make_args, fragment: str, tmp_path: Path, capsys) -> None:
    assert main(["eval", *make_args(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vista-edge: error:") and fragment in err and "\n" not in err


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path
