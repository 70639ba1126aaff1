"""One keyframe's point cloud for a map output: confident pixels on a thinned grid, in the SLAM world.

The selection is the live view's (`runtime.viz.scene.cloud`, every `CLOUD_STEP`-th pixel each way,
finite positive depth, confidence above `point_conf_thres`) so a bag and a Rerun recording show
the same points; the back-projection is the output folder's (`K^-1 [u, v, 1] z`, integer pixels).
"""

from __future__ import annotations

import numpy as np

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
    z = np.asarray(depth, dtype=np.float64)[::step, ::step]
    c = np.asarray(conf)[::step, ::step]
    v, u = np.mgrid[0 : depth.shape[0] : step, 0 : depth.shape[1] : step]
    keep = np.isfinite(z) & (z > 0) & (c > conf_thres)
    z = z[keep]
    cam = np.stack([(u[keep] - K[0, 2]) / K[0, 0] * z, (v[keep] - K[1, 2]) / K[1, 1] * z, z], axis=1)
    world = cam @ world_T_cam_sim3[:3, :3].T + world_T_cam_sim3[:3, 3]
    rgb = np.asarray(colors)[::step, ::step][keep]
    if rgb.ndim == 1:
        rgb = np.repeat(rgb[:, None], 3, axis=1)
    return world, rgb.astype(np.uint8)
