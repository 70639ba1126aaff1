"""Trajectory file formats: the only place where external layouts (quaternion order, units) are converted."""

from vista_edge.formats.tum import read_tum, write_tum

__all__ = ["read_tum", "write_tum"]
