"""Command-line options of live operation, added to the `vista-edge` parser.

`add_live_arguments` only declares options (no heavy imports); `live_options` checks them
and returns a frozen `LiveOptions`, with one-line errors naming the fix.
"""

from __future__ import annotations

import argparse
import math

from runtime.live.config import LiveOptions
from runtime.sources.recording import KINDS
from vista_edge.errors import ConfigError


def add_live_arguments(parser: argparse.ArgumentParser) -> None:
    """Add camera, realtime, MAVLink and UDP options to the run parser."""
    live = parser.add_argument_group("live operation (a pose for every frame, streamed to a flight controller)")
    live.add_argument("--camera", metavar="DEV", help="/dev/videoN or an index (V4L2), or 'oak' (DepthAI v3 device)")
    live.add_argument("--camera-size", metavar="WxH", default="640x480", help="requested size (default 640x480)")
    live.add_argument("--camera-fps", metavar="HZ", type=float, default=30.0, help="requested rate (default 30)")
    live.add_argument(
        "--realtime", action="store_true", help="replay a recording (--tum, --rosbag …) at its rate, dropping"
    )
    live.add_argument("--realtime-speed", metavar="X", type=float, default=1.0, help="replay speed factor (default 1)")
    live.add_argument("--mavlink", metavar="LINK", help="/dev/ttyUSB0:921600, udpout:HOST:PORT or udpin:HOST:PORT")
    live.add_argument(
        "--mavlink-messages",
        choices=("odometry", "vision"),
        default="odometry",
        help="ODOMETRY (default) or VISION_POSITION/SPEED_ESTIMATE for older firmware",
    )
    live.add_argument("--mavlink-sysid", metavar="N", type=int, help="our system id (default: the flight controller's)")
    live.add_argument("--gps-origin", metavar="LAT,LON,ALT", help="send SET_GPS_GLOBAL_ORIGIN until it is echoed")
    live.add_argument("--udp-json", metavar="HOST:PORT", help="also stream one JSON object per pose over UDP")
    live.add_argument(
        "--camera-mount", metavar="forward|down|R,P,Y", default="forward", help="camera on the body (default forward)"
    )
    live.add_argument("--camera-lever-arm", metavar="X,Y,Z", default="0,0,0", help="camera position, body FRD, metres")
    live.add_argument("--scale", metavar="M", type=float, help="metres per SLAM unit, when known from elsewhere")
    live.add_argument(
        "--rangefinder-scale", action="store_true", help="metric scale from the FC's downward DISTANCE_SENSOR"
    )
    live.add_argument("--allow-unscaled", action="store_true", help="stream SLAM units to the FC (unsafe)")
    live.add_argument("--no-oak-depth", action="store_true", help="OAK: RGB only, no stereo depth")
    live.add_argument(
        "--level-wait", metavar="S", type=float, default=3.0, help="wait this long for the FC's ATTITUDE (default 3)"
    )
    live.add_argument("--duration", metavar="S", type=float, help="stop after S seconds")
    live.add_argument(
        "--frontend-factory",
        metavar="MODULE:CALLABLE",
        help="your own Frontend (vista_edge.frontend): CALLABLE() is called in the keyframe process instead of --model",
    )


def wants_live(args: argparse.Namespace) -> bool:
    """True when the parsed arguments ask for the live loop (camera or realtime pacing or a pose link)."""
    return bool(
        getattr(args, "camera", None)
        or getattr(args, "realtime", False)
        or getattr(args, "mavlink", None)
        or getattr(args, "udp_json", None)
    )


def _size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    if not sep or not width.isdigit() or not height.isdigit() or int(width) < 64 or int(height) < 64:
        raise ConfigError(f"bad --camera-size {text!r}: use WIDTHxHEIGHT, e.g. 640x480")
    return int(width), int(height)


def _positive(value: float | None, option: str, unit: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ConfigError(f"{option} must be a positive number of {unit}, got {value}")


def _origin(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"bad --gps-origin {text!r}: use LAT,LON,ALT in degrees and metres") from None
    if not math.isfinite(alt):
        raise ConfigError(f"bad --gps-origin {text!r}: the altitude must be a number of metres")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise ConfigError(f"--gps-origin {text!r} is off the globe: latitude in [-90, 90], longitude in [-180, 180]")
    return lat, lon, alt


def live_options(args: argparse.Namespace) -> LiveOptions:
    """Check the live arguments together; ConfigError with the fix when they do not fit."""
    recorded = [name for name in KINDS if getattr(args, name, None)]
    if args.camera and recorded:
        raise ConfigError(f"--camera and --{recorded[0]} both given: use a live camera or a recording, not both")
    if not args.camera and not recorded:
        raise ConfigError("no input: give --camera /dev/video0 (or oak), or a recording with --realtime")
    if recorded and not args.realtime:
        raise ConfigError(f"streaming from --{recorded[0]} needs --realtime (pace it like a camera)")
    if args.camera and args.realtime:
        raise ConfigError("--realtime paces recordings; a --camera is live already: drop --realtime")
    _positive(args.scale, "--scale", "metres per SLAM unit")
    _positive(args.duration, "--duration", "seconds")
    _positive(args.realtime_speed, "--realtime-speed", "times the recorded rate")
    _positive(args.camera_fps, "--camera-fps", "frames per second")
    if not (math.isfinite(args.level_wait) and args.level_wait >= 0):
        raise ConfigError(f"--level-wait must be 0 or more seconds, got {args.level_wait}")
    if args.mavlink_sysid is not None and not 1 <= args.mavlink_sysid <= 255:
        raise ConfigError(f"--mavlink-sysid must be a MAVLink system id, 1 to 255, got {args.mavlink_sysid}")
    if args.rangefinder_scale and not args.mavlink:
        raise ConfigError("--rangefinder-scale reads the flight controller's DISTANCE_SENSOR: it needs --mavlink")
    if args.udp_json:
        from runtime.outputs.udp_json import parse_udp_target

        parse_udp_target(args.udp_json)  # a bad address or port: one line before anything opens
    width, height = _size(args.camera_size)
    options = LiveOptions(
        camera=args.camera,
        width=width,
        height=height,
        fps=args.camera_fps,
        realtime_speed=args.realtime_speed,
        mavlink=args.mavlink,
        mavlink_messages=args.mavlink_messages,
        mavlink_sysid=args.mavlink_sysid,
        gps_origin=_origin(args.gps_origin),
        udp_json=args.udp_json,
        mount=args.camera_mount,
        lever_arm=args.camera_lever_arm,
        scale=args.scale,
        rangefinder_scale=args.rangefinder_scale,
        allow_unscaled=args.allow_unscaled,
        oak_depth=not args.no_oak_depth,
        level_wait_s=args.level_wait,
        duration_s=args.duration,
    )
    if options.mavlink and not options.has_scale_source and not options.allow_unscaled:
        raise ConfigError(
            "a monocular camera has no metric scale and an EKF fed unscaled positions diverges: give --scale M, "
            "--rangefinder-scale, an OAK camera with stereo depth, or --allow-unscaled to stream SLAM units anyway"
        )
    return options
