"""The keyframe process's job: build the SLAM pipeline there, finish and write it at the end.

A `SlamJob` is a small picklable description (model folder, config, frontend factory, output
folder), because the keyframe process is spawned: it builds its ONNX sessions itself and never
inherits any of the parent's. `--frontend-factory package.module:callable` (or a Python
callable) replaces the ONNX frontend with any object following `vista_edge.frontend.Frontend`.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.keyframes.backend import SlamBackend
from vista_edge.errors import ConfigError

STREAM_PGO_EVERY = 10  # keyframes between the windowed PGOs that keep the anchors' poses optimised


def keyframe_threads() -> int:
    """Inference threads for keyframe work: all cores but one, which stays with the frame loop."""
    import os

    return max(1, (os.cpu_count() or 2) - 1)


def live_config(source: str | None) -> Any:
    """The `live` preset with a preset or YAML file's keys on top (a user YAML starts from `live`)."""
    from vista_edge.config import PRESETS, load_config

    if source is None or str(source) in PRESETS:
        return load_config(source or "live")
    return load_config(source, base="live")  # its errors name the file and line, as a recorded run's


def resolve_factory(spec: str | Callable[[], Any]) -> Callable[[], Any]:
    """`package.module:callable` -> the callable (or a callable as is); ConfigError naming the fix."""
    if callable(spec):
        return spec
    module_name, sep, attribute = spec.partition(":")
    if not sep or not module_name or not attribute:
        raise ConfigError(f"bad --frontend-factory {spec!r}: use package.module:callable")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError(
            f"--frontend-factory {spec!r}: cannot import {module_name!r} ({err}): check PYTHONPATH"
        ) from None
    factory = getattr(module, attribute, None)
    if not callable(factory):
        raise ConfigError(f"--frontend-factory {spec!r}: {module_name} has no callable {attribute!r}")
    return factory


@dataclass(frozen=True)
class FinishRequest:
    """What the frame loop tells the keyframe side at the end: the pipeline's `summary.json` needs it."""

    wall_seconds: float
    interrupted: bool
    stopped_by: str


@dataclass(frozen=True)
class KeyframeResult:
    """What the keyframe side reports when it finished (`keyframe_process` in `live_summary.json`)."""

    keyframes: int
    passes_shed: int
    passes_against_odometry: int
    passes_placed_by_odometry: int
    pgo_runs: int
    final_pgo_abandoned: bool
    write_error: str | None
    loop_retrieval: dict  # which retrieval ran (dbow and its vocabulary, or tokens)


@dataclass(frozen=True)
class SlamJob:
    """Everything the keyframe process needs; picklable (it crosses a spawn)."""

    output: Path
    model: str | None = None
    config: str | None = None
    frontend_factory: str | Callable[[], Any] | None = None
    providers: Any = None  # a runtime.onnx.providers.ProviderChoice (--providers); None: the default order
    remote: str | None = None  # triton://HOST:PORT: the network on a server, `model` its fallback

    def build(self) -> SlamBackend:
        from vista_edge.pass_check import PassCheck
        from vista_edge.slam import SchedulingPolicy, Slam

        if self.frontend_factory is not None:
            frontend = resolve_factory(self.frontend_factory)()
        else:
            from runtime.keyframes.frontend import open_frontend

            frontend = open_frontend(
                self.model, threads=keyframe_threads(), providers=self.providers, remote=self.remote
            )
        from vista_edge.spill import Spill
        from vista_edge.staging import STAGING_MARK

        # in the output folder (its file system), locked: a kill -9 leftover goes next run, a live one stays
        spill = Spill(Path(self.output).absolute(), STAGING_MARK + "keyframes-")
        slam = Slam(
            frontend,
            live_config(self.config),
            SchedulingPolicy.live(background_pgo=True, stream_pgo_every=STREAM_PGO_EVERY),
            spill=spill,
            pass_check=PassCheck(),
        )
        return SlamBackend(slam)

    def finish(self, backend: SlamBackend, request: FinishRequest, control: Any) -> KeyframeResult:
        """Full PGO (skipped or abandoned after a second stop request), then the pipeline's output folder.

        `control` is the keyframe process's `FinishControl`. A write that fails (disk full) is
        returned, not raised: the parent still writes its live files and reports it in one line.
        """
        from runtime.keyframes.run_summary import run_summary
        from vista_edge.errors import OutputError
        from vista_edge.outputs import collect_results, write_output_folder
        from vista_edge.stop import Abandoned

        slam = backend.slam
        control.phase("final-pgo")
        abandoned = False
        try:
            with control.abandonable():
                backend.finish()
        except Abandoned:
            abandoned = True  # the poses from before it; its worker thread is left to the process exit
        control.phase("write")
        stats = slam.stats()
        summary = run_summary(slam, request.wall_seconds, request.interrupted, False, self.model)
        summary["stopped_by"] = request.stopped_by
        summary["final_pgo_abandoned"] = abandoned
        write_error = None
        try:
            write_output_folder(collect_results(slam, [], summary), self.output)
        except OutputError as err:
            write_error = str(err)
        finally:
            if slam.spill is not None:
                slam.spill.close()  # the retired keyframes' files: no longer needed once written
        return KeyframeResult(
            keyframes=stats.keyframes,
            passes_shed=stats.passes_shed,
            passes_against_odometry=slam.pass_check.contradicted if slam.pass_check else 0,
            passes_placed_by_odometry=slam.pass_check.replaced if slam.pass_check else 0,
            pgo_runs=stats.pgo_runs,
            final_pgo_abandoned=abandoned,
            write_error=write_error,
            loop_retrieval=slam.loop_retrieval,
        )
