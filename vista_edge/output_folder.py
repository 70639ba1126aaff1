"""Check the `-o DIR` of a run before it reads a single frame; clear an earlier run only on request.

A run that finds out at the end that it cannot write has wasted the flight. So before the
source opens: the folder must be a folder (or creatable), writable, hold at least
`min_free_bytes`, and be empty — a folder with an earlier run is refused unless `overwrite`,
which removes that run's files (pipeline files, `live_*` files, leftovers of a killed run)
first, so results of two runs are never mixed. Files that no run writes are never removed.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from pathlib import Path

from vista_edge.errors import OutputError
from vista_edge.staging import STAGING_MARK, remove_stale_staging

# Everything a recorded run writes; `live_*` files and hidden temporaries (`.NAME.*`) are matched by prefix.
RUN_FILES = frozenset(
    {
        "trajectory.npy",
        "scales.npy",
        "depths.npy",
        "confs.npz",
        "intrinsics.npy",
        "view_graph.npz",
        "pointcloud.ply",
        "trajectory_tum.txt",
        "summary.json",
        "trajectory.png",
    }
)
LIVE_PREFIX = "live_"
# What the small files of a run need (trajectory, summary, plot, live poses): below it, refuse.
MIN_FREE_BYTES = 4 * 1024 * 1024


def describe_os_error(err: OSError) -> str:
    """`err`'s reason in words, never "(None)" (an OSError without errno carries only its args)."""
    if err.errno == errno.EFBIG:
        return "file too large for the file-size limit"
    return err.strerror or str(err) or type(err).__name__


def prepare_output_folder(folder: str | Path, *, overwrite: bool, min_free_bytes: int = MIN_FREE_BYTES) -> Path:
    """Make `folder` an empty, writable folder with `min_free_bytes` free, or raise one-line `OutputError`.

    Call it before the input is opened. With `overwrite` an earlier run's files are removed;
    without it a folder that holds anything is refused.
    """
    target = Path(folder)
    _require_folder(target)
    remove_stale_staging(target)
    leftovers = sorted(entry.name for entry in target.iterdir())
    if leftovers:
        foreign = [name for name in leftovers if not is_run_file(name)]
        shown = ", ".join(leftovers[:3]) + (", …" if len(leftovers) > 3 else "")
        if foreign:
            raise OutputError(
                f"-o {target} holds files that are not a vista-edge run ({', '.join(foreign[:3])}): "
                "choose a new or empty folder"
            )
        if not overwrite:
            raise OutputError(
                f"-o {target} holds an earlier run ({shown}): pass --overwrite to replace it, or choose a new folder"
            )
        _remove_run_files(target, leftovers)
    _require_writable(target)
    _require_free_space(target, min_free_bytes)
    return target


def is_run_file(name: str) -> bool:
    """True for a file name that some vista-edge run writes (or leaves while writing)."""
    if name in RUN_FILES or name.startswith(LIVE_PREFIX) or STAGING_MARK in name:
        return True
    hidden = name.startswith(".") and name[1:]
    return bool(hidden) and (hidden.startswith(LIVE_PREFIX) or any(hidden.startswith(f"{run}.") for run in RUN_FILES))


def _require_folder(target: Path) -> None:
    if target.exists() and not target.is_dir():
        raise OutputError(f"-o {target} is a file, not a folder: give a folder path")
    for parent in target.parents:
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"-o {target}: {parent} is a file, not a folder: give a folder path")
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create -o {target} ({describe_os_error(err)}): choose a writable folder") from None


def _require_writable(target: Path) -> None:
    """Create and remove a probe where the files (in `target`) and the staging folder (beside it) go.

    `os.access` is no answer for root, who may write anywhere but on a read-only mount.
    """
    for where in (target, target.resolve().parent):
        try:
            Path(tempfile.mkdtemp(prefix=".vista-probe-", dir=where)).rmdir()
        except OSError as err:
            raise OutputError(
                f"-o {target}: cannot write in {where} ({describe_os_error(err)}): choose a writable folder"
            ) from None


def _require_free_space(target: Path, min_free_bytes: int) -> None:
    free = shutil.disk_usage(target).free
    if free < min_free_bytes:
        raise OutputError(
            f"-o {target}: only {free / 2**20:.1f} MiB free, a run needs at least {min_free_bytes / 2**20:.1f} MiB: "
            "free some space or choose another folder"
        )


def _remove_run_files(target: Path, names: list[str]) -> None:
    for name in names:
        path = target / name
        try:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                os.unlink(path)
        except OSError as err:
            raise OutputError(
                f"--overwrite: cannot remove {path} ({describe_os_error(err)}): remove it by hand"
            ) from None
