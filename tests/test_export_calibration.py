"""`vista-export --calibration-images`: int8 calibrated on the user's frames (folder or video), bad input one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import REPO

from export.precision import MAX_CALIBRATION_FRAMES, calibration_views, view_pairs
from vista_edge.errors import InputError
from vista_edge.preprocess import crop_resize

SCRIPT = Path(sys.executable).with_name("vista-export")
FRAMES = REPO / "samples" / "loop2_short" / "rgb"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(SCRIPT), *args], capture_output=True, text=True, timeout=300)


def _frames(folder: Path, count: int, size: tuple[int, int] = (96, 128)) -> list[np.ndarray]:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (*size, 3), dtype=np.uint8) for _ in range(count)]
    for k, image in enumerate(images):
        cv2.imwrite(str(folder / f"{k:03d}.png"), image[:, :, ::-1])
    return images


def test_folder_frames_are_preprocessed_like_keyframes(tmp_path: Path) -> None:
    images = _frames(tmp_path / "f", 3)
    (tmp_path / "f" / "notes.txt").write_text("not an image")
    views = calibration_views(tmp_path / "f")
    assert len(views) == 3 and all(v.shape == (224, 224, 3) and v.dtype == np.uint8 for v in views)
    np.testing.assert_array_equal(views[1], crop_resize(images[1]))
    pairs = view_pairs(views)
    assert len(pairs) == 2 and pairs[0][1] is views[1]


def test_many_frames_are_spread_evenly() -> None:
    views = calibration_views(FRAMES, limit=5)
    files = sorted(FRAMES.iterdir())
    first, last = (cv2.imread(str(files[k]))[:, :, ::-1] for k in (0, len(files) - 1))
    assert len(views) == 5
    np.testing.assert_array_equal(views[0], crop_resize(np.ascontiguousarray(first)))
    np.testing.assert_array_equal(views[-1], crop_resize(np.ascontiguousarray(last)))
    assert MAX_CALIBRATION_FRAMES == 32


def test_video_frames(tmp_path: Path) -> None:
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (128, 96))
    for image in _frames(tmp_path / "src", 6):
        writer.write(image[:, :, ::-1].copy())
    writer.release()
    assert len(calibration_views(video, limit=4)) == 4


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda p: p / "absent", "does not exist"),
        (lambda p: (p / "empty").mkdir() or p / "empty", "holds no images"),
        (lambda p: _frames(p / "one", 1) and p / "one", "1 frame(s) read, at least 2"),
        (lambda p: (p / "bad.mp4").write_bytes(b"junk") and p / "bad.mp4", "nor a video"),
        (lambda p: _frames(p / "small", 2, (16, 16)) and p / "small", "too small"),
    ],
)
def test_bad_calibration_input_is_one_line(make, fragment: str, tmp_path: Path) -> None:
    path = make(tmp_path)
    with pytest.raises(InputError) as err:
        calibration_views(path)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_unreadable_image_names_the_file(tmp_path: Path) -> None:
    _frames(tmp_path / "f", 2)
    (tmp_path / "f" / "001.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match=r"cannot read .*001\.png"):
        calibration_views(tmp_path / "f")


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--precision", "fp32"], "--calibration-images applies to --precision int8 only"),
        (["--precision", "int8"], "does not exist"),
    ],
)
def test_cli_refusals_are_one_line_and_exit_2(args: list[str], fragment: str, tmp_path: Path) -> None:
    result = _run("--tiny", "-o", str(tmp_path / "m"), "--calibration-images", str(tmp_path / "absent"), *args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vista-export: error: ") and fragment in lines[0]
    assert not (tmp_path / "m").exists()


@pytest.mark.slow  # a full tiny int8 export in a subprocess; CI runs it
def test_int8_calibrated_on_your_frames_end_to_end(tmp_path: Path) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    for path in sorted(FRAMES.iterdir())[::30]:
        (frames / path.name).write_bytes(path.read_bytes())
    out = tmp_path / "int8"
    result = _run("--tiny", "-o", str(out), "--precision", "int8", "--calibration-images", str(frames))
    assert result.returncode == 0, result.stderr
    assert "5 frames of" in result.stdout and "4 pairs" in result.stdout
    assert "on 4 pairs of your frames: int8: tokens" in result.stdout
    verification = json.loads((out / "manifest.json").read_text())["verification"]
    assert verification["calibration_frames"]["pairs"] == 4
    assert verification["calibration_frames"]["tokens_cosine"] >= 0.999
    assert set(verification["calibration_frames"]["errors"]) == set(verification["errors"])
