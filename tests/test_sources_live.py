"""Live sources without hardware: realtime pacing and dropping, the V4L2 grabber on a fake driver."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from runtime.sources.base import Frame
from runtime.sources.capture_thread import LatestFrameSlot
from runtime.sources.realtime import RealtimeSource
from runtime.sources.v4l2 import CameraRequest, V4L2Source, capture_time_ns, check_mode, open_capture
from vista_edge.errors import CameraError, ConfigError

RATE_HZ = 50.0


class RecordedFrames:
    """A recorded source of `count` small frames at RATE_HZ, recording clock from 5 s."""

    name = "synthetic"

    def __init__(self, count: int) -> None:
        self.count = count
        self.closed = False

    def __iter__(self):
        for k in range(self.count):
            yield Frame(
                rgb=np.full((48, 64, 3), k % 256, np.uint8),
                timestamp_ns=5_000_000_000 + round(k / RATE_HZ * 1e9),
                seq=k,
            )

    def expected_frames(self):
        return self.count

    def close(self):
        self.closed = True


def test_realtime_stamps_frames_with_the_host_monotonic_clock():
    start = time.monotonic_ns()
    source = RealtimeSource(RecordedFrames(5), speed=10.0)
    frames = list(source)
    source.close()
    stamps = np.array([f.timestamp_ns for f in frames])
    assert stamps[0] >= start and np.all(np.diff(stamps) > 0) and stamps[-1] <= time.monotonic_ns()


class WatchedFrames(RecordedFrames):
    """Recorded frames that count how far the replay has read: a frame is read only once the one before is out."""

    def __init__(self, count: int) -> None:
        super().__init__(count)
        self.read = 0
        self.changed = threading.Condition()

    def __iter__(self):
        for frame in super().__iter__():
            with self.changed:
                self.read += 1
                self.changed.notify_all()
            yield frame
        with self.changed:
            self.read = self.count + 1
            self.changed.notify_all()


class SimulatedClock:
    """Host time that moves only when the replay sleeps: pacing is checked exactly, whatever the machine's load.

    Each sleep also waits (in real time) until the consumer has taken every frame put so far, so a
    consumer that keeps up in simulated time is never outrun by a thread the machine runs faster."""

    def __init__(self, inner: WatchedFrames, taken: list, start_ns: int = 1_000_000_000) -> None:
        self.inner, self.taken = inner, taken
        self.now_ns = start_ns

    def clock(self) -> int:
        return self.now_ns

    def sleep(self, seconds: float) -> None:
        self.now_ns += round(seconds * 1e9)
        deadline = time.monotonic() + 30
        while len(self.taken) < self.inner.read - 1 and time.monotonic() < deadline:
            time.sleep(0.001)


def test_realtime_replays_at_the_recorded_rate_with_host_timestamps():
    inner, frames = WatchedFrames(25), []
    host = SimulatedClock(inner, frames)
    source = RealtimeSource(inner, clock=host.clock, sleep=host.sleep)
    for frame in source:
        frames.append(frame)  # the clock sees each take
    source.close()
    assert [f.seq for f in frames] == list(range(25)) and source.dropped == 0
    stamps = np.array([f.timestamp_ns for f in frames])
    assert stamps[0] == 1_000_000_000 and stamps[-1] - stamps[0] == round(24 / RATE_HZ * 1e9)
    assert np.all(np.diff(stamps) == round(1e9 / RATE_HZ))  # each frame at its recorded instant, host clock
    assert [f.source_ns for f in frames] == [5_000_000_000 + round(k / RATE_HZ * 1e9) for k in range(25)]
    assert source.inner.closed


def test_a_slow_consumer_gets_the_newest_frame_and_the_rest_are_dropped():
    inner = WatchedFrames(40)
    source = RealtimeSource(inner, speed=1000.0)
    seen = []
    for frame in source:
        seen.append(frame.seq)
        with inner.changed:  # slower than the camera by construction: three more frames are out before the next take
            inner.changed.wait_for(lambda seq=frame.seq: inner.read > seq + 4, timeout=30)
    source.close()
    assert seen[-1] == 39 and seen == sorted(seen)  # the newest frame is never lost, order is kept
    assert np.all(np.diff(seen)[:-1] >= 3) and len(seen) <= 14
    assert source.dropped == 40 - len(seen)


def test_realtime_speed_must_be_positive():
    with pytest.raises(ConfigError, match="realtime-speed"):
        RealtimeSource(RecordedFrames(1), speed=0)


def test_slot_reraises_a_capture_error_in_the_consumer():
    slot = LatestFrameSlot()
    slot.finish(CameraError("camera unplugged"))
    with pytest.raises(CameraError, match="unplugged"):
        slot.take(timeout_s=0.1)


def test_missing_camera_is_a_clear_camera_error():
    with pytest.raises(CameraError, match="does not exist"):
        open_capture(CameraRequest("/dev/video_vista_absent"))


def test_kernel_timestamps_are_used_when_on_the_host_clock():
    host = time.monotonic_ns()
    assert capture_time_ns(0.0, host) == host
    assert capture_time_ns((host - 5_000_000) / 1e6, host) == pytest.approx(host - 5_000_000, abs=1000)
    assert capture_time_ns(12.0, host) == host  # a stamp from another clock


class FakeCapture:
    """A V4L2 driver stand-in: frames at ~200 Hz, an unplug after `unplug_after` reads."""

    def __init__(self, unplug_after: int | None = None, width: int = 640) -> None:
        self.reads = 0
        self.unplug_after = unplug_after
        self.width = width
        self.released = False

    def read(self):
        time.sleep(0.005)
        self.reads += 1
        if self.unplug_after is not None and self.reads > self.unplug_after:
            return False, None
        return True, np.full((48, 64, 3), self.reads % 256, np.uint8)

    def get(self, prop):
        values = {
            cv2.CAP_PROP_POS_MSEC: time.monotonic_ns() / 1e6,
            cv2.CAP_PROP_FRAME_WIDTH: self.width,
            cv2.CAP_PROP_FRAME_HEIGHT: 480,
            cv2.CAP_PROP_FPS: 30.0,
            cv2.CAP_PROP_FOURCC: cv2.VideoWriter_fourcc(*"MJPG"),
        }
        return values[prop]

    def release(self):
        self.released = True


def test_check_mode_reports_what_the_driver_did_not_take():
    assert check_mode(FakeCapture(), CameraRequest("0")) == []
    warnings = check_mode(FakeCapture(width=320), CameraRequest("0"))
    assert len(warnings) == 1 and "320x480" in warnings[0]


def test_grabber_hands_over_latest_frames_and_reconnects_after_an_unplug(capsys, channel):
    captures = [FakeCapture(unplug_after=20), FakeCapture()]
    opened = []

    def opener(request):
        if not captures:
            raise CameraError("gone")
        opened.append(captures.pop(0))
        return opened[-1]

    source = V4L2Source(CameraRequest("0"), opener=opener)
    seen = []
    stop_at = time.monotonic() + 5.0

    def consume():
        for frame in source:
            seen.append(frame)
            time.sleep(0.02)  # slower than the 200 Hz driver: drops
            if (source.reconnects and len(seen) > 30) or time.monotonic() > stop_at:
                return

    consumer = threading.Thread(target=consume)
    consumer.start()
    consumer.join(timeout=10)
    source.close()
    assert source.reconnects == 1 and opened[0].released
    assert source.dropped > 0
    assert np.all(np.diff([f.timestamp_ns for f in seen]) > 0) and np.all(np.diff([f.seq for f in seen]) > 0)
    err = capsys.readouterr().err
    assert "stopped delivering frames; reconnecting" in err and "is back" in err


# -- DepthAI: the host back of the pipeline runs without a device -------------------------


def write_test_video(path, frames: int = 45) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    for k in range(frames):
        image = np.zeros((240, 320, 3), np.uint8)
        image[..., 0], image[..., 1], image[..., 2] = 200, (k * 5) % 256, 20  # strong red, little blue
        writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    writer.release()


def test_oak_replay_runs_sync_imagemanip_and_the_threaded_host_node(tmp_path):
    pytest.importorskip("depthai")
    from runtime.sources.depthai_source import DepthAISource, OakRequest

    video = tmp_path / "oak.avi"
    write_test_video(video)
    source = DepthAISource(OakRequest(160, 120, 30.0, depth=False, replay_video=video))
    start = time.monotonic_ns()
    frames = list(source)
    source.close()
    assert len(frames) + source.dropped >= 40
    assert {f.rgb.shape for f in frames} == {(120, 160, 3)}  # resized by ImageManip on the host
    assert [f.seq for f in frames] == list(range(len(frames)))
    stamps = np.array([f.timestamp_ns for f in frames])
    assert np.all(np.diff(stamps) > 0) and abs(stamps[0] - start) < 5e9  # host monotonic clock
    first = frames[0].rgb.astype(float)
    assert first[..., 0].mean() > 170 and first[..., 2].mean() < 50  # RGB order, not BGR


def test_oak_depth_and_timestamp_conversions():
    import datetime

    from runtime.sources.depthai_source import depth_metres, timestamp_ns

    depth = depth_metres(np.array([[0, 1500], [65535, 250]], np.uint16))
    assert np.isnan(depth[0, 0]) and depth[0, 1] == pytest.approx(1.5) and depth[1, 1] == pytest.approx(0.25)
    assert timestamp_ns(datetime.timedelta(seconds=3, microseconds=5)) == 3_000_005_000


def test_oak_missing_is_a_clear_camera_error():
    dai = pytest.importorskip("depthai")
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is attached")
    from runtime.sources.depthai_source import DepthAISource, OakRequest

    with pytest.raises(CameraError, match="no OAK device found"):
        DepthAISource(OakRequest())


def test_oak_device_streams_rgb_depth_and_imu():
    dai = pytest.importorskip("depthai")
    if not dai.Device.getAllAvailableDevices():
        pytest.skip("device-only: no OAK attached")
    from runtime.sources.depthai_source import DepthAISource, OakRequest

    source = DepthAISource(OakRequest(320, 240, 30.0, depth=True))
    frames = []
    for frame in source:
        frames.append(frame)
        if len(frames) == 30:
            break
    source.close()
    assert frames[-1].depth is not None and frames[-1].depth.shape == (240, 320)
    assert frames[-1].intrinsics.shape == (3, 3) and any(f.imu for f in frames)
