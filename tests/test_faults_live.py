"""Stops, kills and full disks in live mode, through the real `vista-edge … --realtime` script (issue 10).

Signals are sent when the run announces (and holds at) a phase, never after a sleep. Every stop
must leave `live_poses.tum`, `live_poses.csv`, `live_summary.json` and the pipeline folder
complete and parseable, exit 130 after SIGINT and 0 after SIGTERM or SIGHUP, no temporary
file and no process behind (the keyframe process included). A `kill -9` loses at most the
last second of live poses, and the keyframe process does not outlive its parent.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from fault_harness import (
    ALL_FILES,
    LARGE_FILES,
    Run,
    assert_no_temporaries,
    assert_one_line_error,
    check_run_folder,
    file_size_limit,
    session_processes,
    short_tum,
    strict_json,
)

from runtime.stream.pose_log import CSV_HEADER
from vista_edge.formats.tum import read_tum

FRAMES = 24
EXIT = {signal.SIGINT: 130, signal.SIGTERM: 0, signal.SIGHUP: 0}
LIVE_FILES = ("live_poses.tum", "live_poses.csv", "live_summary.json")
GONE_WITHIN_S = 5.0
FRAME_S = 1 / 30  # the sample's frame interval, replayed in real time
KILL_AT_SEQ = 60


@pytest.fixture(scope="module")
def tum(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return short_tum(tmp_path_factory.mktemp("tum"), FRAMES)


def live_run(tum: Path, out: Path, *extra: str, udp_port: int = 9, **kwargs) -> Run:
    return Run(
        "vista-edge",
        "--tum",
        str(tum),
        "--realtime",
        "--udp-json",
        f"127.0.0.1:{udp_port}",
        "-o",
        str(out),
        *extra,
        **kwargs,
    )


def read_pose_csv(path: Path) -> list[dict[str, str]]:
    """Every row of `live_poses.csv`, checked whole: the header, 12 numeric fields a row."""
    with path.open(encoding="utf-8", newline="") as handle:
        assert handle.readline().rstrip("\n") == CSV_HEADER
        rows = list(csv.DictReader(handle, fieldnames=CSV_HEADER.split(",")))
    for row in rows:
        assert None not in row and all(value is not None for value in row.values()), row
        assert all(np.isfinite(float(value)) for value in row.values()), row
    return rows


def tracked_poses(path: Path) -> int:
    """Poses in `live_poses.tum` (every line whole); 0 for the header alone."""
    lines = [line for line in path.read_text(encoding="utf-8").splitlines() if line and not line.startswith("#")]
    if lines:
        assert len(read_tum(path).world_T_cam) == len(lines)
    return len(lines)


def check_live_folder(out: Path, pipeline_files: tuple[str, ...] = ALL_FILES) -> tuple[dict, dict]:
    """The live files and the pipeline folder complete and consistent; (live_summary, summary)."""
    summary = check_run_folder(out, expected=(*pipeline_files, *LIVE_FILES))
    live = strict_json(out / "live_summary.json")
    rows = read_pose_csv(out / "live_poses.csv")
    assert len(rows) == live["frames"]
    assert tracked_poses(out / "live_poses.tum") == live["tracked"] == sum(int(r["quality"]) >= 0 for r in rows)
    assert isinstance(live["keyframe_process"]["keyframes"], int)
    return live, summary


def _stopped(tum: Path, out: Path, phase: str, number: signal.Signals, *, group: bool = False) -> tuple[Run, int]:
    run = live_run(tum, out, hold=phase)
    run.wait_for_phase(phase)
    if group:  # what a Ctrl-C in the terminal does: the whole process group, keyframe process included
        os.killpg(run.process.pid, number)
    else:
        run.send(number)
    return run, run.finish()


@pytest.mark.parametrize(
    ("phase", "number"),
    [
        pytest.param("start", signal.SIGINT, marks=pytest.mark.slow),  # before the keyframe process exists
        ("model", signal.SIGTERM),  # while the keyframe process loads the model: no pose ever sent
        pytest.param("model", signal.SIGHUP, marks=pytest.mark.slow),
        ("frames", signal.SIGINT),  # mid-run, after the first frame
        pytest.param("frames", signal.SIGTERM, marks=pytest.mark.slow),
        pytest.param("frames", signal.SIGHUP, marks=pytest.mark.slow),
    ],
)
def test_a_live_stop_writes_everything_computed_so_far(tum: Path, tmp_path: Path, phase: str, number) -> None:
    out = tmp_path / "out"
    run, code = _stopped(tum, out, phase, number)
    assert code == EXIT[number], run.stderr
    assert "Traceback" not in run.stderr
    live, summary = check_live_folder(out)
    assert live["stopped_by"] == summary["stopped_by"] == number.name
    assert live["frames"] == (1 if phase == "frames" else 0)
    if phase != "frames":  # no pose ever sent: every latency is null, never NaN
        assert live["tracked_latency_ms_median"] is None and live["links"]["udp_json"]["count"] == 0


@pytest.mark.parametrize(
    ("phase", "number"),
    [
        pytest.param("final-pgo", signal.SIGTERM, marks=pytest.mark.slow),  # the keyframe process's full PGO
        pytest.param("final-pgo", signal.SIGINT, marks=pytest.mark.slow),
        pytest.param("write", signal.SIGINT, marks=pytest.mark.slow),  # the keyframe process writes
        pytest.param("write", signal.SIGHUP, marks=pytest.mark.slow),
    ],
)
def test_a_stop_during_the_final_work_still_leaves_complete_files(tum: Path, tmp_path: Path, phase, number) -> None:
    out = tmp_path / "out"
    run, code = _stopped(tum, out, phase, number)
    assert code == EXIT[number], run.stderr
    for announced in ("start", "model", "frames", "final-pgo", "write", "done"):
        assert f"phase: {announced}" in run.stderr
    live, summary = check_live_folder(out)
    assert live["stopped_by"] == "end of input" and live["frames"] > 0
    assert not live["final_pgo_abandoned"] and not summary["final_pgo_abandoned"]


@pytest.mark.parametrize(
    "phase", ["write", pytest.param("model", marks=pytest.mark.slow), pytest.param("frames", marks=pytest.mark.slow)]
)
def test_ctrl_c_to_the_whole_process_group_spares_the_keyframe_process(tum: Path, tmp_path: Path, phase) -> None:
    out = tmp_path / "out"
    run, code = _stopped(tum, out, phase, signal.SIGINT, group=True)
    assert code == 130, run.stderr
    check_live_folder(out)


@pytest.mark.parametrize("first", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow)])
def test_a_second_signal_abandons_the_final_pgo_and_still_writes(tum: Path, tmp_path: Path, first) -> None:
    out = tmp_path / "out"
    run = live_run(tum, out, hold="frames,final-pgo")
    run.wait_for_phase("frames")
    run.send(first)
    run.wait_for_phase("final-pgo")
    run.send(signal.SIGTERM)
    assert run.finish() == EXIT[first], run.stderr
    assert "final PGO abandoned" in run.stderr
    live, summary = check_live_folder(out)
    assert live["final_pgo_abandoned"] and summary["final_pgo_abandoned"] and live["stopped_by"] == first.name


@pytest.mark.slow
def test_a_signal_at_every_phase_of_one_run_waits_for_the_write(tum: Path, tmp_path: Path) -> None:
    """Signals keep coming (a stuck operator): the first stops, the second abandons, the rest wait."""
    out = tmp_path / "out"
    run = live_run(tum, out, hold="frames,final-pgo,write")
    for phase, number in (("frames", signal.SIGHUP), ("final-pgo", signal.SIGINT), ("write", signal.SIGTERM)):
        run.wait_for_phase(phase)
        run.send(number)
    assert run.finish() == 0, run.stderr
    live, _ = check_live_folder(out)
    assert live["stopped_by"] == "SIGHUP" and live["final_pgo_abandoned"]


@pytest.mark.slow
def test_the_end_of_input_is_exit_0_with_every_file(tum: Path, tmp_path: Path) -> None:
    run = live_run(tum, tmp_path / "out")
    assert run.finish() == 0, run.stderr
    for phase in ("start", "model", "frames", "final-pgo", "write", "done"):
        assert f"phase: {phase}" in run.stderr
    live, summary = check_live_folder(tmp_path / "out")
    assert live["stopped_by"] == summary["stopped_by"] == "end of input" and live["frames"] > 0


def test_kill_9_of_the_parent_ends_the_keyframe_process(tum: Path, tmp_path: Path) -> None:
    run = live_run(tum, tmp_path / "out", hold="frames")
    run.wait_for_phase("frames")
    children = [pid for pid in session_processes(run.process.pid) if pid != run.process.pid]
    assert children, "no keyframe process"
    run.process.kill()
    run.process.wait(10)
    deadline = time.monotonic() + GONE_WITHIN_S
    while session_processes(run.process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)  # polling for the exit, bounded: not a sleep the outcome depends on
    assert not session_processes(run.process.pid), "the keyframe process outlived its parent"


def _udp_listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(60)
    return sock


def test_kill_9_mid_run_loses_at_most_the_last_second_of_poses(tmp_path: Path) -> None:
    from fault_harness import SAMPLE

    out = tmp_path / "out"
    with _udp_listener() as sock:
        run = live_run(SAMPLE, out, udp_port=sock.getsockname()[1])
        try:
            last_seq = -1
            while last_seq < KILL_AT_SEQ:  # 2 s into the 5 s flight, counted on the link
                last_seq = json.loads(sock.recv(65535))["seq"]
        finally:
            os.killpg(run.process.pid, signal.SIGKILL)  # parent and keyframe process: nothing gets to write
        run.process.wait(10)
    rows = read_pose_csv(out / "live_poses.csv")
    tracked_poses(out / "live_poses.tum")  # whole lines only
    assert rows, "no pose reached the disk"
    written = max(int(row["seq"]) for row in rows)
    assert written >= last_seq - 1.0 / FRAME_S, f"file ends at seq {written}, link was at {last_seq}"


def test_a_full_disk_keeps_the_live_poses_and_names_the_large_files(tum: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    run = live_run(tum, out, preexec_fn=file_size_limit(256 * 1024))
    run.finish()
    assert_one_line_error(run, "could not write")
    error = next(line for line in run.lines if "error" in line)
    assert all(name in error for name in LARGE_FILES) and "(None)" not in error
    live, summary = check_live_folder(out, pipeline_files=tuple(n for n in ALL_FILES if n not in LARGE_FILES))
    assert live["frames"] > 0 and summary["keyframes"] > 0
    assert all(name in live["pipeline_write_error"] for name in LARGE_FILES)
    assert live["pose_log_error"] is None
    assert_no_temporaries(out)


@pytest.mark.slow
def test_a_disk_too_full_for_the_pose_csv_keeps_whole_lines_and_says_so(tmp_path: Path) -> None:
    from fault_harness import SAMPLE

    out = tmp_path / "out"
    run = live_run(SAMPLE, out, preexec_fn=file_size_limit(4 * 1024))
    run.finish()
    assert_one_line_error(run, "live_poses.csv")
    error = next(line for line in run.lines if "error" in line)
    assert "(None)" not in error and "file size limit" in error
    rows = read_pose_csv(out / "live_poses.csv")
    assert 0 < len(rows) < strict_json(out / "live_summary.json")["frames"]
    assert (out / "live_poses.csv").stat().st_size <= 4 * 1024
    assert_no_temporaries(out)


@pytest.mark.parametrize(
    ("option", "value", "fragment"),
    [
        ("--realtime-speed", "inf", "--realtime-speed must be a positive number"),
        ("--camera-fps", "nan", "--camera-fps must be a positive number"),
        ("--duration", "inf", "--duration must be a positive number"),
        ("--scale", "inf", "--scale must be a positive number"),
        ("--level-wait", "-1", "--level-wait must be 0 or more"),
        ("--mavlink-sysid", "300", "1 to 255"),
        ("--gps-origin", "0,0,nan", "altitude"),
    ],
)
def test_bad_live_values_are_one_line_before_anything_starts(
    tum: Path, tmp_path: Path, capsys, option: str, value: str, fragment: str
) -> None:
    from runtime.cli import main

    argv = ["--tum", str(tum), "--realtime", "--mavlink", "udpout:127.0.0.1:9", "--allow-unscaled"]
    assert main([*argv, "-o", str(tmp_path / "out"), option, value]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vista-edge: error: ") and fragment in err[0], err
    assert not (tmp_path / "out").exists()


class _LongFinishJob:
    """A keyframe job whose final PGO never ends by itself: only a shorten request ends it."""

    def __init__(self, blocking: bool) -> None:
        self.blocking = blocking

    def build(self) -> _IdleBackend:
        return _IdleBackend()

    def finish(self, _backend: _IdleBackend, _info: object, control) -> dict:
        from vista_edge.stop import Abandoned

        control.phase("final-pgo")
        try:
            with control.abandonable():
                if self.blocking:  # a wait for the PGO worker thread
                    threading.Event().wait()
                while True:  # an optimisation running in Python
                    sum(range(1000))
        except Abandoned:
            return {"abandoned": True}


class _IdleBackend:
    backlog = 0

    def wants_frame(self, _urgent: bool) -> bool:
        return True

    def take_frame(self, _frame: object) -> None:
        return None


@pytest.mark.parametrize("blocking", [False, True])
def test_a_shorten_request_abandons_a_running_final_pgo(blocking: bool) -> None:
    from runtime.keyframes.process import KeyframeProcess

    worker = KeyframeProcess(_LongFinishJob(blocking))
    worker.wait_ready(lambda: False)
    phases: list[str] = []
    checks_after_the_phase: list[int] = []

    def shorten_when() -> bool:  # false until the go-ahead for final-pgo went out, then true
        if phases:
            checks_after_the_phase.append(1)
        return len(checks_after_the_phase) >= 2

    result = worker.stop({}, on_phase=phases.append, shorten_when=shorten_when, timeout_s=30)
    assert result == {"abandoned": True} and phases == ["final-pgo"]


def test_a_bad_model_is_one_line_and_leaves_no_live_files(tum: Path, tmp_path: Path) -> None:
    run = live_run(tum, tmp_path / "out", "--model", str(tmp_path / "no-model"))
    run.finish()
    assert_one_line_error(run, "does not exist")
    assert not (tmp_path / "out").exists()
    assert_no_temporaries(tmp_path / "out")


def _keyframe_process(parent: int) -> int:
    """The spawned keyframe child of `parent` (not multiprocessing's resource tracker)."""
    for pid in session_processes(parent):
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ")
        if pid != parent and b"spawn_main" in cmdline:
            return pid
    raise AssertionError("no keyframe process")


def test_a_keyframe_process_killed_mid_run_keeps_the_poses_and_says_why(tmp_path: Path) -> None:
    from fault_harness import SAMPLE

    out = tmp_path / "out"
    with _udp_listener() as sock:
        run = live_run(SAMPLE, out, udp_port=sock.getsockname()[1])
        while json.loads(sock.recv(65535))["seq"] < KILL_AT_SEQ // 2:
            pass
        os.kill(_keyframe_process(run.process.pid), signal.SIGKILL)  # what the out-of-memory killer does
        code = run.finish()
    assert code == 2
    assert_one_line_error(run, "the keyframe process died (killed by SIGKILL")
    live = strict_json(out / "live_summary.json")
    assert "killed by SIGKILL" in live["keyframe_process_error"]
    assert live["stopped_by"] == "keyframe process died"  # not "end of input" (issue 20)
    rows = read_pose_csv(out / "live_poses.csv")
    assert len(rows) == live["frames"]
    assert max(int(row["seq"]) for row in rows) >= KILL_AT_SEQ // 2  # every pose sent before the kill
    assert tracked_poses(out / "live_poses.tum") == live["tracked"]
    assert_no_temporaries(out.parent)
