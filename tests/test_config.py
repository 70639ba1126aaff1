"""Config: official preset values, overrides, and one-line ConfigErrors for bad input."""

from __future__ import annotations

import dataclasses

import pytest

from vista_edge.config import PRESETS, SlamConfig, coerce_config, load_config
from vista_edge.errors import ConfigError

# OFFICIAL_FACTS §9, column by column.
OFFICIAL = {
    "default": {
        "max_view_num": 400,
        "neighbor_edge_num": 3,
        "loop_edge_num": 3,
        "keyframe_detection": "flow_stride",
        "stride": 25,
        "pgo_every": 500,
    },
    "7scenes": {
        "max_view_num": 400,
        "neighbor_edge_num": 2,
        "loop_edge_num": 3,
        "keyframe_detection": "stride",
        "stride": 5,
        "pgo_every": 500,
    },
    "tumrgbd": {
        "max_view_num": 400,
        "neighbor_edge_num": 3,
        "loop_edge_num": 2,
        "keyframe_detection": "stride",
        "stride": 3,
        "pgo_every": 500,
    },
    "live": {
        "max_view_num": 800,
        "neighbor_edge_num": 3,
        "loop_edge_num": 3,
        "keyframe_detection": "flow",
        "stride": 25,
        "pgo_every": 100,
    },
}
COMMON = {
    "loop_dist_min": 40,
    "loop_nms": 40,
    "loop_cand_thresh_neighbor": 5,
    "point_conf_thres": 4.2,
    "rel_pose_thres": 0.75,
    "flow_thres": 5.0,
}


@pytest.mark.parametrize("preset", PRESETS)
def test_presets_carry_the_official_values(preset: str) -> None:
    config = load_config(preset)
    for key, value in {**OFFICIAL[preset], **COMMON}.items():
        assert getattr(config, key) == value, key
    assert config.pgo and config.loop_closure and config.vocab_path == "pretrains/ORBvoc.txt"  # the official value


def test_dataclass_defaults_equal_the_default_preset() -> None:
    assert load_config("default") == SlamConfig()


def test_official_yaml_with_desktop_keys_loads(tmp_path) -> None:
    path = tmp_path / "official.yaml"
    path.write_text('device: "cuda"\nrerun_vis: False\nSTA_pretrain_path: x.pth\nrandom_seed: 43\nstride: 7\n')
    config = load_config(path)
    assert config.stride == 7  # kept, never dropped: the run honours or refuses each (tests/test_cli_config.py)
    assert (config.device, config.STA_pretrain_path, config.random_seed) == ("cuda", "x.pth", 43)


def test_overrides_and_dict_coercion() -> None:
    config = load_config("tumrgbd", {"pgo": False, "loop_closure": False})
    assert (config.stride, config.pgo, config.loop_closure) == (3, False, False)
    assert coerce_config({"stride": 2}).stride == 2
    assert coerce_config(config) is config
    assert coerce_config(None) == SlamConfig()


def test_int_is_accepted_for_float_keys() -> None:
    config = SlamConfig(flow_thres=3)
    assert isinstance(config.flow_thres, float) and config.flow_thres == 3.0


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"strid": 3}, "did you mean 'stride'"),
        ({"stride": 0}, "'stride'"),
        ({"stride": 2.5}, "expected int"),
        ({"pgo": "yes"}, "expected bool"),
        ({"keyframe_detection": "orb"}, "flow, stride, flow_stride"),
        ({"rel_pose_thres": 1.5}, "[0, 1]"),
        ({"loop_nms": -1}, "'loop_nms'"),
        ({"neighbor_edge_num": True}, "expected int"),
    ],
)
def test_bad_values_raise_one_line_config_errors(overrides: dict, fragment: str) -> None:
    with pytest.raises(ConfigError) as err:
        SlamConfig().with_overrides(overrides)
    assert fragment in str(err.value) and "\n" not in str(err.value)


def test_bad_files(tmp_path) -> None:
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="is a folder"):
        load_config(tmp_path)
    broken = tmp_path / "broken.yaml"
    broken.write_text("stride: [1,\n")
    with pytest.raises(ConfigError, match="invalid YAML"):
        load_config(broken)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_config(listing)
    with pytest.raises(ConfigError, match="SlamConfig or a dict"):
        coerce_config(3)  # type: ignore[arg-type]


def test_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        SlamConfig().stride = 2  # type: ignore[misc]
