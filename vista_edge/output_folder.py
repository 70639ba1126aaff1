"""Check and claim the `-o DIR` of a run before it reads a single frame; clear an earlier run only on request.

A run that finds out at the end that it cannot write has wasted the flight. So before the
source opens, `-o` is resolved (symlinks followed) and must be a folder (or creatable) with at
least `min_free_bytes` free, and nobody else may be writing there: the run takes the folder's
lock (`fcntl.flock`, see `vista_edge.staging`) and holds it to its end, so a second run into the
same folder is refused before it touches anything. The check then makes a staging folder where
the run will stage its files and writes a byte there, so what would fail at the end (a
read-only mount, a file-size limit, a full card) fails now.

A folder with an earlier run is refused unless `overwrite`, which removes exactly the files a
run writes (`RUN_FILES`, `LIVE_FILES`) and says which; it never recurses into a folder and never
removes a file no run writes. A folder holding only files of others is refused without
`overwrite`; with it, the run is written beside them.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import resource
import shutil
from dataclasses import dataclass
from pathlib import Path

from vista_edge.errors import OutputError
from vista_edge.staging import STAGING_MARK, FolderLock, holder_pid, new_staging, remove_stale_staging

# Everything a recorded run writes (and the official `rerun_save` recording, also in the folder).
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
        "rerun_recording.rrd",
    }
)
# What a live run writes as it goes, and its one temporary (`live_summary.json` is replaced by rename).
LIVE_FILES = frozenset({"live_poses.tum", "live_poses.csv", "live_summary.json", ".live_summary.json.tmp"})
# What a file system puts at its root (an SD card or a USB stick as -o): never a user's file, never ours.
FILE_SYSTEM_ENTRIES = frozenset(
    {"lost+found", "System Volume Information", ".Trashes", ".fseventsd", ".Spotlight-V100"}
)
# What the small files of a run need (trajectory, summary, plot, live poses): below it, refuse.
MIN_FREE_BYTES = 512 * 1024
log = logging.getLogger(__name__)


def effective_errno(err: OSError, where: Path | None = None) -> int | None:
    """`err.errno`, or for a short write without one (NumPy's "N requested and 0 written") the
    likely cause: the file-size limit when one is set, else a full file system at `where`."""
    if err.errno is not None:
        return err.errno
    if resource.getrlimit(resource.RLIMIT_FSIZE)[0] != resource.RLIM_INFINITY:
        return errno.EFBIG
    if where is not None:
        with contextlib.suppress(OSError):
            if shutil.disk_usage(nearest_existing(where)).free < MIN_FREE_BYTES:
                return errno.ENOSPC
    return None


def describe_os_error(err: OSError, where: Path | None = None) -> str:
    """`err`'s reason in words, never "(None)" (an OSError without errno carries only its args)."""
    number = effective_errno(err, where)
    if number == errno.EFBIG:
        return "file size limit reached (ulimit -f)"
    if number is not None and err.errno is None:
        return os.strerror(number)
    return err.strerror or str(err) or type(err).__name__


def os_error_fix(err: OSError, where: Path) -> str:
    """What to do about `err` while writing in `where`, by its errno (a full disk names its free space)."""
    number = effective_errno(err, where)
    if number == errno.EFBIG:
        return "raise the file size limit (ulimit -f unlimited) and run again"
    if number in (errno.ENOSPC, errno.EDQUOT):
        try:
            free = shutil.disk_usage(nearest_existing(where)).free
        except OSError:
            return "free some space on that file system and run again"
        return f"{free / 2**20:.1f} MiB free on that file system: free some space there and run again"
    if number == errno.EROFS:
        return "the file system is read-only: choose a -o DIR on a writable one"
    if number in (errno.EACCES, errno.EPERM):
        return "no permission to write there: choose a -o DIR you may write in"
    if number == errno.ENAMETOOLONG:
        return "the path is too long for the file system: choose a shorter -o DIR"
    return "choose another -o DIR"


@dataclass
class ClaimedFolder:
    """An output folder this process holds (`lock`) until `release`; `path` is resolved.

    A folder the claim created and nothing was written to (the run failed before its first
    file) is removed again on release, so a refused run leaves no trace.
    """

    path: Path
    lock: FolderLock
    created: bool = False

    def release(self) -> None:
        if self.created:
            with contextlib.suppress(OSError):
                self.path.rmdir()  # only when still empty, and while still holding it
        self.lock.release()


def prepare_output_folder(
    folder: str | Path, *, overwrite: bool, min_free_bytes: int = MIN_FREE_BYTES, label: str | None = None
) -> ClaimedFolder:
    """Check and claim `folder` for a run, or raise a one-line `OutputError` (see the module docstring).

    Call it before the input is opened. The folder is created (empty) if missing, and removed
    again by `release` if nothing was written to it; what was there of an earlier run is
    removed only with `overwrite`. Errors start with `label` (default `-o FOLDER`).
    """
    return claim_output_folder(folder, overwrite=overwrite, min_free_bytes=min_free_bytes, kind="run", label=label)


def claim_output_folder(
    folder: str | Path,
    *,
    overwrite: bool,
    min_free_bytes: int = MIN_FREE_BYTES,
    kind: str = "run",
    label: str | None = None,
) -> ClaimedFolder:
    """Resolve, lock and probe `folder`; clear an earlier run's files (`kind` "run") with `overwrite`.

    `kind` "export" leaves the folder's entries to the caller (an export replaces its earlier
    files only once the new one is complete).
    """
    given = Path(folder)
    label = label or f"-o {given}"  # how errors name the folder: as the user chose it
    target = Path(os.path.realpath(given))
    if target.exists() and not target.is_dir():
        raise OutputError(f"{label} is a file, not a folder: give a folder path")
    existing = nearest_existing(target)
    if not existing.is_dir():
        raise OutputError(f"{label}: {existing} is a file, not a folder: give a folder path")
    created = not target.exists() and _create(label, target, existing)
    lock = _lock(label, target)
    try:
        remove_stale_staging(target)
        if kind == "run":
            _clear_earlier_run(label, given, target, overwrite)
        _probe(label, target)
        _require_free_space(label, target, min_free_bytes)
    except BaseException:
        ClaimedFolder(target, lock, created).release()
        raise
    return ClaimedFolder(target, lock, created)


def nearest_existing(path: Path) -> Path:
    """`path` itself or its closest ancestor that exists."""
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _create(label: str, target: Path, existing: Path) -> bool:
    """Make the missing folder; False when another run made it just now (then the lock decides)."""
    try:
        target.mkdir(parents=True)
    except FileExistsError:
        return False
    except OSError as err:
        raise OutputError(
            f"{label}: cannot write in {existing} ({describe_os_error(err)}): {os_error_fix(err, existing)}"
        ) from None
    return True


def _lock(label: str, target: Path) -> FolderLock:
    """The folder's lock, or the one-line refusal naming the run that holds it."""
    try:
        lock = FolderLock.take(target)
    except OSError as err:
        raise OutputError(f"{label}: cannot open {target} ({describe_os_error(err)}): choose another -o") from None
    if lock is None:
        pid = holder_pid(target)
        who = f"another run (pid {pid})" if pid else "another run"
        raise OutputError(
            f"{label}: {who} is writing there now: wait for it to end or choose another -o (nothing was touched)"
        )
    return lock


def _clear_earlier_run(label: str, given: Path, target: Path, overwrite: bool) -> None:
    entries = sorted(entry.name for entry in target.iterdir() if entry.name not in FILE_SYSTEM_ENTRIES)
    ours = [name for name in entries if is_run_file(name) and not (target / name).is_dir()]
    foreign = [name for name in entries if name not in ours and not name.startswith(STAGING_MARK)]
    if not overwrite and ours:
        shown = ", ".join(ours[:3]) + (", …" if len(ours) > 3 else "")
        raise OutputError(
            f"{label} holds an earlier run ({shown}): pass --overwrite to replace it, or choose a new folder"
        )
    if not overwrite and foreign:
        shown = ", ".join(foreign[:3]) + (", …" if len(foreign) > 3 else "")
        raise OutputError(
            f"{label} holds files that are not a vista-edge run ({shown}): choose a new or empty folder, "
            "or pass --overwrite to write the run beside them (they are kept)"
        )
    if ours:
        remove_entries(target, ours)
        kept = f"; kept {', '.join(foreign)}" if foreign else ""
        log.info(f"--overwrite: removed {', '.join(ours)} from {given}{kept}")


def is_run_file(name: str) -> bool:
    """True for the exact name of a file some vista-edge run writes (or leaves while writing)."""
    return name in RUN_FILES or name in LIVE_FILES


def _probe(label: str, target: Path) -> None:
    """Make a staging folder where the run's will go and write a byte in it: an unwritable, read-only,
    full or size-limited file system fails here, not after the flight. `os.access` is no answer
    for root, who may write anywhere but on a read-only mount."""
    try:
        staging, lock = new_staging(target, "probe-")
    except OSError as err:
        raise OutputError(
            f"{label}: cannot write in {target} ({describe_os_error(err)}): {os_error_fix(err, target)}"
        ) from None
    try:
        with open(staging / "probe", "wb") as handle:
            handle.write(b"\0")
            handle.flush()
            os.fsync(handle.fileno())
    except OSError as err:
        raise OutputError(
            f"{label}: cannot write in {target} ({describe_os_error(err)}): {os_error_fix(err, target)}"
        ) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        lock.release()


def _require_free_space(label: str, where: Path, min_free_bytes: int) -> None:
    free = shutil.disk_usage(where).free
    if free < min_free_bytes:
        raise OutputError(
            f"{label}: only {free / 2**20:.1f} MiB free there, a run needs at least "
            f"{min_free_bytes / 2**20:.1f} MiB: free some space on that file system or choose another folder"
        )


def remove_entries(target: Path, names: list[str]) -> None:
    """Remove the named files of `target` (never a folder): what `--overwrite` replaces."""
    for name in names:
        path = target / name
        try:
            os.unlink(path)
        except FileNotFoundError:
            continue
        except OSError as err:
            raise OutputError(
                f"--overwrite: cannot remove {path} ({describe_os_error(err)}): remove it by hand"
            ) from None
