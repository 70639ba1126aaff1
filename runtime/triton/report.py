"""The one line a run prints about its Triton server (from the `remote` block of summary.json)."""

from __future__ import annotations


def remote_line(remote: dict) -> str:
    """`remote: triton://h:p fp32, 412 calls, median 31.2 ms (p99 80.1), 0.95 MB up / 3.4 MB down per keyframe, …`."""
    parts = [f"remote: {remote['server']} {remote['wire']}, {remote['calls']} calls"]
    if remote["latency_ms_median"] is not None:
        parts.append(f"median {remote['latency_ms_median']:.1f} ms (p99 {remote['latency_ms_p99']:.1f})")
    if remote["bytes_up_per_keyframe"] is not None:
        up, down = remote["bytes_up_per_keyframe"] / 1e6, remote["bytes_down_per_keyframe"] / 1e6
        parts.append(f"{up:.2f} MB up / {down:.2f} MB down per keyframe")
    parts.append(f"{remote['outages']} outages ({remote['outage_seconds']:.1f} s, {remote['local_calls']} local calls)")
    return ", ".join(parts)
