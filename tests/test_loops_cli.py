"""`vista-edge vocab build` end to end: train from images, load the result, typed errors."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import skimage.data

from runtime.cli import main
from vista_edge.loops import load_vocabulary


def _write_images(folder: Path) -> list[str]:
    paths = []
    for name in ("coins", "horse", "clock", "page"):
        photo = np.asarray(getattr(skimage.data, name)())
        photo = photo if photo.ndim == 2 else cv2.cvtColor(photo[..., :3], cv2.COLOR_RGB2BGR)
        path = folder / f"{name}.png"
        cv2.imwrite(str(path), photo.astype(np.uint8))
        paths.append(str(path))
    return paths


def test_build_writes_a_loadable_vocabulary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    output = tmp_path / "voc.txt"
    assert main(["vocab", "build", *_write_images(tmp_path), "-o", str(output), "-k", "5", "-L", "3"]) == 0
    vocabulary = load_vocabulary(output)
    assert (vocabulary.branching, vocabulary.depth) == (5, 3)
    assert 10 < vocabulary.n_words <= 5**3
    assert f"{vocabulary.n_words} words" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        (["-k", "1"], "out of range"),
        (["--bad-image"], "cannot read image"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(extra: list[str], fragment: str, tmp_path: Path, capsys) -> None:
    images = _write_images(tmp_path)
    if extra == ["--bad-image"]:
        broken = tmp_path / "broken.png"
        broken.write_bytes(b"not a png")
        images, extra = [*images, str(broken)], []
    assert main(["vocab", "build", *images, "-o", str(tmp_path / "v.txt"), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("vista-edge: error:") and fragment in err and "\n" not in err
