"""Lie groups for the pose graph: one group per module, tangent order documented at each `exp`.

`so3`: rotations (..., 3, 3), tangent φ (..., 3).
`sim3`: similarities (..., 4, 4) [[sR, t], [0, 1]], tangent (rho, phi, sigma) (..., 7).
"""

from vista_edge.geometry import sim3, so3

__all__ = ["sim3", "so3"]
