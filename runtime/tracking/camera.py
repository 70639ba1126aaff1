"""The camera image the tracker works on, and how it maps to the network's 224 view.

The network sees a trimmed, resized, centre-cropped 224 x 224 view of each frame
(`vista_edge.preprocess.crop_resize`); its intrinsics and depth belong to that view. The
tracker works on the camera's own image (downscaled only when it is wider than
`max_width`), where corners are sharper and a pixel is a smaller angle. `ViewMapping` carries
pixels and intrinsics between the two, with the resize's pixel-centre convention.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from vista_edge.frontend import IMAGE_SIZE
from vista_edge.preprocess import EDGE_TRIM

DEFAULT_MAX_WIDTH = 640  # the working resolution's width cap: LK cost grows with the pixels


@dataclass(frozen=True)
class ViewMapping:
    """Working image (width x height) <-> network view: view = (work + 0.5) * scale - 0.5 - offset."""

    width: int
    height: int
    scale: float  # view pixels per working pixel
    offset: tuple[float, float]  # (x, y) in view pixels

    @classmethod
    def for_camera(cls, camera_width: int, camera_height: int, max_width: int = DEFAULT_MAX_WIDTH) -> ViewMapping:
        """The mapping for a camera image, and the working size it is tracked at."""
        shrink = min(1.0, max_width / camera_width)
        trimmed_w, trimmed_h = camera_width - 2 * EDGE_TRIM, camera_height - 2 * EDGE_TRIM
        view_scale = max(IMAGE_SIZE / trimmed_w, IMAGE_SIZE / trimmed_h) + 1e-8
        new_w, new_h = int(trimmed_w * view_scale), int(trimmed_h * view_scale)
        left, top = int(np.round(new_w / 2 - IMAGE_SIZE / 2)), int(np.round(new_h / 2 - IMAGE_SIZE / 2))
        # camera pixel c -> trimmed (c - trim) -> resized ((t + 0.5) * s - 0.5) -> cropped (- offset)
        # working pixel w -> camera ((w + 0.5) / shrink - 0.5)
        scale = view_scale / shrink
        offset_x = left + view_scale * EDGE_TRIM
        offset_y = top + view_scale * EDGE_TRIM
        return cls(round(camera_width * shrink), round(camera_height * shrink), scale, (offset_x, offset_y))

    def working_grey(self, rgb_u8: np.ndarray) -> np.ndarray:
        """The frame as the tracker sees it: grey, at the working size."""
        grey = cv2.cvtColor(rgb_u8, cv2.COLOR_RGB2GRAY)
        if grey.shape != (self.height, self.width):
            grey = cv2.resize(grey, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return grey

    def to_view(self, uv: np.ndarray) -> np.ndarray:
        """Working pixels (N, 2) -> network-view pixels."""
        return (np.asarray(uv, np.float64) + 0.5) * self.scale - 0.5 - np.asarray(self.offset)

    def to_working(self, uv_view: np.ndarray) -> np.ndarray:
        """Network-view pixels (N, 2) -> working pixels."""
        return (np.asarray(uv_view, np.float64) + 0.5 + np.asarray(self.offset)) / self.scale - 0.5

    def working_K(self, K_view: np.ndarray) -> np.ndarray:
        """Intrinsics of the 224 view -> the working image's."""
        centre = self.to_working(np.array([[K_view[0, 2], K_view[1, 2]]]))[0]
        return np.array(
            [[K_view[0, 0] / self.scale, 0.0, centre[0]], [0.0, K_view[1, 1] / self.scale, centre[1]], [0.0, 0.0, 1.0]]
        )
