"""Keyframe selection: official stride indices and the flow rule on moving and static images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from conftest import REPO
from hypothesis import given
from hypothesis import strategies as st

from runtime.sources.recorded import open_tum
from vista_edge.keyframes import _CORNERS, _LK, FlowKeyframer, StrideKeyframer, stride_keyframe_indices
from vista_edge.preprocess import crop_resize, grey


def test_stride_skips_frame_zero() -> None:
    assert stride_keyframe_indices(10, 3) == [1, 4, 7]
    keyframer = StrideKeyframer(3)
    assert [k for k in range(10) if keyframer.is_keyframe(k, None)] == [1, 4, 7]


@given(total=st.integers(2, 3000), stride=st.integers(1, 40), max_views=st.integers(2, 500))
def test_stride_cap_matches_the_official_linspace(total: int, stride: int, max_views: int) -> None:
    indices = stride_keyframe_indices(total, stride, max_views)
    official = list(range(1, total, stride))
    if len(official) > max_views:
        official = [int(i) for i in torch.linspace(0, total - 1, steps=max_views).long()]
    assert indices == official


def _textured(shift: float) -> np.ndarray:
    rng = np.random.default_rng(0)
    base = (rng.random((64, 64)) * 255).astype(np.uint8)
    big = np.kron(base, np.ones((8, 8), np.uint8))
    import cv2

    big = cv2.GaussianBlur(big, (0, 0), 2.0)
    matrix = np.float32([[1, 0, shift], [0, 1, 0]])
    return cv2.warpAffine(big, matrix, (512, 512))[100:324, 100:324].copy()


def test_flow_keyframes_follow_the_displacement() -> None:
    keyframer = FlowKeyframer(flow_thres=5.0)
    assert keyframer.is_keyframe(0, _textured(0.0))  # the first frame always
    assert not keyframer.is_keyframe(1, _textured(2.0))  # 2 px from the keyframe
    assert not keyframer.is_keyframe(2, _textured(4.0))
    assert keyframer.is_keyframe(3, _textured(7.0))  # 7 px > 5 px: new keyframe
    assert not keyframer.is_keyframe(4, _textured(9.0))  # measured from the new keyframe: 2 px


def test_flow_restarts_on_a_textureless_keyframe() -> None:
    keyframer = FlowKeyframer(flow_thres=5.0)
    flat = np.full((224, 224), 128, np.uint8)
    assert keyframer.is_keyframe(0, flat)
    assert keyframer.is_keyframe(1, flat)  # fewer than 10 corners: every frame re-initialises


def _official_flow_decisions(greys: list[np.ndarray], flow_thres: float) -> list[bool]:
    """The official FlowTracker rule, written plainly: one LK call over all the keyframe's corners."""
    decisions, keyframe, points = [], None, None
    for frame in greys:
        new = keyframe is None or points is None or len(points) < 10
        if not new:
            tracked, status, _ = cv2.calcOpticalFlowPyrLK(keyframe, frame, points, None, **_LK)
            good = status.ravel() == 1
            new = np.count_nonzero(good) < 10
            new = new or float(np.mean(np.linalg.norm(tracked[good] - points[good], axis=-1))) > flow_thres
        if new:
            keyframe, points = frame, cv2.goodFeaturesToTrack(frame, **_CORNERS)
        decisions.append(new)
    return decisions


@pytest.fixture(scope="module")
def sample_greys() -> list[np.ndarray]:
    return [grey(crop_resize(frame.rgb)) for frame in open_tum(REPO / "samples" / "loop2_short")]


@pytest.mark.parametrize("flow_thres", [5.0, 19.0])
def test_sliced_tracking_selects_the_official_keyframes(sample_greys: list[np.ndarray], flow_thres: float) -> None:
    # the sample as recorded (~19 px per frame) and slowed down (each of its first 40 frames three times)
    slow = [frame for frame in sample_greys[:40] for _ in range(3)]
    for greys in (sample_greys, slow):
        keyframer = FlowKeyframer(flow_thres)
        decisions = [keyframer.is_keyframe(k, frame) for k, frame in enumerate(greys)]
        official = _official_flow_decisions(greys, flow_thres)
        assert decisions == official
        assert 0 < sum(official) < len(official)
