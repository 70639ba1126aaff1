"""Build a folder beside its target, then put it in place in one step.

A reader (or a stop, a crash, a full disk) then sees the target either as it was or complete:
never half a file, never old and new files mixed. The staging folder is hidden in the
target's parent (same file system, so the final rename is atomic) and is removed on any exit
from `staged_folder`, including exceptions raised by stop signals.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

STAGING_MARK = ".vista-staging-"
FOLDER_MODE = 0o755  # mkdtemp creates 0700; the published folder is meant to be shared


def staging_prefix(target: Path) -> str:
    """Hidden name prefix of `target`'s staging folders (also what `remove_stale_staging` looks for)."""
    return f".{target.name}{STAGING_MARK}"


@contextmanager
def staged_folder(target: Path) -> Iterator[Path]:
    """A fresh empty folder beside `target`, removed on exit unless `publish` moved it away."""
    staging = Path(tempfile.mkdtemp(prefix=staging_prefix(target), dir=target.parent))
    try:
        os.chmod(staging, FOLDER_MODE)
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def publish(staging: Path, target: Path) -> None:
    """Put `staging`'s files at `target`: one atomic rename when `target` is missing or empty.

    A target that already holds files (the `live_*` files a live run appends as it goes) gets
    the staged files moved in one by one, each rename atomic, same names replaced.
    """
    try:
        os.replace(staging, target)  # POSIX: replaces an empty folder in one step
        return
    except OSError as err:
        if err.errno not in (errno.ENOTEMPTY, errno.EEXIST):
            raise
    for entry in sorted(staging.iterdir()):
        os.replace(entry, target / entry.name)
    staging.rmdir()


def remove_stale_staging(target: Path) -> None:
    """Remove staging folders of `target` that a killed process (kill -9, power loss) left behind."""
    if not target.parent.is_dir():
        return
    for leftover in target.parent.glob(staging_prefix(target) + "*"):
        shutil.rmtree(leftover, ignore_errors=True)
