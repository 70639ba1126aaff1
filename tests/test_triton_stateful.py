"""The server's per-robot caches and requests (`runtime.triton.stateful`), on fake graphs: no server, no ONNX."""

from __future__ import annotations

import numpy as np
import pytest

from runtime.triton import protocol as p
from runtime.triton.stateful import RequestError, StatefulFrontend


class FakeGraphs:
    """Tokens carry the image's first pixel, so a pair's answer tells which images it was made of."""

    def __init__(self) -> None:
        self.points_calls = 0

    def encode(self, image_u8: np.ndarray) -> np.ndarray:
        return np.full((1, 196, 8), float(image_u8[0, 0, 0]), np.float32)

    def decode(self, tokens_i: np.ndarray, tokens_j: np.ndarray) -> list[np.ndarray]:
        a, b = float(tokens_i[0, 0, 0]), float(tokens_j[0, 0, 0])
        hidden = np.zeros((1, 3, 196, 8), np.float32)
        conf = np.float32(a / 255.0)
        return [np.full((1, 9), a), np.full((1, 3), b), np.array([conf]), hidden] * 2

    def points(self, tokens: np.ndarray, hidden: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.points_calls += 1
        value = float(tokens[0, 0, 0])
        return np.full((224, 224, 3), value, np.float32), np.full((224, 224), 1.0 + value, np.float32)


def encode(frontend: StatefulFrontend, robot: str, view: int, value: int, wire: str = "fp32") -> dict:
    image = np.full((1, 224, 224, 3), value, np.uint8)
    inputs = {p.OP: np.array([[p.OP_ENCODE]], np.int32), p.VIEWS: np.array([[view, -1]]), p.IMAGE: image}
    return frontend.handle(robot, inputs, wire)


def pair(frontend: StatefulFrontend, robot: str, i: int, j: int, min_conf: float = np.nan, wire: str = "fp32") -> dict:
    inputs = {p.OP: np.array([[p.OP_PAIR]], np.int32), p.VIEWS: np.array([[i, j]]), p.MIN_CONF: np.array([[min_conf]])}
    return frontend.handle(robot, inputs, wire)


def test_robots_with_the_same_view_ids_never_see_each_others_tokens():
    frontend = StatefulFrontend(FakeGraphs())
    for robot, base in (("1", 10), ("2", 100), ("3", 200)):
        encode(frontend, robot, 0, base)
        encode(frontend, robot, 1, base + 1)
    for robot, base in (("1", 10), ("2", 100), ("3", 200)):
        out = pair(frontend, robot, 1, 0)
        assert out[p.POSE_RAW][0, 0, 0] == base + 1 and out[p.POSE_RAW][0, 0, 9] == base
        assert out[p.PTS3D][0, 0, 0, 0, 0] == base + 1 and out[p.PTS3D][0, 1, 0, 0, 0] == base
        assert (out[p.MISSING] == -1).all()


def test_the_least_recently_used_views_leave_first_and_come_back_by_put():
    frontend = StatefulFrontend(FakeGraphs(), views_per_robot=3)
    for view in range(4):
        encode(frontend, "r", view, view)
    assert frontend.held("r") == [1, 2, 3]
    pair(frontend, "r", 3, 1)  # 1 and 3 used: 2 is now the oldest
    encode(frontend, "r", 4, 4)
    assert frontend.held("r") == [3, 1, 4]
    out = pair(frontend, "r", 4, 0)
    assert out[p.MISSING].tolist() == [[-1, 0]] and p.POSE_RAW not in out
    tokens = np.full((1, 1, 196, 8), 0.0, np.float32)
    put = {p.OP: np.array([[p.OP_PUT]], np.int32), p.VIEWS: np.array([[0, -1]]), p.TOKENS_IN: tokens}
    assert frontend.handle("r", put)[p.MISSING].tolist() == [[-1, -1]]
    assert pair(frontend, "r", 4, 0)[p.POSE_RAW][0, 0, 0] == 4


def test_a_robot_that_ends_leaves_no_cache():
    frontend = StatefulFrontend(FakeGraphs())
    encode(frontend, "r", 0, 1)
    end = {p.OP: np.array([[p.OP_END]], np.int32), p.VIEWS: np.array([[-1, -1]])}
    assert frontend.handle("r", end)[p.MISSING].tolist() == [[-1, -1]] and frontend.held("r") == []


def test_a_silent_robot_is_dropped_after_its_idle_time():
    now = [0.0]
    frontend = StatefulFrontend(FakeGraphs(), idle_s=10.0, clock=lambda: now[0])
    encode(frontend, "old", 0, 1)
    now[0] = 11.0
    encode(frontend, "new", 0, 2)
    assert frontend.held("old") == [] and frontend.held("new") == [0]


def test_the_point_head_is_skipped_below_the_threshold_and_nothing_large_goes_back():
    graphs = FakeGraphs()
    frontend = StatefulFrontend(graphs)
    encode(frontend, "r", 0, 51)  # conf_ij = 51 / 255 = 0.2
    encode(frontend, "r", 1, 51)
    out = pair(frontend, "r", 1, 0, min_conf=0.5)
    assert set(out) == {p.POSE_RAW, p.POSE_CONF, p.MISSING} and graphs.points_calls == 0
    assert set(pair(frontend, "r", 1, 0, min_conf=0.1)) >= {p.PTS3D, p.PTS_CONF} and graphs.points_calls == 2


def test_fp16_wire_names_and_halves_the_large_outputs():
    frontend = StatefulFrontend(FakeGraphs())
    tokens = encode(frontend, "r", 0, 7, wire="fp16")[p.TOKENS + p.FP16_SUFFIX]
    assert tokens.dtype == np.float16 and tokens.shape == (1, 1, 196, 8)
    encode(frontend, "r", 1, 8)
    out = pair(frontend, "r", 1, 0, wire="fp16")
    assert out[p.PTS3D + p.FP16_SUFFIX].dtype == np.float16 and out[p.POSE_RAW].dtype == np.float32
    assert out[p.PTS3D + p.FP16_SUFFIX].nbytes * 2 == pair(frontend, "r", 1, 0)[p.PTS3D].nbytes


@pytest.mark.parametrize(
    ("inputs", "wire", "message"),
    [
        ({p.OP: np.array([[9]]), p.VIEWS: np.array([[0, -1]])}, "fp32", "unknown operation 9"),
        ({p.VIEWS: np.array([[0, -1]])}, "fp32", "no OP input"),
        ({p.OP: np.array([[p.OP_ENCODE]]), p.VIEWS: np.array([[0, -1]])}, "fp32", "no IMAGE input"),
        ({p.OP: np.array([[p.OP_ENCODE]]), p.VIEWS: np.array([[0, -1]])}, "int8", "unknown wire precision"),
    ],
)
def test_a_malformed_request_is_a_request_error_naming_it(inputs, wire, message):
    with pytest.raises(RequestError, match=message):
        StatefulFrontend(FakeGraphs()).handle("r", inputs, wire)
