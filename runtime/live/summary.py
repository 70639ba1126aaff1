"""`live_summary.json`: what a user counts — tracked frames, lost frames, rates, latencies, accuracy.

A lost pose is not a pose: the tracked-pose rate counts quality >= 0 samples only, and the
capture-to-send latency is that of tracked poses. The anchor latency is the time from the
keyframe process taking a frame to the tracker leading with its keyframe. When the replayed
recording has ground truth (`groundtruth.txt` of a TUM folder), the ATE of the tracked stream
and of the keyframe trajectory are reported side by side (Sim(3)-aligned); a ground-truth file
that cannot be read costs the accuracy only (one warning, its error in `accuracy`). Bad frames
of a replayed recording are counted, and `stopped_by` names what ended the frames.

The file is strict JSON (no NaN: a number that does not exist, e.g. a latency with no pose
sent, is null) and replaced in one rename, so a reader, a stop or a full disk sees the previous
version or the new one, never half of one.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from runtime.keyframes.job import KeyframeResult
from runtime.live.loop import LiveLoop
from runtime.sources.recorded import bad_frame_summary
from runtime.sources.recording import Recording, groundtruth_of
from vista_edge import json_safe
from vista_edge.errors import OutputError, VistaEdgeError
from vista_edge.output_folder import describe_os_error

log = logging.getLogger(__name__)

SUMMARY_NAME = "live_summary.json"


def frame_loop_counts(loop: LiveLoop, source: Any, wall_s: float, stopped_by: str | None, sent: int) -> dict:
    stats = loop.stats
    return {
        "frames": stats.frames,
        "tracked": stats.tracked,
        "lost": stats.lost,
        "tracked_fraction": stats.tracked / stats.frames if stats.frames else None,
        "tracked_pose_rate_hz": stats.tracked / wall_s if wall_s > 0 else 0.0,
        "tracked_latency_ms_median": stats.tracked_latency.ms(50),
        "tracked_latency_ms_p99": stats.tracked_latency.ms(99),
        "anchor_latency_ms_median": stats.anchor_latency.ms(50),
        "anchor_latency_ms_p99": stats.anchor_latency.ms(99),
        "tracked_before_metric_scale": stats.unscaled_frames,
        "frames_dropped_by_source": getattr(source, "dropped", 0),
        "frames_sent_to_keyframe_process": sent,
        "urgent_frames": stats.urgent_frames,
        "anchors_received": stats.anchors_received,
        "anchors_refused_intrinsics": len(loop.tracker.refused),
        "anchors_untrusted": loop.tracker.untrusted,
        "odometry": {
            "keyframes": loop.tracker.odometry.keyframes_made,
            "sessions": loop.tracker.odometry.session,
            "restarts": loop.tracker.odometry.restarts,
            "relocalisations": loop.tracker.odometry.relocalisations,
            "bridged_losses": loop.tracker.odometry.bridged,
            "starts_from_keyframe_depth": loop.tracker.depth_starts,
        },
        "keyframe_switches": stats.keyframe_switches,
        "keyframes": stats.keyframes,
        "snapshot_generation": stats.snapshot_generation,
        "pose_graph_corrections": stats.corrections,
        "loop_closures": stats.loop_closures,
        "reset_counter": loop.stream.reset_counter,
        "resets": loop.stream.resets,
        "resets_by_reason": dict(loop.stream.reset_reasons),
        "blended_corrections": loop.stream.blends,
        "implausible_frames": loop.stream.implausible,
        "metric_scale": loop.metric.value,
        "levelled_from": loop.levelled_from,
        "tracker_stage_ms_per_frame": {  # wall time of the odometry's stages, over every frame
            name: 1e3 * loop.tracker.odometry.timer.seconds(name) / max(stats.frames, 1)
            for name in ("lk", "pnp", "keyframe", "bundle")
        },
        "frame_step_ms_median": stats.step.ms(50),
        "frame_step_ms_p99": stats.step.ms(99),
        "wall_seconds": wall_s,
        "stopped_by": stopped_by or "end of input",
        **bad_frame_summary(source),
    }


def stop_reason(signal_name: str | None, source: Any, died: BaseException | None) -> str:
    """What ended the frame loop, in the summary's words: the signal, the keyframe process's death,
    too many bad frames in a replayed recording, or the end of the input."""
    if signal_name:
        return signal_name
    if died is not None:
        return "keyframe process died"
    if getattr(source, "failure", None):
        return "too many bad frames"
    return "end of input"


def evaluate_stream(recording: Recording | None, output: Path) -> dict | None:
    """ATE (m, Sim(3)-aligned) of the tracked stream and the keyframes against the recording's ground truth."""
    from vista_edge.evaluation import evaluate_ate
    from vista_edge.formats.tum import read_tum

    truth = groundtruth_of(recording)
    if truth is None:
        return None
    label, reader = truth
    result: dict[str, Any] = {"groundtruth": label}
    try:
        reference = reader()
    except (VistaEdgeError, OSError, ValueError) as err:  # the flight is done: a bad truth costs its ATE only
        log.warning(f"no accuracy in {SUMMARY_NAME}: {err}")
        return result | {"error": str(err)}
    for key, name in (("stream", "live_poses.tum"), ("keyframes", "trajectory_tum.txt")):
        try:
            ate = evaluate_ate(read_tum(output / name), reference)
            result[f"{key}_ate_rmse_m"], result[f"{key}_pairs"] = ate.rmse, ate.pairs
        except (VistaEdgeError, OSError, ValueError):
            result[f"{key}_ate_rmse_m"], result[f"{key}_pairs"] = None, 0  # too few poses to align
    return result


@dataclass
class LiveSummary:
    """`live_summary.json`: the frame loop's counts (`loop`, from `frame_loop_counts`) and what the
    rest of the run adds as it goes: the links' latencies, the pose log's and the keyframe process's
    errors, the ROS 2 bag's report, the keyframe side's result and the accuracy."""

    loop: dict
    links: dict
    pose_log_error: str | None = None
    keyframe_process_error: str | None = None
    ros2_bag: dict | None = None
    keyframes: KeyframeResult | None = None
    accuracy: dict | None = None

    def to_json(self) -> dict:
        result = self.keyframes
        return {
            **self.loop,
            "keyframe_process": None if result is None else dataclasses.asdict(result),
            "final_pgo_abandoned": None if result is None else result.final_pgo_abandoned,
            "pipeline_write_error": None if result is None else result.write_error,
            "loop_retrieval": None if result is None else result.loop_retrieval,
            "links": self.links,
            "pose_log_error": self.pose_log_error,
            "accuracy": self.accuracy,
            "keyframe_process_error": self.keyframe_process_error,
            "ros2_bag": self.ros2_bag,
        }


class LiveSummaryFile:
    """The one writer of `live_summary.json`. Each `write` replaces the file whole; a failed write
    returns its error line (the run still has files to write) and the last good version stays;
    `written` says whether there is one."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.written = False

    def write(self, summary: LiveSummary) -> str | None:
        try:
            write_live_summary(summary.to_json(), self.folder)
        except OutputError as err:
            return str(err)
        self.written = True
        return None


def write_live_summary(summary: dict, folder: Path) -> None:
    """Write `live_summary.json` (strict JSON) in one rename; OutputError naming it when that fails."""
    target = folder / SUMMARY_NAME
    temporary = folder / f".{SUMMARY_NAME}.tmp"
    text = json_safe.dumps(summary)
    try:
        with open(temporary, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except OSError as err:
        with contextlib.suppress(OSError):
            temporary.unlink()
        raise OutputError(f"could not write {SUMMARY_NAME} in {folder} ({describe_os_error(err)})") from None
