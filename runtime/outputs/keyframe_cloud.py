"""One keyframe's point cloud for a map output: confident pixels on a thinned grid, in the SLAM world.

The selection is the live view's (`vista_edge.pointcloud.thinned_points`: every `CLOUD_STEP`-th
pixel each way, finite positive depth, confidence above `point_conf_thres`) so a bag and a Rerun
recording show the same points; the back-projection is the output folder's (`K^-1 [u, v, 1] z`).
"""

from __future__ import annotations

import numpy as np

from vista_edge.geometry import sim3
from vista_edge.pointcloud import thinned_points

CLOUD_STEP = 2  # the Rerun view's full density (its newest keyframes)


def keyframe_cloud(
    depth: np.ndarray,
    conf: np.ndarray,
    K: np.ndarray,
    world_T_cam_sim3: np.ndarray,
    colors: np.ndarray,
    conf_thres: float,
    step: int = CLOUD_STEP,
) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float64 world points and (M, 3) uint8 colours (grey `colors` replicated)."""
    cam, rgb = thinned_points(depth, conf, K, colors, conf_thres, step)
    return sim3.act(world_T_cam_sim3, cam), rgb
