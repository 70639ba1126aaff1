"""What a live run is asked to do, as frozen values built once: by the CLI from its arguments
(`runtime.cli.live_config`) or by a Python caller. Nothing past `runtime.cli` reads argparse.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.sources.recording import Recording
from runtime.stream.frames import Mounting

OAK = "oak"


@dataclass(frozen=True)
class LiveOptions:
    camera: str | None
    width: int
    height: int
    fps: float
    realtime_speed: float
    mavlink: str | None
    mavlink_messages: str
    mavlink_sysid: int | None
    gps_origin: tuple[float, float, float] | None
    udp_json: str | None
    mount: str
    lever_arm: str
    scale: float | None
    rangefinder_scale: bool
    allow_unscaled: bool
    oak_depth: bool
    level_wait_s: float
    duration_s: float | None

    @property
    def is_oak(self) -> bool:
        return self.camera == OAK

    @property
    def has_scale_source(self) -> bool:
        return self.scale is not None or self.rangefinder_scale or (self.is_oak and self.oak_depth)


@dataclass(frozen=True)
class LiveRunConfig:
    """A live run: the checked options, where it writes, what it reads and which network it runs.

    `recording` replaces the camera with a recording paced like one (`--realtime`); `pipeline_config`
    is the preset or YAML of the keyframe side; `providers` a `runtime.onnx.providers.ProviderChoice`;
    `remote` a `triton://HOST:PORT` network (`model` its fallback); `frontend_factory` any
    `vista_edge.frontend.Frontend` factory (`package.module:callable` or a picklable callable),
    built in the keyframe process; `ros2_bag` a ROS 2 bag to record, its clouds cut at `point_conf_thres`.
    """

    options: LiveOptions
    output: Path
    mounting: Mounting
    recording: Recording | None = None
    model: str | None = None
    pipeline_config: str | None = None
    providers: Any = None
    remote: str | None = None
    frontend_factory: str | Callable[[], Any] | None = None
    ros2_bag: Path | None = None
    point_conf_thres: float = 0.0
