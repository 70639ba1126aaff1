"""`--viz` and the official `rerun_*` config keys -> where the live view goes; nothing heavy is imported.

Forms (repeatable, combined): `save:FILE.rrd` records a file; `web` (or `serve`, optionally
`web:HTTP_PORT[:GRPC_PORT]`) hosts Rerun's gRPC server and web viewer on the robot for a
browser; `connect[:HOST:PORT]` (or `connect:rerun+http://HOST:PORT/proxy`) streams to a
running viewer; `off` turns off what the config asked for. Without `--viz` the official keys
decide: `rerun_save: true` records `<output>/rerun_recording.rrd`, `rerun_vis: true` streams
to `rerun_url` when it is set and serves the web viewer from the robot otherwise.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from vista_edge.errors import ConfigError

DEFAULT_WEB_PORT = 9090
DEFAULT_GRPC_PORT = 9876
DEFAULT_CONNECT = "rerun+http://127.0.0.1:9876/proxy"
OFFICIAL_RECORDING = "rerun_recording.rrd"  # the official rerun_save file name, in the output folder
FORMS = "save:FILE.rrd, web[:HTTP_PORT[:GRPC_PORT]] (or serve), connect[:HOST:PORT] or off"


@dataclass(frozen=True)
class VizTarget:
    """One place the view goes. `kind` save: `path`; web: `web_port` and `grpc_port`; connect: `url`."""

    kind: Literal["save", "web", "connect"]
    path: Path | None = None
    web_port: int = DEFAULT_WEB_PORT
    grpc_port: int = DEFAULT_GRPC_PORT
    url: str = DEFAULT_CONNECT


@dataclass(frozen=True)
class VizOptions:
    """Every target of this run, and how many of the newest keyframes keep their full point cloud."""

    targets: tuple[VizTarget, ...]
    view_max: int = 10


def parse_target(text: str) -> VizTarget | None:
    """One `--viz` value -> its target (None for `off`); ConfigError naming the fix."""
    kind, _, rest = text.partition(":")
    if kind == "off" and not rest:
        return None
    if kind == "save":
        return VizTarget("save", path=_rrd_path(rest, text))
    if kind in ("web", "serve"):
        ports = rest.split(":") if rest else []
        if len(ports) > 2:
            raise ConfigError(f"bad --viz {text!r}: use web, web:HTTP_PORT or web:HTTP_PORT:GRPC_PORT")
        web = _port(ports[0], text) if ports else DEFAULT_WEB_PORT
        grpc = _port(ports[1], text) if len(ports) > 1 else DEFAULT_GRPC_PORT
        if web == grpc:
            raise ConfigError(f"bad --viz {text!r}: the web viewer and gRPC ports must differ")
        return VizTarget("web", web_port=web, grpc_port=grpc)
    if kind == "connect":
        return VizTarget("connect", url=connect_url(rest, text) if rest else DEFAULT_CONNECT)
    raise ConfigError(f"bad --viz {text!r}: use one of {FORMS}")


def connect_url(address: str, text: str) -> str:
    """`HOST:PORT` or a `rerun+http(s)://HOST:PORT/proxy` URL -> the URL a gRPC sink takes."""
    if address.startswith(("rerun://", "rerun+http://", "rerun+https://")):
        if not address.rstrip("/").endswith("/proxy"):
            raise ConfigError(f"bad viewer URL {address!r} in {text!r}: a Rerun gRPC URL ends in /proxy")
        return address
    host, sep, port = address.rpartition(":")
    if not sep or not host:
        raise ConfigError(f"bad --viz {text!r}: use connect:HOST:PORT, e.g. connect:192.168.1.20:9876")
    return f"rerun+http://{host}:{_port(port, text)}/proxy"


def viz_options(values: Sequence[str], config: Any, output: Path, *, overwrite: bool = False) -> VizOptions:
    """The run's targets: the `--viz` values if any, else the config's `rerun_*` keys; checked, not opened."""
    if values:
        targets = [target for target in (parse_target(value) for value in values) if target is not None]
    else:
        targets = config_targets(config, Path(output))
    kinds = [target.kind for target in targets]
    if kinds.count("web") > 1:
        raise ConfigError("more than one --viz web: one web viewer per run (give it both ports: web:HTTP:GRPC)")
    for target in targets:
        if target.path is not None:
            _check_writable(target.path, overwrite=overwrite)
    return VizOptions(tuple(dict.fromkeys(targets)), view_max=config.rerun_vis_view_max)


def config_targets(config: Any, output: Path) -> list[VizTarget]:
    """The official keys: `rerun_save` records into the output folder, `rerun_vis` streams or serves."""
    targets: list[VizTarget] = []
    if config.rerun_save:
        targets.append(VizTarget("save", path=output / OFFICIAL_RECORDING))
    if config.rerun_vis:
        if config.rerun_url:
            targets.append(VizTarget("connect", url=connect_url(config.rerun_url, f"rerun_url: {config.rerun_url}")))
        else:
            targets.append(VizTarget("web"))
    return targets


def remove_earlier_recording(options: VizOptions, overwrite: bool) -> None:
    """`--overwrite` replaces an earlier recording of the same name (before the output folder is checked)."""
    if not overwrite:
        return
    for target in options.targets:
        if target.path is not None and target.path.is_file():
            try:
                target.path.unlink()
            except OSError as err:
                problem = f"--overwrite: cannot remove {target.path} ({err.strerror})"
                raise ConfigError(f"{problem}: remove it by hand") from None


def _rrd_path(rest: str, text: str) -> Path:
    if not rest:
        raise ConfigError(f"bad --viz {text!r}: name the recording, e.g. save:out/run.rrd")
    path = Path(rest)
    if path.suffix != ".rrd":
        raise ConfigError(f"bad --viz {text!r}: a Rerun recording ends in .rrd, e.g. save:{path.with_suffix('.rrd')}")
    return path


def _check_writable(path: Path, overwrite: bool) -> None:
    """The recording's folder must be creatable and writable; an earlier file needs --overwrite."""
    if path.is_dir():
        raise ConfigError(f"--viz save:{path} is a folder: name a .rrd file")
    if path.exists() and not overwrite:
        raise ConfigError(f"--viz save:{path} exists: pass --overwrite to replace it, or choose another name")
    parent = path.absolute().parent
    existing = parent
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise ConfigError(f"--viz save:{path}: cannot write in {existing}: choose a writable folder")


def _port(text: str, whole: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise ConfigError(f"bad port {text!r} in --viz {whole!r}: use a number from 1 to 65535")
    return int(text)
