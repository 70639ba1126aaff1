"""`summary.json` of a run, recorded or live: counts, per-stage seconds, FPS and the config."""

from __future__ import annotations

import dataclasses
from typing import Any

from runtime.keyframes.frontend import DEFAULT_MODEL


def run_summary(slam: Any, wall: float, interrupted: bool, restarted: bool, model: str | None) -> dict:
    """summary.json: counts, per-stage seconds (the paper's timing table), FPS and the config."""
    stats = slam.stats()
    remote = getattr(slam.frontend, "remote_summary", None)  # --frontend triton://: latency, bytes, outages
    return {
        "frames": stats.frames,
        "keyframes": stats.keyframes,
        "loops_accepted": stats.loops_accepted,
        "loops_rejected": stats.loops_rejected,
        "passes_rejected": stats.passes_rejected,
        "pgo_runs": stats.pgo_runs,
        "robust": slam.robust_summary(),
        "stage_seconds": dict(stats.stage_seconds),
        "wall_seconds": wall,
        "fps": stats.frames / wall if wall > 0 else 0.0,
        "interrupted": interrupted,
        "restarted_in_stride": restarted,
        "model": model or str(DEFAULT_MODEL),
        "config": dataclasses.asdict(slam.config),
        "loop_retrieval": slam.loop_retrieval,
        **({"remote": remote()} if remote is not None else {}),
    }
