"""Where a run without -o writes: the next free out/run, out/run2, …, claimed once, released when left empty."""

from __future__ import annotations

import argparse
from pathlib import Path

from runtime.cli.output_choice import choose_output, claim_default, next_free_folder, release_default
from vista_edge.config import SlamConfig


def test_the_next_free_folder_skips_files_folders_and_links() -> None:
    Path("out").mkdir()
    Path("out/run").mkdir()
    Path("out/run2").write_text("a file")
    Path("out/run3").symlink_to("nowhere")
    assert next_free_folder() == Path("out/run4")


def test_a_folder_another_run_took_meanwhile_is_passed_over() -> None:
    choice = choose_output(argparse.Namespace(output=None), SlamConfig())
    assert choice.path == "out/run" and choice.is_default and not choice.created
    Path("out/run").mkdir(parents=True)  # a run started at the same moment got there first
    claimed = claim_default(choice)
    assert claimed.path == "out/run2" and claimed.label == "the default output folder out/run2"
    assert Path("out/run2").is_dir() and claimed.created == ("out/run2",)


def test_release_removes_only_what_claim_made_and_the_run_left_empty() -> None:
    claimed = claim_default(choose_output(argparse.Namespace(output=None), SlamConfig()))
    assert claimed.created == ("out/run", "out")
    release_default(claimed)
    assert not Path("out").exists()
    written = claim_default(choose_output(argparse.Namespace(output=None), SlamConfig()))
    (Path(written.path) / "summary.json").write_text("{}")
    release_default(written)  # a run that wrote anything keeps its folder
    assert (Path("out/run") / "summary.json").is_file()


def test_given_folders_are_taken_as_given_and_never_created(tmp_path: Path) -> None:
    given = claim_default(choose_output(argparse.Namespace(output="mine/"), SlamConfig(output_dir="theirs")))
    assert (given.path, given.label, given.created) == ("mine/", "-o mine/", ())
    configured = claim_default(choose_output(argparse.Namespace(output=None), SlamConfig(output_dir="theirs")))
    assert configured.label == "the config's output_dir theirs" and not Path("theirs").exists()
