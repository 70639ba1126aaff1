"""A pose for every frame: PnP against a local map of keyframe points, extended frame to frame.

ViSTA-SLAM only estimates keyframes, and on a robot's CPU a keyframe's pointmap arrives
half a second or more after its frame was captured. The tracker bridges that gap:

- **Local map.** Each keyframe anchor (its grey view, raw depth, K and Sim(3) pose) gives map
  points: confident corners lifted with its depth. A point is stored in its host keyframe's
  camera frame, in the pass's units, so a pose-graph correction of the host — scale included —
  moves it with no patching: world = world_T_host (Sim(3)) · X_host.
- **Frame to frame.** Every point's pixel is tracked with forward-backward checked pyramidal LK
  from the previous frame (started at its predicted projection), and the camera is solved with
  PnP + RANSAC against the points' world positions.
- **Map extension.** New corners are tracked as candidates from the frame they were detected in;
  once their rays have enough parallax they are triangulated from the two tracked poses and join
  the map, hosted by the newest anchor. So tracking goes on where no keyframe has looked yet.
- **A new anchor** is brought to the present in one LK hop from its own image, started at the
  projection through the current pose; its points then lead the map.
- **Lost** (too few inliers) is reported, never papered over; `relocalise` tries ORB matches
  against the newest anchors.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from runtime.live.anchor import (
    KeyframeAnchor,
    TrackResult,
    implausible_intrinsics,
    lift,
    pixels,
    split_sim3,
    transform_pose,
    valid_mask,
)
from runtime.live.frames import invert_rigid, rigid
from runtime.live.relocalise import OrbMatcher
from runtime.live.track_store import Candidates, MapPoints
from runtime.live.triangulation import midpoints, rays
from vista_edge.frontend import IMAGE_SIZE
from vista_edge.geometry import so3

MAX_EXTRAPOLATION = 10.0  # frames' worth of constant-velocity prediction after a stall
MIN_IN_FRONT = 0.9  # fraction of PnP inliers that must lie in front of the camera


@dataclass(frozen=True)
class TrackerParams:
    max_corners: int = 300
    min_corner_distance: int = 7
    quality_level: float = 0.005
    conf_quantile: float = 0.3  # corners on the least confident 30 % of a pointmap are not used
    lk_window: int = 21
    lk_levels: int = 3
    forward_backward_px: float = 2.0
    ransac_reprojection_px: float = 3.0
    drop_reprojection_px: float = 8.0  # tracks that far off the solved pose leave the map
    ransac_iterations: int = 60
    min_inliers: int = 15
    min_inlier_ratio: float = 0.3
    good_inliers: int = 120  # quality saturates here
    target_tracks: int = 220  # corners are added while points + candidates are fewer
    min_parallax_deg: float = 2.0  # a candidate is triangulated once its rays are this far apart
    max_candidate_frames: int = 45  # candidates that never gain parallax are dropped
    local_map_keyframes: int = 4  # anchors kept for hand-overs and relocalisation
    history_frames: int = 120  # tracked poses kept by capture time, to place late anchors
    thin_map: int = 60  # fewer points than this: old candidates join at the median depth
    promote_after_frames: int = 3
    trusted_pose_conf: float = 0.75  # the official rel_pose_thres: a weaker pass's pose is not trusted
    anchor_min_points: int = 20  # an anchor that lifts fewer tracks than this does not lead the map


class FrameTracker:
    """Tracks every frame against the local map; see the module docstring."""

    def __init__(self, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self.anchors: dict[int, KeyframeAnchor] = {}  # the local map's keyframes, oldest first
        self.poses: dict[int, np.ndarray] = {}  # their current Sim(3) poses, as tracking uses them
        self._placement: dict[int, np.ndarray] = {}  # per anchor: tracking's pose = placement @ SLAM's pose
        self._history: dict[int, np.ndarray] = {}  # capture_ns -> tracked world_T_cam
        self.placed_by_tracking = 0
        self.refused: dict[int, str] = {}  # keyframe id -> why its map is not tracked on
        self._corners: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._seen: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # capture_ns -> (track ids, pixels) then
        self._next_id = 0
        self._last_ns = 0
        self.newest: int | None = None  # the anchor that hosts new points
        self._points = MapPoints()
        self._candidates = Candidates()
        self._prev_grey: np.ndarray | None = None
        self._motion: list[tuple[int, np.ndarray]] = []  # (capture_ns, world_T_cam) of the last two poses
        self._K: np.ndarray | None = None
        self._matcher = OrbMatcher()
        p = self.params
        self._lk = {
            "winSize": (p.lk_window, p.lk_window),
            "maxLevel": p.lk_levels,
            "criteria": (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 0.01),
        }

    # -- the local map ------------------------------------------------------------------------

    @property
    def last_pose(self) -> np.ndarray | None:
        return self._motion[-1][1] if self._motion else None

    @property
    def anchored_points(self) -> int:
        """Points from keyframe pointmaps now tracked (the rest were triangulated)."""
        return int(self._points.anchored.sum())

    def add_anchor(self, anchor: KeyframeAnchor) -> None:
        """Take a new keyframe into the local map (it leads once `hand_over` brought it to the present).

        A keyframe whose estimated intrinsics no camera has is left out (`refused`): its map would
        track, and the stream would go out confident and wrong.
        """
        reason = implausible_intrinsics(anchor.K)
        if reason is not None:
            self.refused[anchor.keyframe_id] = reason
            return
        slam_pose = np.asarray(anchor.world_T_cam, dtype=np.float64)
        placement = self._place(anchor, slam_pose)
        self.anchors[anchor.keyframe_id] = anchor
        self._placement[anchor.keyframe_id] = placement
        self.poses[anchor.keyframe_id] = placement @ slam_pose
        while len(self.anchors) > self.params.local_map_keyframes:
            oldest = next(iter(self.anchors))
            del self.anchors[oldest], self.poses[oldest], self._placement[oldest]
            self._points.keep(self._points.host != oldest)

    def _place(self, anchor: KeyframeAnchor, slam_pose: np.ndarray) -> np.ndarray:
        """Sim(3) placing the anchor where tracking saw its frame when its pass was weak; else identity.

        A keyframe chained through a weak pass (little overlap: the network's pose is garbage and
        says so with a low confidence) would drag the stream tens of degrees off; tracking's own
        pose of the same instant is then the better start, and later pose-graph corrections still
        move it (as changes of SLAM's pose).
        """
        tracked = self._history.get(anchor.capture_ns)
        if tracked is None or anchor.pose_conf >= self.params.trusted_pose_conf:
            return np.eye(4)
        _, scale = split_sim3(slam_pose)
        self.placed_by_tracking += 1
        target = tracked.copy()
        target[:3, :3] *= scale  # keep SLAM's scale for the pointmap
        return target @ np.linalg.inv(slam_pose)

    def overlap(self, anchor_id: int | None = None) -> float:
        """Share of a keyframe's (default: the newest) confident corners inside the current view."""
        anchor_id = self.newest if anchor_id is None else anchor_id
        pose = self.last_pose
        if anchor_id is None or pose is None or anchor_id not in self.anchors:
            return 0.0
        uv, xyz, _ = self._anchor_corners(self.anchors[anchor_id])
        if not len(uv):
            return 0.0
        projected = self._project(self._world(np.full(len(xyz), anchor_id), xyz), pose, fallback=np.full_like(uv, -1))
        inside = np.all((projected >= 0) & (projected <= IMAGE_SIZE - 1), axis=1)
        return float(inside.mean())

    def update_poses(self, world_T_keyframes: Mapping[int, np.ndarray]) -> np.ndarray | None:
        """Pose-graph results for local-map keyframes; returns the Sim(3) correction of the newest one.

        Points move with their hosts; the motion history moves with the newest keyframe.
        """
        correction = None
        for keyframe_id, pose in world_T_keyframes.items():
            if keyframe_id not in self.poses:
                continue
            pose = self._placement[keyframe_id] @ pose
            if np.allclose(pose, self.poses[keyframe_id]):
                continue
            if keyframe_id == self.newest:
                correction = pose @ np.linalg.inv(self.poses[keyframe_id])
            self.poses[keyframe_id] = np.asarray(pose, dtype=np.float64)
        if correction is not None:
            self._motion = [(t, transform_pose(correction, pose)) for t, pose in self._motion]
            self._history = {t: transform_pose(correction, pose) for t, pose in self._history.items()}
            self._candidates.first_pose = np.array([transform_pose(correction, p) for p in self._candidates.first_pose])
            self._candidates.first_pose = self._candidates.first_pose.reshape(-1, 4, 4)
        return correction

    def hand_over(self, anchor_id: int, grey: np.ndarray) -> TrackResult | None:
        """Lead with an anchor: the tracks alive now that were seen in its frame get its depth.

        The anchor's grey view is the very frame the tracker saw at its capture time, so every
        track that lived through since is lifted at its pixel of then with the keyframe's depth —
        no search across the frames in between, however late the keyframe came. Returns this
        frame's pose re-solved with the lifted points, or None (nothing changed) when too few
        tracks survived or they do not agree.
        """
        anchor = self.anchors.get(anchor_id)
        seen = self._seen.get(anchor.capture_ns) if anchor is not None else None
        pose = self.last_pose  # None while lost: then this is how tracking comes back
        if seen is None:
            return None
        ids_then, uv_then = seen
        valid = valid_mask(anchor, self.params.conf_quantile)
        lifted_ids, lifted_xyz, lifted_conf = [], [], []
        then = {int(track): k for k, track in enumerate(ids_then)}
        for ids in (self._points.ids, self._candidates.ids):
            found = np.array([int(track) in then for track in ids], bool)
            uv = uv_then[[then[int(track)] for track in ids[found]]].reshape(-1, 2)
            rows, cols = pixels(uv)
            ok = valid[rows, cols]
            xyz, conf = lift(anchor, uv[ok])
            lifted_ids.append(ids[found][ok])
            lifted_xyz.append(xyz)
            lifted_conf.append(conf)
        ids = np.concatenate(lifted_ids)
        hop_uv, hop_xyz, hop_conf = self._hop(anchor, grey, pose, uv_then[np.isin(ids_then, ids)])
        if len(ids) + len(hop_uv) < self.params.anchor_min_points:
            return None
        before = (self._points, self._candidates, self.newest, self._K)
        points, candidates = self._points.copy(), self._candidates.copy()
        uv_now = np.concatenate([points.uv, candidates.uv])
        id_now = np.concatenate([points.ids, candidates.ids])
        position = {int(i): k for k, i in enumerate(id_now)}
        moved_uv = uv_now[[position[int(i)] for i in ids]]
        # the anchor leads: the lifted tracks become its points; triangulated ones wait for its pose
        lifted = np.isin(points.ids, ids)
        triangulated = points.selected(~points.anchored & ~lifted)
        triangulated_world = self._world(triangulated.host, triangulated.xyz)
        points.keep(points.anchored & ~lifted)
        candidates.keep(~np.isin(candidates.ids, ids))
        points.extend(anchor_id, np.concatenate(lifted_xyz), moved_uv, np.concatenate(lifted_conf), True, ids)
        points.extend(anchor_id, hop_xyz, hop_uv, hop_conf, True, self._new_ids(len(hop_uv)))
        self._points, self._candidates, self.newest, self._K = points, candidates, anchor_id, anchor.K
        # lifted tracks were not checked while they waited: only those that fit the pose stay
        result = self._solve(self._world(self._points.host, self._points.xyz), pose, self.params.ransac_reprojection_px)
        if result.lost or result.anchored < self.params.anchor_min_points // 2:
            self._points, self._candidates, self.newest, self._K = before
            return None
        if pose is None:  # after a loss, where the candidates were first seen is unknown: start them afresh
            self._candidates = Candidates()
        else:  # the world moved under the camera: carry what was measured in the old one along
            delta = result.world_T_cam @ invert_rigid(pose)
            self._candidates.first_pose = delta @ self._candidates.first_pose
            self._history = {t: delta @ past for t, past in self._history.items()}
            moved = triangulated_world @ delta[:3, :3].T + delta[:3, 3]
            self._points.extend(
                anchor_id, self._in_host(anchor_id, moved), triangulated.uv, triangulated.conf, False, triangulated.ids
            )
        self._motion = [(self._last_ns, result.world_T_cam)]
        self._history[self._last_ns] = result.world_T_cam
        self._replenish(grey, result.world_T_cam)
        self._remember(self._last_ns)  # this frame's tracks as they are now (a keyframe of it may come)
        return result

    def _hop(
        self, anchor: KeyframeAnchor, grey: np.ndarray, pose: np.ndarray | None, taken: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The anchor's other corners found in `grey` in one LK hop from its own image.

        Started at their projections through the current pose (and the anchor's), so the hop
        spans any motion since the anchor's capture; corners near a lifted track are skipped.
        Without a current pose there is no start: nothing.
        """
        empty = np.zeros((0, 2), np.float32), np.zeros((0, 3)), np.zeros(0)
        uv, xyz, conf = self._anchor_corners(anchor)
        if pose is None or not len(uv):
            return empty
        if len(taken):
            near = (
                np.min(np.linalg.norm(uv[:, None, :] - taken[None, :, :], axis=2), axis=1)
                < self.params.min_corner_distance
            )
            uv, xyz, conf = uv[~near], xyz[~near], conf[~near]
        if not len(uv):
            return empty
        host = np.full(len(xyz), anchor.keyframe_id)
        guess = self._project(self._world(host, xyz), pose, fallback=np.full_like(uv, -1.0), K=anchor.K)
        inside = np.all((guess >= 0) & (guess <= IMAGE_SIZE - 1), axis=1)
        if not inside.any():
            return empty
        keep, moved = self._flow(anchor.grey, grey, uv[inside], guess[inside], hop=True)
        close = np.linalg.norm(moved - guess[inside], axis=1) < 4 * self.params.ransac_reprojection_px
        keep &= close  # a hop that slid far from its start found something else
        return moved[keep], xyz[inside][keep], conf[inside][keep]

    def _new_ids(self, count: int) -> np.ndarray:
        ids = np.arange(self._next_id, self._next_id + count, dtype=np.int64)
        self._next_id += count
        return ids

    def _remember(self, capture_ns: int) -> None:
        """Which tracks were where in this frame (a keyframe of it may arrive later)."""
        self._last_ns = capture_ns
        self._seen[capture_ns] = (
            np.concatenate([self._points.ids, self._candidates.ids]),
            np.concatenate([self._points.uv, self._candidates.uv]).astype(np.float64),
        )
        while len(self._seen) > self.params.history_frames:
            del self._seen[next(iter(self._seen))]

    def _anchor_corners(self, anchor: KeyframeAnchor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The anchor's confident corners, their points (its frame) and confidences; detected once."""
        cached = self._corners.get(anchor.keyframe_id)
        if cached is None:
            cached = self._corners[anchor.keyframe_id] = self._detect_corners(anchor)
            while len(self._corners) > self.params.local_map_keyframes + 2:
                del self._corners[next(iter(self._corners))]
        return cached

    def _detect_corners(self, anchor: KeyframeAnchor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mask = valid_mask(anchor, self.params.conf_quantile).astype(np.uint8) * 255
        if not mask.any():
            return np.zeros((0, 2), np.float32), np.zeros((0, 3)), np.zeros(0)
        corners = cv2.goodFeaturesToTrack(
            anchor.grey,
            maxCorners=self.params.max_corners,
            qualityLevel=self.params.quality_level,
            minDistance=self.params.min_corner_distance,
            mask=mask,
            blockSize=7,
        )
        if corners is None:
            return np.zeros((0, 2), np.float32), np.zeros((0, 3)), np.zeros(0)
        uv = corners.reshape(-1, 2).astype(np.float32)
        xyz, conf = lift(anchor, uv)
        return uv, xyz, conf

    def _in_host(self, keyframe_id: int, world: np.ndarray) -> np.ndarray:
        """World points -> the host keyframe's frame (its pass's units): the inverse of `_world`."""
        pose = self.poses[keyframe_id]
        return (world - pose[:3, 3]) @ np.linalg.inv(pose[:3, :3]).T

    def _world(self, host: np.ndarray, xyz: np.ndarray) -> np.ndarray:
        """Points in their hosts' frames -> world, through each host's current Sim(3) pose."""
        out = np.empty_like(xyz)
        for keyframe_id in np.unique(host):
            pose = self.poses[int(keyframe_id)]
            rows = host == keyframe_id
            out[rows] = xyz[rows] @ pose[:3, :3].T + pose[:3, 3]
        return out

    # -- per frame ----------------------------------------------------------------------------

    def track(self, grey: np.ndarray, capture_ns: int) -> TrackResult:
        """Pose of the camera that saw `grey` ((224, 224) uint8 view) at `capture_ns`, or a loss.

        The 2D tracks go on whether or not a pose is found (also before the first keyframe):
        a keyframe of any remembered frame can give them depth later (`hand_over`).
        """
        p = self.params
        predicted = self._predict(capture_ns)
        if self._prev_grey is not None:
            self._flow_tracks(grey, predicted)
        self._prev_grey = grey
        result = self._lost(len(self._points))
        if len(self._points) >= p.min_inliers and self._K is not None:
            world = self._world(self._points.host, self._points.xyz)
            result = self._solve(world, predicted)
            if result.lost and predicted is not None:
                result = self._solve(world, None)  # the prediction may be what failed: solve from scratch
        if result.lost:
            self._motion.clear()
            self._replenish(grey, None)
        else:
            self._motion.append((capture_ns, result.world_T_cam))
            del self._motion[:-2]
            self._history[capture_ns] = result.world_T_cam
            while len(self._history) > self.params.history_frames:
                del self._history[next(iter(self._history))]
            self._triangulate(result.world_T_cam)
            self._promote(result)
            self._replenish(grey, result.world_T_cam)
        self._remember(capture_ns)
        return result

    def _flow_tracks(self, grey: np.ndarray, predicted: np.ndarray | None) -> None:
        """One LK call for every track: map points start at their predicted pixels, candidates where they were.

        If most map points fail from the prediction (it was wrong), they are searched again from
        where they were.
        """
        points, candidates = self._points, self._candidates
        if not len(points) and not len(candidates):
            return
        start = points.uv
        if predicted is not None and self._K is not None and len(points):
            start = self._project(self._world(points.host, points.xyz), predicted, points.uv)
        uv = np.concatenate([points.uv, candidates.uv])
        keep, moved = self._flow(self._prev_grey, grey, uv, np.concatenate([start, candidates.uv]))
        n = len(points)
        keep_p, moved_p = keep[:n], moved[:n]
        if start is not points.uv and n and keep_p.sum() < 0.5 * n:  # a wrong prediction
            plain_keep, plain_moved = self._flow(self._prev_grey, grey, points.uv, None)
            if plain_keep.sum() > keep_p.sum():
                keep_p, moved_p = plain_keep, plain_moved
        points.uv = moved_p
        points.keep(keep_p)
        candidates.uv = moved[n:]
        candidates.age += 1
        candidates.keep(keep[n:] & (candidates.age <= self.params.max_candidate_frames))

    def relocalise(self, grey: np.ndarray, capture_ns: int) -> TrackResult:
        """Find the newest anchors' points in `grey` by ORB matching (any displacement), then solve PnP.

        On success the matched points replace the map; on failure nothing changes.
        """
        for anchor_id in reversed(list(self.anchors)):
            anchor = self.anchors[anchor_id]
            matches = self._matcher.match(anchor.grey, valid_mask(anchor, self.params.conf_quantile), grey)
            if len(matches.current_uv) < self.params.min_inliers:
                continue
            xyz, conf = lift(anchor, matches.keyframe_uv)
            before = (self._points, self._candidates, self._K, self._prev_grey, self.newest)
            self._points = MapPoints()
            self._points.extend(anchor_id, xyz, matches.current_uv, conf, anchored=True, ids=self._new_ids(len(xyz)))
            self._candidates = Candidates()
            self._K, self._prev_grey, self.newest = anchor.K, grey, anchor_id
            result = self._solve(self._world(self._points.host, self._points.xyz), None)
            if not result.lost:
                self._motion = [(capture_ns, result.world_T_cam)]
                self._replenish(grey, result.world_T_cam)
                self._remember(capture_ns)
                return result
            self._points, self._candidates, self._K, self._prev_grey, self.newest = before
        return self._lost(len(self._points))

    def _predict(self, capture_ns: int) -> np.ndarray | None:
        """This frame's pose under constant velocity from the last two."""
        if not self._motion:
            return None
        if len(self._motion) < 2:
            return self._motion[-1][1]
        (t0, pose0), (t1, pose1) = self._motion
        if t1 <= t0 or capture_ns <= t1:
            return pose1
        ratio = min((capture_ns - t1) / (t1 - t0), MAX_EXTRAPOLATION)
        step = pose1[:3, :3] @ pose0[:3, :3].T  # world-frame rotation from t0 to t1
        rotation = so3.exp(so3.log(step) * ratio) @ pose1[:3, :3]
        return rigid(rotation, pose1[:3, 3] + ratio * (pose1[:3, 3] - pose0[:3, 3]))

    def _project(
        self, world: np.ndarray, world_T_cam: np.ndarray, fallback: np.ndarray, K: np.ndarray | None = None
    ) -> np.ndarray:
        """Pixels of world points for a camera at `world_T_cam`; `fallback` where behind it."""
        cam = (world - world_T_cam[:3, 3]) @ world_T_cam[:3, :3]
        z = cam[:, 2]
        K = self._K if K is None else K
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([K[0, 0] * cam[:, 0] / z + K[0, 2], K[1, 1] * cam[:, 1] / z + K[1, 2]], axis=1)
        ok = (z > 0) & np.all(np.isfinite(uv), axis=1) & np.all(np.abs(uv) < 4 * IMAGE_SIZE, axis=1)
        return np.where(ok[:, None], uv, fallback).astype(np.float32)

    def _flow(
        self, previous: np.ndarray, grey: np.ndarray, uv: np.ndarray, start: np.ndarray | None, *, hop: bool = False
    ) -> tuple[np.ndarray, np.ndarray]:
        """Forward-backward checked LK from `previous` (from `start` positions when given).

        `hop`: a jump across many frames, beyond LK's pyramid reach; the backward pass then
        starts at the original pixels too.
        """
        if len(uv) == 0:
            return np.zeros(0, bool), np.zeros((0, 2), np.float32)
        flags = 0 if start is None else cv2.OPTFLOW_USE_INITIAL_FLOW
        guess = None if start is None else start.reshape(-1, 1, 2).astype(np.float32).copy()
        points = uv.reshape(-1, 1, 2).astype(np.float32)
        forward, status, _ = cv2.calcOpticalFlowPyrLK(previous, grey, points, guess, flags=flags, **self._lk)
        if hop:
            back_guess = points.copy()
            backward, status_back, _ = cv2.calcOpticalFlowPyrLK(
                grey, previous, forward, back_guess, flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **self._lk
            )
        else:
            backward, status_back, _ = cv2.calcOpticalFlowPyrLK(grey, previous, forward, None, **self._lk)
        error = np.linalg.norm(backward.reshape(-1, 2) - uv, axis=1)
        keep = (status.ravel() == 1) & (status_back.ravel() == 1) & (error < self.params.forward_backward_px)
        forward = forward.reshape(-1, 2)
        inside = np.all((forward >= 0) & (forward <= IMAGE_SIZE - 1), axis=1)
        return keep & inside, forward

    def _solve(self, world: np.ndarray, predicted: np.ndarray | None, drop_px: float | None = None) -> TrackResult:
        """PnP + RANSAC; points further than `drop_px` (default `drop_reprojection_px`) from the pose leave."""
        p, K = self.params, self._K
        tracked = len(world)
        if tracked < p.min_inliers:
            return self._lost(tracked)
        guess = predicted is not None
        cam_T_world = invert_rigid(predicted) if guess else None
        rvec = cv2.Rodrigues(cam_T_world[:3, :3])[0] if guess else None
        tvec = cam_T_world[:3, 3].reshape(3, 1).copy() if guess else None
        uv = self._points.uv.astype(np.float64)
        ok, rvec, tvec, inliers = cv2.solvePnPRansac(
            world,
            uv,
            K,
            None,
            rvec=rvec,
            tvec=tvec,
            useExtrinsicGuess=guess,
            iterationsCount=p.ransac_iterations,
            reprojectionError=p.ransac_reprojection_px,
            confidence=0.999,
            flags=cv2.SOLVEPNP_ITERATIVE if guess else cv2.SOLVEPNP_EPNP,
        )
        count = 0 if inliers is None else len(inliers)
        if not ok or count < p.min_inliers or count < p.min_inlier_ratio * tracked:
            return self._lost(tracked, count)
        index = inliers.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(world[index], uv[index], K, None, rvec, tvec)
        cam_T_world = rigid(cv2.Rodrigues(rvec)[0], tvec.ravel())
        depth = (world[index] @ cam_T_world[:3, :3].T + cam_T_world[:3, 3])[:, 2]
        if not np.all(np.isfinite(cam_T_world)) or np.mean(depth > 0) < MIN_IN_FRONT:
            return self._lost(tracked, count)  # a degenerate solution with the points behind the camera
        projected, _ = cv2.projectPoints(world[index], rvec, tvec, K, None)
        residual = np.linalg.norm(projected.reshape(-1, 2) - uv[index], axis=1)
        conf = self._points.conf[index]
        anchored = int(self._points.anchored[index].sum())
        every, _ = cv2.projectPoints(world, rvec, tvec, K, None)
        error = np.linalg.norm(every.reshape(-1, 2) - uv, axis=1)
        self._points.keep(error < (drop_px or p.drop_reprojection_px))  # far outliers leave; near ones may return
        rms = float(np.sqrt(np.mean(residual**2)))
        quality = int(np.clip(round(100 * count / tracked * min(1.0, count / p.good_inliers)), 1, 100))
        return TrackResult(
            keyframe_id=-1 if self.newest is None else self.newest,
            world_T_cam=invert_rigid(cam_T_world),
            tracked=tracked,
            inliers=count,
            quality=quality,
            reprojection_px=rms,
            median_depth=float(np.median(depth)),
            mean_conf=float(np.mean(conf)),
            focal_px=float(0.5 * (K[0, 0] + K[1, 1])),
            anchored=anchored,
        )

    def _promote(self, result: TrackResult) -> None:
        """While the map runs thin, old candidates join it at the scene's median depth.

        Turning on the spot gives no parallax, so nothing can be triangulated, yet the pose
        still needs points: for a rotation their depth hardly matters. They are marked as
        not anchored and give way to every keyframe's own points.
        """
        p, c = self.params, self._candidates
        if len(self._points) >= p.thin_map or not len(c) or self.newest is None:
            return
        ready = (c.age >= p.promote_after_frames) & np.all(np.isfinite(c.first_pose[:, 0, :]), axis=1)
        if not ready.any():
            return
        pose, K_inv = result.world_T_cam, np.linalg.inv(self._K)
        bearings = rays(K_inv, c.uv[ready].astype(np.float64))
        points = (bearings * result.median_depth) @ pose[:3, :3].T + pose[:3, 3]
        self._points.extend(
            self.newest,
            self._in_host(self.newest, points),
            c.uv[ready],
            np.full(int(ready.sum()), 0.5),
            False,
            c.ids[ready],
        )
        c.keep(~ready)

    def _triangulate(self, world_T_cam: np.ndarray) -> None:
        """Candidates whose rays now meet at `min_parallax_deg` or more join the map (midpoint method)."""
        c = self._candidates
        if not len(c) or self.newest is None:
            return
        K_inv = np.linalg.inv(self._K)
        first_rays = np.einsum("nij,nj->ni", c.first_pose[:, :3, :3], rays(K_inv, c.first_uv))
        now_rays = rays(K_inv, c.uv.astype(np.float64)) @ world_T_cam[:3, :3].T
        cos = np.sum(first_rays * now_rays, axis=1) / (
            np.linalg.norm(first_rays, axis=1) * np.linalg.norm(now_rays, axis=1)
        )
        with np.errstate(invalid="ignore"):
            ready = cos < np.cos(np.radians(self.params.min_parallax_deg))  # NaN (first pose unknown): never
        if not ready.any():
            return
        origin_a, origin_b = c.first_pose[ready, :3, 3], np.broadcast_to(world_T_cam[:3, 3], (int(ready.sum()), 3))
        points = midpoints(origin_a, first_rays[ready], origin_b, now_rays[ready])
        cam = (points - world_T_cam[:3, 3]) @ world_T_cam[:3, :3]
        cam_a = np.einsum("nji,nj->ni", c.first_pose[ready, :3, :3], points - origin_a)
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2], np.ones(len(cam))], axis=1) @ self._K.T
        error = np.linalg.norm(uv[:, :2] - c.uv[ready], axis=1)
        good = (cam[:, 2] > 0) & (cam_a[:, 2] > 0) & np.isfinite(error) & (error < self.params.ransac_reprojection_px)
        host_xyz = self._in_host(self.newest, points[good])
        self._points.extend(
            self.newest, host_xyz, c.uv[ready][good], np.ones(int(good.sum())), anchored=False, ids=c.ids[ready][good]
        )
        c.keep(~ready)

    def _replenish(self, grey: np.ndarray, world_T_cam: np.ndarray | None) -> None:
        """New corners become candidates while points + candidates are fewer than `target_tracks`.

        Without a pose (lost) their first camera is unknown (NaN): they cannot be triangulated,
        but a keyframe of this frame can still lift them.
        """
        p = self.params
        wanted = p.target_tracks - len(self._points) - len(self._candidates)
        if wanted < p.target_tracks // 4:
            return
        mask = np.full(grey.shape, 255, np.uint8)
        for u, v in np.concatenate([self._points.uv, self._candidates.uv]).astype(int):
            cv2.circle(mask, (int(u), int(v)), p.min_corner_distance, 0, -1)
        corners = cv2.goodFeaturesToTrack(
            grey, maxCorners=wanted, qualityLevel=p.quality_level, minDistance=p.min_corner_distance, mask=mask
        )
        if corners is not None:
            pose = np.full((4, 4), np.nan) if world_T_cam is None else world_T_cam
            self._candidates.extend(corners.reshape(-1, 2), pose, self._new_ids(len(corners)))

    def _lost(self, tracked: int, inliers: int = 0) -> TrackResult:
        keyframe_id = -1 if self.newest is None else self.newest
        nan = float("nan")
        return TrackResult(keyframe_id, None, tracked, inliers, -1, nan, nan, nan, nan)
