"""Metric scale: robust stereo and rangefinder ratios, settling and re-estimation resets."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from runtime.stream.scale import MetricScale, ScaleParams, depth_to_view, range_ratio, stereo_ratio
from vista_edge.preprocess import crop_resize

rng = np.random.default_rng(0)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.05, 20.0), st.floats(0.0, 0.3))
def test_stereo_ratio_recovers_the_scale_despite_outliers(scale, outlier_fraction):
    slam_depth = rng.uniform(0.5, 3.0, (224, 224)).astype(np.float32)
    metric = slam_depth * scale
    bad = rng.random((224, 224)) < outlier_fraction
    metric = np.where(bad, rng.uniform(0.3, 15.0, (224, 224)), metric)
    metric[:20] = 0.0  # stereo holes
    conf = rng.uniform(1, 10, (224, 224)).astype(np.float32)
    params = ScaleParams(min_depth_m=0.0, max_depth_m=1e9)
    assert stereo_ratio(metric, slam_depth, conf, params) == pytest.approx(scale, rel=0.08)


def test_stereo_ratio_needs_enough_valid_pixels():
    depth = np.zeros((224, 224), np.float32)
    assert stereo_ratio(depth, np.ones_like(depth), np.ones_like(depth), ScaleParams()) is None


def test_range_ratio_uses_the_image_centre():
    slam = np.full((224, 224), 2.0, np.float32)
    assert range_ratio(3.0, slam) == pytest.approx(1.5)
    assert range_ratio(0.0, slam) is None


def test_scale_settles_then_resets_only_on_a_real_change():
    metric = MetricScale(params=ScaleParams(window=3))
    assert metric.value is None
    metric.add_ratio(2.0)
    assert metric.value == pytest.approx(2.0) and not metric.take_reset()
    metric.add_ratio(2.04)  # 1 %: same scale
    assert not metric.take_reset()
    metric.add_ratio(2.6)
    metric.add_ratio(2.6)  # the median moves by 30 %: re-estimated, the stream must reset
    assert metric.value == pytest.approx(2.6) and metric.take_reset() and not metric.take_reset()


def test_fixed_scale_ignores_measurements():
    metric = MetricScale(fixed=0.5)
    metric.add_ratio(3.0)
    assert metric.value == 0.5 and not metric.take_reset()


def test_depth_view_matches_the_image_crop():
    """A depth map holding each pixel's column lands where crop_resize puts that column."""
    height, width = 240, 320
    columns = np.tile(np.arange(width, dtype=np.float32), (height, 1))
    view = depth_to_view(columns)
    assert view.shape == (224, 224)
    ramp = np.tile(np.linspace(0, 255, width).astype(np.uint8), (height, 1))
    image_view = crop_resize(np.dstack([ramp] * 3))[..., 0].astype(np.float64)
    expected = image_view / 255.0 * (width - 1)
    assert np.median(np.abs(view - expected)) < 1.5
