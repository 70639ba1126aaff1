"""The wire between a robot and the stateful frontend model: tensor names, operations, parameters.

Self-contained (NumPy only): a generated model repository carries a copy beside its Python model.
Every tensor has a leading batch dimension of 1, so the same request fits a model served with or
without batching. A robot is one sequence of Triton's sequence batcher: its correlation id reaches
the model as the `ROBOT` control input, and all its requests go to the same model instance.
The robot sends a keyframe's image once (`ENCODE`), then asks for pairs by view id (`PAIR`); the
server answers a pair whose tokens it no longer holds with their ids in `MISSING`, and the robot
sends those tokens back (`PUT`) and asks again. A robot that closes sends `END`, which frees its
sequence slot and its cache at once instead of after the idle time.
"""

from __future__ import annotations

import numpy as np

MODEL_NAME = "vista_frontend"

OP_ENCODE, OP_PAIR, OP_PUT, OP_END = 0, 1, 2, 3  # END: the robot is done, its cache goes (sent with sequence END)

# inputs
OP = "OP"  # int32 (1, 1)
VIEWS = "VIEWS"  # int64 (1, 2): (i, j) for PAIR, (v, -1) for ENCODE / PUT
IMAGE = "IMAGE"  # uint8 (1, 224, 224, 3), ENCODE only
TOKENS_IN = "TOKENS_IN"  # float32 (1, 1, 196, C), PUT only
MIN_CONF = "MIN_CONF"  # float64 (1, 1): the point head is skipped when conf_ij < it; NaN = never skipped
ROBOT = "ROBOT"  # uint64 (1, 1): the sequence batcher's correlation id (= the robot), injected by the server

# outputs: float32, or float16 under the `_FP16` name when the request's wire parameter is fp16;
# a response carries only what it has (no pointmaps when the point head was skipped)
TOKENS = "TOKENS"  # (1, 1, 196, C), ENCODE
POSE_RAW = "POSE_RAW"  # float32 (1, 2, 12): rot9 + t of the ij and ji streams, PAIR (the SVD runs on the robot)
POSE_CONF = "POSE_CONF"  # float32 (1, 2): conf_ij, conf_ji
PTS3D = "PTS3D"  # (1, 2, 224, 224, 3): views i, j
PTS_CONF = "PTS_CONF"  # (1, 2, 224, 224)
MISSING = "MISSING"  # int64 (1, 2): the ids of (i, j) that the server's cache does not hold, -1 for a held one

WIRE_OUTPUTS = (TOKENS, PTS3D, PTS_CONF)  # the large ones; the wire precision applies to these
WIRE_DTYPES = {"fp32": np.float32, "fp16": np.float16}
FP16_SUFFIX = "_FP16"

WIRE_PARAMETER = "wire"  # request parameter: fp32 (default) or fp16


def wire_name(output: str, wire: str) -> str:
    """The output's name on a `wire` of fp32 or fp16."""
    return output + FP16_SUFFIX if wire == "fp16" and output in WIRE_OUTPUTS else output


def output_names(op: int, wire: str) -> tuple[str, ...]:
    """The outputs a robot asks for with each operation."""
    if op == OP_ENCODE:
        return (wire_name(TOKENS, wire),)
    if op == OP_PAIR:
        return (POSE_RAW, POSE_CONF, wire_name(PTS3D, wire), wire_name(PTS_CONF, wire), MISSING)
    return (MISSING,)
