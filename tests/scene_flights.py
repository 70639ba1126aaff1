"""Rendered scenes for the flight-controller tests: a still camera on its pad, and a flight's true motion.

`still_sequence()` renders a camera that never moves (scenes tool, scene A): every frame is a
fresh render with its own sensor noise, so it is what a drone on its pad sees, not one image
repeated. `cycled_tum()` lists such frames round and round as a TUM folder of any length, for
`--tum DIR --realtime`. `flight_trajectory()` rebuilds the continuous `T_wc(t)` a rendered
flight was rendered from (its `scene.json`), so a physics backend can move the vehicle exactly
as the camera moved.
"""

from __future__ import annotations

import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
from oracle_frontend import SCENES_TOOL, publish_render, scenes_cache

if str(SCENES_TOOL) not in sys.path:
    sys.path.insert(0, str(SCENES_TOOL))

import make_sequences  # the tool is a folder of scripts, not a package
import trajectories

STILL = "still_pad"
STILL_FRAMES = 30
CAMERA_HZ = 30.0
# The dolly flight's start (benchmarks/live.py): a textured view of the room that tracks well.
STILL_CONFIG = {
    "scene": "A",
    "kind": "still",
    "n_frames": STILL_FRAMES,
    "seed": 31,
    "traj": {"position": (-2.5, -0.9, 1.45), "heading_deg": 0.0, "pitch_deg": -8.0},
    "about": "a camera that never moves (a drone on its pad): only the sensor noise changes from frame to frame",
}
STILL_REALISM = {"gain_var": 0.0}  # no exposure drift: frames cycled round and round show no jump


def _still(
    n_frames: int, seed: int, position: tuple[float, float, float], heading_deg: float, pitch_deg: float
) -> trajectories.Trajectory:
    """A trajectory kind for the scenes tool: one pose for ever (`seed` unused: nothing is random)."""
    world_T_cam = trajectories.pose_from_angles(np.asarray(position, float), heading_deg, pitch_deg, 0.0)
    params = {"seed": seed, "position": list(position), "heading_deg": heading_deg, "pitch_deg": pitch_deg}
    return trajectories.Trajectory("still", n_frames, lambda t: world_T_cam, params)


def still_sequence() -> Path:
    """The rendered still camera (30 frames, ~10 s the first time), cached beside the scenes tool's renders."""
    cache = scenes_cache()
    folder = cache / STILL
    if (folder / "gt.npz").is_file():
        return folder
    cache.mkdir(parents=True, exist_ok=True)
    trajectories.KINDS.setdefault("still", _still)  # one render process (workers=1): this process's table
    with tempfile.TemporaryDirectory(prefix=f".{STILL}.partial-", dir=cache) as staging:
        make_sequences.write_sequence(STILL, STILL_CONFIG, staging, workers=1, realism=STILL_REALISM)
        publish_render(Path(staging) / STILL, folder)
    return folder


def cycled_tum(sequence: Path, out: Path, seconds: float) -> Path:
    """A TUM folder at `out` listing the sequence's frames round and round for `seconds` at 30 Hz."""
    names = [line.split()[1] for line in (sequence / "rgb.txt").read_text().splitlines() if line[0] != "#"]
    count = round(seconds * CAMERA_HZ)
    lines = [f"{make_sequences.T0 + k / CAMERA_HZ:.6f} {sequence / names[k % len(names)]}" for k in range(count)]
    out.mkdir(parents=True)
    (out / "rgb.txt").write_text("# timestamp filename\n" + "\n".join(lines) + "\n")
    return out


def flight_trajectory(sequence: Path) -> tuple[Callable[[float], np.ndarray], float]:
    """(world_T_cam(t) for t in seconds from the first frame, duration s) of a rendered flight."""
    info = json.loads((sequence / "scene.json").read_text())
    config = info["config"]
    trajectory = trajectories.make(config["kind"], n_frames=info["n_frames"], seed=config["seed"], **config["traj"])
    return trajectory, trajectory.duration
