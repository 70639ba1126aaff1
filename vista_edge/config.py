"""SLAM configuration: the official ViSTA-SLAM YAML keys plus vista-edge's own (OFFICIAL_FACTS §9).

A config is a frozen `SlamConfig`. It is built from a preset name (`default`, `7scenes`,
`tumrgbd`, `live`, shipped in `vista_edge/configs/`) or a YAML file, then per-key
overrides. Unknown keys and bad values raise `ConfigError` with one line naming the key
and the fix, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from vista_edge.errors import ConfigError

PRESETS = ("default", "7scenes", "tumrgbd", "live")
KEYFRAME_MODES = ("flow", "stride", "flow_stride")


@dataclass(frozen=True)
class SlamConfig:
    """Every knob of the pipeline; defaults are the official `configs/default.yaml`.

    Counts are in keyframes ("views"), thresholds in the network's units: `point_conf_thres`
    on the point confidence (>= 1), `rel_pose_thres` on the pose confidence (0..1),
    `flow_thres` in pixels of the 224 image.
    """

    verbose: bool = False
    max_view_num: int = 400
    neighbor_edge_num: int = 3
    loop_edge_num: int = 3
    loop_dist_min: int = 40
    loop_nms: int = 40
    loop_cand_thresh_neighbor: int = 5
    point_conf_thres: float = 4.2
    rel_pose_thres: float = 0.75
    keyframe_detection: str = "flow_stride"
    stride: int = 25
    flow_thres: float = 5.0
    pgo_every: int = 500
    vocab_path: str | None = "pretrains/ORBvoc.txt"  # missing: token retrieval (vista_edge.loops.selection)
    # vista-edge keys
    pgo: bool = True
    loop_closure: bool = True
    # wrong passes do not bend the map: consistency checks before a pass enters the graph and
    # data-driven outlier weights in every PGO (vista_edge.posegraph.outliers); false = the official graph
    robust: bool = True
    # official keys of the desktop run, kept so that none is silently dropped: output_dir is the
    # output folder when -o is not given; the CLI refuses the others in one line each (runtime/cli/run_config.py)
    output_dir: str | None = None
    device: str | None = None
    STA_pretrain_path: str | None = None
    random_seed: int | None = None
    # the official Rerun view (runtime/viz): rerun_vis streams to rerun_url, or serves the web viewer
    # from the robot when it is unset; rerun_save records <output>/rerun_recording.rrd; the newest
    # rerun_vis_view_max keyframes keep their full point cloud. `--viz` overrides the first three.
    rerun_vis: bool = False
    rerun_url: str | None = None
    rerun_save: bool = False
    rerun_vis_view_max: int = 10

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _check_value(field.name, getattr(self, field.name), field.type)
            if field.type == "float":
                object.__setattr__(self, field.name, float(getattr(self, field.name)))
        if self.keyframe_detection not in KEYFRAME_MODES:
            modes = ", ".join(KEYFRAME_MODES)
            raise ConfigError(f"config key 'keyframe_detection' is {self.keyframe_detection!r}: use one of {modes}")
        if not 0.0 <= self.rel_pose_thres <= 1.0:
            raise ConfigError(f"config key 'rel_pose_thres' is {self.rel_pose_thres}: use a pose confidence in [0, 1]")
        if self.point_conf_thres < 0.0 or self.flow_thres < 0.0:
            raise ConfigError("config keys 'point_conf_thres' and 'flow_thres' must be >= 0")
        for name in ("max_view_num", "neighbor_edge_num", "stride", "pgo_every", "rerun_vis_view_max"):
            if getattr(self, name) < 1:
                raise ConfigError(f"config key {name!r} is {getattr(self, name)}: use an integer >= 1")
        for name in ("loop_edge_num", "loop_dist_min", "loop_nms", "loop_cand_thresh_neighbor"):
            if getattr(self, name) < 0:
                raise ConfigError(f"config key {name!r} is {getattr(self, name)}: use an integer >= 0")

    def replace(self, **changes: Any) -> SlamConfig:
        """A copy with `changes` applied (validated like a file)."""
        return self.with_overrides(changes)

    def with_overrides(self, overrides: Mapping[str, Any], *, origin: str = "override") -> SlamConfig:
        """A copy with official-key `overrides` applied; unknown keys raise ConfigError (prefixed by `origin`)."""
        values = dataclasses.asdict(self)
        values.update(_known_keys(overrides, origin=origin))
        return SlamConfig(**values)


def load_config(
    source: str | Path | None = None, overrides: Mapping[str, Any] | None = None, *, base: str | None = None
) -> SlamConfig:
    """Preset name or YAML path (None = `default`), then `overrides` on top.

    A YAML file's keys go on top of the preset `base` (None: the defaults); its errors name the
    file and line either way.
    """
    if source is None:
        source = "default"
    if str(source) in PRESETS:
        text = resources.files("vista_edge").joinpath("configs", f"{source}.yaml").read_text(encoding="utf-8")
        origin = f"preset {source}"
        start = SlamConfig()
    else:
        path = Path(source)
        presets = ", ".join(PRESETS)
        if path.is_dir():
            raise ConfigError(f"--config {str(source)!r} is a folder: give a YAML file or a preset ({presets})")
        if not path.is_file():
            raise ConfigError(f"--config {str(source)!r} does not exist: check the path, or give a preset ({presets})")
        text = read_utf8(path)
        origin = str(path)
        start = SlamConfig() if base is None else load_config(base)
    values = parse_yaml(text, origin)
    try:
        config = start.with_overrides(values, origin="")
    except ConfigError as err:
        raise ConfigError(f"{origin}{_line_of(text, values, str(err))}: {err}") from None
    return config.with_overrides(overrides or {})


def read_utf8(path: Path) -> str:
    """A text file's contents; bytes that are not UTF-8 are a one-line error naming the line."""
    data = path.read_bytes()
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        line = data[: err.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}: not UTF-8 text (byte 0x{data[err.start]:02x}): save it as UTF-8") from None


def _line_of(text: str, values: Mapping[str, Any], message: str) -> str:
    """`:LINE` of the first key of `values` that `message` names, or '' when none is found."""
    import yaml

    named = [key for key in values if f"{key!r}" in message]
    if not named:
        return ""
    root = yaml.compose(text)
    for key_node, _ in getattr(root, "value", []):
        if key_node.value == named[0]:
            return f":{key_node.start_mark.line + 1}"
    return ""


def coerce_config(config: SlamConfig | Mapping[str, Any] | None) -> SlamConfig:
    """Accept what the `Slam` API takes: a SlamConfig, a dict of overrides on the defaults, or None."""
    if config is None:
        return SlamConfig()
    if isinstance(config, SlamConfig):
        return config
    if isinstance(config, Mapping):
        return SlamConfig().with_overrides(config)
    raise ConfigError(f"config must be a SlamConfig or a dict of config keys, got {type(config).__name__}")


def parse_yaml(text: str, origin: str) -> dict[str, Any]:
    """YAML text -> a flat mapping; anything but a mapping of keys is a ConfigError."""
    import yaml

    try:
        data = yaml.load(text, Loader=_unique_key_loader())  # a SafeLoader subclass
    except _DuplicateKeyError as duplicate:
        raise ConfigError(f"{origin}:{duplicate.line}: key {duplicate.key!r} is given twice: keep one") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{origin}: invalid YAML{where}: fix the syntax") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{origin}: a config must be a mapping of 'key: value' lines")
    return data


class _DuplicateKeyError(Exception):
    def __init__(self, key: Any, line: int) -> None:
        super().__init__(key)
        self.key, self.line = key, line


def _unique_key_loader() -> type:
    """A `yaml.SafeLoader` that refuses a key given twice in one mapping (PyYAML keeps the last silently)."""
    import yaml

    class Loader(yaml.SafeLoader):
        def construct_mapping(self, node: Any, deep: bool = False) -> dict:
            seen: set[Any] = set()
            for key_node, _ in node.value:
                key = self.construct_object(key_node, deep=True)
                if key in seen:
                    raise _DuplicateKeyError(key, key_node.start_mark.line + 1)
                seen.add(key)
            return super().construct_mapping(node, deep=deep)

    return Loader


def _known_keys(values: Mapping[str, Any], origin: str) -> dict[str, Any]:
    names = [field.name for field in dataclasses.fields(SlamConfig)]
    known: dict[str, Any] = {}
    for key, value in values.items():
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"did you mean {close[0]!r}?" if close else f"valid keys: {', '.join(names)}"
            prefix = f"{origin}: " if origin else ""
            raise ConfigError(f"{prefix}unknown config key {key!r}: {hint}")
        known[key] = value
    return known


def _check_value(name: str, value: Any, annotation: str) -> None:
    """Type check one field: YAML gives bools, ints, floats and strings; reject the wrong kind."""
    if annotation == "bool":
        ok = isinstance(value, bool)
    elif annotation == "int":
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif annotation == "float":
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    elif annotation == "str":
        ok = isinstance(value, str)
    elif annotation == "int | None":
        ok = value is None or (isinstance(value, int) and not isinstance(value, bool))
    else:  # str | None
        ok = value is None or isinstance(value, str)
    if not ok:
        expected = "a finite number" if annotation == "float" else annotation.replace(" | None", " or null")
        raise ConfigError(f"config key {name!r} is {value!r}: expected {expected}")
