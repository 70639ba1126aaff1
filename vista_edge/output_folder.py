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
MIN_FREE_BYTES = 512 * 1024


def describe_os_error(err: OSError) -> str:
    """`err`'s reason in words, never "(None)" (an OSError without errno carries only its args)."""
    if err.errno == errno.EFBIG:
        return "file too large for the file-size limit"
    return err.strerror or str(err) or type(err).__name__


def prepare_output_folder(folder: str | Path, *, overwrite: bool, min_free_bytes: int = MIN_FREE_BYTES) -> Path:
    """Check that `folder` can take a run, or raise a one-line `OutputError`; returns it as a Path.

    Call it before the input is opened. It creates nothing: the folder (or its nearest
    existing parent) must be a writable folder with `min_free_bytes` free, and a folder that
    holds anything is refused, unless `overwrite` and everything in it is an earlier run's
    files, which are then removed.
    """
    target = Path(folder)
    if target.exists() and not target.is_dir():
        raise OutputError(f"-o {target} is a file, not a folder: give a folder path")
    existing = nearest_existing(target)
    if not existing.is_dir():
        raise OutputError(f"-o {target}: {existing} is a file, not a folder: give a folder path")
    remove_stale_staging(target)
    if target.is_dir():
        _clear_earlier_run(target, overwrite)
    require_writable(target)
    _require_free_space(existing, min_free_bytes)
    return target


def nearest_existing(path: Path) -> Path:
    """`path` itself or its closest ancestor that exists."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _clear_earlier_run(target: Path, overwrite: bool) -> None:
    leftovers = sorted(entry.name for entry in target.iterdir())
    if not leftovers:
        return
    foreign = [name for name in leftovers if not is_run_file(name)]
    if foreign:
        raise OutputError(
            f"-o {target} holds files that are not a vista-edge run ({', '.join(foreign[:3])}): "
            "choose a new or empty folder"
        )
    if not overwrite:
        shown = ", ".join(leftovers[:3]) + (", …" if len(leftovers) > 3 else "")
        raise OutputError(
            f"-o {target} holds an earlier run ({shown}): pass --overwrite to replace it, or choose a new folder"
        )
    remove_entries(target, leftovers)


def is_run_file(name: str) -> bool:
    """True for a file name that some vista-edge run writes (or leaves while writing)."""
    if name in RUN_FILES or name.startswith(LIVE_PREFIX) or STAGING_MARK in name:
        return True
    hidden = name.startswith(".") and name[1:]
    return bool(hidden) and (hidden.startswith(LIVE_PREFIX) or any(hidden.startswith(f"{run}.") for run in RUN_FILES))


def require_writable(target: Path) -> None:
    """Create and remove a probe where the files go (`target`, or the parent that will hold it) and
    where the staging folder goes (beside `target`). `os.access` is no answer for root, who may
    write anywhere but on a read-only mount.
    """
    for where in sorted({nearest_existing(target), nearest_existing(target.absolute().parent)}):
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


def remove_entries(target: Path, names: list[str]) -> None:
    """Remove the named files (or folders) of `target`: what `--overwrite` replaces."""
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
