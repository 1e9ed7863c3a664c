"""Image helpers shared by the dataset pipeline and the deploy bridge (numpy and OpenCV, no simulator).

Frames are (T, H, W[, C]) arrays, any dtype cv2.resize takes (uint8 images, uint8 masks); sizes in pixels.
"""

from __future__ import annotations

import cv2
import numpy as np


def resize(frames: np.ndarray, size: int, interpolation: int) -> np.ndarray:
    """(T, H, W[, C]) frames resized to (T, size, size[, C]) with cv2's `interpolation` (e.g. cv2.INTER_AREA)."""
    return np.stack([cv2.resize(f, (size, size), interpolation=interpolation) for f in frames])


WHOLE_FRAME = (1.0, 0.0)  # the (side, down) crop that keeps all of the square (`crop_fraction`)


def square_resize(frames: np.ndarray, size: int, interpolation: int, crop=WHOLE_FRAME) -> np.ndarray:
    """(T, H, W[, C]) frames centre-cropped to (T, S, S[, C]), S = min(H, W), then resized to `size` px.

    `crop` = (side, down) keeps, of that square, the square `side` times its side centred `down` times its side
    below its centre (what the simulator's `EnvConfig.wrist_crop` shows), before the resize; (1, 0): all of it.
    """
    height, width = frames.shape[1:3]
    square = min(height, width)
    top, left = (height - square) // 2, (width - square) // 2
    side, down = crop_fraction(crop)
    top += int(round((0.5 + down - 0.5 * side) * square))
    left += int(round(0.5 * (1.0 - side) * square))
    square = int(round(side * square))
    frames = frames[:, top: top + square, left: left + square]
    return frames if square == size else resize(frames, size, interpolation)


def crop_fraction(crop) -> tuple[float, float]:
    """(side, down) as floats, or ValueError unless 0 < side <= 1 and the square lies inside the frame."""
    side, down = (float(value) for value in crop)
    if not (0.0 < side <= 1.0 and abs(down) + 0.5 * side <= 0.5 + 1e-9):
        raise ValueError(f"wrist_crop must be (side, down) with 0 < side <= 1 and the square inside the frame "
                         f"(|down| + side / 2 <= 1 / 2), got {tuple(crop)!r}")
    return side, down
