"""Byte transports for pose links: serial ports, UDP and TCP, with reopen-on-failure.

A flight controller is often powered after the companion computer, and USB serial
adapters get unplugged in flight tests: a link that is down is reopened every
`retry_s` seconds and reported on stderr once per outage, never raised into the frame loop.
"""

from __future__ import annotations

import contextlib
import logging
import select
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from vista_edge.errors import LinkError

log = logging.getLogger(__name__)

DEFAULT_BAUD = 921600
RETRY_S = 1.0
# A TCP write that cannot go out within this is a dead link (the sender must not stall on it).
WRITE_TIMEOUT_S = 0.2


@dataclass(frozen=True)
class Endpoint:
    """A parsed link address: kind is 'serial', 'udpout', 'udpin', 'tcp' (we connect) or 'tcpin' (we listen)."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


USAGE = "use /dev/ttyUSB0:921600, udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT"
LISTENING = ("udpin", "tcpin")


def parse_endpoint(text: str) -> Endpoint:
    """`/dev/ttyUSB0:921600`, `/dev/ttyACM0`, `udpout:`, `udpin:`, `tcp:` or `tcpin:` `host:port` -> Endpoint."""
    if text.startswith(("udpout:", "udpin:", "udp:", "tcp:", "tcpin:")):
        kind, _, rest = text.partition(":")
        host, sep, port_text = rest.rpartition(":")
        if not sep or not port_text.isdigit() or not 0 < int(port_text) < 65536:
            raise LinkError(f"bad {kind[:3].upper()} link address {text!r}: {USAGE}")
        kind = "udpin" if kind == "udp" else kind
        return Endpoint(kind=kind, host=host or ("0.0.0.0" if kind in LISTENING else "127.0.0.1"), port=int(port_text))
    device, sep, baud_text = text.rpartition(":")
    if not sep:
        return Endpoint(kind="serial", device=text)
    if not baud_text.isdigit() or int(baud_text) <= 0:
        raise LinkError(f"bad baud rate in {text!r}: {USAGE}")
    return Endpoint(kind="serial", device=device, baud=int(baud_text))


class Transport(Protocol):
    def write(self, data: bytes) -> None: ...

    def read(self, timeout_s: float) -> bytes: ...

    def close(self) -> None: ...


class SerialTransport:
    """A serial port through pyserial; writes time out rather than block the sender forever."""

    def __init__(self, endpoint: Endpoint) -> None:
        import serial

        self._serial_error = serial.SerialException
        self._port = serial.Serial(endpoint.device, endpoint.baud, timeout=0.05, write_timeout=0.2, exclusive=True)

    def write(self, data: bytes) -> None:
        try:
            self._port.write(data)
        except (self._serial_error, TypeError, ValueError) as err:  # Type/ValueError: closed by the other thread
            raise OSError(str(err)) from err

    def read(self, timeout_s: float) -> bytes:
        try:
            self._port.timeout = timeout_s
            return self._port.read(max(1, self._port.in_waiting))
        except (self._serial_error, TypeError, ValueError) as err:  # Type/ValueError: closed by the other thread
            raise OSError(str(err)) from err

    def close(self) -> None:
        self._port.close()


class UdpTransport:
    """UDP both ways: `udpout` sends to a fixed address, `udpin` binds and answers its peers."""

    def __init__(self, endpoint: Endpoint) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._peers: list[tuple[str, int]] = []
        if endpoint.kind == "udpin":
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._sock.bind((endpoint.host, endpoint.port))
        else:
            self._peers = [(socket.gethostbyname(endpoint.host), endpoint.port)]
        self._listening = endpoint.kind == "udpin"

    def write(self, data: bytes) -> None:
        for peer in self._peers:
            # Nobody listening yet, or a full buffer: drop this datagram, as UDP does.
            with contextlib.suppress(ConnectionRefusedError, BlockingIOError):
                self._sock.sendto(data, peer)

    def read(self, timeout_s: float) -> bytes:
        self._sock.settimeout(timeout_s)
        try:
            data, peer = self._sock.recvfrom(65535)
        except (TimeoutError, ConnectionRefusedError):
            return b""
        if self._listening and peer not in self._peers:
            self._peers.append(peer)
        return data

    def close(self) -> None:
        self._sock.close()


class TcpTransport:
    """A TCP client (`tcp:`): the peer closing the connection is a failure, so the link reconnects."""

    def __init__(self, endpoint: Endpoint) -> None:
        self._sock = socket.create_connection((endpoint.host, endpoint.port), timeout=1.0)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def write(self, data: bytes) -> None:
        self._sock.settimeout(WRITE_TIMEOUT_S)
        self._sock.sendall(data)

    def read(self, timeout_s: float) -> bytes:
        return _receive(self._sock, timeout_s)

    def close(self) -> None:
        self._sock.close()


class TcpServerTransport:
    """A TCP server (`tcpin:`) for one peer at a time; a newer connection replaces the old one."""

    def __init__(self, endpoint: Endpoint) -> None:
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind((endpoint.host, endpoint.port))
        self._listener.listen(1)
        self._peer: socket.socket | None = None

    def write(self, data: bytes) -> None:
        peer = self._peer
        if peer is None:
            return  # nobody connected yet: dropped, like a UDP datagram
        try:
            peer.settimeout(WRITE_TIMEOUT_S)
            peer.sendall(data)
        except OSError:
            self._drop(peer)

    def read(self, timeout_s: float) -> bytes:
        ready, _, _ = select.select([self._listener], [], [], 0 if self._peer is not None else timeout_s)
        if ready:
            newer, _ = self._listener.accept()
            newer.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._peer is not None:
                self._drop(self._peer)
            self._peer = newer
        peer = self._peer
        if peer is None:
            return b""
        try:
            return _receive(peer, timeout_s)
        except OSError:
            self._drop(peer)
            return b""

    def _drop(self, peer: socket.socket) -> None:
        if self._peer is peer:
            self._peer = None
        with contextlib.suppress(OSError):
            peer.close()

    def close(self) -> None:
        if self._peer is not None:
            self._drop(self._peer)
        self._listener.close()


def _receive(sock: socket.socket, timeout_s: float) -> bytes:
    """Bytes within timeout_s (b"" if none); a connection the peer closed raises OSError."""
    ready, _, _ = select.select([sock], [], [], timeout_s)
    if not ready:
        return b""
    data = sock.recv(65536)
    if not data:
        raise ConnectionResetError("connection closed by the peer")
    return data


TRANSPORTS: dict[str, Callable[[Endpoint], Transport]] = {
    "serial": SerialTransport,
    "udpout": UdpTransport,
    "udpin": UdpTransport,
    "tcp": TcpTransport,
    "tcpin": TcpServerTransport,
}


def open_transport(endpoint: Endpoint) -> Transport:
    return TRANSPORTS[endpoint.kind](endpoint)


class ReopeningLink:
    """A transport that reopens itself after failures; reads and writes never raise.

    `write` returns False while the link is down. Thread-safe: one lock serialises writes,
    reads run without it (serial ports and sockets allow one reader beside one writer).
    """

    def __init__(
        self,
        endpoint: Endpoint,
        opener: Callable[[Endpoint], Transport] = open_transport,
        retry_s: float = RETRY_S,
        label: str = "link",
    ) -> None:
        self.endpoint = endpoint
        self._opener = opener
        self._retry_s = retry_s
        self._label = label
        self._transport: Transport | None = None
        self._next_try = 0.0
        self._down_reported = False
        self._lock = threading.Lock()
        self._write_lock = threading.Lock()
        self.outages = 0
        self._ensure_open()

    @property
    def is_up(self) -> bool:
        return self._transport is not None

    def _ensure_open(self) -> Transport | None:
        with self._lock:
            if self._transport is not None:
                return self._transport
            now = time.monotonic()
            if now < self._next_try:
                return None
            self._next_try = now + self._retry_s
            try:
                self._transport = self._opener(self.endpoint)
            except (OSError, ValueError) as err:
                self._report_down(f"cannot open {self.endpoint} ({err})")
                return None
            if self._down_reported:
                log.info(f"{self._label}: {self.endpoint} is back")
            self._down_reported = False
            return self._transport

    def _report_down(self, why: str) -> None:
        if not self._down_reported:
            self.outages += 1
            log.warning(
                f"{self._label}: {why}; retrying every {self._retry_s:g} s "
                "(check the cable, the port name and that no other program holds it)"
            )
        self._down_reported = True

    def _fail(self, transport: Transport, err: OSError) -> None:
        with self._lock:
            if self._transport is transport:
                self._transport = None
                self._next_try = time.monotonic() + self._retry_s
                with contextlib.suppress(OSError):
                    transport.close()
                self._report_down(f"{self.endpoint} failed ({err})")

    def write(self, data: bytes) -> bool:
        transport = self._ensure_open()
        if transport is None:
            return False
        with self._write_lock:
            try:
                transport.write(data)
            except OSError as err:
                self._fail(transport, err)
                return False
        return True

    def read(self, timeout_s: float) -> bytes:
        transport = self._ensure_open()
        if transport is None:
            time.sleep(timeout_s)
            return b""
        try:
            return transport.read(timeout_s)
        except OSError as err:
            self._fail(transport, err)
            return b""

    def close(self) -> None:
        with self._lock:
            transport, self._transport = self._transport, None
            self._next_try = float("inf")
        if transport is not None:
            with contextlib.suppress(OSError):
                transport.close()


def require_endpoint(text: str) -> Endpoint:
    """Parse and check what can be checked before opening (the UDP host resolves)."""
    endpoint = parse_endpoint(text)
    if endpoint.kind in ("udpout", "tcp"):
        try:
            socket.gethostbyname(endpoint.host)
        except OSError as err:
            raise LinkError(
                f"cannot resolve host {endpoint.host!r} of {text!r} ({err}): give an IP address or a known name"
            ) from None
    return endpoint
