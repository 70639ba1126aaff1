"""What a run hands the view: frozen records, built on the frame loop from what it already has.

They hold references to arrays the run no longer changes (a keyframe's first-node maps, a
frame's image), so building one costs the frame loop no copy; every conversion (point clouds,
JPEG, colours) happens later, on the view's own thread. Poses are `world_T_cam`: SE(3) for
frames, Sim(3) for keyframes (the pose of the node whose depth map the cloud comes from).
`time_s` is the frame's timestamp (None: not known yet); the view counts time from the first one.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FrameView:
    """One frame: the camera (None while lost), tracking quality (1..100, -1 lost; None: recorded
    runs have no per-frame tracking), the 224 view's K, now and then the frame's image, and the time
    series of this frame (stage milliseconds under `timings_ms`, counts and states under `state`)."""

    frame: int
    time_s: float | None
    world_T_cam: np.ndarray | None
    quality: int | None = None
    image_rgb: np.ndarray | None = None
    K: np.ndarray | None = None
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    state: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class KeyframeView:
    """A new keyframe: its depth (224, 224, pass units) and confidence, K, colours ((224, 224, 3) RGB
    or (224, 224) grey uint8) and the Sim(3) pose of the node they belong to."""

    keyframe_id: int
    frame: int
    time_s: float | None
    world_T_cam: np.ndarray
    depth: np.ndarray
    conf: np.ndarray
    K: np.ndarray
    colors: np.ndarray


@dataclass(frozen=True)
class MapPoses:
    """Keyframe poses (Sim(3)) after the pose graph moved them: the map snaps to these."""

    frame: int
    time_s: float | None
    world_T_keyframes: Mapping[int, np.ndarray]


@dataclass(frozen=True)
class LoopEdges:
    """Every loop edge (i, j) accepted so far, as keyframe ids."""

    frame: int
    time_s: float | None
    edges: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class Restart:
    """A recorded run started over in stride mode: the keyframes so far are gone."""

    frame: int
    time_s: float | None


Event = FrameView | KeyframeView | MapPoses | LoopEdges | Restart
