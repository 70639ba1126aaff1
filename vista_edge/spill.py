"""Keyframe data moved out of RAM into files, so a flight of any length has flat memory.

A live run retires keyframes older than its active window: their image, grey view, encoding and
depth / confidence maps are written once to a file each and replaced by a `Spilled` handle. Code
that needs one later — a loop pass with an old keyframe, its scale edge, the final output
folder — calls `resolve()`, which reads it back for that use only: nothing of a retired keyframe
stays resident.
"""

from __future__ import annotations

import logging
import pickle
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from vista_edge.staging import FolderLock

log = logging.getLogger("vista_edge.spill")


class Spilled:
    """A value written to disk; `load()` reads it back (a fresh copy each time).

    The path is kept as a plain string: a flight retires thousands of values, and a `Path`
    object costs several times the bytes of its text.
    """

    __slots__ = ("path",)

    def __init__(self, path: str) -> None:
        self.path = path

    def load(self) -> Any:
        with open(self.path, "rb") as handle:
            return pickle.load(handle)


def resolve(value: Any) -> Any:
    """`value`, read back from disk first if it was spilled."""
    return value.load() if isinstance(value, Spilled) else value


class Spill:
    """A folder of spilled values (a locked staging folder in the run's output folder, removed by `close`).

    A full disk (or a file-size limit) must not stop the flight: from the first failed write
    on, values stay in RAM (`full` is set, a warning is logged once) and scratch arrays are
    plain zeroed arrays.
    """

    def __init__(self, beside: Path, prefix: str) -> None:
        beside.mkdir(parents=True, exist_ok=True)
        self.folder = Path(tempfile.mkdtemp(prefix=prefix, dir=beside))
        # held while this process lives: another run removes the folder only once it is dead
        self._lock = FolderLock.take(self.folder)
        self._folder_text = str(self.folder)
        self._count = 0
        self.full = False

    def _path(self, suffix: str) -> str:
        self._count += 1
        return f"{self._folder_text}/{self._count}{suffix}"

    def keep(self, value: Any) -> Spilled:
        """`value` written to disk once; its handle (a handle is returned as is)."""
        if isinstance(value, Spilled) or self.full:
            return value
        path = self._path(".pickle")
        try:
            with open(path, "wb") as handle:
                pickle.dump(value, handle, protocol=pickle.HIGHEST_PROTOCOL)
        except OSError as err:
            self._disk_full(path, err)
            return value
        return Spilled(path)

    def scratch(self, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        """A writable zero-filled memory-mapped array (large output arrays built without RAM)."""
        if not self.full:
            path = self._path(".npy")
            try:
                return np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=shape)
            except OSError as err:
                self._disk_full(path, err)
        return np.zeros(shape, dtype)

    def _disk_full(self, path: str, err: OSError) -> None:
        Path(path).unlink(missing_ok=True)
        self.full = True
        log.warning(
            "cannot retire keyframes to %s (%s): keeping them in memory; free some disk space", self.folder, err
        )

    def close(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)
        if self._lock is not None:
            self._lock.release()
