"""Monocular visual odometry that stands alone: tracks, a local map, a windowed bundle adjustment.

Every frame: the tracks are followed by LK (started at their predicted pixels), the camera is
solved by PnP against the tracks' points, and a keyframe is taken when the view has changed
(tracked points fell, parallax grew, or time passed). A keyframe brings new corners in empty
grid cells, triangulates the tracks seen in two or more window keyframes (checked in every
view), and runs a bundle adjustment over the window (the oldest two keyframes fixed: the gauge,
scale included); points that then reproject badly anywhere leave the map.

It starts by itself from two frames (`initialisation`), or from a keyframe's depth when one
arrives first (`start_from_depth`), and comes back after a loss by relocalising against its own
keyframes or, failing that, by starting afresh (a new `session`: a new, unrelated frame and
scale, which the anchors align again before any pose of it is sent). While turning on the spot
nothing can be triangulated, so tracks that lived through a few keyframes join the map at the
scene's median depth (`weak` points; a rotation's pose hardly depends on their depth) until
parallax or a keyframe's depth gives them a real one.

Units are the odometry's own (its session's first depth): `runtime.tracking.alignment` maps
them to the SLAM world.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from runtime.tracking.bundle_adjustment import BundleProblem, bundle_adjust
from runtime.tracking.initialisation import two_view_start
from runtime.tracking.local_map import Keyframe, LocalMap
from runtime.tracking.odometry_types import FrameRecord, OdometryFrame, OdometryParams, constant_velocity
from runtime.tracking.pnp import project, solve_pnp
from runtime.tracking.relocalisation import Relocaliser
from runtime.tracking.tracks import Tracker2D, Tracks
from runtime.tracking.triangulation import triangulate_tracks
from vista_edge.geometry import camera, se3
from vista_edge.stage_timer import StageTimer


class Odometry:
    """See the module docstring. `K` (working image) must be set before it can start."""

    def __init__(self, params: OdometryParams | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.params = params or OdometryParams()
        self.timer = StageTimer(clock)  # seconds per stage: lk, pnp, keyframe, bundle
        self.K: np.ndarray | None = None
        self.map: LocalMap | None = None
        self.session = 0
        self.history: OrderedDict[int, FrameRecord] = OrderedDict()
        self.keyframes_made = 0
        self.restarts = 0
        self.relocalisations = 0
        self.bridged = 0  # losses bridged by LK from the last tracked frame
        self._tracker = Tracker2D(self.params.tracks)
        self._relocaliser = Relocaliser()
        self._tracks = Tracks.empty()
        self._prev: np.ndarray | None = None
        self._motion: list[tuple[int, np.ndarray]] = []  # (capture_ns, cam_T_world) of the last two poses
        self._reference: tuple[int, Tracks] | None = None  # two-view start: first frame's tracks
        self._since_keyframe = 0
        self._lost_frames = 0
        self._keyframe_points = 0
        self._last_good: tuple[np.ndarray, Tracks] | None = None  # the last tracked frame and its tracks

    @property
    def started(self) -> bool:
        return self.map is not None

    @property
    def last_pose(self) -> np.ndarray | None:
        """cam_T_world of the newest frame (None when it was lost)."""
        return self._motion[-1][1] if self._motion and self._lost_frames == 0 else None

    def step(self, grey: np.ndarray, capture_ns: int) -> OdometryFrame:
        """Track one working-resolution grey frame."""
        predicted = self._predict(capture_ns)
        if self._prev is not None:
            start = self._predicted_pixels(predicted)
            check = None if self.map is None else ~self.map.lookup(self._tracks.ids)[0]  # PnP checks the rest
            with self.timer.stage("lk"):
                followed = self._tracker.follow(self._prev, grey, self._tracks, start, check)
                if start is not None and len(followed) < 0.6 * len(self._tracks):  # the prediction was wrong
                    plain = self._tracker.follow(self._prev, grey, self._tracks, None, check)
                    followed = plain if len(plain) > len(followed) else followed
                self._tracks = followed
        self._prev = grey
        result = self._lost()
        if self.map is not None and self.K is not None:
            result = self._track(grey, capture_ns, predicted)
            if result.cam_T_world is None:
                result = self._recover(grey, capture_ns)
        elif self.K is not None:
            result = self._try_start(grey, capture_ns)
        if result.cam_T_world is None:
            self._tracks = self._tracker.replenish(grey, self._tracks)
        else:
            self._motion = [*self._motion[-1:], (capture_ns, result.cam_T_world)]
            self._last_good = (grey, self._tracks)
        self._remember(capture_ns, result.cam_T_world)
        return result

    # -- tracking ------------------------------------------------------------------------------

    def _track(self, grey: np.ndarray, capture_ns: int, predicted: np.ndarray | None) -> OdometryFrame:
        assert self.map is not None and self.K is not None
        has, row = self.map.lookup(self._tracks.ids)
        world, uv = self.map.points[row[has]], self._tracks.uv[has]
        with self.timer.stage("pnp"):
            solution = solve_pnp(world, uv, self.K, predicted, self.params.pnp)
            if not solution.found and predicted is not None:
                solution = solve_pnp(world, uv, self.K, None, self.params.pnp)
        if not solution.found:
            return self._lost(int(has.sum()))
        self._lost_frames = 0
        bad = np.zeros(len(self._tracks), bool)
        bad[np.flatnonzero(has)] = solution.residual_px > self.params.drop_px
        self._tracks = self._tracks.subset(~bad)
        pose = solution.cam_T_world
        inliers = int(solution.inliers.sum())
        self._since_keyframe += 1
        keyframe = self._wants_keyframe(inliers)
        if keyframe:
            with self.timer.stage("keyframe"):
                pose = self._insert_keyframe(grey, capture_ns, pose)
        depth = project(pose, world[solution.inliers], self.K)[1]
        rms = float(np.sqrt(np.mean(solution.residual_px[solution.inliers] ** 2)))
        return OdometryFrame(pose, self.session, int(has.sum()), inliers, rms, float(np.median(depth)), keyframe)

    def _wants_keyframe(self, inliers: int) -> bool:
        p = self.params
        if self._since_keyframe < p.keyframe_min_frames:
            return False
        if self._since_keyframe >= p.keyframe_max_frames or inliers < p.keyframe_points_ratio * self._keyframe_points:
            return True
        last = self.map.keyframes[-1]
        common, at_kf, now = np.intersect1d(last.ids, self._tracks.ids, return_indices=True)
        if len(common) < 0.4 * len(last.ids):
            return True
        return float(np.median(np.linalg.norm(self._tracks.uv[now] - last.uv[at_kf], axis=1))) > p.keyframe_flow_px

    def _insert_keyframe(self, grey: np.ndarray, capture_ns: int, pose: np.ndarray) -> np.ndarray:
        """A new keyframe of this frame; returns its pose after the bundle adjustment."""
        p = self.params
        self._tracks = self._tracker.replenish(grey, self._tracks)
        keyframe = Keyframe(self.keyframes_made, capture_ns, pose, self._tracks.ids.copy(), self._tracks.uv.copy())
        self.keyframes_made += 1
        local = self.map.with_keyframe(keyframe, p.window)
        has, _ = local.lookup(self._tracks.ids)
        local = triangulate_tracks(local, self._tracks.ids[~has], self.K, p.triangulation)
        local = self._adjust(local)
        local = self._promote(local)
        local = local.keep_points(local.seen_by_window())
        self.map = local
        self._since_keyframe = 0
        pose = local.keyframes[-1].cam_T_world
        has, _ = local.lookup(self._tracks.ids)
        self._keyframe_points = int(has.sum())
        self._relocaliser.remember(grey, local.keyframes[-1], local)
        return pose

    def _adjust(self, local: LocalMap) -> LocalMap:
        """Bundle adjustment over the window; points that still reproject badly leave."""
        p = self.params
        n = len(local.keyframes)
        if n < 3:
            return local
        view, ids, uv = local.observations()
        has, row = local.lookup(ids)
        view, row, uv = view[has], row[has], uv[has]
        seen = np.bincount(row, minlength=len(local)) >= 2
        use = seen[row]
        if use.sum() < 30:
            return local
        points_used = np.flatnonzero(seen)
        compact = np.full(len(local), -1)
        compact[points_used] = np.arange(len(points_used))
        fixed = np.arange(n) < min(p.fixed, n - 1)
        problem = BundleProblem(
            cam_T_world=np.stack([kf.cam_T_world for kf in local.keyframes]),
            points=local.points[points_used],
            cam_index=view[use],
            point_index=compact[row[use]],
            pixels=uv[use],
            K=self.K,
            fixed=fixed,
        )
        with self.timer.stage("bundle"):
            result = bundle_adjust(problem, p.bundle)
        points = local.points.copy()
        points[points_used] = result.points
        bad_obs = result.residual_px > p.cull_px
        bad = np.zeros(len(local), bool)
        bad[points_used[np.unique(problem.point_index[bad_obs])]] = True
        adjusted = replace(local, points=points).with_poses(result.cam_T_world)
        return adjusted.keep_points(~bad)

    def _promote(self, local: LocalMap) -> LocalMap:
        """While the map is thin, tracks seen by two keyframes without parallax join at the median depth."""
        has, _ = local.lookup(self._tracks.ids)
        if has.sum() >= self.params.thin_points or not has.any():
            return local
        pose = local.keyframes[-1].cam_T_world
        _, row = local.lookup(self._tracks.ids[has])
        depth = project(pose, local.points[row], self.K)[1]
        median = float(np.median(depth[depth > 0])) if np.any(depth > 0) else 1.0
        view, ids, _ = local.observations()
        seen_twice = np.isin(self._tracks.ids, ids[view < len(local.keyframes) - 1])
        ready = ~has & seen_twice
        if not ready.any():
            return local
        world = (camera.rays(self._tracks.uv[ready], self.K) * median - pose[:3, 3]) @ pose[:3, :3]
        return local.with_points(self._tracks.ids[ready], world, np.ones(int(ready.sum()), bool))

    # -- starting and recovering ---------------------------------------------------------------

    def _try_start(self, grey: np.ndarray, capture_ns: int) -> OdometryFrame:
        """Two-view start against the reference frame (the first with tracks since the last loss)."""
        if self._reference is None or len(self._reference[1]) < self.params.init.min_matches // 2:
            self._tracks = self._tracker.replenish(grey, self._tracks)
            self._reference = (capture_ns, self._tracks)
            return self._lost()
        first_ns, first = self._reference
        common, at_first, now = np.intersect1d(first.ids, self._tracks.ids, return_indices=True)
        start = two_view_start(first.uv[at_first].astype(np.float64), self._tracks.uv[now].astype(np.float64), self.K)
        if start is None:
            if len(common) < 0.5 * len(first):  # the view moved on without parallax: a new reference
                self._reference = None
            return self._lost()
        ids = common[start.good]
        frames = (
            Keyframe(self.keyframes_made, first_ns, np.eye(4), first.ids, first.uv),
            Keyframe(
                self.keyframes_made + 1, capture_ns, start.cam_T_world, self._tracks.ids.copy(), self._tracks.uv.copy()
            ),
        )
        self._begin(LocalMap.start(frames, ids, start.points[start.good]))
        return OdometryFrame(start.cam_T_world, self.session, len(ids), len(ids), 0.0, 1.0, True)

    def start_from_depth(self, record: FrameRecord, depth: np.ndarray) -> bool:
        """Start (or restart) from a keyframe's depth at a remembered frame's tracks (NaN: none there).

        The remembered frame becomes the world origin; the depth's units become the odometry's.
        The current frame is then solved against those points.
        """
        if self.K is None or self._prev is None:
            return False
        ok = np.isfinite(depth) & (depth > 0) & np.isin(record.ids, self._tracks.ids)
        if ok.sum() < self.params.pnp.min_inliers * 2:
            return False
        points = camera.rays(record.uv[ok], self.K) * depth[ok, None]
        first = Keyframe(self.keyframes_made, record.capture_ns, np.eye(4), record.ids, record.uv)
        local = LocalMap.start((first,), record.ids[ok], points)
        has, row = local.lookup(self._tracks.ids)
        solution = solve_pnp(local.points[row[has]], self._tracks.uv[has], self.K, None, self.params.pnp)
        if not solution.found:
            return False
        now = Keyframe(
            self.keyframes_made + 1, self.last_ns, solution.cam_T_world, self._tracks.ids.copy(), self._tracks.uv.copy()
        )
        self._begin(replace(local, keyframes=(first, now)))
        self._motion = [(now.capture_ns, solution.cam_T_world)]
        last = self.history.popitem()[1]
        self._remember(last.capture_ns, solution.cam_T_world)
        return True

    def add_depth(self, record: FrameRecord, depth: np.ndarray) -> int:
        """A keyframe's depth (odometry units) at a remembered frame's tracks: points where none or a weak one."""
        if self.map is None or record.cam_T_world is None or record.session != self.session:
            return 0
        has, row = self.map.lookup(record.ids)
        weak = np.zeros(len(record.ids), bool)
        weak[has] = self.map.weak[row[has]]
        ok = np.isfinite(depth) & (depth > 0) & (~has | weak) & np.isin(record.ids, self._tracks.ids)
        if not ok.any():
            return 0
        points = camera.rays(record.uv[ok], self.K) * depth[ok, None]
        world = se3.act(se3.inverse(record.cam_T_world), points)
        self.map = self.map.with_points(record.ids[ok], world)
        return int(ok.sum())

    def _begin(self, local: LocalMap) -> None:
        self.session += 1
        self.map = local
        self.keyframes_made += len(local.keyframes)
        self._reference = None
        self._since_keyframe = 0
        self._lost_frames = 0
        has, _ = local.lookup(self._tracks.ids)
        self._keyframe_points = int(has.sum())
        for keyframe in local.keyframes:  # the frames that started the session now have poses in it
            record = self.history.get(keyframe.capture_ns)
            if record is not None:
                has, row = local.lookup(record.ids)
                depth = np.full(len(record.ids), np.nan)
                depth[has] = project(keyframe.cam_T_world, local.points[row[has]], self.K)[1]
                self.history[keyframe.capture_ns] = replace(
                    record, cam_T_world=keyframe.cam_T_world, session=self.session, depth=depth
                )

    def _recover(self, grey: np.ndarray, capture_ns: int) -> OdometryFrame:
        """Relocalise against the odometry's own keyframes (each of the first lost frames, then every few);
        start afresh when that still fails after `restart_after` lost frames."""
        self._lost_frames += 1
        lost = self._lost_frames
        bridged = self._bridge(grey, capture_ns)
        if bridged is not None:
            return bridged
        if lost > self.params.relocalise_every and lost % self.params.relocalise_every:
            return self._lost()  # a long loss: relocalisation is tried every few frames only
        found = self._relocaliser.relocalise(grey, self.K, self.params.pnp)
        if found is not None:
            pose, ids, uv = found
            self.relocalisations += 1
            self._lost_frames = 0
            fresh = Tracks(ids, uv.astype(np.float32))
            self._tracks = fresh.joined(self._tracks.subset(~np.isin(self._tracks.ids, ids)))
            return OdometryFrame(pose, self.session, len(ids), len(ids), 0.0, float("nan"), False)
        if lost >= self.params.restart_after:
            self.map = None  # start afresh: a new session
            self._motion, self._last_good = [], None
            self.restarts += 1
            self._reference = None
        return self._lost()

    def _bridge(self, grey: np.ndarray, capture_ns: int) -> OdometryFrame | None:
        """A short loss (a bad frame, blur): the last tracked frame's points found again by LK.

        Started at their projections through the last motion carried over the gap, so the
        same map goes on with no relocalisation search at all.
        """
        if self._last_good is None or len(self._motion) < 2 or self._lost_frames > self.params.restart_after:
            return None
        last_grey, last_tracks = self._last_good
        has, row = self.map.lookup(last_tracks.ids)
        if has.sum() < self.params.pnp.min_inliers:
            return None
        predicted = self._predict(capture_ns)
        with_points = last_tracks.subset(has)
        uv, depth = project(predicted, self.map.points[row[has]], self.K)
        start = np.where(((depth > 0) & np.all(np.isfinite(uv), axis=1))[:, None], uv, with_points.uv)
        with self.timer.stage("lk"):
            found = self._tracker.follow(last_grey, grey, with_points, start)
        has, row = self.map.lookup(found.ids)
        solution = solve_pnp(self.map.points[row], found.uv, self.K, predicted, self.params.pnp)
        if not solution.found:
            return None
        self._tracks = self._tracker.replenish(grey, found.subset(solution.residual_px < self.params.drop_px))
        self._since_keyframe = self.params.keyframe_max_frames  # the next tracked frame rebuilds the map's points
        self._lost_frames = 0
        self.bridged += 1
        inliers = int(solution.inliers.sum())
        return OdometryFrame(solution.cam_T_world, self.session, len(found), inliers, 0.0, float("nan"), False)

    # -- bookkeeping ---------------------------------------------------------------------------

    def _predict(self, capture_ns: int) -> np.ndarray | None:
        return constant_velocity(self._motion, capture_ns)

    def _predicted_pixels(self, predicted: np.ndarray | None) -> np.ndarray | None:
        if predicted is None or self.map is None or not len(self._tracks):
            return None
        has, row = self.map.lookup(self._tracks.ids)
        start = self._tracks.uv.astype(np.float64).copy()
        uv, depth = project(predicted, self.map.points[row[has]], self.K)
        good = (depth > 0) & np.all(np.isfinite(uv), axis=1)
        index = np.flatnonzero(has)[good]
        start[index] = uv[good]
        if has.any() and self._motion:  # tracks without a point move with the points' median flow
            flow = np.median(start[index] - self._tracks.uv[index], axis=0) if len(index) else np.zeros(2)
            start[~has] += flow
        return start

    def _remember(self, capture_ns: int, cam_T_world: np.ndarray | None) -> None:
        """This frame's record, with its tracks' depths then: a keyframe arriving seconds later compares
        its depth with these, long after the points themselves left the window."""
        depth = np.full(len(self._tracks), np.nan)
        if cam_T_world is not None and self.map is not None:
            has, row = self.map.lookup(self._tracks.ids)
            firm = has.copy()
            firm[has] = ~self.map.weak[row[has]]  # a guessed depth says nothing about the scale
            depth[firm] = project(cam_T_world, self.map.points[row[firm]], self.K)[1]
        record = FrameRecord(capture_ns, cam_T_world, self.session, self._tracks.ids, self._tracks.uv, depth)
        self.history[capture_ns] = record
        while len(self.history) > self.params.history_frames:
            self.history.popitem(last=False)

    @property
    def last_ns(self) -> int:
        """Capture time of the newest frame stepped (-1 before the first)."""
        return next(reversed(self.history)) if self.history else -1

    def _lost(self, tracked: int = 0) -> OdometryFrame:
        return OdometryFrame(None, self.session, tracked, 0, float("nan"), float("nan"), False)
