"""vista_edge.program: the one stderr channel (one line per record, tagged by level) and the program's name."""

from __future__ import annotations

import logging
import subprocess
import sys

from vista_edge.program import PROGRAM, StderrHandler, command, command_logger, configure, levels


def test_each_level_keeps_its_one_line_format(channel, capsys) -> None:
    log = logging.getLogger("runtime.anything")
    log.info("SIGINT: stopping, writing what was computed so far")
    log.warning("skipping bad frame %d (%s): truncated", 3, "rgb/3.png")
    log.error("cannot write out/: read-only file system")
    log.debug("reject pass (1, 2)")  # only with --verbose
    assert capsys.readouterr().err.splitlines() == [
        "vista-edge: SIGINT: stopping, writing what was computed so far",
        "vista-edge: warning: skipping bad frame 3 (rgb/3.png): truncated",
        "vista-edge: error: cannot write out/: read-only file system",
    ]


def test_a_sub_command_names_itself_and_the_entry_point_names_the_rest(channel, capsys) -> None:
    command_logger("runtime.cli_eval", command("eval")).warning("no plot: %s", "disk full")
    logging.getLogger("vista_edge.entry").error("bad file")
    assert capsys.readouterr().err.splitlines() == [
        "vista-edge eval: warning: no plot: disk full",
        "vista-edge: error: bad file",
    ]


def test_configuring_again_replaces_the_handler_and_its_program(channel, capsys) -> None:
    configure("vista-export")
    logging.getLogger("export.pipeline").warning("once")
    assert capsys.readouterr().err == "vista-export: warning: once\n"
    assert sum(isinstance(handler, StderrHandler) for handler in logging.getLogger().handlers) == 1


def test_other_libraries_print_only_their_warnings(channel, capsys) -> None:
    logging.getLogger("onnxruntime.quantization").info("pre-processing hint")
    logging.getLogger("onnxruntime.quantization").warning("real problem")
    assert capsys.readouterr().err == "vista-edge: warning: real problem\n"


def test_the_handler_writes_to_the_stderr_of_the_moment() -> None:
    """A stream swapped after `configure` (a --log-file tee, a test's capture) still gets every line."""
    script = (
        "import io, logging, sys\n"
        "from vista_edge.program import configure\n"
        "configure()\n"
        "sys.stderr = io.StringIO()\n"
        "logging.getLogger('vista_edge.x').warning('late')\n"
        "sys.__stdout__.write(sys.stderr.getvalue())\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True)
    assert result.stdout == "vista-edge: warning: late\n" and result.stderr == ""


def test_sub_commands_derive_their_names_from_the_program() -> None:
    assert PROGRAM == "vista-edge" and command("doctor") == "vista-edge doctor"


def test_a_spawned_process_takes_over_the_levels_of_the_run(channel, capsys) -> None:
    """-q and --verbose reach the keyframe process: `configure(levels=levels())` there."""
    providers = logging.getLogger("vista_edge.providers")
    providers.setLevel(logging.WARNING)  # -q
    try:
        taken = levels()
        assert taken["vista_edge.providers"] == logging.WARNING and taken["vista_edge"] == logging.INFO
        providers.setLevel(logging.NOTSET)  # as in a fresh process
        configure(levels=taken)
        providers.info("providers: encoder, decoder, point_head run on cpu")
        providers.warning("cuda skipped: not in this onnxruntime build")
        assert capsys.readouterr().err == "vista-edge: warning: cuda skipped: not in this onnxruntime build\n"
    finally:
        providers.setLevel(logging.NOTSET)
