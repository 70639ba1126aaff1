"""`vista-edge doctor [--model DIR] [--json]`: what will run on this robot, and how fast.

Lists the installed onnxruntime build(s) and this build's execution providers, the GPUs / NPUs
the system shows, the providers the model would use (with `--providers`, the same choice a run
takes); then opens each graph on each provider, with onnxruntime's own logging silenced, and gives
every provider that cannot start one line with the cause and the fix (`runtime.onnx.start_failures`).
The providers that start are timed interleaved, run by run in turn (`runtime.onnx.provider_timing`),
against the CPU provider: median ms, max relative error, and the load average before and after.
Short by design (one warm-up, `--repeat` timed runs): the first thing to run on a new GPU machine.

Exit 0 when every provider asked for runs; 1 when one cannot start, is not in the build, or two
builds are installed (the `problem:` lines); 2 for bad input. `--json` prints the same as one object.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from vista_edge.program import PROGRAM, command
from vista_edge.versions import add_version_argument, runtime_lines

COMMAND = command("doctor")


def build_parser() -> argparse.ArgumentParser:
    from runtime.cli.provider_options import add_provider_arguments

    parser = argparse.ArgumentParser(
        prog=COMMAND, description="Show the onnxruntime build, providers and accelerators; time the model on each."
    )
    parser.add_argument("--model", metavar="DIR", default=None, help="export folder (default: the bundled tiny model)")
    add_provider_arguments(parser)
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per graph and provider (default 5)")
    parser.add_argument("--json", action="store_true", help="print one JSON object (for scripts and fleet checks)")
    add_version_argument(parser, lambda: runtime_lines(PROGRAM))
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


def installation(report: dict[str, Any]) -> list[str]:
    """The build, its providers and the accelerators into `report`; problems found."""
    import onnxruntime as ort

    from runtime.onnx import gpu_libraries
    from runtime.onnx.builds import installed_builds

    builds = installed_builds()
    loads, cuda = gpu_libraries.driver()
    report["nvidia_driver"] = {"loads": loads, "cuda": None if cuda is None else "{}.{}".format(*cuda)}
    report["build_cuda"] = gpu_libraries.build_cuda_major()
    report["not_preloaded"] = list(gpu_libraries.preload())  # NVIDIA pip libraries onnxruntime could not load
    report["onnxruntime"] = ort.__version__
    report["builds"] = [{"name": name, "version": version} for name, version in builds]
    report["providers_in_build"] = ort.get_available_providers()
    report["accelerators"] = accelerators()
    if len(builds) > 1:
        return ["more than one onnxruntime build is installed: keep exactly one (README, Set up)"]
    return []


def open_sessions(model: Path, manifest: Any, plan: Any) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """Every graph on every provider of the plan (CPU behind each, as a run has); the ones that started."""
    from runtime.onnx.providers import CPU, ProviderPlan
    from runtime.onnx.sessions import create_session
    from runtime.onnx.start_failures import alias_of
    from vista_edge.contract import ROLES

    started: dict[str, dict[str, Any]] = {}
    failed = []
    for name, options in plan.providers:
        fallback = ((CPU, {}),) if name != CPU else ()
        single = ProviderPlan(((name, options), *fallback), plan.session_config)
        sessions = {role: create_session(model, manifest.graphs[role], single) for role in ROLES}
        if all(session.get_providers()[0] == name for session in sessions.values()):
            started[alias_of(name)] = sessions
        else:
            failed.append(name)
    return started, failed


def diagnose(model: Path, choice: Any, repeat: int, report: dict[str, Any]) -> list[str]:
    """The plan, the causes of providers that cannot start, and the interleaved timings, into `report`."""
    from runtime.onnx.builds import check_single_build
    from runtime.onnx.provider_timing import sample_feeds, timings
    from runtime.onnx.providers import engine_cache_root, model_digest
    from runtime.onnx.sessions import plan_providers
    from runtime.onnx.start_failures import cause
    from vista_edge.contract import read_manifest

    manifest = read_manifest(model)
    cache = engine_cache_root() / model_digest(entry.sha256 for entry in manifest.graphs.values())
    plan = plan_providers(choice, cache)
    report["model"] = {
        "path": str(model),
        "precision": manifest.precision,
        "widths": [manifest.enc_dim, manifest.dec_dim],
    }
    report["would_use"] = plan.describe().split(", ")
    report["engine_cache"] = str(cache) if plan.cache_dirs else None
    problems = [f"{skipped.alias} skipped: {skipped.reason}" for skipped in plan.skipped]
    started, failed = open_sessions(model, manifest, plan)
    build = (check_single_build() or ("onnxruntime",))[0]
    causes = [cause(name, build) for name in failed]
    report["cannot_start"] = [asdict(found) for found in causes]
    problems += [found.line() for found in causes]
    feeds = sample_feeds(started["cpu"])
    report["load_average_before"] = round(os.getloadavg()[0], 2)
    report["timings"] = [asdict(row) for row in timings(started, feeds, repeat)]
    report["load_average_after"] = round(os.getloadavg()[0], 2)
    report["repeat"] = repeat
    return problems


def print_report(report: dict[str, Any]) -> None:
    builds = ", ".join(f"{b['name']} {b['version']}" for b in report["builds"]) or "none found by package metadata"
    print(f"onnxruntime {report['onnxruntime']} imported; installed builds: {builds}")
    print(f"providers in this build: {', '.join(report['providers_in_build'])}")
    seen = report["accelerators"]
    print(f"accelerators seen: {'; '.join(seen) if seen else 'none (CPU only)'}")
    driver = report["nvidia_driver"]
    runs = f"runs CUDA {driver['cuda']}" if driver["cuda"] else "loads" if driver["loads"] else "none (no libcuda.so.1)"
    built = f"; this onnxruntime is built for CUDA {report['build_cuda']}" if report["build_cuda"] else ""
    print(f"NVIDIA driver: {runs}{built}")
    for line in report["not_preloaded"]:
        print(f"not preloaded: {line}")
    if "model" not in report:
        return
    model = report["model"]
    widths = "encoder {} / decoder {} wide".format(*model["widths"])
    print(f"model: {model['path']} ({model['precision']}, {widths})")
    cache = f"; engine cache {report['engine_cache']}" if report["engine_cache"] else ""
    print(f"would use, in order: {', '.join(report['would_use'])}{cache}")
    print(
        f"\ntimed interleaved, median of {report['repeat']}; load average {report['load_average_before']:.2f} "
        f"before, {report['load_average_after']:.2f} after"
    )
    print(f"{'provider':<10}{'graph':<12}{'runs on':<10}{'median ms':>10}{'max error vs cpu':>18}")
    for row in report["timings"]:
        error = "reference" if row["max_error"] is None else f"{row['max_error']:.2e}"
        print(f"{row['provider']:<10}{row['graph']:<12}{row['runs_on']:<10}{row['median_ms']:>10.1f}{error:>18}")


def run(args: argparse.Namespace) -> int:
    from runtime.cli.inputs import provider_choice
    from runtime.keyframes.frontend import DEFAULT_MODEL
    from vista_edge.errors import ConfigError

    if args.repeat < 1:
        raise ConfigError(f"--repeat {args.repeat}: give at least 1")
    choice = provider_choice(args)
    report: dict[str, Any] = {}
    problems = installation(report)
    if not problems:
        problems += diagnose(Path(args.model) if args.model else DEFAULT_MODEL, choice, args.repeat, report)
    report["problems"] = problems
    report["ok"] = not problems
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print_report(report)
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

    sys.exit(run_entry_point(COMMAND, main, None))
