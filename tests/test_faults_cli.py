"""`vista-edge eval` and `vocab build` faults through the real script (issue 10)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from fault_harness import assert_one_line_error, file_size_limit, run_to_end
from test_loops_cli import _write_images

DATA = Path(__file__).parent / "data"
GT = DATA / "freiburg1_xyz-groundtruth.txt"
EST = DATA / "freiburg1_xyz-ORB_kf_mono.txt"


def test_eval_prints_the_numbers_even_when_the_default_plot_cannot_be_written(tmp_path: Path) -> None:
    est = tmp_path / "est.txt"
    shutil.copy(EST, est)
    run = run_to_end("vista-edge", "eval", str(GT), str(est), preexec_fn=file_size_limit(0))
    assert run.process.returncode == 0, run.stderr
    assert "ate_rmse" in run.stdout and "warning: no plot" in run.stderr and "Traceback" not in run.stderr


def test_eval_with_an_unwritable_plot_still_prints_the_numbers_first(tmp_path: Path) -> None:
    plot = str(tmp_path / "p.png")
    run = run_to_end("vista-edge", "eval", str(GT), str(EST), "--json", "--plot", plot, preexec_fn=file_size_limit(0))
    assert_one_line_error(run, "cannot write plot")
    assert json.loads(run.stdout)["pairs"] == 32


def test_eval_plot_into_a_folder_says_where_it_went(tmp_path: Path) -> None:
    run = run_to_end("vista-edge", "eval", str(GT), str(EST), "--plot", str(tmp_path))
    assert run.process.returncode == 0, run.stderr
    png = tmp_path / "freiburg1_xyz-ORB_kf_mono.ate.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"plot: {png}" in run.stdout


def test_vocab_build_expands_a_quoted_glob(tmp_path: Path) -> None:
    _write_images(tmp_path)
    output = tmp_path / "voc.txt"
    run = run_to_end("vista-edge", "vocab", "build", str(tmp_path / "*.png"), "-o", str(output), "-k", "5", "-L", "2")
    assert run.process.returncode == 0, run.stderr
    assert "of 4 images" in run.stdout and output.stat().st_size > 0
    missing = run_to_end("vista-edge", "vocab", "build", str(tmp_path / "*.jpg"), "-o", str(output))
    assert_one_line_error(missing, "matches no files")
