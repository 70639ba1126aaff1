"""The frontend protocol: what the SLAM core asks of a two-view network.

The ONNX frontend (`runtime.onnx.frontend.OnnxFrontend`) implements it; tests plug in an
oracle. Keeping the protocol here lets the core stay free of onnxruntime and torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

IMAGE_SIZE = 224


@dataclass(frozen=True)
class EncodedView:
    """One view after the encoder, cached per keyframe.

    `tokens` is (1, 196, Ce) float32 for the STA network; other frontends may put any
    array there. The SLAM core only reads it for vocabulary-free loop retrieval.
    """

    tokens: np.ndarray


@dataclass(frozen=True)
class PairResult:
    """One symmetric pass of views (i, j).

    Poses map camera-i coordinates into camera-j coordinates (`X_j = pose_ij @ X_i`), i.e.
    the pose of camera i expressed in camera j, so `world_T_i = world_T_j @ pose_ij`.
    Pointmaps are (224, 224, 3) float32 in each view's own camera frame, confidences
    (224, 224) float32 >= 1. They are None when the point head was skipped because the
    pose confidence was below the caller's threshold.
    """

    pose_ij: np.ndarray
    conf_ij: float
    pose_ji: np.ndarray
    conf_ji: float
    pts3d_i: np.ndarray | None = None
    conf_i: np.ndarray | None = None
    pts3d_j: np.ndarray | None = None
    conf_j: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("pose_ij", "pose_ji"):
            if getattr(self, name).shape != (4, 4):
                raise ValueError(f"{name} must be 4x4, got {getattr(self, name).shape}")
        maps = (self.pts3d_i, self.conf_i, self.pts3d_j, self.conf_j)
        if any(m is None for m in maps) and not all(m is None for m in maps):
            raise ValueError("pointmaps and confidences must be all present or all skipped")
        if self.pts3d_i is not None:
            size = (IMAGE_SIZE, IMAGE_SIZE)
            if self.pts3d_i.shape != (*size, 3) or self.pts3d_j.shape != (*size, 3):
                raise ValueError(f"pts3d must be {(*size, 3)}, got {self.pts3d_i.shape}")
            if self.conf_i.shape != size or self.conf_j.shape != size:
                raise ValueError(f"conf must be {size}, got {self.conf_i.shape}")

    @property
    def has_points(self) -> bool:
        return self.pts3d_i is not None


class Frontend(Protocol):
    """A two-view network: encode each view once, then associate pairs of encoded views."""

    def encode(self, image_rgb_u8: np.ndarray) -> EncodedView:
        """Encode one preprocessed (224, 224, 3) uint8 RGB image."""
        ...

    def associate(self, view_i: EncodedView, view_j: EncodedView, *, min_pose_conf: float | None = None) -> PairResult:
        """Run the decoder and heads on (i, j).

        With `min_pose_conf`, the point head is skipped (pointmaps None) when
        `conf_ij < min_pose_conf` — the official pipeline's rejection of weak pairs.
        """
        ...
