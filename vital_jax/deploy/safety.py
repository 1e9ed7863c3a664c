"""Safety checks of the deploy bridge: bad input never moves the robot.

Every check raises a subclass of `UnsafeInput` (itself a `ValueError`) whose message names the problem, and
the bridge returns no action. A robot loop catches `UnsafeInput`, stops the arm and ends the episode:

  UnsafeInput(ValueError)
    BadObservation   wrong shape, dtype or range, NaN or Inf, a tactile vector of the wrong length
    StaleSensor      a sensor whose readings repeat recent ones bit for bit (a frozen or looping stream)
    NotCalibrated    an action asked for before the tactile baseline is set
    SafetyStop       the skin feels more than the configured limit, or the policy produced a non-finite action

Safety limits are data (`SafetyConfig`), separate from success detection. Tactile values are in µT.
"""

from __future__ import annotations

import collections
import dataclasses
import hashlib

import numpy as np


class UnsafeInput(ValueError):
    """Root of the bridge's refusals: the robot must not move on this input."""


class BadObservation(UnsafeInput):
    """An observation of the wrong shape, dtype or range, or with NaN / Inf values."""


class StaleSensor(UnsafeInput):
    """`SafetyConfig.max_identical` readings in a row of a sensor each repeated, bit for bit, one of its last
    `SafetyConfig.stale_window` readings."""


class NotCalibrated(UnsafeInput):
    """`act` was called before `calibrate` collected the tactile baseline."""


class SafetyStop(UnsafeInput):
    """A safety limit was crossed: too much tactile contact, or a non-finite action from the network."""


@dataclasses.dataclass(frozen=True)
class SafetyConfig:
    """Limits of the deploy bridge.

    Attributes:
      max_tactile_magnitude: µT; `act` raises SafetyStop when `tactile_magnitude` of the baseline-subtracted
        reading exceeds it (the original ViTaL code stops an episode above 400). The simulator's skin reads
        about 300 µT for a 3 N press (vital_jax.envs.tactile).
      max_raw_tactile: µT; a raw reading with any |value| above it is corrupt (the AnySkin board's MLX90393
        magnetometers measure at most about ±50 mT = 50,000 µT), and raises BadObservation.
      max_identical, stale_window: this many camera frames or skin readings in a row that each equal, bit for
        bit, one of the sensor's last `stale_window` readings raise StaleSensor: a frozen stream (the same frame
        again) or a looping one (two or more stale frames in turn, which the previous-frame test never sees).
        Real sensors are noisy, so exact repeats do not happen by chance; 3 in a row is half a second at 6 Hz,
        at most 2 steps of motion on a stale view.
    """

    max_tactile_magnitude: float = 400.0
    max_raw_tactile: float = 1e5
    max_identical: int = 3
    stale_window: int = 8

    def __post_init__(self):
        if not self.max_tactile_magnitude > 0 or not self.max_raw_tactile > 0:
            raise ValueError(f"SafetyConfig: limits must be positive, got {self}")
        if self.max_identical < 2:
            raise ValueError(f"SafetyConfig: max_identical must be at least 2, got {self.max_identical}")
        if self.stale_window < 1:
            raise ValueError(f"SafetyConfig: stale_window must be at least 1, got {self.stale_window}")


def check_image(image, min_side: int) -> np.ndarray:
    """The wrist image as uint8 (H, W, 3), or BadObservation.

    Refuses other dtypes (a float image in [0, 1] is the classic mistake), other ranks or channel counts, and
    images whose shorter side is below `min_side` (the policy's training size: upsampling would invent detail
    the policy never saw)."""
    if not isinstance(image, np.ndarray):
        raise BadObservation(f"image must be a numpy array, got {type(image).__name__}")
    if image.dtype != np.uint8:
        raise BadObservation(f"image must have dtype uint8 (0..255 RGB), got {image.dtype}")
    if image.ndim != 3 or image.shape[2] != 3:
        raise BadObservation(f"image must have shape (H, W, 3), got {image.shape}")
    if min(image.shape[:2]) < min_side:
        raise BadObservation(f"image {image.shape[0]}x{image.shape[1]} is smaller than the policy's "
                             f"{min_side}x{min_side} input")
    return image


def check_tactile(tactile, dim: int, max_raw: float) -> np.ndarray:
    """A raw skin reading as float32 (dim,) µT, or BadObservation (wrong type, length, NaN / Inf, range)."""
    if not isinstance(tactile, np.ndarray):
        raise BadObservation(f"tactile must be a numpy array, got {type(tactile).__name__}")
    if tactile.dtype.kind not in "fiu":
        raise BadObservation(f"tactile must hold real numbers (µT), got dtype {tactile.dtype}")
    if tactile.shape != (dim,):
        raise BadObservation(f"tactile must have shape ({dim},) (the raw AnySkin values), got {tactile.shape}")
    if not np.all(np.isfinite(tactile)):
        raise BadObservation(f"tactile holds NaN or Inf at index {np.flatnonzero(~np.isfinite(tactile)).tolist()}")
    if np.max(np.abs(tactile)) > max_raw:
        raise BadObservation(f"tactile value {float(np.max(np.abs(tactile))):.1f} µT is beyond the sensor's "
                             f"range (limit {max_raw:g} µT): a corrupt reading")
    return tactile.astype(np.float32)


def tactile_magnitude(delta: np.ndarray) -> float:
    """|B| in µT: the Euclidean norm over all values of a baseline-subtracted reading (15 for one AnySkin)."""
    return float(np.linalg.norm(np.asarray(delta, np.float64)))


class RepeatDetector:
    """Counts a sensor's readings that repeat, bit for bit, one of its last `window` readings (by a hash of
    their bytes, shape and dtype); raises StaleSensor at `max_identical` in a row (a fresh reading counts 1)."""

    def __init__(self, sensor: str, max_identical: int, window: int):
        self.sensor, self.max_identical, self.window = sensor, max_identical, window
        self.reset()

    def reset(self) -> None:
        self.recent, self.count = collections.deque(maxlen=self.window), 0

    def update(self, value: np.ndarray) -> None:
        value = np.ascontiguousarray(value)
        digest = hashlib.blake2b(value.tobytes() + str((value.shape, value.dtype.str)).encode(), digest_size=16).digest()
        self.count = self.count + 1 if digest in self.recent else 1
        self.recent.append(digest)
        if self.count >= self.max_identical:
            raise StaleSensor(f"{self.sensor}: {self.count} readings in a row repeat one of its last {self.window} "
                              "bit for bit (a frozen or looping stream?)")
