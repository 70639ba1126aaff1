"""A real ArduCopter SITL for the tests: start, configure over MAVLink, watch its telemetry, always stop.

The binary and its README live in `shared/tools/sitl/`. Each instance runs in its own
temporary folder (eeprom, logs) with its own instance number, so parallel sessions do not
collide; every wait is bounded, and the process is killed however the test ends.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from conftest import REPO, SHARED
from pymavlink import mavutil

SITL_DIR = SHARED / "tools" / "sitl"
GCS_PORT_BASE = 5760
JSON_PORT_BASE = 9002  # `--model JSON`: SITL sends its servo packets here (+ 10 per instance)
STARTUP_TIMEOUT_S = 60.0
FLIGHT_CONTROLLER_DOC = REPO / "docs" / "flight-controller.md"
# The documented block of ArduPilot parameters starts after this line.
PARAMETERS_MARK = "ArduPilot parameters for vista-edge as the only position source"


def documented_ardupilot_parameters() -> dict[str, float]:
    """The `NAME VALUE` lines of docs/flight-controller.md's ArduPilot parameter block (the one users paste)."""
    text = FLIGHT_CONTROLLER_DOC.read_text()
    _, found, rest = text.partition(PARAMETERS_MARK)
    if not found:
        raise AssertionError(f"{FLIGHT_CONTROLLER_DOC} has no {PARAMETERS_MARK!r} block")
    block = rest.split("```", 2)[1]
    parameters = {}
    for line in block.splitlines():
        match = re.match(r"^([A-Z][A-Z0-9_]+)\s+(-?[0-9.]+)\b", line.strip())
        if match:
            parameters[match.group(1)] = float(match.group(2))
    return parameters


def companion_parameters() -> dict[str, float]:
    """The documented block with its SERIAL2 (the port a user wires) as SITL's SERIAL1, where tests connect."""
    return {
        ("SERIAL1_PROTOCOL" if name.startswith("SERIAL") else name): value
        for name, value in documented_ardupilot_parameters().items()
    }


def _port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance() -> int:
    """An instance number whose ports (GCS TCP, simulator and JSON physics UDP) nobody holds, spread by our pid."""
    start = 20 + os.getpid() % 40
    for offset in range(60):
        instance = 20 + (start + offset) % 60
        udp = (5501 + 10 * instance, JSON_PORT_BASE + 10 * instance)
        if _port_free(GCS_PORT_BASE + 10 * instance, socket.SOCK_STREAM) and all(
            _port_free(port, socket.SOCK_DGRAM) for port in udp
        ):
            return instance
    raise RuntimeError("no free SITL instance number between 20 and 79")


class Sitl:
    """One running `arducopter` and a ground-station connection to it that records every message."""

    def __init__(
        self,
        workdir: Path,
        serial1: str,
        model: str = "quad",
        extra: tuple[str, ...] = (),
        instance: int | None = None,
    ) -> None:
        self.workdir = workdir
        self.instance = free_instance() if instance is None else instance
        self.log_path = workdir / "arducopter.log"
        self._log = self.log_path.open("w")
        command = [
            str(SITL_DIR / "arducopter"),
            "--model",
            model,
            "--speedup",
            "1",
            "--defaults",
            str(SITL_DIR / "copter.parm"),
            f"-I{self.instance}",
            "-w",
            "--serial1",
            serial1,
            *extra,
        ]
        self._process = subprocess.Popen(command, cwd=workdir, stdout=self._log, stderr=subprocess.STDOUT)
        self.messages: list[tuple[float, object]] = []
        self._changed = threading.Condition()
        self._stop = threading.Event()
        try:
            self.gcs = self._connect()
        except BaseException:
            self._kill()  # a SITL that never answered must not outlive the test
            raise
        self._reader = threading.Thread(target=self._read_loop, name="sitl-gcs", daemon=True)
        self._reader.start()

    # -- lifecycle ----------------------------------------------------------------------
    def _connect(self) -> mavutil.mavfile:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        address = f"tcp:127.0.0.1:{GCS_PORT_BASE + 10 * self.instance}"
        while True:
            if self._process.poll() is not None:
                raise RuntimeError(f"arducopter exited ({self._process.returncode}); see {self.log_path}")
            try:
                gcs = mavutil.mavlink_connection(address, source_system=255, autoreconnect=True, retries=1)
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        if gcs.wait_heartbeat(timeout=max(1.0, deadline - time.monotonic())) is None:
            raise RuntimeError(f"no HEARTBEAT from SITL within {STARTUP_TIMEOUT_S:g} s; see {self.log_path}")
        return gcs

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self.gcs.close()
        self._kill()

    def _kill(self) -> None:
        self._process.terminate()
        try:
            self._process.wait(timeout=5.0)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait(timeout=5.0)
        self._log.close()

    def _read_loop(self) -> None:
        """Record everything; beat like a ground station (ArduPilot only talks to links that speak)."""
        next_beat = 0.0
        while not self._stop.is_set():
            try:
                if time.monotonic() >= next_beat:
                    next_beat = time.monotonic() + 1.0
                    self.gcs.mav.heartbeat_send(
                        mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                    )
                message = self.gcs.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                time.sleep(0.1)  # rebooting: autoreconnect
                continue
            if message is None or message.get_type() == "BAD_DATA":
                continue
            with self._changed:
                self.messages.append((time.monotonic(), message))
                self._changed.notify_all()

    # -- telemetry ----------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[object], bool], timeout_s: float, since: float = 0.0) -> object | None:
        """The first message since `since` (monotonic s) that satisfies predicate, or None at the timeout."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        with self._changed:
            while True:
                for arrival, message in self.messages[seen:]:
                    if arrival >= since and predicate(message):
                        return message
                seen = len(self.messages)
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return None
                self._changed.wait(remaining)

    def wait_text(self, pattern: str, timeout_s: float, since: float = 0.0) -> str | None:
        found = self.wait_for(
            lambda m: m.get_type() == "STATUSTEXT" and re.search(pattern, m.text) is not None, timeout_s, since
        )
        return None if found is None else found.text

    def texts(self, since: float = 0.0) -> list[str]:
        with self._changed:
            return [m.text for t, m in self.messages if t >= since and m.get_type() == "STATUSTEXT"]

    def of_type(self, name: str, since: float = 0.0) -> list:
        with self._changed:
            return [m for t, m in self.messages if t >= since and m.get_type() == name]

    # -- commands -----------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        """COMMAND_LONG to the autopilot; its COMMAND_ACK result, None if none came."""
        since = time.monotonic()
        values = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.gcs.mav.command_long_send(1, 1, command, 0, *values)
        ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command, timeout_s, since)
        return None if ack is None else ack.result

    def stream(self, message_id: int, rate_hz: float) -> None:
        result = self.command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)
        if result != mavutil.mavlink.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"SITL refused to stream message {message_id} (result {result})")

    def set_parameter(self, name: str, value: float, timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            since = time.monotonic()
            self.gcs.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            echo = self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 1.0, since)
            if echo is not None and abs(echo.param_value - value) < 1e-4:
                return
        raise RuntimeError(f"SITL did not take {name} = {value:g}")

    def reboot(self) -> None:
        since = time.monotonic()
        self.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        time.sleep(1.0)
        if self.wait_text("ArduPilot Ready", STARTUP_TIMEOUT_S, since) is None:
            raise RuntimeError(f"SITL did not come back from the reboot; see {self.log_path}")

    def configure(self, parameters: dict[str, float]) -> None:
        """Set parameters, rebooting once after VISO_TYPE so that the other VISO_* exist."""
        later = {name: value for name, value in parameters.items() if name.startswith("VISO_") and name != "VISO_TYPE"}
        for name, value in parameters.items():
            if name not in later:
                self.set_parameter(name, value)
        self.reboot()
        for name, value in later.items():
            self.set_parameter(name, value)

    def set_mode(self, mode: str, timeout_s: float = 5.0) -> None:
        number = self.gcs.mode_mapping()[mode]
        since = time.monotonic()
        self.gcs.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        if self.wait_for(lambda m: _is_autopilot_heartbeat(m) and m.custom_mode == number, timeout_s, since) is None:
            raise RuntimeError(f"SITL did not enter {mode}: {self.texts(since)[-5:]}")

    def arm(self, timeout_s: float) -> bool:
        """Try to arm until it works or timeout_s passes (pre-arm checks settle after boot)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            since = time.monotonic()
            self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if self.wait_for(lambda m: _is_autopilot_heartbeat(m) and m.base_mode & 128, 1.5, since) is not None:
                return True
        return False

    def disarm(self) -> None:
        since = time.monotonic()
        self.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)  # forced: it is on the ground
        if self.wait_for(lambda m: _is_autopilot_heartbeat(m) and not m.base_mode & 128, 3.0, since) is None:
            raise RuntimeError("SITL did not disarm")


def _is_autopilot_heartbeat(message: object) -> bool:
    return message.get_type() == "HEARTBEAT" and message.get_srcComponent() == 1


@contextlib.contextmanager
def running_sitl(workdir: Path, serial1: str, **kwargs: object) -> Iterator[Sitl]:
    sitl = Sitl(workdir, serial1, **kwargs)
    try:
        yield sitl
    finally:
        sitl.close()
