"""Back-projection of keyframe depth maps and the binary PLY writer (official `compute_local_pointclouds`)."""

from __future__ import annotations

from typing import BinaryIO

import numpy as np

from vista_edge.geometry import camera, se3


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) z-depth and K -> (H, W, 3) points in the camera frame: K^-1 [u, v, 1] · depth.

    Integer pixel indices as the official code (cx = cy = 112 in K), not pixel centres.
    """
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return camera.backproject(u, v, depth, K)


def thinned_points(
    depth: np.ndarray, conf: np.ndarray, K: np.ndarray, colors: np.ndarray, conf_thres: float, step: int
) -> tuple[np.ndarray, np.ndarray]:
    """Every `step`-th pixel each way with finite positive depth and conf > conf_thres: (M, 3) float64
    points in the camera frame (depth's units) and (M, 3) uint8 colours (grey `colors` replicated).

    The live view and the map outputs show the same points: both take them from here.
    """
    z = np.asarray(depth, dtype=np.float64)[::step, ::step]
    c = np.asarray(conf)[::step, ::step]
    v, u = np.mgrid[0 : depth.shape[0] : step, 0 : depth.shape[1] : step]
    keep = np.isfinite(z) & (z > 0) & (c > conf_thres)
    rgb = np.asarray(colors)[::step, ::step][keep]
    if rgb.ndim == 1:
        rgb = np.repeat(rgb[:, None], 3, axis=1)
    return camera.backproject(u[keep], v[keep], z[keep], K), rgb.astype(np.uint8)


def keyframe_points(
    depth: np.ndarray,
    scale: np.ndarray,
    K: np.ndarray,
    world_T_cam: np.ndarray,
    conf: np.ndarray,
    image_rgb: np.ndarray,
    conf_thres: float,
) -> tuple[np.ndarray, np.ndarray]:
    """One keyframe's points with conf > conf_thres, in the world: (M, 3) float32 xyz, (M, 3) uint8 rgb.

    Depth is scaled by the keyframe's Sim(3) scale, then moved by its [R | t] (official pointcloud.ply).
    """
    keep = np.asarray(conf) > conf_thres
    local = backproject(np.asarray(depth) * float(np.ravel(scale)[0]), K)[keep]
    xyz = se3.act(world_T_cam, local)
    return xyz.astype(np.float32), np.asarray(image_rgb)[keep].astype(np.uint8)


VERTEX = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)])


def ply_header(count: int) -> bytes:
    return (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {count}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    ).encode("ascii")


def ply_vertices(xyz: np.ndarray, rgb: np.ndarray) -> bytes:
    table = np.empty(len(xyz), dtype=VERTEX)
    table["xyz"] = xyz
    table["rgb"] = rgb
    return table.tobytes()


def write_ply(handle: BinaryIO, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY with float x, y, z and uchar red, green, blue per vertex."""
    handle.write(ply_header(len(xyz)))
    handle.write(ply_vertices(xyz, rgb))


def write_keyframes_ply(
    handle: BinaryIO,
    depths: np.ndarray,
    scales: np.ndarray,
    intrinsics: np.ndarray,
    world_T_cam: np.ndarray,
    confs: np.ndarray,
    images_rgb: np.ndarray,
    conf_thres: float,
) -> None:
    """Every keyframe's `keyframe_points` as one PLY, written one keyframe at a time (flat memory)."""
    count = sum(int(np.count_nonzero(np.asarray(conf) > conf_thres)) for conf in confs)
    handle.write(ply_header(count))
    for keyframe in zip(depths, scales, intrinsics, world_T_cam, confs, images_rgb, strict=True):
        handle.write(ply_vertices(*keyframe_points(*keyframe, conf_thres)))


def read_ply(handle: BinaryIO) -> tuple[np.ndarray, np.ndarray]:
    """Read back what `write_ply` wrote: (M, 3) float32 xyz, (M, 3) uint8 rgb."""
    count = 0
    while True:
        line = handle.readline()
        if not line:
            raise ValueError("PLY header has no end_header line")
        if line.startswith(b"element vertex"):
            count = int(line.split()[2])
        if line.strip() == b"end_header":
            break
    table = np.frombuffer(handle.read(), dtype=VERTEX, count=count)
    return table["xyz"].copy(), table["rgb"].copy()
