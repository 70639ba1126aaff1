"""`vista-edge serve`: the stateful frontend behind a real Triton server, the one PyTriton ships.

The `nvidia-pytriton` wheel carries `tritonserver`, its Python backend and a backend stub per
Python version. We run that server on a repository `repository.write_repository` generates with
`graphs=vista-edge` (the frontend model runs this environment's `OnnxFrontend`), so `serve` and a
stock server run the same model code and the same sequence-batcher config. (PyTriton's own
Python layer is not used: with NumPy 2 its tensors arrive empty; our model passes DLPack.)

The stub links the system's `libpython3.11`; when this interpreter is another 3.11 build, model
start fails with `'_thread.RLock' object has no attribute '_recursion_count'`. `LD_LIBRARY_PATH`
starts with this interpreter's `LIBDIR`, so the stub loads our own libpython.
"""

from __future__ import annotations

import ctypes
import importlib.util
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from runtime.triton import protocol as p
from runtime.triton.repository import RepositoryOptions, write_repository
from vista_edge.errors import ConfigError, ModelError

log = logging.getLogger(__name__)
ROOT = Path(__file__).resolve().parents[2]  # the folder that holds the runtime and vista_edge packages
START_TIMEOUT_S = 120.0
WORKSPACE_PREFIX = "vista-edge-serve-"  # + pid + random: the generated repository and backend folder


def pytriton_server() -> Path:
    """The `tritonserver` folder inside the installed nvidia-pytriton wheel (not imported)."""
    spec = importlib.util.find_spec("pytriton")
    if spec is None or spec.origin is None:
        raise ConfigError("nvidia-pytriton is not installed (it ships tritonserver): pip install -e '.[triton]'")
    return Path(spec.origin).parent / "tritonserver"


def server_environment(server: Path) -> dict[str, str]:
    """Our libpython first (the stub fix), the wheel's libraries, and our packages for the model's imports.

    The stub's interpreter ignores PYTHONPATH; the model reads `VISTA_EDGE_SERVER_PATH` itself."""
    env = dict(os.environ)
    libs = [sysconfig.get_config_var("LIBDIR") or "", str(server.parent.parent / "nvidia_pytriton.libs")]
    env["LD_LIBRARY_PATH"] = os.pathsep.join([x for x in [*libs, env.get("LD_LIBRARY_PATH", "")] if x])
    paths = [str(ROOT), sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    env["VISTA_EDGE_SERVER_PATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


def backend_folder(server: Path, workspace: Path) -> Path:
    """The wheel's Python backend with the stub for this interpreter's Python version."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    stub = server / "python_backend_stubs" / version / "triton_python_backend_stub"
    if not stub.is_file():
        raise ConfigError(f"nvidia-pytriton has no Python-backend stub for Python {version}: use Python 3.8-3.13")
    backends = workspace / "backends"
    shutil.copytree(server / "backends", backends, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(stub, backends / "python" / "triton_python_backend_stub")
    return backends


def check_port_free(address: str, port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as gRPC binds: a closing socket is no owner
        try:
            probe.bind((address, port))
        except OSError as err:
            raise ConfigError(f"cannot listen on {address}:{port} ({err.strerror}): choose another --port") from None


def _die_with_parent() -> None:
    """In the server's child: SIGTERM when `vista-edge serve` dies, even by kill -9 (no orphaned server)."""
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def remove_dead_workspaces() -> None:
    """Workspaces of `serve` processes that were killed (kill -9, power cut) and could not clean up."""
    for folder in Path(tempfile.gettempdir()).glob(f"{WORKSPACE_PREFIX}*-*"):
        pid = folder.name[len(WORKSPACE_PREFIX) :].split("-")[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:  # another user's live server
            pass


def wait_ready(process: subprocess.Popen, port: int, timeout_s: float = START_TIMEOUT_S) -> None:
    import tritonclient.grpc as grpcclient

    client = grpcclient.InferenceServerClient(f"127.0.0.1:{port}")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ModelError(f"tritonserver exited with code {process.returncode} while loading (its log is above)")
        try:
            if client.is_model_ready(p.MODEL_NAME, client_timeout=1.0):
                return
        except Exception:  # not listening yet
            pass
        time.sleep(0.2)
    raise ModelError(f"tritonserver did not get {p.MODEL_NAME} ready in {timeout_s:.0f} s (its log is above)")


def serve(
    model_dir: str | Path,
    options: RepositoryOptions,
    port: int = 8001,
    address: str = "0.0.0.0",
    until: Callable[[], bool] = lambda: False,
) -> int:
    """Serve `model_dir` on gRPC `address:port` until `until()` (a stop signal); the server's exit code."""
    server = pytriton_server()
    check_port_free(address, port)
    remove_dead_workspaces()
    workspace = Path(tempfile.mkdtemp(prefix=f"{WORKSPACE_PREFIX}{os.getpid()}-"))
    try:
        options = replace(options, graphs="vista-edge", model_dir=str(Path(model_dir).resolve()))
        repository = write_repository(model_dir, workspace / "repository", options)
        command = [
            str(server / "bin" / "tritonserver"),
            f"--model-repository={repository}",
            f"--backend-directory={backend_folder(server, workspace)}",
            f"--grpc-address={address}",
            f"--grpc-port={port}",
            "--allow-http=false",
            "--allow-metrics=false",
            "--log-info=false",
            "--exit-timeout-secs=5",
        ]
        process = subprocess.Popen(command, env=server_environment(server), preexec_fn=_die_with_parent)
        try:
            wait_ready(process, port)
            log.info(
                f"serving {model_dir} on grpc {address}:{port} (robots: --frontend triton://HOST:{port}); Ctrl-C stops"
            )
            while not until() and process.poll() is None:
                time.sleep(0.2)
        finally:
            if process.poll() is None:
                process.terminate()
                try:
                    process.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        return 0 if until() else process.returncode
    finally:
        shutil.rmtree(workspace, ignore_errors=True)
