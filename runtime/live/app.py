"""`vista-edge --camera … --mavlink …`: the live loop from a camera (or a paced recording) to the links.

Order of work: check the options, fork the keyframe process (it loads the model), open the
source (a missing camera fails at once) and the links, wait for the model and the flight
controller's ATTITUDE, then run the frame loop until the input ends, `--duration` passes, or
SIGINT/SIGTERM arrives. Whatever stopped it, the keyframe process finishes its pipeline (full
PGO) and writes the pipeline's output folder, the loop adds `live_poses.tum`/`.csv` and
`live_summary.json`, and the measured capture-to-send latency is printed for VISO_DELAY_MS /
EKF2_EV_DELAY.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from runtime.live.frames import parse_mounting
from runtime.live.keyframes import SlamBackend
from runtime.live.loop import LiveLoop
from runtime.live.options import LiveOptions, live_options
from runtime.live.scale import MetricScale
from runtime.live.worker import KeyframeProcess
from runtime.outputs.sample import close_all
from vista_edge.entry import EXIT_INTERRUPTED
from vista_edge.errors import OutputError

PROGRAM = "vista-edge"
ATTITUDE_POLL_S = 0.05


def open_live_source(options: LiveOptions, args: argparse.Namespace) -> Any:
    """The camera, or the recording wrapped in realtime pacing."""
    if options.is_oak:
        from runtime.sources.depthai_source import DepthAISource, OakRequest

        return DepthAISource(OakRequest(options.width, options.height, options.fps, depth=options.oak_depth))
    if options.camera is not None:
        from runtime.sources.v4l2 import CameraRequest, V4L2Source

        return V4L2Source(CameraRequest(options.camera, options.width, options.height, options.fps))
    from runtime.cli_run import open_source
    from runtime.sources.realtime import RealtimeSource

    return RealtimeSource(open_source(args), speed=options.realtime_speed)


def open_sinks(options: LiveOptions) -> tuple[list[Any], Any]:
    """(all sinks, the MAVLink output or None)."""
    sinks: list[Any] = []
    mavlink = None
    if options.udp_json:
        from runtime.outputs.udp_json import UdpJsonOutput, parse_udp_target

        sinks.append(UdpJsonOutput(parse_udp_target(options.udp_json)))
    if options.mavlink:
        from runtime.outputs.link import require_endpoint
        from runtime.outputs.mavlink import GpsOrigin, MavlinkConfig, MavlinkOutput

        origin = GpsOrigin(*options.gps_origin) if options.gps_origin else None
        config = MavlinkConfig(
            require_endpoint(options.mavlink),
            messages=options.mavlink_messages,
            source_system=options.mavlink_sysid,
            gps_origin=origin,
        )
        mavlink = MavlinkOutput(config)
        sinks.append(mavlink)
    return sinks, mavlink


def wait_for_attitude(mavlink: Any, wait_s: float, stop: threading.Event) -> None:
    """Give the flight controller `wait_s` to send ATTITUDE, which levels the start frame."""
    deadline = time.monotonic() + wait_s
    while mavlink.state.attitude is None and time.monotonic() < deadline and not stop.is_set():
        time.sleep(ATTITUDE_POLL_S)


def keyframe_threads() -> int:
    """Inference threads for keyframe work: all cores but one, which stays with the frame loop."""
    return max(1, (os.cpu_count() or 2) - 1)


def open_live_frontend(model: str | None) -> Any:
    """The ONNX frontend with `keyframe_threads()` threads (the bundled tiny model, with a warning, by default)."""
    from runtime.cli_run import open_frontend

    return open_frontend(model, threads=keyframe_threads())


def backend_factory(args: argparse.Namespace, frontend: Any) -> Callable[[], SlamBackend]:
    """Builds the pipeline inside the keyframe process (ONNX sessions must not cross a fork)."""

    def make() -> SlamBackend:
        from vista_edge.config import load_config
        from vista_edge.slam import Slam

        network = frontend if frontend is not None else open_live_frontend(args.model)
        return SlamBackend(Slam(network, load_config(args.config or "live"), background_pgo=True))

    return make


def pipeline_finisher(args: argparse.Namespace) -> Callable[[SlamBackend, dict], dict]:
    """Runs in the keyframe process at the end: full PGO, then the pipeline's output folder."""

    def finish(backend: SlamBackend, info: dict) -> dict:
        from runtime.cli_run import run_summary
        from vista_edge.outputs import collect_results, write_output_folder

        backend.finish()
        slam = backend.slam
        summary = run_summary(slam, info["wall_seconds"], info["interrupted"], False, args)
        write_output_folder(collect_results(slam, [], {**summary, "live": info["live"]}), info["output"])
        return {"keyframes": slam.keyframe_count}

    return finish


class StopFlag:
    """SIGINT/SIGTERM set an event instead of raising in the middle of a frame."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal_name: str | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopFlag:
        if threading.current_thread() is threading.main_thread():
            for number in (signal.SIGINT, signal.SIGTERM):
                self._previous[number] = signal.signal(number, self._handle)
        return self

    def _handle(self, number: int, _frame: Any) -> None:
        self.signal_name = signal.Signals(number).name
        self.event.set()

    def __exit__(self, *exc: object) -> None:
        for number, handler in self._previous.items():
            signal.signal(number, handler)


def run_frames(loop: LiveLoop, source: Any, stop: threading.Event, duration_s: float | None) -> None:
    end = None if duration_s is None else time.monotonic() + duration_s
    for frame in source:
        loop.step(frame)
        if stop.is_set() or (end is not None and time.monotonic() >= end):
            return


def _percentile_ms(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1e3, q)) if values else float("nan")


def link_label(sink: Any) -> str:
    return "mavlink" if hasattr(sink, "state") else "udp_json"


def link_summary(sinks: list[Any]) -> dict:
    """Per link (after it closed): poses that left, and their capture-to-send latency."""
    links = {}
    for sink in sinks:
        latency = sink.latency.summary()
        links[link_label(sink)] = {
            "poses_sent": latency.count,
            "latency_ms_median": latency.median_ms,
            "latency_ms_p99": latency.p99_ms,
            "latency_ms_max": latency.max_ms,
        }
        if hasattr(sink, "link"):  # serial / UDP MAVLink: how often the port went away and came back
            links[link_label(sink)]["outages"] = sink.link.outages
    return links


def live_summary(loop: LiveLoop, source: Any, wall_s: float, stopped_by: str | None) -> dict:
    return {
        "frames": loop.stats.frames,
        "poses": loop.stats.poses,
        "lost": loop.stats.lost,
        "tracked_before_metric_scale": loop.stats.unscaled_frames,
        "pose_rate_hz": loop.stats.poses / wall_s if wall_s > 0 else 0.0,
        "frames_dropped_by_source": getattr(source, "dropped", 0),
        "frames_skipped_by_keyframe_worker": loop.worker.skipped,
        "keyframe_switches": loop.stats.keyframe_switches,
        "pose_graph_corrections": loop.stats.corrections,
        "reset_counter": loop.stream.reset_counter,
        "resets": loop.stream.resets,
        "resets_by_reason": dict(loop.stream.reset_reasons),
        "blended_corrections": loop.stream.blends,
        "metric_scale": loop.metric.value,
        "levelled_from": loop.levelled_from,
        "frame_step_ms_median": _percentile_ms(loop.stats.step_seconds, 50),
        "frame_step_ms_p99": _percentile_ms(loop.stats.step_seconds, 99),
        "wall_seconds": wall_s,
        "stopped_by": stopped_by or "end of input",
    }


def write_live_files(loop: LiveLoop, summary: dict, folder: Path) -> None:
    """Every streamed pose (local FRD body pose, metres, monotonic capture seconds) and the run summary.

    `live_poses.tum` is the TUM format evo reads; `live_poses.csv` adds the frame number,
    quality (-1 = lost) and reset_counter.
    """
    tum = ["# capture_s x y z qx qy qz qw  (body in the levelled local FRD frame, metres)"]
    csv = ["seq,capture_s,x,y,z,qw,qx,qy,qz,quality,reset_counter"]
    for record in loop.records:
        w, x, y, z = record.quat_wxyz
        px, py, pz = record.position
        stamp = f"{record.capture_ns * 1e-9:.9f}"
        tum.append(f"{stamp} {px:.6f} {py:.6f} {pz:.6f} {x:.8f} {y:.8f} {z:.8f} {w:.8f}")
        csv.append(
            f"{record.seq},{stamp},{px:.6f},{py:.6f},{pz:.6f},{w:.8f},{x:.8f},{y:.8f},{z:.8f},"
            f"{record.quality},{record.reset_counter}"
        )
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "live_poses.tum").write_text("\n".join(tum) + "\n", encoding="utf-8")
        (folder / "live_poses.csv").write_text("\n".join(csv) + "\n", encoding="utf-8")
        (folder / "live_summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    except OSError as err:
        raise OutputError(f"cannot write live results to {folder} ({err.strerror}): choose a writable -o DIR") from None


def print_latency(sinks: list[Any]) -> None:
    for sink in sinks:
        summary = sink.latency.summary()
        label = link_label(sink)
        print(f"{PROGRAM}: {label}: {summary.describe()}", file=sys.stderr)
        if label == "mavlink" and summary.count:
            delay = round(summary.median_ms)
            print(
                f"{PROGRAM}: set ArduPilot VISO_DELAY_MS = {delay} or PX4 EKF2_EV_DELAY = {delay} "
                "(add your camera's exposure-to-driver delay if known)",
                file=sys.stderr,
            )


def run_live(args: argparse.Namespace, frontend: Any = None) -> int:
    """Run the live loop; returns 0, or 130 after SIGINT (SIGTERM is a normal stop); outputs are always written."""
    options = live_options(args)
    mounting = parse_mounting(options.mount, options.lever_arm)
    output = Path(args.output)
    # Fork first: the child must inherit no thread, camera handle or socket of ours. It loads
    # the model meanwhile; a missing camera below still fails at once (and ends the child).
    worker = KeyframeProcess(backend_factory(args, frontend), pipeline_finisher(args))
    source = None
    sinks: list[Any] = []
    finished = None
    try:
        source = open_live_source(options, args)
        sinks, mavlink = open_sinks(options)
        # Without a scale source, SLAM units (allowed for non-FC consumers or with --allow-unscaled).
        fixed = options.scale if options.scale is not None else (None if options.has_scale_source else 1.0)
        loop = LiveLoop(
            worker,
            sinks,
            mounting,
            MetricScale(fixed=fixed),
            fc_state=(lambda: mavlink.state) if mavlink is not None else None,
            rangefinder_scale=options.rangefinder_scale,
        )
        with StopFlag() as stop:
            worker.wait_ready(stop.event)  # the model loads before the camera starts: no stale first frames
            if mavlink is not None:
                wait_for_attitude(mavlink, options.level_wait_s, stop.event)
            start = time.perf_counter()
            run_frames(loop, source, stop.event, options.duration_s)
        wall = time.perf_counter() - start
        summary = live_summary(loop, source, wall, stop.signal_name)
        info = {"wall_seconds": wall, "interrupted": stop.signal_name is not None, "live": summary, "output": output}
        finished = worker.stop(info)
    finally:
        if source is not None:
            source.close()
        if finished is None:
            worker.abort()  # an error or interrupt already propagates: no full PGO, no pipeline files
        close_all(sinks)
    summary["links"] = link_summary(sinks)
    write_live_files(loop, summary, output)
    print(
        f"{PROGRAM}: {summary['poses']} poses ({summary['lost']} lost) from {summary['frames']} frames, "
        f"{summary['pose_rate_hz']:.1f} Hz, {finished['keyframes']} keyframes, reset_counter "
        f"{summary['reset_counter']} -> {output}/",
        file=sys.stderr,
    )
    print_latency(sinks)
    return EXIT_INTERRUPTED if stop.signal_name == "SIGINT" else 0
