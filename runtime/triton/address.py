"""`--frontend triton://HOST:PORT[?wire=fp16&timeout=S&retry=S]`: where the robot's network runs.

Parsed at start-up, before anything opens, into a frozen `TritonAddress`; a bad one is one
ConfigError line naming the form. Imports nothing heavy.
"""

from __future__ import annotations

from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from vista_edge.errors import ConfigError

SCHEME = "triton"
FORM = "triton://HOST:PORT[?wire=fp16&timeout=S&retry=S]"


@dataclass(frozen=True)
class TritonAddress:
    """A Triton gRPC endpoint and how to use it.

    `wire`: fp32 (exact, the default) or fp16 (half the bytes of tokens and pointmaps); `timeout_s`:
    the limit of one call; `retry_s`: how often a server that failed is tried again.
    """

    host: str
    port: int
    wire: str = "fp32"
    timeout_s: float = 10.0
    retry_s: float = 1.0

    @property
    def target(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"

    def __str__(self) -> str:
        return f"{SCHEME}://{self.target}"


def is_remote(text: str | None) -> bool:
    return bool(text) and str(text).startswith(f"{SCHEME}:")


def _seconds(query: dict[str, list[str]], key: str, default: float, text: str) -> float:
    if key not in query:
        return default
    try:
        value = float(query[key][-1])
    except ValueError:
        value = -1.0
    if not value > 0:
        raise ConfigError(f"bad --frontend {text!r}: {key} must be a positive number of seconds ({FORM})")
    return value


def parse_address(text: str) -> TritonAddress:
    """`triton://HOST:PORT?...` -> TritonAddress; one ConfigError line otherwise."""
    parts = urlsplit(text)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != SCHEME or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise ConfigError(f"bad --frontend {text!r}: use {FORM}")
    query = parse_qs(parts.query, keep_blank_values=True)
    unknown = sorted(set(query) - {"wire", "timeout", "retry"})
    if unknown:
        raise ConfigError(f"bad --frontend {text!r}: unknown option {unknown[0]!r} (options: wire, timeout, retry)")
    wire = query.get("wire", ["fp32"])[-1]
    if wire not in ("fp32", "fp16"):
        raise ConfigError(f"bad --frontend {text!r}: wire must be fp32 or fp16")
    return TritonAddress(
        host=parts.hostname,
        port=port,
        wire=wire,
        timeout_s=_seconds(query, "timeout", 10.0, text),
        retry_s=_seconds(query, "retry", 1.0, text),
    )
