"""`vista-edge bag info PATH`: what a ROS 1 or ROS 2 bag holds, before a run reads it.

One line per topic: name, type, message count and rate (messages over the span of their log
times), marking the topics `--image-topic` and `--groundtruth-topic` take. The rates read those
topics once, decoding nothing. Parsing imports nothing of `rosbags`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from vista_edge.program import PROGRAM, command
from vista_edge.versions import add_version_argument, runtime_lines

COMMAND = command("bag")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=COMMAND, description="Inspect a ROS 1 .bag or a ROS 2 bag folder.")
    add_version_argument(parser, lambda: runtime_lines(PROGRAM))
    commands = parser.add_subparsers(dest="command", required=True, metavar="info")
    info = commands.add_parser("info", help="topics, types, counts and rates")
    info.add_argument("path", type=Path, metavar="PATH", help="a ROS 1 .bag file or a ROS 2 bag folder")
    return parser


def topic_rates(reader: Any, names: list[str]) -> dict[str, float | None]:
    """Messages per second of each topic over the span of its log times (None: fewer than 2 messages)."""
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    connections = [c for c in reader.connections if c.topic in names]
    for connection, log_ns, _ in reader.messages(connections=connections):
        first.setdefault(connection.topic, log_ns)
        last[connection.topic] = log_ns
    counts = {name: info.msgcount for name, info in reader.topics.items()}
    rates: dict[str, float | None] = {}
    for name in names:
        span = last.get(name, 0) - first.get(name, 0)
        rates[name] = (counts[name] - 1) / (span * 1e-9) if counts[name] > 1 and span > 0 else None
    return rates


def info_lines(path: Path) -> list[str]:
    from runtime.sources.ros_groundtruth import GROUNDTRUTH_TYPES
    from runtime.sources.rosbag import open_reader, topics

    reader = open_reader(path, "bag info")
    try:
        infos = topics(reader)
        rates = topic_rates(reader, [t.name for t in infos if t.is_image or t.msgtype in GROUNDTRUTH_TYPES])
        kind = "ROS 1" if path.suffix == ".bag" else "ROS 2"
        lines = [f"{path}: {kind}, {reader.message_count} messages over {reader.duration * 1e-9:.2f} s"]
    finally:
        reader.close()
    width = max(len(t.name) for t in infos)
    type_width = max(len(t.msgtype) for t in infos)
    for topic in infos:
        rate = rates.get(topic.name)
        shown = f"{rate:7.2f} Hz" if rate is not None else " " * 10
        trajectory = topic.msgtype in GROUNDTRUTH_TYPES and not topic.name.endswith("tf_static")
        use = "--image-topic" if topic.is_image else "--groundtruth-topic" if trajectory else ""
        lines.append(
            f"  {topic.name:<{width}}  {topic.msgtype:<{type_width}}  {topic.count:>7}  {shown}  {use}".rstrip()
        )
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    print("\n".join(info_lines(args.path)))
    return 0
