"""What a recorded run is asked to do, frozen once (by `runtime.cli.run` from its arguments, or in Python)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.sources.recording import Recording
from runtime.stream.frames import Mounting
from vista_edge.config import SlamConfig


@dataclass(frozen=True)
class RecordedRunConfig:
    """The recording, the output folder, the pipeline's config and the network to run.

    `providers` is a `runtime.onnx.providers.ProviderChoice` (None: the default order); `remote` a
    `triton://HOST:PORT` network (`model` its fallback); `ros2_bag` a ROS 2 bag to write, its poses
    mapped to the body by `mounting`.
    """

    recording: Recording
    output: Path
    slam_config: SlamConfig
    model: str | None = None
    providers: Any = None
    remote: str | None = None
    quiet: bool = False
    ros2_bag: Path | None = None
    mounting: Mounting | None = None
