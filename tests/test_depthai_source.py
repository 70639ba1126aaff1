"""DepthAI 3.x idioms of the OAK source, checked against the installed depthai without a device."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

dai = pytest.importorskip("depthai")

from runtime.sources import depthai_source  # noqa: E402
from runtime.sources.depthai_source import DepthAISource, OakRequest  # noqa: E402


def test_link_loss_errors_are_the_ones_depthai_raises():
    assert depthai_source.is_link_loss(dai, dai.XLinkError("X_LINK_ERROR"))
    assert depthai_source.is_link_loss(dai, RuntimeError("No available devices"))  # rebuilding while unplugged
    assert not depthai_source.is_link_loss(dai, RuntimeError("StereoDepth: invalid configuration"))


class FakeDevicePipeline:
    """Stands in for a started device pipeline: runs until stopped, reports a USB3 link."""

    def __init__(self, started: threading.Event) -> None:
        self._started = started
        self.stopped = False

    def getDefaultDevice(self):
        return SimpleNamespace(getUsbSpeed=lambda: SimpleNamespace(name="SUPER"))

    def start(self) -> None:
        self._started.set()

    def isRunning(self) -> bool:
        return not self.stopped

    def stop(self) -> None:
        self.stopped = True


def test_an_unplugged_oak_is_retried_until_it_is_back(monkeypatch, capsys, channel):
    monkeypatch.setattr(depthai_source, "RECONNECT_S", 0.01)
    monkeypatch.setattr(dai.Device, "getAllAvailableDevices", staticmethod(lambda: ["oak"]))
    started = threading.Event()
    outcomes = [dai.XLinkError("X_LINK_ERROR"), *[RuntimeError("No available devices")] * 4]

    def build(dai_module, request, slot):
        if outcomes:
            raise outcomes.pop(0)
        return FakeDevicePipeline(started), None

    monkeypatch.setattr(depthai_source, "build_pipeline", build)
    source = DepthAISource(OakRequest())
    thread = threading.Thread(target=lambda: list(source), daemon=True)
    thread.start()
    assert started.wait(5.0), "the source gave up before the device came back"
    source.close()
    thread.join(5.0)
    assert source.reconnects == 5
    err = capsys.readouterr().err
    assert err.count("OAK link lost") == 1 and "OAK is back" in err


def test_a_real_pipeline_failure_is_a_camera_error(monkeypatch):
    monkeypatch.setattr(dai.Device, "getAllAvailableDevices", staticmethod(lambda: ["oak"]))

    def build(dai_module, request, slot):
        raise RuntimeError("StereoDepth: invalid configuration")

    monkeypatch.setattr(depthai_source, "build_pipeline", build)
    source = DepthAISource(OakRequest())
    with pytest.raises(Exception, match="OAK pipeline failed: StereoDepth") as caught:
        list(source)
    assert type(caught.value).__name__ == "CameraError"


def test_the_host_node_stops_on_the_queue_exception_of_a_closed_queue():
    pipeline = dai.Pipeline(False)
    sink = pipeline.create(depthai_source.make_frame_sink(dai))

    def closed_queue():
        raise dai.MessageQueue.QueueException("queue closed")

    sink.frames = SimpleNamespace(get=closed_queue)
    sink.isRunning = lambda: True
    sink.run()  # returns instead of raising out of the node's thread


def test_imu_samples_are_rotated_into_the_camera_frame():
    cam_R_imu = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    calibration = SimpleNamespace(
        getImuToCameraExtrinsics=lambda socket, spec: [[*row, 0.0] for row in cam_R_imu.tolist()] + [[0, 0, 0, 1]]
    )
    rotation = depthai_source.camera_rotation_from_imu(calibration, dai)
    np.testing.assert_array_equal(rotation, cam_R_imu)
    stamp = SimpleNamespace(getTimestamp=lambda: __import__("datetime").timedelta(seconds=1))
    packet = SimpleNamespace(
        acceleroMeter=SimpleNamespace(x=9.81, y=0.0, z=0.0, **vars(stamp)),
        gyroscope=SimpleNamespace(x=0.0, y=0.5, z=0.0),
    )
    (sample,) = depthai_source.imu_samples([SimpleNamespace(packets=[packet])], rotation)
    np.testing.assert_allclose(sample.accel, [0.0, 9.81, 0.0])
    np.testing.assert_allclose(sample.gyro, [-0.5, 0.0, 0.0])


class LinkRecorder:
    """A fake pipeline that records which output is linked to which input, by name."""

    def __init__(self, platform) -> None:
        self.links: list[tuple[str, str]] = []
        self._platform = platform

    def getDefaultDevice(self):
        return SimpleNamespace(getPlatform=lambda: self._platform)

    def create(self, node_type):
        name = node_type.__name__
        recorder = self

        class Port:
            def __init__(self, label: str) -> None:
                self.label = label

            def link(self, other) -> None:
                recorder.links.append((self.label, other.label))

        class Node:
            def build(self, socket):
                self.socket = socket
                return self

            def requestOutput(self, *args, **kwargs):
                return Port(f"{name}.out")

            def __getattr__(self, attribute):
                return Port(f"{name}.{attribute}")

        return Node()


@pytest.mark.parametrize(
    ("platform", "expected"),
    [
        (dai.Platform.RVC2, {("rgb", "StereoDepth.inputAlignTo")}),
        (dai.Platform.RVC4, {("StereoDepth.depth", "ImageAlign.input"), ("rgb", "ImageAlign.inputAlignTo")}),
    ],
)
def test_depth_is_aligned_to_the_rgb_output_the_v3_way(platform, expected):
    recorder = LinkRecorder(platform)
    rgb = SimpleNamespace(label="rgb", link=lambda other: recorder.links.append(("rgb", other.label)))
    aligned = depthai_source.aligned_depth(dai, recorder, rgb, 30.0)
    assert expected <= set(recorder.links)
    assert ("Camera.out", "StereoDepth.left") in recorder.links and (
        "Camera.out",
        "StereoDepth.right",
    ) in recorder.links
    assert aligned.label == ("ImageAlign.outputAligned" if platform == dai.Platform.RVC4 else "StereoDepth.depth")


def test_replay_crops_like_the_device_path(tmp_path):
    video = tmp_path / "stripes.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (320, 240))
    image = np.full((240, 320, 3), 128, np.uint8)
    image[:, :40] = (255, 0, 0)  # BGR blue bands outside the centred 240 x 240 square
    image[:, 280:] = (255, 0, 0)
    for _ in range(20):
        writer.write(image)
    writer.release()
    source = DepthAISource(OakRequest(120, 120, 30.0, depth=False, replay_video=video))
    start = time.monotonic()
    frames = list(source)
    source.close()
    assert frames and time.monotonic() - start < 30
    rgb = frames[-1].rgb.astype(float)
    assert rgb.shape == (120, 120, 3)
    assert abs(rgb[:, :5, 2].mean() - 128) < 20  # no blue at the edges: cropped, not stretched
    assert frames[-1].intrinsics is None  # a video carries no calibration


def test_intrinsics_follow_the_crop_and_scale_of_the_produced_image():
    sensor_K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]
    transformation = dai.ImgTransformation(640, 480, sensor_K)
    transformation.addCrop(80, 0, 480, 480)  # what a square CROP output does on the device
    transformation.addScale(0.5, 0.5)
    image = dai.ImgFrame()
    image.setTransformation(transformation)
    np.testing.assert_allclose(
        depthai_source.frame_intrinsics(image), [[250.0, 0.0, 120.0], [0.0, 250.0, 120.0], [0.0, 0.0, 1.0]]
    )
