"""Where a run writes: `-o DIR`, else the config's `output_dir`, else a fresh numbered folder.

A run without `-o` never lands in an earlier run's folder, as in Ultralytics (`runs/detect/predict`,
`predict2`, …): it takes the first of `out/run`, `out/run2`, `out/run3`, … that does not exist,
relative to the working directory, and creates it just before the output folder is checked, so two
runs started at once never share one. A folder the run created and left empty (an error before
anything was written) is removed again. `-o` and `output_dir` are taken as given: an earlier run
there is refused unless `--overwrite`. Errors name the folder the way it was chosen: `-o out/`,
`the config's output_dir runs/a`, or `the default output folder out/run3`.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import logging
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
DEFAULT_PARENT = Path("out")
DEFAULT_NAME = "run"


@dataclass(frozen=True)
class OutputChoice:
    """The output folder of a run, how errors name it, and whether this run created it (a default folder)."""

    path: str
    label: str
    is_default: bool = False
    created: tuple[str, ...] = ()  # the folders `claim_default` made, innermost first


def numbered_folder(parent: Path, name: str, number: int) -> Path:
    """`parent/name` for the first run, `parent/name2`, `parent/name3`, … after it."""
    return parent / (name if number == 1 else f"{name}{number}")


def next_free_folder(parent: Path = DEFAULT_PARENT, name: str = DEFAULT_NAME) -> Path:
    """The first numbered folder that does not exist yet (nothing is created)."""
    for number in itertools.count(1):
        candidate = numbered_folder(parent, name, number)
        if not candidate.exists() and not candidate.is_symlink():
            break
    return candidate


def choose_output(args: argparse.Namespace, config: Any) -> OutputChoice:
    """`-o` if given, else the config's `output_dir`, else the next free default folder (not created yet).

    One line when `-o` overrides a different `output_dir`.
    """
    if args.output is not None:
        if config.output_dir is not None and str(args.output) != config.output_dir:
            log.info(f"-o {args.output} wins over the config's output_dir {config.output_dir}")
        return OutputChoice(str(args.output), f"-o {args.output}")
    if config.output_dir is not None:
        return OutputChoice(config.output_dir, f"the config's output_dir {config.output_dir}")
    folder = next_free_folder()
    return OutputChoice(str(folder), default_label(folder), is_default=True)


def default_label(folder: Path) -> str:
    return f"the default output folder {folder}"


def claim_default(choice: OutputChoice) -> OutputChoice:
    """Create the default folder (the next free one, if another run took it meanwhile); others as they are.

    A folder that cannot be created is returned uncreated: the output-folder check names the reason.
    """
    if not choice.is_default:
        return choice
    folder = Path(choice.path)
    missing = [str(parent) for parent in folder.parents if parent != Path(".") and not parent.exists()]
    while True:
        try:
            folder.mkdir(parents=True)
        except FileExistsError:  # another run took it since it was chosen
            folder = next_free_folder(folder.parent)
            continue
        except OSError:
            return choice
        return replace(choice, path=str(folder), label=default_label(folder), created=(str(folder), *missing))


def release_default(choice: OutputChoice) -> None:
    """Remove the folders `claim_default` created that the run left empty (it stopped before writing)."""
    for folder in choice.created:
        with contextlib.suppress(OSError):
            Path(folder).rmdir()  # fails, as it should, once anything is in it
