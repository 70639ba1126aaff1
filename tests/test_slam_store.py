"""`KeyframeStore`: dense view ids, strictly increasing times, frozen records replaced, spilled arrays read back."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vista_edge.frontend import EncodedView
from vista_edge.slam import KeyframeRecord, KeyframeStore, KeyframeStoreError
from vista_edge.spill import Spill, Spilled

times = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)


def image(value: int) -> np.ndarray:
    return np.full((224, 224, 3), value % 256, np.uint8)


def grey(value: int) -> np.ndarray:
    return np.full((224, 224), value % 256, np.uint8)


def encoded(value: int) -> EncodedView:
    return EncodedView(tokens=np.full((1, 196, 4), value, np.float32))


def filled(stamps: list[float]) -> KeyframeStore:
    store = KeyframeStore()
    for k, stamp in enumerate(stamps):
        store.add(3 * k, stamp, image(k), grey(k), encoded(k))
    return store


@settings(max_examples=200, deadline=None)
@given(st.lists(times, min_size=1, max_size=30))
def test_times_strictly_increase_and_move_only_when_they_must(stamps: list[float]) -> None:
    store = filled(stamps)
    kept = store.timestamps()
    assert kept.dtype == np.float64 and kept.shape == (len(stamps),)
    assert np.all(np.diff(kept) > 0)
    assert kept[0] == stamps[0]
    for previous, wanted, got in zip(kept[:-1], stamps[1:], kept[1:], strict=True):
        # a later time is kept as given; an equal or earlier one moves to the next float after the previous
        assert got == (wanted if wanted > previous else np.nextafter(previous, np.inf))


@settings(max_examples=100, deadline=None)
@given(st.lists(times, min_size=1, max_size=20), st.data())
def test_view_ids_are_dense_and_records_hold_what_was_added(stamps: list[float], data) -> None:
    store = KeyframeStore()
    arrays = []
    for k, stamp in enumerate(stamps):
        parts = (image(k), grey(k), encoded(k))
        arrays.append(parts)
        assert store.add(3 * k, stamp, *parts) == k
    assert len(store) == len(stamps) == len(list(store))
    view = data.draw(st.integers(0, len(stamps) - 1))
    record = store[view]
    assert record.frame_index == 3 * view and record.first_pass_conf is None
    assert record.image_rgb is arrays[view][0] and record.grey is arrays[view][1]
    assert store.encoded(view) is arrays[view][2]
    count = data.draw(st.integers(0, len(stamps)))
    assert np.array_equal(store.timestamps(count), store.timestamps()[:count])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 2.0, allow_nan=False), min_size=2, max_size=10), st.data())
def test_a_first_pass_confidence_changes_only_its_own_record(confidences: list[float], data) -> None:
    store = filled([float(k) for k in range(len(confidences))])
    before = list(store)
    view = data.draw(st.integers(0, len(confidences) - 1))
    store.set_first_pass_conf(view, confidences[view])
    assert store[view].first_pass_conf == confidences[view]
    assert store[view] is not before[view]  # replaced, not mutated
    assert all(store[v] is before[v] for v in range(len(confidences)) if v != view)


def test_records_are_frozen() -> None:
    store = filled([0.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        store[0].timestamp = 5.0


def test_retired_arrays_are_handles_that_read_back_the_same_values(tmp_path) -> None:
    spill = Spill(tmp_path, ".test-keyframes-")
    store = filled([0.0, 1.0, 2.0])
    store.retire(1, spill.keep)
    record = store[1]
    assert all(isinstance(value, Spilled) for value in (record.image_rgb, record.grey, record.encoded))
    assert np.array_equal(record.image_rgb.load(), image(1)) and np.array_equal(record.grey.load(), grey(1))
    assert np.array_equal(store.encoded(1).tokens, encoded(1).tokens)
    store.retire(1, spill.keep)  # a handle is kept as it is: nothing written twice
    assert store[1].image_rgb.path == record.image_rgb.path
    assert not isinstance(store[0].image_rgb, Spilled) and not isinstance(store[2].encoded, Spilled)
    assert store[1].timestamp == 1.0 and store[1].frame_index == 3
    spill.close()


@pytest.mark.parametrize(
    ("frame_index", "timestamp", "rgb", "grey_view", "names"),
    [
        (-1, 0.0, image(0), grey(0), "frame indices count from 0"),
        (0, float("nan"), image(0), grey(0), "times must be finite"),
        (0, float("inf"), image(0), grey(0), "times must be finite"),
        (0, 0.0, grey(0), grey(0), "(H, W, 3) uint8 RGB"),
        (0, 0.0, image(0).astype(np.float32), grey(0), "(H, W, 3) uint8 RGB"),
        (0, 0.0, image(0), image(0), "(H, W) uint8"),
    ],
)
def test_a_malformed_record_names_the_problem(frame_index, timestamp, rgb, grey_view, names: str) -> None:
    with pytest.raises(KeyframeStoreError, match=names.replace("(", r"\(").replace(")", r"\)")):
        KeyframeRecord(frame_index, timestamp, rgb, grey_view, encoded(0))
