"""A real Triton server for the tests: `vista-edge serve` on the tiny model, on its own loopback port.

Started through the real entry point in its own process group, so a test can kill it (and the
tritonserver it runs) at once, as a crash or a power cut would, and start it again on the same port.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from conftest import TINY_MODEL

START_TIMEOUT_S = 90.0


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class ServeProcess:
    """`vista-edge serve models/tiny --port PORT --address 127.0.0.1 --providers cpu [extra]`."""

    def __init__(self, port: int, log: Path, *extra: str) -> None:
        self.port, self.log, self.extra = port, log, extra
        self.process: subprocess.Popen | None = None

    @property
    def address(self) -> str:
        return f"triton://127.0.0.1:{self.port}"

    def start(self) -> ServeProcess:
        command = [sys.executable, "-m", "runtime.cli", "serve", str(TINY_MODEL), "--port", str(self.port)]
        command += ["--address", "127.0.0.1", "--providers", "cpu", *self.extra]
        with self.log.open("ab") as log:
            self.process = subprocess.Popen(
                command, cwd=self.log.parent, stdout=log, stderr=log, start_new_session=True
            )
        self._wait_ready()
        return self

    def _wait_ready(self) -> None:
        import tritonclient.grpc as grpcclient

        client = grpcclient.InferenceServerClient(f"127.0.0.1:{self.port}")
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"vista-edge serve exited ({self.process.returncode}):\n{self.log.read_text()[-3000:]}"
                )
            try:
                if client.is_model_ready("vista_frontend", client_timeout=1.0):
                    return
            except Exception:
                pass
            time.sleep(0.2)
        self.kill()
        raise RuntimeError(f"vista-edge serve not ready in {START_TIMEOUT_S} s:\n{self.log.read_text()[-3000:]}")

    def kill(self) -> None:
        """SIGKILL to the server's whole process group (serve and its tritonserver); the port is free after."""
        if self.process is None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(timeout=30)
        self.process = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                try:
                    probe.bind(("127.0.0.1", self.port))
                    return
                except OSError:
                    time.sleep(0.2)

    def stop(self) -> int:
        """SIGTERM, as a user's stop: the exit code of vista-edge serve."""
        assert self.process is not None
        self.process.send_signal(signal.SIGTERM)
        code = self.process.wait(timeout=60)
        self.process = None
        return code
