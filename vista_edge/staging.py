"""Build a run's files in a hidden staging folder inside its output folder, then move them in.

A reader (or a stop, a crash, a full disk) then sees each file either as it was or complete:
never half a file. The staging folder lives *inside* the output folder, so it is always on the
output's own file system — an SD card, a USB stick, a docker volume, a symlinked `-o` — and its
name has a fixed length whatever the folder is called. Publishing moves the files, never the
folder (a mount point cannot be renamed), each rename atomic, the file that says "complete"
(`summary.json`, `manifest.json`) last. Before it moves anything it checks that no file it is
about to publish appeared meanwhile (another run): such a run's files are kept, not mixed in.

Each staging folder is locked (`fcntl.flock`) by the process that fills it, for as long as it
lives; the kernel drops the lock when that process dies, even by kill -9 or a power cut. So a
later run removes a leftover staging folder only when nobody holds its lock.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vista_edge.errors import OutputError

STAGING_MARK = ".vista-staging-"
FOLDER_MODE = 0o755  # mkdtemp creates 0700; the published folder is meant to be shared
COMPLETE_LAST = ("summary.json", "manifest.json")  # published last: present means complete
KEPT_PREFIX = "unpublished-"  # where a run's files go when another run published meanwhile


class FolderLock:
    """An exclusive `flock` on a folder, held until `release` or the end of this process.

    The descriptor is not inherited by child processes (Python's default), so a lock dies with
    its process. On a file system without flock (some network mounts) the lock is a no-op.
    """

    def __init__(self, fd: int, held: bool = True) -> None:
        self._fd: int | None = fd
        self.held = held  # False where the file system has no flock

    @classmethod
    def take(cls, folder: Path) -> FolderLock | None:
        """The lock of `folder`, or None while another process holds it."""
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                os.close(fd)
                return None
            return cls(fd, held=False)  # no flock here: nothing to hold, nothing to tell
        return cls(fd)

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)  # closing the last descriptor drops the flock
            self._fd = None


def in_use(folder: Path) -> bool:
    """True while a live process holds `folder`'s lock (or when that cannot be told)."""
    try:
        lock = FolderLock.take(folder)
    except OSError:
        return True
    if lock is None:
        return True
    lock.release()
    return not lock.held  # without flock, a staging folder might be in use: keep it


def holder_pid(folder: Path) -> int | None:
    """The pid holding `folder`'s flock, from /proc/locks (None when not found)."""
    try:
        info = folder.stat()
        table = Path("/proc/locks").read_text()
    except OSError:
        return None
    device = f"{os.major(info.st_dev):02x}:{os.minor(info.st_dev):02x}:{info.st_ino}"
    for line in table.splitlines():
        fields = line.split()
        if len(fields) > 5 and fields[1] == "FLOCK" and fields[5] == device and fields[4].isdigit():
            return int(fields[4])
    return None


def share(path: Path, mode: int) -> None:
    """`chmod` where the file system keeps modes; FAT and exFAT cards refuse it (EPERM) and fix them."""
    with contextlib.suppress(PermissionError, NotImplementedError):
        os.chmod(path, mode)


def new_staging(target: Path, kind: str = "") -> tuple[Path, FolderLock]:
    """A fresh, locked, hidden folder inside `target` (created), e.g. kind "keyframes-" for a spill."""
    target.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=STAGING_MARK + kind, dir=target))
    share(staging, FOLDER_MODE)
    lock = FolderLock.take(staging)
    if lock is None:  # a folder made just now: nobody else can hold it
        raise OutputError(f"{staging} is locked by another process: choose another -o")
    return staging, lock


# What each open staging folder's target held when staging began: publish compares against it.
_BEFORE: dict[Path, dict[str, tuple[int, int]]] = {}


def _identities(target: Path) -> dict[str, tuple[int, int]]:
    """Name -> (inode, mtime) of every entry in `target`."""
    found = {}
    for entry in os.scandir(target):
        info = entry.stat(follow_symlinks=False)
        found[entry.name] = (info.st_ino, info.st_mtime_ns)
    return found


@contextmanager
def staged_folder(target: Path) -> Iterator[Path]:
    """A fresh empty staging folder in `target`, removed on exit (once `publish` emptied it, or not)."""
    staging, lock = new_staging(target)
    _BEFORE[staging] = _identities(target)
    try:
        yield staging
    finally:
        _BEFORE.pop(staging, None)
        shutil.rmtree(staging, ignore_errors=True)
        lock.release()


def publish(staging: Path, target: Path) -> None:
    """Move `staging`'s files into `target`, one atomic rename each, the completion files last.

    A file of the same name that appeared (or changed) in `target` since `staged_folder` began
    means another run published there meanwhile: then nothing is moved, the staged files are
    kept in `target/unpublished-PID/` and the OutputError says so. Files that were there before
    (an earlier save of the same results) are replaced.
    """
    names = sorted((entry.name for entry in staging.iterdir()), key=lambda name: (name in COMPLETE_LAST, name))
    before, now = _BEFORE.get(staging, {}), _identities(target)
    clashing = [name for name in names if name in now and before.get(name) != now[name]]
    if clashing:
        kept = target / f"{KEPT_PREFIX}{os.getpid()}"
        os.replace(staging, kept)
        raise OutputError(
            f"{target} got {', '.join(clashing[:3])} from another run while this one ran: this run's files "
            f"are kept in {kept}; give each run its own -o"
        )
    for name in names:
        os.replace(staging / name, target / name)


def remove_stale_staging(target: Path) -> list[str]:
    """Remove the staging folders in `target` whose owner is dead (kill -9, power loss); their names."""
    removed = []
    if not target.is_dir():
        return removed
    for leftover in sorted(target.glob(STAGING_MARK + "*")):
        if leftover.is_dir() and not leftover.is_symlink() and not in_use(leftover):
            shutil.rmtree(leftover, ignore_errors=True)
            removed.append(leftover.name)
    return removed
