"""Robot hardware behind small interfaces: a wrist camera, the AnySkin skin, the xArm, an optional RGB-D camera.

Each interface (a Protocol) has a real adapter here and a fake in `vital_jax.deploy.fakes`. The real ones
import their SDK lazily, when constructed, from the `robot` extra (`pip install -e ".[robot]"`):

  OpenCVCamera  wrist camera through cv2.VideoCapture (a required dependency already)
  AnySkin       the AnySkin board over USB serial, read by the `anyskin` package (pyserial)
  XArm          the arm through the xArm Python SDK (`xarm-python-sdk`), relative Cartesian moves
  RealSense     an Intel RealSense RGB-D camera through `pyrealsense2`, for the reaching phase

Units at the interfaces are the dataset's: images uint8 RGB, tactile raw µT, actions m / rad / 0..1 in the
end-effector heading frame (see `XArm.move`). Every call the robot loop makes goes through `call_with_timeout`.
"""

from __future__ import annotations

import importlib
import math
import struct
import threading
import time
from typing import Callable, Protocol, TypeVar

import cv2
import numpy as np

from vital_jax.spaces import TACTILE_AXES, TACTILE_CHIPS, heading_to_world

T = TypeVar("T")

# The AnySkin board's binary burst stream (the `anyskin` package's burst_mode, the board's
# 5X_binary_burst_stream firmware): per message, for each magnetometer chip 4 float32 (temperature, Bx, By, Bz),
# little-endian, then b"\r\n".
ANYSKIN_VALUES_PER_CHIP = 4
ANYSKIN_TERMINATOR = b"\r\n"


def anyskin_message_bytes(num_chips: int) -> int:
    return 4 * ANYSKIN_VALUES_PER_CHIP * num_chips + len(ANYSKIN_TERMINATOR)


def anyskin_message(temperatures: np.ndarray, fields: np.ndarray) -> bytes:
    """One message of the burst stream: temperatures (chips,) °C and fields (chips * 3,) µT as [Bx, By, Bz]."""
    chips = len(temperatures)
    values = np.concatenate([np.asarray(temperatures, np.float32)[:, None],
                             np.asarray(fields, np.float32).reshape(chips, TACTILE_AXES)], axis=1)
    return struct.pack(f"<{values.size}f", *values.ravel()) + ANYSKIN_TERMINATOR


class AdapterTimeout(TimeoutError):
    """A hardware call did not return within its timeout."""


class HardwareError(RuntimeError):
    """A device reported a failure (a camera that returns no frame, an arm error code)."""


class Camera(Protocol):
    def read(self) -> np.ndarray:
        """The newest frame, uint8 (H, W, 3) RGB."""

    def close(self) -> None: ...


class Skin(Protocol):
    def read(self) -> np.ndarray:
        """The newest raw reading, float32 (15,) µT, [Bx, By, Bz] x 5 chips."""

    def close(self) -> None: ...


class Arm(Protocol):
    def move(self, action: np.ndarray) -> None:
        """Starts the relative move `action` (A,): dx, dy, dz (m) and dyaw (rad) in the end-effector heading frame,
        then the gripper (0 open .. 1 closed) when A = 5. Returns without waiting for the motion to finish."""

    def stop(self) -> None:
        """Stops any motion now (a safety stop); the arm stays where it is."""

    def close(self) -> None: ...


class DepthCamera(Protocol):
    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """(uint8 (H, W, 3) RGB, float32 (H, W) depth in m along the optical axis, 0 where unknown)."""

    def intrinsics(self) -> dict:
        """fx, fy, cx, cy (pixels, in `vital_jax.reach.camera`'s convention), width, height, distortion."""

    def close(self) -> None: ...


def call_with_timeout(function: Callable[[], T], timeout_s: float, what: str) -> T:
    """function() run in a daemon thread; AdapterTimeout naming `what` after timeout_s seconds.

    A daemon thread, not a pool: a call that never returns (a hung USB read) must neither block the loop's safety
    stop nor keep the process alive at exit. Exceptions of the call are re-raised here."""
    result: dict = {}

    def target():
        try:
            result["value"] = function()
        except BaseException as error:  # re-raised in the caller's thread
            result["error"] = error

    thread = threading.Thread(target=target, name=what, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise AdapterTimeout(f"{what}: no answer within {timeout_s:g} s")
    if "error" in result:
        raise result["error"]
    return result["value"]


def _require(module: str, package: str):
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ImportError(f"{module} is not installed: pip install {package} (or the project's [robot] "
                          f"extra)") from None


class OpenCVCamera:
    """A wrist camera through cv2.VideoCapture (a V4L2 device index or path, or a video file)."""

    def __init__(self, device: int | str = 0, width: int | None = None, height: int | None = None):
        self._capture = cv2.VideoCapture(device)
        if not self._capture.isOpened():
            raise HardwareError(f"camera {device!r}: cv2.VideoCapture could not open it")
        # One buffered frame: the default queue of several would hand the policy a frame a period or more old.
        self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        if width and height:
            self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.device = device

    def read(self) -> np.ndarray:
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise HardwareError(f"camera {self.device!r}: no frame")
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)  # OpenCV delivers BGR; the policy was trained on RGB

    def close(self) -> None:
        self._capture.release()


class AnySkin:
    """The AnySkin board over USB serial, decoded by the `anyskin` package's reader (`AnySkinBase`).

    The package's reader waits for data without a timeout, at construction and in every `get_sample`; this
    adapter skips the wait at construction and calls `get_sample` only once a whole message is buffered, so a
    silent board raises AdapterTimeout after `timeout_s` instead of spinning forever.
    """

    def __init__(self, port: str, num_chips: int = TACTILE_CHIPS, timeout_s: float = 0.2, baudrate: int = 115200):
        anyskin = _require("anyskin", "anyskin")

        class Reader(anyskin.AnySkinBase):
            def _initialize(self):
                self.reset_input_buffer()

        self._reader = Reader(num_mags=num_chips, port=port, temp_filtered=True, burst_mode=True, baudrate=baudrate)
        self._message_bytes = anyskin_message_bytes(num_chips)
        self.port, self.timeout_s = port, timeout_s

    def read(self) -> np.ndarray:
        # The board streams continuously and get_sample decodes the oldest buffered message: drop the backlog
        # so the reading is at most one message old (the reader resynchronises on b"\r\n" after the cut).
        self._reader.reset_input_buffer()
        deadline = time.monotonic() + self.timeout_s
        while self._reader.in_waiting <= self._message_bytes:  # get_sample's own condition to decode
            if time.monotonic() > deadline:
                raise AdapterTimeout(f"skin {self.port}: no message within {self.timeout_s:g} s")
            time.sleep(2e-4)
        _, values = self._reader.get_sample()
        return np.asarray(values, np.float32)

    def close(self) -> None:
        self._reader.close()


MAX_SPEED_MM_S = 250.0  # the fastest Cartesian speed the bridge sends the arm: 4x the policies' 60 mm/s


class XArm:
    """A UFACTORY xArm through the xArm Python SDK, in position mode, with relative Cartesian moves.

    `set_position(..., relative=True)` moves in the robot base frame, in mm and degrees. The policy's deltas
    are in the end-effector heading frame — the base frame turned about its z axis by the tool's yaw — as the
    datasets define them (`vital_jax.data.vital_pickle`, the simulator's hand), so `move` turns (dx, dy) into
    the base frame by the yaw of the SDK's last commanded pose first; dz and dyaw are the same in both frames
    (with the tool pointing down, roll 180° and pitch 0°, the RPY yaw is that heading). Relative moves add to
    the last commanded pose (the SDK's `last_used_position`, synchronised with the measured pose when the arm
    is made ready), as the simulator moves its Cartesian target.

    Args:
      ip: the controller's address.
      speed_mm_s: Cartesian speed of each move, mm/s; choose it so the largest per-step move ends within one
        control period (run_robot.py derives it from the exported limits).
      gripper_open, gripper_closed: the xArm Gripper's pulse positions for command 0 (open) and 1 (closed).
      boundary_mm: (x_max, x_min, y_max, y_min, z_max, z_min) of the tool point in the base frame, mm: set on
        the controller as its reduced-mode TCP boundary with the TCP speed capped at `speed_mm_s`, so the
        arm itself refuses to leave the box whatever it is sent (None: the controller's settings stand).
    """

    def __init__(self, ip: str, speed_mm_s: float, gripper_open: float = 850.0, gripper_closed: float = 0.0,
                 boundary_mm: tuple[float, ...] | None = None):
        if not (0 < speed_mm_s <= MAX_SPEED_MM_S):
            raise ValueError(f"XArm: speed_mm_s must be in (0, {MAX_SPEED_MM_S:g}] mm/s, got {speed_mm_s}")
        if boundary_mm is not None and (len(boundary_mm) != 6 or not all(
                boundary_mm[i] > boundary_mm[i + 1] for i in (0, 2, 4))):
            raise ValueError(f"XArm: boundary_mm must be (x_max, x_min, y_max, y_min, z_max, z_min) with each max "
                             f"above its min, got {boundary_mm}")
        wrapper = _require("xarm.wrapper", "xarm-python-sdk")
        self._arm = wrapper.XArmAPI(ip, is_radian=False)
        self._check(self._arm.motion_enable(enable=True), "motion_enable")
        self._check(self._arm.set_mode(0), "set_mode(0) (position control)")
        if boundary_mm is not None:
            self._check(self._arm.set_reduced_tcp_boundary([float(v) for v in boundary_mm]),
                        "set_reduced_tcp_boundary")
            self._check(self._arm.set_reduced_max_tcp_speed(float(speed_mm_s)), "set_reduced_max_tcp_speed")
            self._check(self._arm.set_fense_mode(True), "set_fense_mode(True) (the boundary enforced)")
            self._check(self._arm.set_reduced_mode(True), "set_reduced_mode(True)")
        self._check(self._arm.set_state(0), "set_state(0) (ready)")
        self.speed_mm_s, self.gripper_open, self.gripper_closed = speed_mm_s, gripper_open, gripper_closed
        self._gripper_enabled = False

    def move(self, action: np.ndarray) -> None:
        yaw = math.radians(self._arm.last_used_position[5])  # degrees, as is_radian=False
        dx, dy = (float(v) * 1000.0 for v in action[:2])  # m -> mm
        base_dx, base_dy = (float(v) for v in heading_to_world(dx, dy, yaw))
        self._check(self._arm.set_position(x=base_dx, y=base_dy, z=float(action[2]) * 1000.0, roll=0.0, pitch=0.0,
                                           yaw=math.degrees(float(action[3])), relative=True,
                                           speed=self.speed_mm_s, is_radian=False, wait=False), "set_position")
        if len(action) > 4:
            if not self._gripper_enabled:
                self._check(self._arm.set_gripper_mode(0), "set_gripper_mode(0)")
                self._check(self._arm.set_gripper_enable(True), "set_gripper_enable")
                self._gripper_enabled = True
            pulse = self.gripper_open + (self.gripper_closed - self.gripper_open) * float(action[4])
            self._check(self._arm.set_gripper_position(pulse, wait=False), "set_gripper_position")

    def stop(self) -> None:
        self._check(self._arm.set_state(4), "set_state(4) (stop)")

    def close(self) -> None:
        self._arm.disconnect()

    @staticmethod
    def _check(code, what: str) -> None:
        if isinstance(code, (list, tuple)):  # some calls of some SDK versions return [code, ...]
            code = code[0] if code else None
        if code != 0:
            raise HardwareError(f"xArm {what}: returned code {code} (see the SDK's API code documentation)")


class RealSense:
    """An Intel RealSense RGB-D camera through pyrealsense2: colour and depth aligned to the colour image."""

    def __init__(self, width: int = 640, height: int = 480, fps: int = 30, serial: str | None = None):
        rs = _require("pyrealsense2", "pyrealsense2")
        config = rs.config()
        if serial:
            config.enable_device(serial)
        config.enable_stream(rs.stream.color, width, height, rs.format.rgb8, fps)
        config.enable_stream(rs.stream.depth, width, height, rs.format.z16, fps)
        self._pipeline = rs.pipeline()
        profile = self._pipeline.start(config)
        self._depth_scale = profile.get_device().first_depth_sensor().get_depth_scale()  # m per z16 unit
        self._align = rs.align(rs.stream.color)
        colour = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        self._intrinsics = {"fx": colour.fx, "fy": colour.fy,
                            # RealSense puts pixel (0, 0)'s centre at (0, 0); vital_jax.reach at (0.5, 0.5).
                            "cx": colour.ppx + 0.5, "cy": colour.ppy + 0.5, "width": colour.width,
                            "height": colour.height, "distortion": list(colour.coeffs),
                            "distortion_model": str(colour.model)}

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        frames = self._align.process(self._pipeline.wait_for_frames())
        rgb = np.asanyarray(frames.get_color_frame().get_data()).copy()
        depth = np.asanyarray(frames.get_depth_frame().get_data()).astype(np.float32) * self._depth_scale
        return rgb, depth

    def intrinsics(self) -> dict:
        return dict(self._intrinsics)

    def close(self) -> None:
        self._pipeline.stop()
