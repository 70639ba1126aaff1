"""The output folder of a run: the official `save_data_all` layout plus TUM, summary and a plot.

    trajectory.npy (N,4,4) float32 camera->world, scale dropped    scales.npy (N,1) float32
    depths.npy (N,224,224) raw best-node depth    confs.npz confs (N,224,224), thres
    intrinsics.npy (N,3,3)    view_graph.npz view_graph (dict), loop_min_dist, view_names
    pointcloud.ply (conf > point_conf_thres, coloured)    trajectory_tum.txt    summary.json
    trajectory.png (x-y, loop edges in red)

The files are built in a hidden staging folder inside the output folder and moved in one rename
each, `summary.json` last, so a reader (or a stop, a crash, a full disk mid-write) never sees half
a file, and a folder with `summary.json` is complete. On a full disk the small files come first
and are kept.
"""

from __future__ import annotations

import io
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from vista_edge import json_safe
from vista_edge.errors import OutputError
from vista_edge.formats.tum import write_tum
from vista_edge.output_folder import describe_os_error, os_error_fix
from vista_edge.pointcloud import write_keyframes_ply
from vista_edge.staging import publish, share, staged_folder
from vista_edge.trajectory import Trajectory

log = logging.getLogger("vista_edge.outputs")
IMAGE_SIZE = 224
FILE_MODE = 0o644  # whatever the umask: results are meant to be shared


@dataclass(frozen=True)
class RunResults:
    """Everything a finished (or interrupted) run leaves, keyframe arrays of length N."""

    timestamps: np.ndarray
    world_T_cam: np.ndarray
    scales: np.ndarray
    depths: np.ndarray
    confs: np.ndarray
    intrinsics: np.ndarray
    images_rgb: np.ndarray
    view_graph: dict[int, list[int]]
    view_names: list[str]
    loop_edges: list[tuple[int, int]]
    point_conf_thres: float
    loop_dist_min: int
    summary: Mapping[str, Any] = field(default_factory=dict)


def collect_results(
    slam: Any,
    view_names: list[str],
    summary: Mapping[str, Any],
    allocate: Callable[[tuple[int, ...], Any], np.ndarray] | None = None,
) -> RunResults:
    """Gather a `vista_edge.slam.Slam`'s keyframes into arrays (views without a node: zeros).

    `allocate(shape, dtype)` makes the three per-pixel stacks (default: zeroed RAM); a long live
    flight passes `Spill.scratch`, so they are built in memory-mapped files instead.
    """
    n = slam.keyframe_count
    size = (IMAGE_SIZE, IMAGE_SIZE)
    allocate = allocate or np.zeros
    depths = allocate((n, *size), np.float32)
    confs = allocate((n, *size), np.float32)
    intrinsics = np.tile(np.eye(3, dtype=np.float32), (n, 1, 1))
    images = allocate((n, *size, 3), np.uint8)
    poses = np.tile(np.eye(4), (n, 1, 1))
    scales = np.ones((n, 1), np.float32)
    timestamps = np.zeros(n)
    for view in range(n):
        keyframe = slam.keyframe(view)
        timestamps[view] = keyframe.timestamp
        images[view] = keyframe.image_rgb
        poses[view] = keyframe.world_T_cam
        scales[view, 0] = keyframe.scale
        if keyframe.depth is not None:
            depths[view], confs[view], intrinsics[view] = keyframe.depth, keyframe.conf, keyframe.K
    names = [view_names[slam.keyframe(v).frame_index] for v in range(n)] if view_names else []
    return RunResults(
        timestamps=timestamps,
        world_T_cam=poses,
        scales=scales,
        depths=depths,
        confs=confs,
        intrinsics=intrinsics,
        images_rgb=images,
        view_graph=slam.view_graph(),
        view_names=names,
        loop_edges=slam.loop_edges(),
        point_conf_thres=slam.config.point_conf_thres,
        loop_dist_min=slam.config.loop_dist_min,
        summary=summary,
    )


# Written first, so that a full disk costs the large files, not the trajectory.
SMALL_FILES = (
    "trajectory_tum.txt",
    "summary.json",
    "trajectory.npy",
    "scales.npy",
    "intrinsics.npy",
    "view_graph.npz",
    "trajectory.png",
)
LARGE_FILES = ("depths.npy", "confs.npz", "pointcloud.ply")


def write_output_folder(results: RunResults, folder: str | Path) -> list[Path]:
    """Write every output file into `folder` (created); returns the written paths.

    The files are built in a staging folder inside `folder` and published together (see
    `vista_edge.staging`). A file that fails (disk full, file-size limit) is left out, the others
    are still published, and one `OutputError` names what is missing and why.
    """
    root = Path(folder)
    try:
        with staged_folder(root) as staging:
            written, failed = _write_all(_writers(results), staging)
            publish(staging, root)
    except OSError as err:
        raise OutputError(
            f"cannot write the output folder {root} ({describe_os_error(err, root)}): {os_error_fix(err, root)}"
        ) from None
    if failed:
        names = ", ".join(failed)
        error = next(iter(failed.values()))
        kept = ", ".join(written) or "nothing"
        reason = describe_os_error(error, root)
        raise OutputError(f"could not write {names} in {root} ({reason}); kept {kept}: {os_error_fix(error, root)}")
    return [root / name for name in written]


def _writers(results: RunResults) -> dict[str, Callable[[IO[bytes]], None]]:
    """File name -> writer, in the order of SMALL_FILES then LARGE_FILES."""
    writers: dict[str, Callable[[IO[bytes]], None]] = {
        "trajectory_tum.txt": lambda f: _write_tum_bytes(f, results),
        "summary.json": lambda f: f.write(json_safe.dumps(dict(results.summary)).encode("utf-8")),
        "trajectory.npy": lambda f: np.save(f, results.world_T_cam.astype(np.float32)),
        "scales.npy": lambda f: np.save(f, results.scales.astype(np.float32)),
        "intrinsics.npy": lambda f: np.save(f, results.intrinsics.astype(np.float32)),
        "view_graph.npz": lambda f: np.savez(
            f,
            view_graph=np.array(results.view_graph, dtype=object),
            loop_min_dist=results.loop_dist_min,
            view_names=np.array(results.view_names, dtype=str),
        ),
    }
    plot = _plot_png(results)
    if plot is not None:
        writers["trajectory.png"] = lambda f: f.write(plot)
    writers["depths.npy"] = lambda f: np.save(f, results.depths.astype(np.float32))
    writers["confs.npz"] = lambda f: np.savez(f, confs=results.confs.astype(np.float32), thres=results.point_conf_thres)
    writers["pointcloud.ply"] = lambda f: _write_points(f, results)
    return {name: writers[name] for name in (*SMALL_FILES, *LARGE_FILES) if name in writers}


def _write_all(
    writers: Mapping[str, Callable[[IO[bytes]], None]], staging: Path
) -> tuple[list[str], dict[str, OSError]]:
    """Write each file into `staging`; a failed one is removed and reported, the rest go on."""
    written: list[str] = []
    failed: dict[str, OSError] = {}
    for name, writer in writers.items():
        path = staging / name
        try:
            with open(path, "wb") as handle:
                writer(handle)
            share(path, FILE_MODE)
            written.append(name)
        except OSError as err:
            path.unlink(missing_ok=True)
            failed[name] = err
    return written, failed


def _write_points(handle: IO[bytes], results: RunResults) -> None:
    write_keyframes_ply(
        handle,
        results.depths,
        results.scales,
        results.intrinsics.astype(np.float64),
        results.world_T_cam,
        results.confs,
        results.images_rgb,
        results.point_conf_thres,
    )


def _write_tum_bytes(handle: IO[bytes], results: RunResults) -> None:
    text = io.StringIO()
    if len(results.timestamps):
        write_tum(Trajectory(results.timestamps, results.world_T_cam), text)
    handle.write(text.getvalue().encode("utf-8"))


def _plot_png(results: RunResults) -> bytes | None:
    """PNG bytes of the x-y trajectory with loop edges, or None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib.figure import Figure
    except ImportError:
        log.warning("matplotlib is not installed: no trajectory.png (pip install 'vista-edge[plot]')")
        return None
    xyz = results.world_T_cam[:, :3, 3]
    figure = Figure(figsize=(6, 6), dpi=100)
    axes = figure.add_subplot()
    axes.plot(xyz[:, 0], xyz[:, 1], "-", color="tab:blue", linewidth=1.2, label="keyframes")
    if len(xyz):
        axes.plot(xyz[:1, 0], xyz[:1, 1], "o", color="tab:green", label="start")
    for index, (i, j) in enumerate(results.loop_edges):
        label = "loop edges" if index == 0 else None
        axes.plot(xyz[[i, j], 0], xyz[[i, j], 1], "-", color="tab:red", linewidth=0.8, label=label)
    axes.set_xlabel("x")
    axes.set_ylabel("y")
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_title(f"{len(xyz)} keyframes, {len(results.loop_edges)} loop edges")
    axes.legend(loc="best")
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    return buffer.getvalue()
