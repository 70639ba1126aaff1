"""The frontend a pipeline runs on: the ONNX graphs of a model folder, or the network on a Triton server.

Shared by the recorded run and the keyframe process (which builds its own, after the spawn).
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)
DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "tiny"


def open_frontend(
    model: str | None, threads: int | None = None, providers: Any = None, remote: str | None = None
) -> Any:
    """The ONNX frontend of `model`, or the bundled tiny model with a warning.

    `providers`: a `runtime.onnx.providers.ProviderChoice`, `"tensorrt,cuda,cpu"`-style text or None
    (the default order); `threads` is `cpu.threads` unless the choice sets it. `remote`
    (`triton://HOST:PORT`): the network on a Triton server, `model` (if given) its fallback.
    """
    if remote is not None:
        from runtime.triton.resilient import open_remote

        return open_remote(remote, model, threads=threads, providers=providers)
    from runtime.onnx.frontend import OnnxFrontend

    if model is None:
        log.warning(
            "no --model given, using the bundled tiny random model: its poses mean nothing; "
            "export a real checkpoint with vista-export and pass --model DIR"
        )
        model = str(DEFAULT_MODEL)
    return OnnxFrontend(model, providers=providers, threads=threads)
