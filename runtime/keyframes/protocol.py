"""The keyframe process's protocol: frozen messages, matched by type on both ends of the pipe.

Parent -> child: `FrameOffer`, `Urgent`, `Stop`, `Shorten`, `Go`.
Child -> parent: `Ready`, `Want`, `Update`, `Phase`, `Finished`, `Failed`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from runtime.keyframes.backend import MapSnapshot
from runtime.sources.base import Frame


@dataclass(frozen=True)
class FrameOffer:
    """The newest frame, sent when the child asked for one (`Want`)."""

    frame: Frame


@dataclass(frozen=True)
class Urgent:
    """Tracking needs a new keyframe soon (or no longer does)."""

    value: bool


@dataclass(frozen=True)
class Stop:
    """Finish: the child runs its job's final work with the parent's request (`job.FinishRequest`);
    with `phases`, it reports each phase of that work (`Phase`) and waits for the parent's `Go`."""

    request: Any
    phases: bool = False


@dataclass(frozen=True)
class Shorten:
    """A second stop request: skip (or abandon) the final PGO."""


@dataclass(frozen=True)
class Go:
    """The parent's go-ahead after a `Phase`."""


@dataclass(frozen=True)
class Ready:
    """The child built its pipeline."""


@dataclass(frozen=True)
class Want:
    """The child is about to take a frame."""


@dataclass(frozen=True)
class Update:
    """A published state of the keyframe side."""

    snapshot: MapSnapshot


@dataclass(frozen=True)
class Phase:
    """A phase of the final work starts; the child waits for `Go`."""

    name: str


@dataclass(frozen=True)
class Finished:
    """The job's final result."""

    result: Any


@dataclass(frozen=True)
class Failed:
    """The child stopped on an error (handed to the parent, which reports it)."""

    error: BaseException


ToChild = FrameOffer | Urgent | Stop | Shorten | Go
ToParent = Ready | Want | Update | Phase | Finished | Failed
