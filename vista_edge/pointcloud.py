"""Back-projection of keyframe depth maps and the binary PLY writer (official `compute_local_pointclouds`)."""

from __future__ import annotations

from typing import BinaryIO

import numpy as np


def backproject(depth: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(H, W) z-depth and K -> (H, W, 3) points in the camera frame: K^-1 [u, v, 1] · depth.

    Integer pixel indices as the official code (cx = cy = 112 in K), not pixel centres.
    """
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x * depth, y * depth, depth], axis=-1)


def world_points(
    depths: np.ndarray,
    scales: np.ndarray,
    intrinsics: np.ndarray,
    world_T_cam: np.ndarray,
    confs: np.ndarray,
    images_rgb: np.ndarray,
    conf_thres: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Every keyframe's points with conf > conf_thres, in the world: (M, 3) float32 xyz, (M, 3) uint8 rgb.

    Depth is scaled by the keyframe's Sim(3) scale, then moved by its [R | t] (official pointcloud.ply).
    """
    xyz_parts, rgb_parts = [], []
    for depth, scale, K, pose, conf, image in zip(
        depths, scales, intrinsics, world_T_cam, confs, images_rgb, strict=True
    ):
        keep = conf > conf_thres
        local = backproject(depth * float(np.ravel(scale)[0]), K)[keep]
        xyz_parts.append(local @ pose[:3, :3].T + pose[:3, 3])
        rgb_parts.append(image[keep])
    if not xyz_parts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    return np.concatenate(xyz_parts).astype(np.float32), np.concatenate(rgb_parts).astype(np.uint8)


def write_ply(handle: BinaryIO, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY with float x, y, z and uchar red, green, blue per vertex."""
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    vertex = np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)])
    table = np.empty(len(xyz), dtype=vertex)
    table["xyz"] = xyz
    table["rgb"] = rgb
    handle.write(header.encode("ascii"))
    handle.write(table.tobytes())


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
    table = np.frombuffer(handle.read(), dtype=np.dtype([("xyz", "<f4", 3), ("rgb", "u1", 3)]), count=count)
    return table["xyz"].copy(), table["rgb"].copy()
