"""The scene-to-Rerun mapping: events in, entities out. The only module that imports `rerun`.

Entities (world = the first keyframe's camera, x right, y down, z forward):
- `world/keyframes/<id>`: the keyframe's Sim(3) pose as a transform (re-logged when the pose graph
  moves it, so the map snaps), with `points` below it in its own pass units: the confident
  pixels of its depth map on a `FULL_STEP` grid for the newest `view_max` keyframes, a
  `THIN_STEP` grid for older ones.
- `world/trajectory` (keyframe centres), `world/loops` (one segment per accepted loop edge),
  `world/live_path` (the newest frames' centres, coloured by tracking quality).
- `world/camera`: the current camera; `world/camera/image` its frustum (coloured by quality)
  and, now and then, its image (the 224 network view, JPEG).
- `timings/<stage>_ms` and `state/<name>` time series; `events` a text log of loops and corrections.
Timelines: `frame` (frame index) and `time` (seconds since the first timestamp).
"""

from __future__ import annotations

from collections import deque

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from runtime.viz.events import Event, FrameView, KeyframeView, LoopEdges, MapPoses, Restart
from vista_edge.geometry import sim3
from vista_edge.pointcloud import thinned_points
from vista_edge.preprocess import crop_resize

FULL_STEP = 2  # pixel grid of a full keyframe cloud (every 2nd pixel each way: <= 12 544 points)
THIN_STEP = 8  # pixel grid of an older, thinned cloud (<= 784 points)
LIVE_PATH_FRAMES = 300  # frames on the live path (10 s at 30 Hz)
JPEG_QUALITY = 80
TRAJECTORY_RGB = (255, 150, 0)
LOOP_RGB = (230, 0, 230)
LOST_RGB = (128, 128, 128)
LINE_RADIUS = rr.Radius.ui_points(2.0)  # trajectory and loop edges stay visible at any zoom


def blueprint() -> rrb.Blueprint:
    """The operator's layout: the map large, beside it the camera, the stage times, the state and the events."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="map"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="world/camera/image", name="camera"),
                rrb.TimeSeriesView(origin="timings", name="stage ms"),
                rrb.TimeSeriesView(origin="state", name="state"),
                rrb.TextLogView(origin="events", name="events"),
            ),
            column_shares=[3, 1],
        ),
        collapse_panels=True,
    )


def quality_rgb(quality: np.ndarray) -> np.ndarray:
    """Tracking quality (1..100; -1 lost) -> uint8 RGB from red (weak) through yellow to green; grey when lost."""
    q = np.clip(np.asarray(quality, dtype=np.float64) / 100.0, 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - q)), np.minimum(1.0, 2.0 * q), np.zeros_like(q)], axis=-1)
    rgb = (255 * rgb).astype(np.uint8)
    rgb[np.asarray(quality) < 0] = LOST_RGB
    return rgb


def cloud(view: KeyframeView, step: int, conf_thres: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (M, 3) float32 in the keyframe's camera frame (pass units) and colours (M, 3) uint8:
    valid depth with confidence above `conf_thres` on a `step` pixel grid (official K^-1 [u, v, 1] z)."""
    points, colors = thinned_points(view.depth, view.conf, view.K, view.colors, conf_thres, step)
    return points.astype(np.float32), colors


class RerunScene:
    """Keeps what it needs to re-log (keyframe poses, full clouds of the newest ones, loop edges)."""

    def __init__(self, stream: rr.RecordingStream, *, view_max: int, conf_thres: float) -> None:
        self.stream = stream
        self.view_max = view_max
        self.conf_thres = conf_thres
        self._poses: dict[int, np.ndarray] = {}
        self._full: dict[int, KeyframeView] = {}  # keyframe id -> its view, shown at full density
        self._edges: tuple[tuple[int, int], ...] = ()
        self._path: deque[tuple[np.ndarray, int]] = deque(maxlen=LIVE_PATH_FRAMES)
        self._K: np.ndarray | None = None
        self._t0: float | None = None
        self._newest = -1
        stream.log("world", rr.ViewCoordinates.RDF, static=True)

    def log(self, event: Event) -> None:
        self.stream.set_time("frame", sequence=event.frame)
        if event.time_s is not None:
            self._t0 = event.time_s if self._t0 is None else self._t0
            self.stream.set_time("time", duration=event.time_s - self._t0)
        if isinstance(event, FrameView):
            self._frame(event)
        elif isinstance(event, KeyframeView):
            self._keyframe(event)
        elif isinstance(event, MapPoses):
            self._snap(event)
        elif isinstance(event, LoopEdges):
            self._loops(event)
        elif isinstance(event, Restart):
            self._restart()

    def _frame(self, view: FrameView) -> None:
        log = self.stream.log
        for name, value in view.timings_ms.items():
            log(f"timings/{name}_ms", rr.Scalars(value))
        for name, value in view.state.items():
            log(f"state/{name}", rr.Scalars(value))
        quality = -1 if view.world_T_cam is None else (100 if view.quality is None else view.quality)
        if view.quality is not None:
            log("state/tracked", rr.Scalars(float(quality >= 0)))
            log("state/quality", rr.Scalars(float(quality)))
        self._K = view.K if view.K is not None else self._K
        if view.world_T_cam is not None:
            log("world/camera", rr.Transform3D(translation=view.world_T_cam[:3, 3], mat3x3=view.world_T_cam[:3, :3]))
            self._path.append((view.world_T_cam[:3, 3].astype(np.float32), quality))
            centres = np.array([centre for centre, _ in self._path])
            log("world/live_path", rr.Points3D(centres, colors=quality_rgb(np.array([q for _, q in self._path]))))
        if self._K is not None:
            rgb = tuple(int(c) for c in quality_rgb(np.array([quality]))[0])
            log("world/camera/image", rr.Pinhole(image_from_camera=self._K, resolution=[224, 224], color=rgb))
        if view.image_rgb is not None:
            image = view.image_rgb if view.image_rgb.shape[:2] == (224, 224) else crop_resize(view.image_rgb)
            bgr = np.ascontiguousarray(image[..., ::-1])
            ok, jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if ok:
                log("world/camera/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))

    def _keyframe(self, view: KeyframeView) -> None:
        """A new keyframe, or new maps of a shown one (its best node changed): full or thinned by age."""
        self._poses[view.keyframe_id] = view.world_T_cam
        self._log_pose(view.keyframe_id)
        self._newest = max(self._newest, view.keyframe_id)
        oldest_full = self._newest - self.view_max + 1
        if view.keyframe_id >= oldest_full:
            self._full[view.keyframe_id] = view
            self._log_points(view, FULL_STEP)
        else:
            self._full.pop(view.keyframe_id, None)  # these maps replace the ones it holds
            self._log_points(view, THIN_STEP)
        # by id, not by arrival: keyframes come again out of order (new maps), some never (dropped)
        while self._full and (len(self._full) > self.view_max or min(self._full) < oldest_full):
            self._log_points(self._full.pop(min(self._full)), THIN_STEP)
        self._log_map()

    def _log_points(self, view: KeyframeView, step: int) -> None:
        points, colors = cloud(view, step, self.conf_thres)
        self.stream.log(f"world/keyframes/{view.keyframe_id}/points", rr.Points3D(points, colors=colors))

    def _snap(self, poses: MapPoses) -> None:
        """Re-log every shown keyframe's pose (clouds move with their transforms) and the lines between them."""
        new = poses.world_T_keyframes
        shown = [k for k in new if k in self._poses]
        shift = max((float(np.linalg.norm(new[k][:3, 3] - self._poses[k][:3, 3])) for k in shown), default=0.0)
        for k in shown:
            self._poses[k] = new[k]
            self._log_pose(k)
        self._log_map()
        self.stream.log("events", rr.TextLog(f"pose graph: {len(shown)} keyframes re-posed, largest shift {shift:.3f}"))

    def _loops(self, loops: LoopEdges) -> None:
        new = [edge for edge in loops.edges if edge not in set(self._edges)]
        self._edges = loops.edges
        self._log_map()
        for i, j in new:
            self.stream.log("events", rr.TextLog(f"loop edge accepted: keyframe {i} - keyframe {j}"))

    def _restart(self) -> None:
        self.stream.log("world/keyframes", rr.Clear(recursive=True))
        self.stream.log("events", rr.TextLog("restarted in stride mode: the keyframes so far are dropped"))
        self._poses.clear()
        self._full.clear()
        self._newest = -1
        self._edges = ()
        self._log_map()

    def _log_pose(self, keyframe_id: int) -> None:
        pose, scale = sim3.split(self._poses[keyframe_id])
        self.stream.log(
            f"world/keyframes/{keyframe_id}",
            rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3], scale=float(scale)),
        )

    def _log_map(self) -> None:
        """The trajectory and loop edges between the keyframes' current centres."""
        centres = {k: pose[:3, 3] for k, pose in sorted(self._poses.items())}
        strips = [list(centres.values())] if centres else []
        self.stream.log("world/trajectory", rr.LineStrips3D(strips, colors=[TRAJECTORY_RGB], radii=LINE_RADIUS))
        segments = [[centres[i], centres[j]] for i, j in self._edges if i in centres and j in centres]
        self.stream.log("world/loops", rr.LineStrips3D(segments, colors=[LOOP_RGB], radii=LINE_RADIUS))
