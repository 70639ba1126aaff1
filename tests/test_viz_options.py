"""`--viz` forms and the official `rerun_*` keys: what each asks for, one-line errors (exit 2), and no
rerun import at all when the view is off."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import write_short_tum

from runtime.cli import main
from runtime.viz.options import OFFICIAL_RECORDING, VizTarget, parse_target, viz_options
from vista_edge.config import load_config
from vista_edge.errors import ConfigError


@pytest.mark.parametrize(
    ("text", "target"),
    [
        ("save:out/run.rrd", VizTarget("save", path=Path("out/run.rrd"))),
        ("web", VizTarget("web")),
        ("serve", VizTarget("web")),
        ("web:8080", VizTarget("web", web_port=8080)),
        ("web:8080:8081", VizTarget("web", web_port=8080, grpc_port=8081)),
        ("connect", VizTarget("connect")),
        ("connect:192.168.1.20:9876", VizTarget("connect", url="rerun+http://192.168.1.20:9876/proxy")),
        ("connect:rerun+http://laptop:9877/proxy", VizTarget("connect", url="rerun+http://laptop:9877/proxy")),
        ("off", None),
    ],
)
def test_forms(text: str, target: VizTarget | None) -> None:
    assert parse_target(text) == target


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("save:", "name the recording"),
        ("save:run.txt", "ends in .rrd, e.g. save:run.rrd"),
        ("web:http", "bad port 'http'"),
        ("web:70000", "1 to 65535"),
        ("web:9090:9090", "ports must differ"),
        ("web:1:2:3", "web:HTTP_PORT:GRPC_PORT"),
        ("connect:laptop", "connect:HOST:PORT"),
        ("connect:rerun+http://laptop:9876", "ends in /proxy"),
        ("rerun", "use one of save:FILE.rrd"),
    ],
)
def test_bad_values_name_the_fix(text: str, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        parse_target(text)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def options_of(tmp_path: Path, config, *viz: str):
    return viz_options(list(viz), config, tmp_path / "out")


def test_official_keys_choose_the_targets(tmp_path: Path) -> None:
    config = load_config("default", {"rerun_save": True, "rerun_vis": True, "rerun_vis_view_max": 3})
    options = options_of(tmp_path, config)
    assert options.view_max == 3
    assert options.targets == (VizTarget("save", path=tmp_path / "out" / OFFICIAL_RECORDING), VizTarget("web"))
    url = config.replace(rerun_url="rerun+http://laptop:9876/proxy")
    assert options_of(tmp_path, url).targets[1] == VizTarget("connect", url="rerun+http://laptop:9876/proxy")
    # --viz wins over the keys; `off` silences them
    assert options_of(tmp_path, config, "connect").targets == (VizTarget("connect"),)
    assert options_of(tmp_path, config, "off").targets == ()
    assert options_of(tmp_path, load_config("live")).targets == ()


def test_a_bad_rerun_url_is_refused(tmp_path: Path) -> None:
    config = load_config("default", {"rerun_vis": True, "rerun_url": "http://laptop"})
    with pytest.raises(ConfigError, match="rerun_url"):
        options_of(tmp_path, config)


@pytest.fixture(scope="module")
def tiny_tum(tmp_path_factory) -> Path:
    return write_short_tum(tmp_path_factory.mktemp("tum"), 4)


@pytest.mark.parametrize(
    ("viz", "fragment"),
    [
        ("save:run.txt", "a Rerun recording ends in .rrd"),
        ("cloud", "bad --viz 'cloud'"),
        ("web:0:9876", "bad port '0'"),
    ],
)
def test_bad_viz_is_one_line_and_exit_2(tiny_tum: Path, tmp_path: Path, capsys, viz: str, fragment: str) -> None:
    assert main(["--tum", str(tiny_tum), "-o", str(tmp_path / "out"), "--viz", viz, "-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vista-edge: error: ") and fragment in err[0]
    assert not (tmp_path / "out").exists()


def test_a_port_in_use_is_one_line_and_exit_2(tiny_tum: Path, tmp_path: Path, capsys) -> None:
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["--tum", str(tiny_tum), "-o", str(tmp_path / "out"), "--viz", f"web:{port + 1}:{port}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("vista-edge: error: --viz: cannot open web") and "choose other ports" in err[-1]


def test_without_viz_rerun_is_never_imported(tiny_tum: Path, tmp_path: Path) -> None:
    """A run with the view off, in a fresh interpreter: `rerun` stays out of sys.modules."""
    out = tmp_path / "out"
    code = (
        "import sys\nfrom runtime.cli import main\n"
        f"code = main(['--tum', {str(tiny_tum)!r}, '-o', {str(out)!r}, '--config', 'tumrgbd', '-q'])\n"
        "print(code, sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings', 'pyarrow')))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert result.stdout.split(maxsplit=1) == ["0", "[]\n"], result.stderr
    assert json.loads((out / "summary.json").read_text())["frames"] == 4


def test_a_viewer_that_is_not_there_does_not_stop_the_run(tiny_tum: Path, tmp_path: Path, capsys) -> None:
    """`connect:` to a port nobody listens on: the run writes its folder, exit 0, within the view's bound."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    out = tmp_path / "out"
    start = time.monotonic()
    assert (
        main(
            ["--tum", str(tiny_tum), "-o", str(out), "--config", "tumrgbd", "-q", "--viz", f"connect:127.0.0.1:{port}"]
        )
        == 0
    )
    assert time.monotonic() - start < 120
    assert json.loads((out / "summary.json").read_text())["frames"] == 4
    assert "viz: logged" in capsys.readouterr().err


def test_a_view_that_does_not_start_in_time_is_one_warning_and_the_run_goes_on(
    tiny_tum: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    """As on a CPU too busy to spawn Python and import Rerun within the bound (here: no time at all)."""
    from runtime.viz import logger

    monkeypatch.setattr(logger, "START_TIMEOUT_S", 0.0)
    out = tmp_path / "out"
    argv = ["--tum", str(tiny_tum), "-o", str(out), "--config", "tumrgbd", "-q", "--viz", f"save:{tmp_path / 'r.rrd'}"]
    assert main([*argv, "--viz", "web"]) == 0
    assert json.loads((out / "summary.json").read_text())["frames"] == 4
    err = capsys.readouterr().err
    assert err.count("warning: viz stopped (the view did not start within 0 s") == 1 and "Traceback" not in err
    assert "stays up until Ctrl-C" not in err  # a web viewer that never started keeps nobody waiting
    assert "viz: logged nothing" in err.strip().splitlines()[-1]


def test_a_view_process_that_dies_does_not_stop_the_run(tiny_tum: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    """The view's process killed mid-run (SIGKILL): one warning, the run writes its folder, exit 0."""
    from runtime.viz import recorded

    real_step = recorded.RecordedViz.step

    def step(self, slam, result) -> None:
        if result.frame_index == 1:
            os.kill(self.logger._process.pid, signal.SIGKILL)
            self.logger._process.join(10)
        real_step(self, slam, result)

    monkeypatch.setattr(recorded.RecordedViz, "step", step)
    out = tmp_path / "out"
    assert (
        main(
            ["--tum", str(tiny_tum), "-o", str(out), "--config", "tumrgbd", "-q", "--viz", f"save:{tmp_path / 'r.rrd'}"]
        )
        == 0
    )
    assert json.loads((out / "summary.json").read_text())["frames"] == 4
    err = capsys.readouterr().err
    assert err.count("warning: viz stopped (the view process ended") == 1 and "Traceback" not in err


def test_a_full_disk_under_the_recording_does_not_stop_the_run(tiny_tum: Path, tmp_path: Path, monkeypatch, capsys):
    """The view's process may write 64 KiB (a file-size limit it inherits, as a disk that fills during a
    flight): the recording fails after its start, the run writes its own folder and ends (exit 0) within
    the view's bound, and says the recording could not be finished."""
    import resource

    from runtime.viz import logger

    rrd = tmp_path / "full.rrd"
    real_start = logger.VizLogger.start

    def start_on_a_full_disk(self) -> None:
        limits = resource.getrlimit(resource.RLIMIT_FSIZE)
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, limits[1]))
        try:
            real_start(self)  # the spawned view inherits the limit
        finally:
            resource.setrlimit(resource.RLIMIT_FSIZE, limits)

    monkeypatch.setattr(logger.VizLogger, "start", start_on_a_full_disk)
    out = tmp_path / "out"
    start = time.monotonic()
    assert main(["--tum", str(tiny_tum), "-o", str(out), "--config", "tumrgbd", "-q", "--viz", f"save:{rrd}"]) == 0
    assert time.monotonic() - start < 180
    assert json.loads((out / "summary.json").read_text())["frames"] == 4
    assert (out / "pointcloud.ply").is_file()
    err = capsys.readouterr().err
    assert "viz: logged" in err and "the recording could not be finished" in err and "Traceback" not in err
    assert rrd.stat().st_size <= 64 * 1024
