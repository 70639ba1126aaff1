"""`SchedulingPolicy`: the presets, bad values refused, and each field changing only what its name says."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_slam_graph import ExactFrontend, frames
from test_slam_robust import WrongPasses

from vista_edge.errors import ConfigError
from vista_edge.slam import SchedulingPolicy, Slam
from vista_edge.slam.policy import ACTIVE_VIEWS, BOOTSTRAP_S, LIVE_OUTLIER_ROUNDS

STRIDE = {"keyframe_detection": "stride", "stride": 1, "pgo": False, "loop_closure": False}
RECORDED = SchedulingPolicy.recorded()


def one_field(**field) -> SchedulingPolicy:
    """The recorded schedule with one field changed."""
    return dataclasses.replace(RECORDED, **field)


def stepped(slam: Slam, count: int, frontend_frames=None) -> Slam:
    for rgb, stamp in frontend_frames if frontend_frames is not None else frames(count):
        slam.step(rgb, stamp)
    return slam


def test_the_presets() -> None:
    assert SchedulingPolicy() == RECORDED
    live = SchedulingPolicy.live(background_pgo=True, stream_pgo_every=5)
    assert live.defer_work and live.first_pass_with_newest and not live.cap_at_max_view_num
    assert live.still_camera_keyframe_s == BOOTSTRAP_S and not live.check_neighbour_cycles
    assert live.outlier_rounds == LIVE_OUTLIER_ROUNDS and live.background_pgo and live.stream_pgo_every == 5
    assert live.active_views == RECORDED.active_views == ACTIVE_VIEWS
    assert SchedulingPolicy.recorded(background_pgo=True) == SchedulingPolicy(background_pgo=True)


@pytest.mark.parametrize(
    "field",
    [
        {"outlier_rounds": 0},
        {"stream_pgo_every": -2},
        {"stream_pgo_every": 2.5},
        {"active_views": 0},
        {"still_camera_keyframe_s": -1.0},
        {"still_camera_keyframe_s": float("nan")},
        {"still_camera_keyframe_s": "1"},
    ],
)
def test_a_bad_value_is_one_config_error_naming_the_field(field: dict) -> None:
    (name,) = field
    with pytest.raises(ConfigError, match=f"SchedulingPolicy {name}="):
        SchedulingPolicy(**field)


def test_defer_work_leaves_all_but_the_first_pass_to_run_deferred() -> None:
    frontend = ExactFrontend(6)
    slam = stepped(Slam(frontend, STRIDE, one_field(defer_work=True)), 6)
    assert slam.deferred_units == 1 + 2 + 2  # views 2, 3, 4 wait for their other neighbour passes
    assert frontend.calls[-1][:2] == (5, 2)  # the newest keyframe's first pass ran, oldest partner first
    assert slam.keyframe_count == 2  # views 0 and 1 have nothing waiting
    slam.finish()
    assert slam.deferred_units == 0 and slam.keyframe_count == 5
    recorded = stepped(Slam(ExactFrontend(6), STRIDE), 6)
    assert recorded.deferred_units == 0 and recorded.keyframe_count == 5


def test_first_pass_with_newest_reverses_only_the_partner_order() -> None:
    newest, official = ExactFrontend(6), ExactFrontend(6)
    stepped(Slam(newest, STRIDE, one_field(first_pass_with_newest=True)), 6).finish()
    stepped(Slam(official, STRIDE), 6).finish()
    assert [c[:2] for c in newest.calls if c[0] == 5] == [(5, 4), (5, 3), (5, 2)]
    assert [c[:2] for c in official.calls if c[0] == 5] == [(5, 2), (5, 3), (5, 4)]


def test_cap_at_max_view_num_off_keeps_taking_keyframes() -> None:
    config = {**STRIDE, "max_view_num": 4}
    capped = stepped(Slam(ExactFrontend(10), config), 10)
    uncapped = stepped(Slam(ExactFrontend(10), config, one_field(cap_at_max_view_num=False)), 10)
    assert capped.stats().keyframes == 5 and capped.step(*next(frames(1))).stopped
    assert uncapped.stats().keyframes == 9 and not uncapped.step(*next(frames(1))).stopped


def test_still_camera_keyframe_s_gives_a_still_camera_its_second_keyframe() -> None:
    rng = np.random.default_rng(3)
    texture = rng.uniform(0, 255, (120, 160, 3)).astype(np.uint8)
    still = [(texture, 5.0 + k / 30) for k in range(30)]  # one second of the same view
    config = {**STRIDE, "keyframe_detection": "flow"}
    waiting = stepped(Slam(ExactFrontend(256), config, one_field(still_camera_keyframe_s=0.5)), 0, still)
    official = stepped(Slam(ExactFrontend(256), config), 0, still)
    assert official.keyframe_count == 1 and waiting.keyframe_count == 2
    assert waiting.keyframe(1).timestamp - waiting.keyframe(0).timestamp == pytest.approx(0.5, abs=1 / 30)


def test_check_neighbour_cycles_off_lets_a_wrong_neighbour_pass_in() -> None:
    config = {**STRIDE, "pgo": True, "pgo_every": 10}
    checked = stepped(Slam(WrongPasses(40, {(21, 19)}), config), 40)
    unchecked = stepped(Slam(WrongPasses(40, {(21, 19)}), config, one_field(check_neighbour_cycles=False)), 40)
    checked.finish()
    unchecked.finish()
    assert checked.robust_summary()["inconsistent_neighbour_passes"] == 1
    assert unchecked.robust_summary()["inconsistent_neighbour_passes"] == 0
    assert (20, 18, 0.0) not in unchecked.pass_outcomes()


def test_outlier_rounds_reach_the_pgo() -> None:
    config = {**STRIDE, "pgo": True}
    assert Slam(ExactFrontend(2), config, one_field(outlier_rounds=2)).pgo.outliers.max_rounds == 2
    assert Slam(ExactFrontend(2), config).pgo.outliers.max_rounds != 2
    assert Slam(ExactFrontend(2), {**config, "robust": False}, one_field(outlier_rounds=2)).pgo.outliers is None
