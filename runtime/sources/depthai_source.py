"""An OAK camera through DepthAI v3 (`--camera oak`, extra `depthai`).

The pipeline has a device front and a host back. Front: RGB requested small on the device
(the network only needs 224 x 224; centre-cropped, `ImgResizeMode.CROP`), optional stereo
depth aligned to that RGB output (the metric-scale source: the v3 idiom links the RGB output
to `StereoDepth.inputAlignTo` on RVC2, through an `ImageAlign` node on RVC4) and the IMU
(start-frame levelling), its samples rotated into the RGB camera's frame with the device
calibration (`getImuToCameraExtrinsics`). Back, on the host: `Sync` pairs RGB with depth, and
`FrameSink` (a ThreadedHostNode) turns each group into a `Frame` in a one-frame slot, the
frame loop always taking the newest; intrinsics come from each image's own
`ImgFrame.getTransformation()` (the crop and scale actually applied). Device timestamps are
synced to the host's monotonic clock by DepthAI. A USB2 link is warned about; after a link
loss (`dai.XLinkError`: unplugged, brown-out; "No available devices" while it is away) the
pipeline is rebuilt every second until the device is back.

`replay_video` swaps the device front for `ReplayVideo` (centre-cropped like the device
path), so the host back runs (and is tested) without a device.
"""

from __future__ import annotations

import datetime
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from runtime.sources.base import Frame, ImuSample
from runtime.sources.capture_thread import CaptureThreadSource, LatestFrameSlot
from vista_edge.errors import CameraError

log = logging.getLogger(__name__)

RECONNECT_S = 1.0
STEREO_SIZE = (640, 400)
IMU_RATE_HZ = 100
SYNC_THRESHOLD = datetime.timedelta(milliseconds=20)
SLOW_USB = ("LOW", "FULL", "HIGH")  # HIGH is USB2's 480 Mbit/s
# What DepthAI raises while the device is gone, besides dai.XLinkError: the rebuilt pipeline finds none.
LINK_LOSS_TEXTS = ("X_LINK", "No available devices", "Device already closed")


@dataclass(frozen=True)
class OakRequest:
    width: int = 640
    height: int = 480
    fps: float = 30.0
    depth: bool = True
    replay_video: Path | None = None


def import_depthai() -> Any:
    try:
        import depthai
    except ImportError:
        raise CameraError("--camera oak needs DepthAI v3: pip install 'vista-edge[depthai]'") from None
    return depthai


def timestamp_ns(delta: datetime.timedelta) -> int:
    """DepthAI's host-synced steady-clock timestamp (a timedelta) -> monotonic ns."""
    return (delta // datetime.timedelta(microseconds=1)) * 1000


def depth_metres(depth_mm: np.ndarray) -> np.ndarray:
    """RAW16 stereo depth in millimetres (0 = no measurement) -> float32 metres, NaN where missing."""
    metres = depth_mm.astype(np.float32) * np.float32(1e-3)
    metres[depth_mm == 0] = np.nan
    return metres


def imu_samples(packets: list[Any], cam_R_imu: np.ndarray) -> tuple[ImuSample, ...]:
    """IMUData messages -> samples in the RGB camera's frame (accelerometer time), in arrival order."""
    samples = []
    for message in packets:
        for packet in message.packets:
            accel, gyro = packet.acceleroMeter, packet.gyroscope
            samples.append(
                ImuSample(
                    timestamp_ns=timestamp_ns(accel.getTimestamp()),
                    gyro=cam_R_imu @ np.array([gyro.x, gyro.y, gyro.z]),
                    accel=cam_R_imu @ np.array([accel.x, accel.y, accel.z]),
                )
            )
    return tuple(samples)


def camera_rotation_from_imu(calibration: Any, dai: Any) -> np.ndarray:
    """cam_R_imu of the RGB camera from the device's calibration (the IMU is mounted rotated on most OAKs)."""
    extrinsics = np.array(calibration.getImuToCameraExtrinsics(dai.CameraBoardSocket.CAM_A, True), dtype=np.float64)
    return extrinsics[:3, :3]


def frame_intrinsics(image: Any) -> np.ndarray | None:
    """K of the image as produced (after the device's crop and scale), None when it carries no calibration."""
    transformation = image.getTransformation()
    if not transformation.isValid() or np.allclose(transformation.getSourceIntrinsicMatrix(), np.eye(3)):
        return None  # a replayed video: DepthAI starts it from an identity K
    return np.array(transformation.getIntrinsicMatrix(), dtype=np.float64)


def is_link_loss(dai: Any, err: BaseException) -> bool:
    """True for the errors of a device that went away and may come back (retried), False for real failures."""
    return isinstance(err, dai.XLinkError) or any(text in str(err) for text in LINK_LOSS_TEXTS)


def make_frame_sink(dai: Any) -> type:
    """The ThreadedHostNode class (built lazily: it subclasses a depthai type)."""

    class FrameSink(dai.node.ThreadedHostNode):
        """Host node: synced RGB (+ depth) groups and IMU packets -> `Frame`s in a slot."""

        def __init__(self) -> None:
            super().__init__()
            self.frames = self.createInput()
            self.frames.setBlocking(False)
            self.frames.setMaxSize(1)
            self.imu = self.createInput()
            self.imu.setBlocking(False)
            self.imu.setMaxSize(50)
            self.slot: LatestFrameSlot | None = None
            self.cam_R_imu = np.eye(3)
            self.seq = 0

        def run(self) -> None:
            while self.isRunning():
                try:
                    group = self.frames.get()
                except dai.MessageQueue.QueueException:
                    return  # the pipeline stopped: the queue was closed
                self.slot.put(self.to_frame(group, self.imu.tryGetAll() if self.imu.isConnected() else []))

        def to_frame(self, group: Any, imu: list[Any]) -> Frame:
            rgb_msg = group["rgb"]
            rgb = np.ascontiguousarray(rgb_msg.getCvFrame()[..., ::-1])  # BGR888i -> RGB
            depth = depth_metres(group["depth"].getFrame()) if "depth" in group.getMessageNames() else None
            frame = Frame(
                rgb=rgb,
                timestamp_ns=timestamp_ns(rgb_msg.getTimestamp()),
                seq=self.seq,
                depth=depth,
                imu=imu_samples(imu, self.cam_R_imu),
                intrinsics=frame_intrinsics(rgb_msg),
            )
            self.seq += 1
            return frame

    return FrameSink


def build_pipeline(dai: Any, request: OakRequest, slot: LatestFrameSlot) -> tuple[Any, Any]:
    """(pipeline, its FrameSink) for the device or, with `replay_video`, for the host alone."""
    pipeline = dai.Pipeline(False) if request.replay_video is not None else dai.Pipeline()
    size = (request.width, request.height)
    sync = pipeline.create(dai.node.Sync)
    sync.setRunOnHost(True)
    sync.setSyncThreshold(SYNC_THRESHOLD)
    sink = pipeline.create(make_frame_sink(dai))
    sink.slot = slot
    if request.replay_video is not None:
        replay = pipeline.create(dai.node.ReplayVideo)
        replay.setReplayVideoFile(str(request.replay_video))
        replay.setOutFrameType(dai.ImgFrame.Type.BGR888i)
        replay.setLoop(False)
        replay.setFps(request.fps)
        manip = pipeline.create(dai.node.ImageManip)
        manip.setRunOnHost(True)
        manip.initialConfig.setOutputSize(*size, dai.ImageManipConfig.ResizeMode.CENTER_CROP)
        manip.initialConfig.setFrameType(dai.ImgFrame.Type.BGR888i)
        replay.out.link(manip.inputImage)
        manip.out.link(sync.inputs["rgb"])
    else:
        camera = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_A)
        rgb = camera.requestOutput(size, dai.ImgFrame.Type.BGR888i, dai.ImgResizeMode.CROP, fps=request.fps)
        rgb.link(sync.inputs["rgb"])
        if request.depth:
            aligned_depth(dai, pipeline, rgb, request.fps).link(sync.inputs["depth"])
        imu = pipeline.create(dai.node.IMU)
        imu.enableIMUSensor([dai.IMUSensor.ACCELEROMETER_RAW, dai.IMUSensor.GYROSCOPE_RAW], IMU_RATE_HZ)
        imu.setBatchReportThreshold(1)
        imu.setMaxBatchReports(10)
        imu.out.link(sink.imu)
        sink.cam_R_imu = camera_rotation_from_imu(pipeline.getDefaultDevice().readCalibration(), dai)
    sync.out.link(sink.frames)
    return pipeline, sink


def aligned_depth(dai: Any, pipeline: Any, rgb: Any, fps: float) -> Any:
    """Stereo depth in the pixels of the `rgb` output, the DepthAI v3 way for the device's platform."""
    left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
    right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
    stereo = pipeline.create(dai.node.StereoDepth)
    left.requestOutput(STEREO_SIZE, fps=fps).link(stereo.left)
    right.requestOutput(STEREO_SIZE, fps=fps).link(stereo.right)
    if pipeline.getDefaultDevice().getPlatform() == dai.Platform.RVC4:
        align = pipeline.create(dai.node.ImageAlign)
        stereo.depth.link(align.input)
        rgb.link(align.inputAlignTo)
        return align.outputAligned
    rgb.link(stereo.inputAlignTo)
    return stereo.depth


def usb_warning(dai: Any, pipeline: Any) -> str | None:
    speed = pipeline.getDefaultDevice().getUsbSpeed()
    if speed.name in SLOW_USB:
        return f"OAK link runs at USB {speed.name} speed (USB2 or slower): use a USB3 port and cable for full rate"
    return None


class DepthAISource(CaptureThreadSource):
    """Frames from an OAK (or a replayed video through the same host nodes); see the module docstring."""

    join_timeout_s = 5.0  # stopping a device pipeline takes longer than a V4L2 read

    def __init__(self, request: OakRequest) -> None:
        self.dai = import_depthai()
        self.request = request
        self.name = "oak" if request.replay_video is None else f"oak replay {request.replay_video}"
        if request.replay_video is None and not self.dai.Device.getAllAvailableDevices():
            raise CameraError(
                "no OAK device found: check the USB cable, power and udev rules (or use --camera /dev/videoN)"
            )
        self.reconnects = 0
        self._link_lost = False  # reported once per outage
        super().__init__("oak-supervisor")

    def _run_once(self) -> None:
        pipeline, _ = build_pipeline(self.dai, self.request, self.slot)
        if self.request.replay_video is None:
            warning = usb_warning(self.dai, pipeline)
            if warning:
                log.warning("%s", warning)
        pipeline.start()
        if self._link_lost:
            log.info("OAK is back")
            self._link_lost = False
        try:
            while pipeline.isRunning() and not self._stop.is_set():
                time.sleep(0.05)
        finally:
            pipeline.stop()

    def _capture_loop(self) -> None:
        error: BaseException | None = None
        while not self._stop.is_set():
            try:
                self._run_once()
            except RuntimeError as err:
                if not is_link_loss(self.dai, err) or self.request.replay_video is not None:
                    error = CameraError(f"OAK pipeline failed: {err}")
                    break
                if not self._link_lost:
                    warning = f"OAK link lost ({err}); retrying every {RECONNECT_S:g} s until it is back"
                    log.warning("%s", warning)
                self._link_lost = True
                self._stop.wait(RECONNECT_S)
                self.reconnects += 1
                continue
            if self.request.replay_video is not None or self._stop.is_set():
                break  # the recording ended, or we were closed
            log.warning("OAK pipeline stopped; reconnecting")
            self._stop.wait(RECONNECT_S)
            self.reconnects += 1
        self.slot.finish(error)
