"""Config conventions through the real entry point: --print-config, output_dir, refused desktop keys, the vocabulary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO, write_short_tum
from live_helpers import free_udp_port

from runtime.cli import main
from vista_edge.config import load_config
from vista_edge.loops import save_vocabulary, train_vocabulary

FRAMES = 10
OFFICIAL_YAML = (
    'device: "cuda"\nrerun_vis: False\nSTA_pretrain_path: pretrains/frontend_sta_weights.pth\n'
    "random_seed: 43\nvocab_path: pretrains/ORBvoc.txt\nstride: 7\n"
)


@pytest.fixture(scope="module")
def short_tum(tmp_path_factory) -> Path:
    return write_short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def print_config(argv: list[str], capsys) -> tuple[dict, str]:
    assert main(["--print-config", *argv]) == 0
    captured = capsys.readouterr()
    return yaml.safe_load(captured.out), captured.err


@pytest.mark.parametrize("preset", ["default", "7scenes", "tumrgbd", "live"])
def test_print_config_dumps_the_preset_with_official_keys(preset: str, capsys) -> None:
    dumped, err = print_config(["--config", preset], capsys)
    assert dumped == {**vars(load_config(preset)), "output_dir": "out/run"}  # the folder this run would take
    assert dumped["vocab_path"] == "pretrains/ORBvoc.txt" and err == ""


def test_print_config_of_a_live_run_is_the_live_preset_under_the_users_yaml(tmp_path: Path, capsys) -> None:
    user = tmp_path / "mine.yaml"
    user.write_text("stride: 9\n")
    dumped, _ = print_config(["--camera", "/dev/video_absent", "--config", str(user)], capsys)
    assert dumped["stride"] == 9 and dumped["max_view_num"] == 800 and dumped["pgo_every"] == 100  # live's
    recorded, _ = print_config(["--config", str(user)], capsys)
    assert recorded["max_view_num"] == 400  # a recorded run starts from the defaults


def test_printed_config_loads_back_to_the_same_config(tmp_path: Path, capsys) -> None:
    assert main(["--print-config", "--config", "tumrgbd", "--verbose"]) == 0
    text = capsys.readouterr().out
    assert text.startswith("# vista-edge effective config (preset tumrgbd)")
    saved = tmp_path / "saved.yaml"
    saved.write_text(text)
    assert load_config(saved) == load_config("tumrgbd", {"verbose": True, "output_dir": "out/run"})


def test_a_bad_config_is_one_line_before_anything_starts(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("strde: 3\n")
    assert main(["--print-config", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vista-edge: error:") and "did you mean 'stride'" in err and "\n" not in err


def test_official_desktop_keys_are_refused_one_line_each(tmp_path: Path, capsys) -> None:
    official = tmp_path / "official.yaml"
    official.write_text(OFFICIAL_YAML)
    dumped, err = print_config(["--config", str(official)], capsys)
    lines = err.splitlines()
    assert len(lines) == 3, err
    fixes = {"device": "--providers", "STA_pretrain_path": "vista-export", "random_seed": "no random numbers"}
    for key, fix in fixes.items():
        assert any(line.startswith(f"vista-edge: config key {key!r}") and fix in line for line in lines), key
    assert dumped["device"] == "cuda" and dumped["random_seed"] == 43 and dumped["stride"] == 7


def test_output_dir_is_the_output_folder_without_o(short_tum: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "from_config"
    config = tmp_path / "run.yaml"
    config.write_text(f"keyframe_detection: stride\nstride: 3\noutput_dir: {target}\nvocab_path: null\n")
    assert main(["--tum", str(short_tum), "--config", str(config), "-q"]) == 0
    assert json.loads((target / "summary.json").read_text())["frames"] == FRAMES
    assert not (tmp_path / "out").exists()


def test_o_wins_over_output_dir_and_says_so(tmp_path: Path, capsys) -> None:
    config = tmp_path / "run.yaml"
    config.write_text("output_dir: from_config\n")
    dumped, err = print_config(["--config", str(config), "-o", "given"], capsys)
    assert dumped["output_dir"] == "given"
    assert err.strip() == "vista-edge: -o given wins over the config's output_dir from_config"
    same, err = print_config(["--config", str(config), "-o", "from_config"], capsys)
    assert same["output_dir"] == "from_config" and err == ""


def test_a_presets_missing_vocabulary_falls_back_to_tokens_quietly(short_tum: Path, tmp_path: Path, caplog, capsys):
    # the working folder is a fresh one (conftest): no pretrains/ORBvoc.txt here, as on a fresh clone
    assert main(["--tum", str(short_tum), "-o", "run", "--config", "tumrgbd", "-q"]) == 0
    assert "vocab_path" not in caplog.text and "ORBvoc" not in capsys.readouterr().err
    record = json.loads(Path("run/summary.json").read_text())["loop_retrieval"]
    assert record["retrieval"] == "tokens" and record["vocab_path"] == "pretrains/ORBvoc.txt"
    assert record["fallback"] == f"{Path.cwd() / 'pretrains' / 'ORBvoc.txt'} not found"


def test_the_official_vocabulary_named_in_your_yaml_warns_once_when_missing(short_tum: Path, tmp_path: Path, caplog):
    config = tmp_path / "run.yaml"
    config.write_text("keyframe_detection: stride\nstride: 3\nvocab_path: pretrains/ORBvoc.txt\n")
    assert main(["--tum", str(short_tum), "-o", "run", "--config", str(config), "-q"]) == 0
    warnings = [record.getMessage() for record in caplog.records if "vocab_path" in record.getMessage()]
    assert len(warnings) == 1
    assert "pretrains/ORBvoc.txt" in warnings[0] and "official ViSTA-SLAM repository" in warnings[0]
    assert "vista-edge vocab build" in warnings[0]
    record = json.loads(Path("run/summary.json").read_text())["loop_retrieval"]
    assert record["retrieval"] == "tokens" and record["fallback"].endswith("not found")


def test_the_official_vocabulary_is_used_when_it_is_there(short_tum: Path, tmp_path: Path, monkeypatch, caplog) -> None:
    monkeypatch.chdir(tmp_path)  # beside the vocabulary written below
    rng = np.random.default_rng(0)
    vocabulary = train_vocabulary(
        [rng.integers(0, 256, (300, 32), dtype=np.uint8) for _ in range(4)], branching=4, depth=2
    )
    (tmp_path / "pretrains").mkdir()
    save_vocabulary(vocabulary, tmp_path / "pretrains" / "ORBvoc.txt")
    assert main(["--tum", str(short_tum), "-o", "run", "--config", "tumrgbd", "-q"]) == 0
    assert "vocab_path" not in caplog.text
    record = json.loads((tmp_path / "run" / "summary.json").read_text())["loop_retrieval"]
    text = tmp_path / "pretrains" / "ORBvoc.txt"
    assert record == {
        "retrieval": "dbow",
        "vocab_path": "pretrains/ORBvoc.txt",
        "vocab_file": str(text),
        "vocab_bytes": text.stat().st_size,
        "fallback": None,
    }


def test_a_missing_vocabulary_of_your_own_is_an_error(short_tum: Path, tmp_path: Path, capsys) -> None:
    config = tmp_path / "run.yaml"
    config.write_text(f"vocab_path: {tmp_path / 'myvoc.txt'}\n")
    assert main(["--tum", str(short_tum), "-o", str(tmp_path / "run"), "--config", str(config), "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("vista-edge: error: vocabulary") and "does not exist" in err


def test_live_summary_records_the_retrieval(short_tum: Path, tmp_path: Path) -> None:
    command = [sys.executable, "-m", "runtime.cli", "--tum", str(short_tum), "--realtime", "-q", "-o", "run"]
    command += ["--udp-json", f"127.0.0.1:{free_udp_port()}"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=180, check=False)
    assert result.returncode == 0, result.stderr
    assert "vocab_path" not in result.stderr  # the live preset's vocabulary is missing: quietly tokens
    assert "providers:" not in result.stderr  # -q reaches the keyframe process too (vista_edge.program.levels)
    live = json.loads((tmp_path / "run" / "live_summary.json").read_text())["loop_retrieval"]
    assert live["retrieval"] == "tokens" and live["fallback"].endswith("not found")
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["loop_retrieval"] == live


def test_without_loop_closure_no_retrieval_runs(short_tum: Path, tmp_path: Path, caplog) -> None:
    config = tmp_path / "run.yaml"
    config.write_text("keyframe_detection: stride\nstride: 3\nloop_closure: false\n")
    assert main(["--tum", str(short_tum), "-o", str(tmp_path / "run"), "--config", str(config), "-q"]) == 0
    record = json.loads((tmp_path / "run" / "summary.json").read_text())["loop_retrieval"]
    assert record["retrieval"] == "none" and record["vocab_path"] == "pretrains/ORBvoc.txt"
    assert "vocab_path" not in caplog.text  # nothing to fall back from
