"""`vista-edge doctor [--model DIR]`: what will run on this robot, and how fast.

Lists the installed onnxruntime build(s) and this build's execution providers, the GPUs / NPUs
the system shows, the providers the model would use (with `--providers`, the same choice a run
takes) and why any is skipped; then runs each graph on each usable provider (with CPU behind it,
as a run does) against the CPU provider: max relative error and median time. Short by design
(one warm-up, `--repeat` timed runs): it is also the first thing to run on a new GPU machine.
Exit 0 when everything asked for is usable, 1 when a problem line was printed.
"""

from __future__ import annotations

import argparse
import glob
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vista_edge.versions import add_version_argument, runtime_lines

PROGRAM = "vista-edge doctor"


def build_parser() -> argparse.ArgumentParser:
    from runtime.cli.provider_options import add_provider_arguments

    parser = argparse.ArgumentParser(
        prog=PROGRAM, description="Show the onnxruntime build, providers and accelerators; time the model on each."
    )
    parser.add_argument("--model", metavar="DIR", default=None, help="export folder (default: the bundled tiny model)")
    add_provider_arguments(parser)
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per graph and provider (default 5)")
    add_version_argument(parser, lambda: runtime_lines("vista-edge"))
    return parser


def accelerators() -> list[str]:
    """GPUs / NPUs the system shows, without importing any vendor library."""
    seen = []
    if shutil.which("nvidia-smi"):
        try:
            listing = subprocess.run(["nvidia-smi", "-L"], capture_output=True, text=True, timeout=10, check=False)
            seen += [line.strip() for line in listing.stdout.splitlines() if line.strip()]
        except (OSError, subprocess.TimeoutExpired):
            seen.append("nvidia-smi present but not answering")
    tegra = Path("/etc/nv_tegra_release")
    if tegra.is_file():
        seen.append(f"Jetson ({tegra.read_text(errors='replace').splitlines()[0][:60].strip('# ')})")
    if not seen and glob.glob("/dev/nvidia[0-9]*"):
        seen.append(f"NVIDIA device nodes {', '.join(sorted(glob.glob('/dev/nvidia[0-9]*')))}")
    renders = sorted(glob.glob("/dev/dri/renderD*"))
    seen += [f"GPU render node {node} (Intel / AMD iGPU: openvino:GPU)" for node in renders]
    seen += [f"NPU {node} (Intel NPU: openvino:NPU)" for node in sorted(glob.glob("/dev/accel/accel*"))]
    return seen


def _relative_error(value: Any, reference: Any) -> float:
    import numpy as np

    scale = float(np.abs(reference).max())
    return float(np.abs(np.asarray(value, np.float64) - reference).max() / (scale if scale > 0 else 1.0))


def sample_feeds(sessions: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """One input per graph: a textured view, its tokens, and the decoder's hidden states (CPU provider)."""
    import numpy as np

    from vista_edge.contract import DECODER, ENCODER, POINT_HEAD
    from vista_edge.preprocess import normalize

    y, x = np.mgrid[0:224, 0:224].astype(np.float64)
    views = [
        np.stack([np.sin(x / (9 + s)) * np.cos(y / 13), np.cos((x + y) / (17 - s)), np.sin(np.hypot(x, y) / 11)], -1)
        for s in (0, 3)
    ]
    images = [normalize(np.round((v * 0.4 + 0.5) * 255).astype(np.uint8)) for v in views]
    tokens = [sessions[ENCODER].run(None, {"image": image})[0] for image in images]
    decoded = sessions[DECODER].run(None, {"tokens_i": tokens[0], "tokens_j": tokens[1]})
    names = [output.name for output in sessions[DECODER].get_outputs()]
    return {
        ENCODER: {"image": images[0]},
        DECODER: {"tokens_i": tokens[0], "tokens_j": tokens[1]},
        POINT_HEAD: {"tokens": tokens[0], "hidden": decoded[names.index("hidden_ij")]},
    }


def time_graph(session: Any, feed: dict[str, Any], repeat: int) -> tuple[list[Any], float]:
    """Outputs of one warm-up run (which also builds TensorRT engines) and the median ms of `repeat` more."""
    import numpy as np

    outputs = session.run(None, feed)
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        session.run(None, feed)
        times.append(1000.0 * (time.perf_counter() - start))
    return outputs, float(np.median(times))


def run(args: argparse.Namespace) -> int:
    import onnxruntime as ort

    from runtime.cli.inputs import provider_choice
    from runtime.keyframes.frontend import DEFAULT_MODEL
    from runtime.onnx.builds import installed_builds
    from runtime.onnx.providers import BY_ORT_NAME, CPU, ProviderPlan, engine_cache_root, model_digest
    from runtime.onnx.sessions import create_session, plan_providers
    from vista_edge.contract import ROLES, read_manifest
    from vista_edge.errors import ConfigError

    if args.repeat < 1:
        raise ConfigError(f"--repeat {args.repeat}: give at least 1")
    choice = provider_choice(args)
    problems = []
    builds = installed_builds()
    listed = ", ".join(f"{name} {version}" for name, version in builds) or "none found by package metadata"
    print(f"onnxruntime {ort.__version__} imported; installed builds: {listed}")
    if len(builds) > 1:
        problems.append("more than one onnxruntime build is installed: keep exactly one (README, Set up)")
    print(f"providers in this build: {', '.join(ort.get_available_providers())}")
    seen = accelerators()
    print(f"accelerators seen: {'; '.join(seen) if seen else 'none (CPU only)'}")

    model = Path(args.model) if args.model else DEFAULT_MODEL
    manifest = read_manifest(model)
    digest = model_digest(entry.sha256 for entry in manifest.graphs.values())
    cache = engine_cache_root() / digest
    plan = plan_providers(choice, cache) if len(builds) <= 1 else None
    if plan is None:
        return _finish(problems)
    print(f"model: {model} ({manifest.precision}, encoder {manifest.enc_dim} / decoder {manifest.dec_dim} wide)")
    print(f"would use, in order: {plan.describe()}" + (f"; engine cache {cache}" if plan.cache_dirs else ""))
    for skipped in plan.skipped:
        problems.append(f"{skipped.alias} skipped: {skipped.reason}")
    reference_plan = ProviderPlan(((CPU, {}),), plan.session_config)
    reference = {role: create_session(model, manifest.graphs[role], reference_plan) for role in ROLES}
    feeds = sample_feeds(reference)
    print(f"\n{'provider':<10}{'graph':<12}{'runs on':<10}{'median ms':>10}{'max error vs cpu':>18}")
    for name, options in plan.providers:
        alias = BY_ORT_NAME[name].alias if name in BY_ORT_NAME else name
        single = ProviderPlan(((name, options),) + (((CPU, {}),) if name != CPU else ()), plan.session_config)
        for role in ROLES:
            session = reference[role] if name == CPU else create_session(model, manifest.graphs[role], single)
            used = session.get_providers()[0]
            outputs, ms = time_graph(session, feeds[role], args.repeat)
            if name == CPU:
                error = "reference"
            else:
                reference_outputs = reference[role].run(None, feeds[role])
                error = f"{max(_relative_error(o, r) for o, r in zip(outputs, reference_outputs, strict=True)):.2e}"
            runs_on = BY_ORT_NAME[used].alias if used in BY_ORT_NAME else used
            if used != name:
                problems.append(f"{alias} could not start for {role}: it ran on {runs_on}")
            print(f"{alias:<10}{role:<12}{runs_on:<10}{ms:>10.1f}{error:>18}")
    return _finish(problems)


def _finish(problems: list[str]) -> int:
    for line in problems:
        print(f"problem: {line}")
    if not problems:
        print("ok: every provider asked for runs")
    return 1 if problems else 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return run(args)


if __name__ == "__main__":
    from vista_edge.entry import run_entry_point

    sys.exit(run_entry_point(PROGRAM, main, None))
