"""Test helper: the scenes tool's `OracleFrontend` behind the `vista_edge.frontend.Frontend` protocol.

The oracle answers for frame indices, the protocol hands over images: `encode()` looks the
preprocessed image up among the sequence's frames (hashing each frame's 224 crop once).
`render_sequence()` renders a scenes-tool sequence once into the user cache
(`$XDG_CACHE_HOME/vista-edge/scenes/<tool version>/`, default `~/.cache`), shared by every
clone and session; the tool version is a hash of its sources, so a changed tool renders anew.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from conftest import REPO, SCENES_TOOL

from vista_edge.frontend import EncodedView, PairResult
from vista_edge.preprocess import crop_resize

if str(SCENES_TOOL) not in sys.path:
    sys.path.insert(0, str(SCENES_TOOL))

from oracle import OracleFrontend, OracleNoise  # the tool is a folder of scripts, not a package

LEGACY_CACHE = REPO / ".cache" / "scenes"  # where renders lived before the user cache


def scenes_version() -> str:
    """Hash of the scenes tool's sources and requirements: a render is valid for this version only."""
    digest = hashlib.blake2b(digest_size=8)
    for path in [*sorted(SCENES_TOOL.glob("*.py")), SCENES_TOOL / "requirements.txt"]:
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def scenes_cache() -> Path:
    """The render cache of this tool version, outside the repository."""
    root = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return root / "vista-edge" / "scenes" / scenes_version()


# The official images-only loader trims 10 px per side before the resize; so does vista_edge.
EDGE_TRIM = 10
PATCH = 16


def render_sequence(name: str) -> Path:
    """Path of the rendered sequence `name` (e.g. 'loop2'), rendering it first if needed (~2 min).

    A render goes to a staging folder and is renamed into place when complete, so concurrent
    sessions never read half a sequence. A complete render in the old in-repo `.cache/scenes`
    is copied over instead of rendered again (it is left where it is).
    """
    cache = scenes_cache()
    folder = cache / name
    if (folder / "gt.npz").is_file():
        return folder
    cache.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{name}.partial-", dir=cache) as staging:
        legacy = LEGACY_CACHE / name
        if (legacy / "gt.npz").is_file() and (legacy / "README.md").is_file():
            shutil.copytree(legacy, Path(staging) / name)
        else:
            subprocess.run(
                [sys.executable, str(SCENES_TOOL / "make_sequences.py"), "--only", name, "--out", staging],
                check=True,
                cwd=SCENES_TOOL,
                capture_output=True,
            )
        publish_render(Path(staging) / name, folder)
    return folder


def publish_render(rendered: Path, folder: Path) -> None:
    """Rename a complete render into the cache in one step; a session that got there first wins."""
    try:
        os.replace(rendered, folder)
    except OSError:
        if not (folder / "gt.npz").is_file():
            raise


def _digest(view_u8: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(view_u8).tobytes(), digest_size=16).hexdigest()


def patch_tokens(view_u8: np.ndarray) -> np.ndarray:
    """(1, 196, 768) float32: the 16x16 RGB patches of the 224 view, a pixel stand-in for encoder tokens."""
    grid = view_u8.astype(np.float32).reshape(14, PATCH, 14, PATCH, 3).transpose(0, 2, 1, 3, 4)
    return (grid.reshape(1, 196, PATCH * PATCH * 3) / 127.5 - 1.0).astype(np.float32)


@dataclass(frozen=True)
class OracleView(EncodedView):
    """An encoded view that remembers which frame of the sequence it is."""

    frame_index: int = -1


class OracleAdapter:
    """`Frontend` over `OracleFrontend`: encode -> frame index, associate -> one oracle pass."""

    def __init__(self, folder: Path, seed: int = 0, noise: OracleNoise | None = None) -> None:
        self.oracle = OracleFrontend(str(folder), seed=seed, noise=noise, edge=EDGE_TRIM)
        self.sequence = self.oracle.seq
        self._index_of: dict[str, int] = {}
        self._next_unhashed = 0
        self.calls = 0

    def frames(self):
        """(rgb, timestamp) of every frame, in order."""
        for index in range(len(self.sequence)):
            yield self.sequence.rgb(index), float(self.sequence.timestamps[index])

    def _frame_index(self, view_u8: np.ndarray) -> int:
        key = _digest(view_u8)
        while key not in self._index_of and self._next_unhashed < len(self.sequence):
            index = self._next_unhashed
            self._index_of.setdefault(_digest(crop_resize(self.sequence.rgb(index))), index)
            self._next_unhashed += 1
        if key not in self._index_of:
            raise KeyError("encode() got an image that is no frame of the oracle's sequence")
        return self._index_of[key]

    def encode(self, image_rgb_u8: np.ndarray) -> OracleView:
        index = self._frame_index(image_rgb_u8)
        return OracleView(tokens=patch_tokens(image_rgb_u8), frame_index=index)

    def associate(self, view_i: OracleView, view_j: OracleView, *, min_pose_conf: float | None = None) -> PairResult:
        self.calls += 1
        out = self.oracle(view_i.frame_index, view_j.frame_index)
        pose_ij = out["T_ij"].astype(np.float32)
        conf = float(out["pose_conf"])
        result = {"pose_ij": pose_ij, "conf_ij": conf, "pose_ji": np.linalg.inv(pose_ij), "conf_ji": conf}
        if min_pose_conf is None or conf >= min_pose_conf:
            result.update(pts3d_i=out["pts3d_i"], conf_i=out["conf_i"], pts3d_j=out["pts3d_j"], conf_j=out["conf_j"])
        return PairResult(**result)
