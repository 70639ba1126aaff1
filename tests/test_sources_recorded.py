"""Recorded sources: TUM (the bundled sample), EuRoC (shared micro set), image globs, video, bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import EUROC_MICRO, REPO

from runtime.sources.recorded import VideoSource, open_euroc, open_images, open_tum
from vista_edge.errors import InputError

SAMPLE = REPO / "samples" / "loop2_short"


def test_tum_sample_frames_and_timestamps() -> None:
    source = open_tum(SAMPLE)
    assert source.expected_frames() == 150
    frames = list(source)
    assert frames[0].rgb.shape == (240, 320, 3) and frames[0].rgb.dtype == np.uint8
    assert frames[1].timestamp_s - frames[0].timestamp_s == pytest.approx(1 / 30, abs=1e-6)
    assert frames[0].timestamp_s == pytest.approx(1700000000.0)


def test_euroc_grey_images_become_three_channels() -> None:
    source = open_euroc(EUROC_MICRO)
    assert source.expected_frames() == 95
    frame = next(iter(source))
    assert frame.rgb.shape == (480, 752, 3)
    assert np.array_equal(frame.rgb[..., 0], frame.rgb[..., 2])
    assert frame.timestamp_ns == 1403715273262142976


def test_image_glob_is_sorted(tmp_path: Path) -> None:
    for name in ("b.png", "a.png", "c.png"):
        cv2.imwrite(str(tmp_path / name), np.full((40, 50, 3), ord(name[0]), np.uint8))
    source = open_images(str(tmp_path / "*.png"))
    assert source.view_names() == ["a.png", "b.png", "c.png"]
    assert [int(f.rgb[0, 0, 0]) for f in source] == [97, 98, 99]


def test_video_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (64, 48))
    for k in range(5):
        writer.write(np.full((48, 64, 3), 40 * k, np.uint8))
    writer.release()
    source = VideoSource(path)
    frames = list(source)
    assert len(frames) == 5 and frames[0].rgb.shape == (48, 64, 3)
    assert frames[2].timestamp_s == pytest.approx(0.2)


@pytest.mark.parametrize(
    ("opener", "argument", "fragment"),
    [
        (open_images, "/nonexistent/*.png", "matches no files"),
        (open_tum, "/nonexistent", "no rgb.txt"),
        (open_euroc, "/nonexistent", "mav0/cam0/data.csv"),
        (VideoSource, "/nonexistent.mp4", "no such file"),
    ],
)
def test_missing_input_is_an_input_error(opener, argument: str, fragment: str) -> None:
    with pytest.raises(InputError, match=fragment):
        opener(argument)


def test_malformed_tum_listing(tmp_path: Path) -> None:
    (tmp_path / "rgb.txt").write_text("# header\n1.0 rgb/a.png extra\n")
    with pytest.raises(InputError, match=r"rgb.txt:2: expected 'timestamp filename'"):
        open_tum(tmp_path)
    (tmp_path / "rgb.txt").write_text("x rgb/a.png\n")
    with pytest.raises(InputError, match="not a number"):
        open_tum(tmp_path)
    (tmp_path / "rgb.txt").write_text("1.0 rgb/a.png\n")
    with pytest.raises(InputError, match="missing"):
        open_tum(tmp_path)


def test_an_undecodable_image_is_a_bad_frame_not_an_exception(tmp_path: Path, capsys, channel) -> None:
    (tmp_path / "bad.png").write_bytes(b"not a png")
    source = open_images(str(tmp_path / "*.png"))
    assert list(source) == [] and source.bad_frames == 1  # the only frame: more than the share, so it ends
    assert "are bad" in source.failure and str(tmp_path / "bad.png") in capsys.readouterr().err
