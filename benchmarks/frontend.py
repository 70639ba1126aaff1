"""Frontend speed: torch eager vs onnxruntime fp32 / int8, per execution provider, measured in one run.

    .venv/bin/python benchmarks/frontend.py                 # full size, random weights (~3.5 GB RAM extra)
    .venv/bin/python benchmarks/frontend.py --tiny          # smoke run on the tiny config
    .venv/bin/python benchmarks/frontend.py --keep /tmp/vbench             # keep the exports (fp32/, int8/)
    /tmp/ov/bin/python benchmarks/frontend.py --from /tmp/vbench           # no torch: e.g. an onnxruntime-openvino venv
    /tmp/ov/bin/python benchmarks/frontend.py --from /tmp/vbench --rounds 2  # two interleaved measurements in a row

With OpenVINOExecutionProvider in the onnxruntime build (`pip install -e '.[openvino]'`), the
OpenVINO EP (device CPU, options from `runtime.onnx.providers`) is timed beside the default CPU provider,
fp32 and int8; with the GPU build (`.[gpu]`), CUDA fp32 and TensorRT fp32 / fp16 on the fp32 export
(engines cached beside the exports: use `--keep DIR` to build them once). `--from DIR` times
exports made earlier with `--keep DIR` without torch: the baseline is then onnxruntime fp32 on
the CPU provider and the inputs come from it.

Times the encoder (one view), the decoder + pose head (one pair) and the point head (one
view) over --repeat runs after two warm-ups, engines interleaved run by run so that load from
other processes hits all of them alike, all on the same thread count; onnxruntime sessions
use the runtime's own options (`runtime.onnx.sessions.session_options`). Prints best and median ms
(on a shared machine the best is the least disturbed estimate of each engine's cost; targets
are judged on it), ratios against torch eager, the 1-minute load average sampled at every timed
round of each graph (`os.getloadavg`: a ratio measured at load 5 on 2 cores is not one measured at
load 1), and the issue's targets (onnxruntime fp32 <= 0.77x torch, int8 <= 0.25x torch with
encoder-token cosine >= 0.999).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import onnxruntime as ort

from runtime.onnx import gpu_libraries
from runtime.onnx.providers import parse_choice, plan
from runtime.onnx.sessions import session_options
from vista_edge.contract import DECODER, ENCODER, POINT_HEAD

FP32_TARGET = 0.77
INT8_TARGET = 0.25
COSINE_TARGET = 0.999


OPENVINO = "OpenVINOExecutionProvider"


ENGINE_OPTIONS = {  # engine name -> (provider, options), all through the runtime's options table
    "cpu": ("cpu", []),
    "openvino": ("openvino", ["openvino.model_cache=false"]),
    "cuda": ("cuda", []),
    "tensorrt fp32": ("tensorrt", ["tensorrt.fp16=false"]),
    "tensorrt fp16": ("tensorrt", ["tensorrt.fp16=true"]),
}
ENGINE_NEEDS = {"openvino": OPENVINO, "cuda": "CUDAExecutionProvider", "tensorrt fp32": "TensorrtExecutionProvider"}
ENGINE_NEEDS["tensorrt fp16"] = ENGINE_NEEDS["tensorrt fp32"]


def provider_list(engine: str, threads: int, cache: Path) -> tuple[list, dict]:
    """The runtime's own provider plan for one engine of `ENGINE_OPTIONS` on `threads` CPU threads."""
    provider, options = ENGINE_OPTIONS[engine]
    options = [*options, f"cpu.threads={threads}"]
    if provider == "openvino":
        options.append(f"openvino.threads={threads}")
    result = plan(parse_choice(provider, options), ort.get_available_providers(), cache)
    for folder in result.cache_dirs:
        folder.mkdir(parents=True, exist_ok=True)
    return [(name, opts) if opts else name for name, opts in result.providers], result.session_config


def onnx_runners(
    folder: Path, threads: int, feeds: dict[str, dict[str, np.ndarray]], engine: str = "cpu"
) -> dict[str, Callable[[], object]]:
    providers, config = provider_list(engine, threads, folder.parent / "engine-cache" / folder.name)
    options = session_options(threads, config)
    runners = {}
    for role in (ENCODER, DECODER, POINT_HEAD):
        session = ort.InferenceSession(str(folder / f"{role}.onnx"), options, providers=providers)
        wanted = providers[0] if isinstance(providers[0], str) else providers[0][0]
        if session.get_providers()[0] != wanted:
            raise SystemExit(f"{role} did not start on {engine}: {session.get_providers()}")
        runners[role] = lambda session=session, feed=feeds[role]: session.run(None, feed)
    return runners


def provider_engines(root: Path, threads: int, feeds: dict) -> dict[str, dict[str, Callable[[], object]]]:
    """onnxruntime on the CPU provider, fp32 and int8, and each accelerator provider this build has.

    OpenVINO runs both exports; CUDA and TensorRT (fp32 and fp16 builds) run the fp32 export.
    """
    available = ort.get_available_providers()
    gpu_libraries.preload()  # NVIDIA's pip libraries, as a run loads them
    engines = {}
    for precision in ("fp32", "int8"):
        engines[f"onnxruntime {precision}"] = onnx_runners(root / precision, threads, feeds)
        for engine in ENGINE_NEEDS:
            if ENGINE_NEEDS[engine] in available and (engine == "openvino" or precision == "fp32"):
                name = f"{engine} {precision}" if engine in ("openvino", "cuda") else engine
                engines[name] = onnx_runners(root / precision, threads, feeds, engine)
    return engines


def feeds_from_onnx(folder: Path, threads: int) -> tuple[dict[str, dict[str, np.ndarray]], np.ndarray]:
    """The benchmark inputs through the fp32 export on the CPU provider (the --from mode has no torch)."""
    from vista_edge.preprocess import normalize

    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:224, 0:224]
    views = [(127 + 100 * np.sin(x / (9 + s) + y / 17)[..., None] * rng.random(3)).astype(np.uint8) for s in (0, 4)]
    image_i, image_j = (normalize(v) for v in views)
    cpu = {
        role: ort.InferenceSession(str(folder / f"{role}.onnx"), session_options(threads))
        for role in (ENCODER, DECODER)
    }
    tokens_i, tokens_j = (cpu[ENCODER].run(None, {"image": image})[0] for image in (image_i, image_j))
    names = [o.name for o in cpu[DECODER].get_outputs()]
    decoded = dict(zip(names, cpu[DECODER].run(None, {"tokens_i": tokens_i, "tokens_j": tokens_j}), strict=True))
    feeds = {
        ENCODER: {"image": image_i},
        DECODER: {"tokens_i": tokens_i, "tokens_j": tokens_j},
        POINT_HEAD: {"tokens": tokens_i, "hidden": decoded["hidden_ij"]},
    }
    return feeds, tokens_i


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tiny", action="store_true", help="use the tiny config instead of the full-size network")
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--rounds", type=int, default=1, help="interleaved measurements in a row, each printed")
    parser.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--keep", type=Path, help="export into (and reuse from) this folder instead of a temporary one")
    parser.add_argument("--from", dest="source", type=Path, help="time the fp32/ and int8/ exports in DIR, no torch")
    args = parser.parse_args()
    if args.source is not None:
        return main_without_torch(args)
    import torch

    from export.checkpoint import build_model
    from export.config import STAConfig
    from export.pipeline import ExportRequest, export_model
    from export.tiny import TINY_CONFIG, tiny_state_dict
    from export.verify import sample_inputs, token_cosine

    torch.set_num_threads(args.threads)
    config = TINY_CONFIG if args.tiny else STAConfig()
    model, _ = build_model(tiny_state_dict(seed=0, config=config))
    image_i, image_j = sample_inputs()
    with torch.no_grad():
        tokens_i = model.encode(torch.from_numpy(image_i))
        tokens_j = model.encode(torch.from_numpy(image_j))
        decoded = model.decode(tokens_i, tokens_j)
    feeds = {
        ENCODER: {"image": image_i},
        DECODER: {"tokens_i": tokens_i.numpy(), "tokens_j": tokens_j.numpy()},
        POINT_HEAD: {"tokens": tokens_i.numpy(), "hidden": decoded.hidden_ij.numpy()},
    }
    torch_runs = {
        ENCODER: lambda: model.encode(torch.from_numpy(image_i)),
        DECODER: lambda: model.decode(tokens_i, tokens_j),
        POINT_HEAD: lambda: model.points(tokens_i, decoded.hidden_ij),
    }
    with tempfile.TemporaryDirectory(prefix="vista-bench-") as scratch:
        root = args.keep or Path(scratch)
        engines: dict[str, dict[str, Callable[[], object]]] = {"torch eager": torch_runs}
        for precision in ("fp32", "int8"):
            folder = root / precision
            if not (folder / "manifest.json").is_file():
                export_model(
                    model, "benchmark", ExportRequest(folder, precision, verify=False), progress=lambda _: None
                )
        engines.update(provider_engines(root, args.threads, feeds))
        cosine = token_cosine(engines["onnxruntime int8"][ENCODER]()[0], tokens_i.numpy())
        size = "tiny" if config == TINY_CONFIG else "full size"
        versions = f"onnxruntime {ort.__version__}, torch {torch.__version__}"
        for _ in range(args.rounds):
            with torch.no_grad():
                times, loads = interleaved_times(engines, args.repeat)
            print_table(times, size, versions, args.threads, cosine, loads)


def main_without_torch(args: argparse.Namespace) -> None:
    from vista_edge.contract import read_manifest

    feeds, tokens = feeds_from_onnx(args.source / "fp32", args.threads)
    engines = provider_engines(args.source, args.threads, feeds)
    int8_tokens = engines["onnxruntime int8"][ENCODER]()[0]
    dots = (int8_tokens * tokens).sum(-1) / (np.linalg.norm(int8_tokens, axis=-1) * np.linalg.norm(tokens, axis=-1))
    width = read_manifest(args.source / "fp32").enc_dim
    size = f"exports in {args.source} (encoder width {width})"
    versions = f"onnxruntime {ort.__version__}, no torch"
    for _ in range(args.rounds):
        times, loads = interleaved_times(engines, args.repeat)
        print_table(times, size, versions, args.threads, float(dots.min()), loads)


Times = dict[str, dict[str, list[float]]]
Loads = dict[str, list[float]]


def interleaved_times(engines: dict[str, dict[str, Callable[[], object]]], repeat: int) -> tuple[Times, Loads]:
    """ms of every run per engine and graph, engines alternating run by run; the load average at each round."""
    times: dict[str, dict[str, list[float]]] = {engine: {role: [] for role in runs} for engine, runs in engines.items()}
    loads: Loads = {role: [] for role in (ENCODER, DECODER, POINT_HEAD)}
    for role in (ENCODER, DECODER, POINT_HEAD):
        for runs in engines.values():
            for _ in range(2):
                runs[role]()
        for _ in range(repeat):
            loads[role].append(os.getloadavg()[0])
            for engine, runs in engines.items():
                start = time.perf_counter()
                runs[role]()
                times[engine][role].append(1000.0 * (time.perf_counter() - start))
    return times, loads


def _verdict(value: float, limit: float, at_most: bool) -> str:
    ok = value <= limit if at_most else value >= limit
    return "met" if ok else "MISSED"


def print_table(times: Times, size: str, versions: str, threads: int, cosine: float, loads: Loads) -> None:
    """Ratios against the first engine (torch eager; onnxruntime fp32 on the CPU provider without torch)."""
    best = {engine: {role: min(t) for role, t in by_role.items()} for engine, by_role in times.items()}
    median = {engine: {role: float(np.median(t)) for role, t in by_role.items()} for engine, by_role in times.items()}
    base_name = next(iter(best))
    baseline = best[base_name]
    runs = len(next(iter(times[base_name].values())))
    print(f"\nfrontend benchmark: {size}, {threads} threads, CPU, {versions}; ratios against {base_name}")
    load = ", ".join(f"{role} {min(seen):.2f}-{max(seen):.2f}" for role, seen in loads.items())
    print(f"best / median of {runs} interleaved runs; 1-min load average while timing: {load}")
    print(f"{'engine':<18}" + "".join(f"{role + ' ms':>22}{'ratio':>7}" for role in baseline) + f"{'total ratio':>13}")
    for engine in best:
        cells = "".join(
            f"{best[engine][role]:12.1f} /{median[engine][role]:8.1f}{best[engine][role] / baseline[role]:7.2f}"
            for role in baseline
        )
        total = sum(best[engine].values()) / sum(baseline.values())
        print(f"{engine:<18}{cells}{total:13.2f}")
    for precision in ("fp32", "int8"):
        if f"openvino {precision}" in best:
            ov, cpu = best[f"openvino {precision}"], best[f"onnxruntime {precision}"]
            graphs = ", ".join(f"{role} {ov[role] / cpu[role]:.2f}" for role in cpu)
            print(f"openvino / cpu provider, {precision}: total {sum(ov.values()) / sum(cpu.values()):.2f} ({graphs})")
    if base_name == "torch eager":
        fp32 = sum(best["onnxruntime fp32"].values()) / sum(baseline.values())
        int8 = sum(best["onnxruntime int8"].values()) / sum(baseline.values())
        print(f"total ratio fp32 {fp32:.2f} (target <= {FP32_TARGET}): {_verdict(fp32, FP32_TARGET, True)}")
        print(f"total ratio int8 {int8:.2f} (target <= {INT8_TARGET}): {_verdict(int8, INT8_TARGET, True)}")
    print(
        f"int8 encoder token cosine {cosine:.5f} (target >= {COSINE_TARGET}): {_verdict(cosine, COSINE_TARGET, False)}"
    )


if __name__ == "__main__":
    main()
