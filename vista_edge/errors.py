"""Typed errors: one root, one subclass per concern.

Every message is one line that names the problem and the fix. Entry points print a
`VistaEdgeError` as a single stderr line and exit 2; anything else is a bug and keeps
its traceback.
"""


class VistaEdgeError(Exception):
    """Root of every error a user can cause and fix."""


class CheckpointError(VistaEdgeError):
    """The PyTorch checkpoint is missing, unreadable or does not match the STA layout."""


class ModelError(VistaEdgeError):
    """An export folder (manifest or ONNX graph) is missing, corrupt or inconsistent."""


class ConfigError(VistaEdgeError):
    """A configuration file or value is malformed."""


class InputError(VistaEdgeError):
    """Recorded input (images, video, dataset folder, trajectory file) is missing or malformed."""


class CameraError(VistaEdgeError):
    """A live camera is missing, busy or was unplugged."""


class OutputError(VistaEdgeError):
    """A result could not be written (folder not writable, disk full)."""


class GraphError(VistaEdgeError):
    """A pose graph was given invalid nodes, edges, measurements or weights."""


class KeyframeProcessError(VistaEdgeError):
    """The live run's keyframe process (model and map) died: killed, out of memory, crashed."""


class LinkError(VistaEdgeError):
    """A pose output link (serial port, UDP endpoint) is unusable."""


class RemoteError(VistaEdgeError):
    """A remote inference server (Triton) is unreachable, misconfigured or refused a request."""
