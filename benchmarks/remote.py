"""Remote inference on Triton against the local frontend, measured in one run on loopback.

Per keyframe (encode + 2 kept pairs with the previous two keyframes, as a SLAM keyframe costs):
the local `OnnxFrontend`, then the same work through `vista-edge serve` with fp32 and fp16 on the
wire — time and tensor bytes up / down. Then server throughput: 1, 2 and 4 robot processes at once
(each its own sequence), with the sequence batcher batching robots (dynamic batching on) and
without (`--no-batching`), in keyframes per second over all robots. Every ratio is against a row
of this same run. Server and robots share this machine's cores, so the throughput rows measure
the server's scheduling, not a GPU server's capacity.

Usage: .venv/bin/python benchmarks/remote.py [--model DIR] [--keyframes 20] [--robots 1,2,4]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def start_server(model: str, port: int, *extra: str) -> subprocess.Popen:
    import tritonclient.grpc as grpcclient

    command = [sys.executable, "-m", "runtime.cli", "serve", model, "--port", str(port), "--address", "127.0.0.1"]
    process = subprocess.Popen([*command, *extra], cwd=REPO, stderr=subprocess.DEVNULL, start_new_session=True)
    client = grpcclient.InferenceServerClient(f"127.0.0.1:{port}")
    for _ in range(600):
        try:
            if client.is_model_ready("vista_frontend", client_timeout=1.0):
                return process
        except Exception:
            pass
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)
    raise SystemExit("vista-edge serve did not start")


def stop_server(process: subprocess.Popen) -> None:
    process.send_signal(signal.SIGTERM)
    process.wait(timeout=60)


def shots(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (224, 224, 3), dtype=np.uint8) for _ in range(count)]


def keyframe_work(frontend, images: list[np.ndarray]) -> float:
    """Seconds for the keyframes' work: encode each, pair it with the previous two (point head kept)."""
    start = time.perf_counter()
    views = []
    for k, image in enumerate(images):
        views.append(frontend.encode(image))
        for back in (1, 2):
            if k >= back:
                frontend.associate(views[k], views[k - back])
    return time.perf_counter() - start


def remote(address: str):
    from runtime.triton.address import parse_address
    from runtime.triton.client import TritonFrontend

    return TritonFrontend(parse_address(address))


def robot(address: str, seed: int, keyframes: int, ready, go, results) -> None:
    """One robot process: warm up, wait for the others, time its keyframes."""
    frontend = remote(address)
    keyframe_work(frontend, shots(seed + 1000, 3))
    ready.release()
    go.wait()
    results.put(keyframe_work(frontend, shots(seed, keyframes)))


def throughput(address: str, robots: int, keyframes: int) -> float:
    """Keyframes per second over `robots` concurrent robot processes."""
    context = multiprocessing.get_context("spawn")
    ready, go, results = context.Semaphore(0), context.Event(), context.Queue()
    processes = [
        context.Process(target=robot, args=(address, seed, keyframes, ready, go, results)) for seed in range(robots)
    ]
    for process in processes:
        process.start()
    for _ in processes:
        ready.acquire()
    go.set()
    seconds = [results.get(timeout=600) for _ in processes]
    for process in processes:
        process.join()
    return robots * keyframes / max(seconds)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(REPO / "models" / "tiny"))
    parser.add_argument("--keyframes", type=int, default=20, help="keyframes per robot per row")
    parser.add_argument("--robots", default="1,2,4")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of every row, interleaved; medians printed")
    args = parser.parse_args()
    from runtime.onnx.frontend import OnnxFrontend
    from vista_edge.contract import read_manifest

    counts = [int(x) for x in args.robots.split(",")]
    images = shots(0, args.keyframes)
    local = OnnxFrontend(args.model, providers="cpu")
    ports = {"on": free_port(), "off": free_port()}
    servers = [start_server(args.model, ports["on"]), start_server(args.model, ports["off"], "--no-batching")]
    times: dict[str, list[float]] = {}
    rates: dict[tuple[str, int], list[float]] = {}
    try:
        frontends = {"local": local}
        for wire in ("fp32", "fp16"):
            frontends[wire] = remote(f"triton://127.0.0.1:{ports['on']}?wire={wire}")
        for frontend in frontends.values():
            keyframe_work(frontend, shots(99, 3))  # warm-up
        for wire in ("fp32", "fp16"):
            frontends[wire].stats = type(frontends[wire].stats)()
        for _ in range(args.rounds):  # interleaved: a busy moment of this shared machine hits every row alike
            for name, frontend in frontends.items():
                times.setdefault(name, []).append(keyframe_work(frontend, images) / args.keyframes)
            for n in counts:
                for batching, port in ports.items():
                    rates.setdefault((batching, n), []).append(
                        throughput(f"triton://127.0.0.1:{port}", n, args.keyframes)
                    )
    finally:
        for server in servers:
            stop_server(server)

    median = {name: float(np.median(values)) for name, values in times.items()}
    rate = {key: float(np.median(values)) for key, values in rates.items()}
    frames = args.keyframes * args.rounds
    name = Path(args.model).name
    print(f"per keyframe (encode + 2 kept pairs), {name} model, CPU, loopback, median of {args.rounds} rounds:")
    print(f"  {'local OnnxFrontend':22s} {median['local'] * 1e3:8.1f} ms")
    for wire in ("fp32", "fp16"):
        stats = frontends[wire].stats
        up, down = stats.bytes_up / frames, stats.bytes_down / frames
        print(
            f"  {'remote, ' + wire + ' wire':22s} {median[wire] * 1e3:8.1f} ms  {median[wire] / median['local']:5.2f}x "
            f"local   up {up / 1e3:7.1f} kB  down {down / 1e6:5.2f} MB"
        )
    tokens = 196 * 1024 * 4  # the full-size network's tokens: 196 x 1024 float32
    print(
        f"  full-size network: its tokens add {tokens / 1e6:.2f} MB (fp32) / {tokens / 2e6:.2f} MB (fp16) down "
        f"per keyframe over this {read_manifest(args.model).enc_dim}-wide model's"
    )
    print("server throughput, keyframes/s over all robots (each robot a process, its own sequence):")
    print(f"  {'robots':>6s} {'batching on':>12s} {'off':>8s} {'on/off':>7s} {'on vs 1 robot':>14s}")
    for n in counts:
        on, off = rate[("on", n)], rate[("off", n)]
        print(f"  {n:6d} {on:12.1f} {off:8.1f} {on / off:7.2f} {on / rate[('on', counts[0])]:14.2f}")


if __name__ == "__main__":
    main()
