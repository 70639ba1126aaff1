"""`vista-edge`: run ViSTA-SLAM on recorded or live input, evaluate a trajectory, build a vocabulary, check the
runtime, inspect a ROS bag.

Subcommands are dispatched on the first word so that `vista-edge --camera /dev/video0`
(the main job) needs none. Parsing imports nothing heavy; each job imports its own
modules when it runs.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from vista_edge.entry import run_entry_point
from vista_edge.program import PROGRAM


def _dispatch(argv: Sequence[str] | None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "eval":
        from runtime.cli.eval import main as eval_main

        return eval_main(args[1:])
    if args and args[0] == "vocab":
        from runtime.cli.vocab import main as vocab_main

        return vocab_main(args[1:])
    if args and args[0] == "bag":
        from runtime.cli.bag import main as bag_main

        return bag_main(args[1:])
    if args and args[0] == "doctor":
        from runtime.cli.doctor import main as doctor_main

        return doctor_main(args[1:])
    if args and args[0] == "serve":
        from runtime.cli.serve import main as serve_main

        return serve_main(args[1:])
    if args and args[0] == "triton-repo":
        from runtime.cli.triton_repo import main as triton_repo_main

        return triton_repo_main(args[1:])
    from runtime.cli.run import main as run_main
    from runtime.cli.values import attach_negative_values

    return run_main(attach_negative_values(args))


def main(argv: Sequence[str] | None = None) -> int:
    return run_entry_point(PROGRAM, _dispatch, argv)


if __name__ == "__main__":
    sys.exit(main())
