"""Fake hardware for tests and dry runs (`run_robot.py --fake`), behind the interfaces of `hardware.py`.

`AnySkinDevice` is not a stand-in for the reader but for the board: it streams the board's binary protocol
on a pseudo-terminal, so the real `anyskin` reader (through `hardware.AnySkin`) opens, decodes and
resynchronises exactly as on the robot. The others replace the device behind the interface: `FakeCamera`
(noisy moving frames), `FakeArm` (records the moves and integrates the pose), `FakeDepthCamera`, and
`FakeClock`, which makes the robot loop run without real-time sleeping.
"""

from __future__ import annotations

import os
import threading
import tty

import numpy as np

from vital_jax.deploy.hardware import anyskin_message
from vital_jax.spaces import TACTILE_AXES, TACTILE_CHIPS, heading_to_world


class AnySkinDevice:
    """A fake AnySkin board on a pseudo-terminal (`port` is the path to open, like /dev/ttyACM0).

    Streams `rate_hz` messages per second: each chip's temperature (°C), then its [Bx, By, Bz] = `rest` +
    `press` + Gaussian noise of `noise_std` (µT). Set `press` (15,) µT at any time to simulate a contact.
    """

    def __init__(self, rest: np.ndarray | None = None, noise_std: float = 2.0, rate_hz: float = 500.0,
                 seed: int = 0, num_chips: int = TACTILE_CHIPS):
        self.num_chips, self.noise_std, self.period = num_chips, noise_std, 1.0 / rate_hz
        # A rest field of a few hundred µT, as the magnetised elastomer gives the simulator's chips.
        self.rest = (np.linspace(-300.0, 300.0, TACTILE_AXES * num_chips) if rest is None
                     else np.asarray(rest, np.float64))
        self.press = np.zeros(TACTILE_AXES * num_chips)
        self._rng = np.random.default_rng(seed)
        self._master, self._slave = os.openpty()
        # A USB CDC device is a raw byte stream: no line discipline may turn b"\r" into b"\n" before the reader.
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._stream, name="fake-anyskin", daemon=True)
        self._thread.start()

    def _stream(self) -> None:
        while not self._stop.is_set():
            fields = self.rest + self.press + self.noise_std * self._rng.standard_normal(TACTILE_AXES * self.num_chips)
            temperatures = 25.0 + 0.1 * self._rng.standard_normal(self.num_chips)
            try:
                os.write(self._master, anyskin_message(temperatures, fields))
            except BlockingIOError:
                pass  # the host is not reading and the buffer is full: the message is lost, as on the board
            self._stop.wait(self.period)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        os.close(self._master)
        os.close(self._slave)


class FakeCamera:
    """Frames uint8 (height, width, 3) RGB: a colour gradient drifting by one pixel a frame, plus noise."""

    def __init__(self, height: int = 120, width: int = 160, seed: int = 0):
        self.height, self.width, self.frames = height, width, 0
        self._rng = np.random.default_rng(seed)

    def read(self) -> np.ndarray:
        rows, cols = np.mgrid[0:self.height, 0:self.width]
        base = np.stack([(cols + self.frames) % 256, rows * 255 // max(self.height - 1, 1),
                         np.full_like(rows, 128)], axis=-1).astype(np.int16)
        self.frames += 1
        noise = self._rng.integers(-3, 4, base.shape, dtype=np.int16)
        return np.clip(base + noise, 0, 255).astype(np.uint8)

    def close(self) -> None:
        pass


class FakeArm:
    """Records every command. `pose` is (x, y, z m, yaw rad) in the base frame, moved as `XArm.move` moves the
    real arm (deltas turned from the heading frame by the current yaw); `gripper` the last command."""

    def __init__(self):
        self.moves: list[np.ndarray] = []
        self.pose = np.zeros(4)
        self.gripper = None
        self.stopped = False
        self.closed = False

    def move(self, action: np.ndarray) -> None:
        if self.stopped:
            raise RuntimeError("FakeArm: move after stop")
        action = np.asarray(action, np.float64)
        self.moves.append(action.copy())
        self.pose += [*heading_to_world(action[0], action[1], self.pose[3]), action[2], action[3]]
        if len(action) > 4:
            self.gripper = float(action[4])

    def stop(self) -> None:
        self.stopped = True

    def close(self) -> None:
        self.closed = True


class FakeDepthCamera:
    """A camera looking straight down at a table `distance` m away: a flat grey image and a constant depth."""

    def __init__(self, height: int = 48, width: int = 64, distance: float = 0.6):
        self.height, self.width, self.distance = height, width, distance

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return (np.full((self.height, self.width, 3), 128, np.uint8),
                np.full((self.height, self.width), self.distance, np.float32))

    def intrinsics(self) -> dict:
        return {"fx": 50.0, "fy": 50.0, "cx": self.width / 2, "cy": self.height / 2, "width": self.width,
                "height": self.height, "distortion": [0.0] * 5, "distortion_model": "none"}

    def close(self) -> None:
        pass


class FakeClock:
    """Monotonic time that advances only when slept: the loop's timing, without waiting."""

    def __init__(self):
        self.time = 0.0

    def now(self) -> float:
        return self.time

    def sleep(self, seconds: float) -> None:
        self.time += max(seconds, 0.0)
