"""Does `vista-edge eval GROUNDTRUTH ESTIMATE` look reversed? Recognise vista-edge's own outputs.

The order is evo's (`evo_ape tum GT EST`); ours used to be the reverse, and a reversed call
silently gives other numbers (the Sim(3) fit scales the other trajectory). So a "ground truth"
that is one of our trajectory files, or lies in a folder holding a run's summary, is named in a
one-line warning; nothing is refused (a user may compare two of our runs on purpose).
"""

from __future__ import annotations

from pathlib import Path

# trajectory files a recorded run (trajectory_tum.txt) and a live run (live_poses.tum) write
OUTPUT_TRAJECTORIES = ("trajectory_tum.txt", "live_poses.tum")
# files only a vista-edge output folder holds
OUTPUT_MARKERS = ("summary.json", "live_summary.json")


def why_output(path: Path) -> str | None:
    """Why `path` looks like a vista-edge output trajectory, or None."""
    if path.name in OUTPUT_TRAJECTORIES:
        return f"{path.name} is what a vista-edge run writes"
    marker = next((name for name in OUTPUT_MARKERS if (path.parent / name).is_file()), None)
    if marker is not None:
        return f"it lies in a vista-edge output folder (beside {marker})"
    return None


def looks_like_groundtruth(path: Path) -> bool:
    """A TUM sequence's ground truth: named groundtruth*, or beside the sequence's rgb.txt."""
    return path.name.lower().startswith("groundtruth") or (path.parent / "rgb.txt").is_file()


def swapped_warning(groundtruth: Path, estimate: Path) -> str | None:
    """One line when the arguments look swapped, else None."""
    reason = why_output(groundtruth)
    if reason is not None:
        problem = f"the GROUNDTRUTH argument {groundtruth} looks like a vista-edge estimate ({reason})"
    elif looks_like_groundtruth(estimate) and why_output(estimate) is None:
        problem = f"the ESTIMATE argument {estimate} looks like a dataset's ground truth"
    else:
        return None
    return f"{problem}: the order is GROUNDTRUTH ESTIMATE, as in evo_ape; swap them if they are reversed"
