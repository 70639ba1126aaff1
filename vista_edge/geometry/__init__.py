"""Lie groups and the camera model: one group per module, tangent order documented at each `exp`.

`so3`: rotations (..., 3, 3), tangent φ (..., 3).
`se3`: rigid transforms (..., 4, 4) [[R, t], [0, 1]] (composition and action shared with sim3).
`sim3`: similarities (..., 4, 4) [[sR, t], [0, 1]], tangent (rho, phi, sigma) (..., 7).
`camera`: the pinhole back-projection (depth maps as the official code, the tracker's bearing rays).
"""

from vista_edge.geometry import camera, se3, sim3, so3

__all__ = ["camera", "se3", "sim3", "so3"]
