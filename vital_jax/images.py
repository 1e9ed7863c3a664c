"""Image helpers shared by the dataset pipeline and the deploy bridge (numpy and OpenCV, no simulator).

Frames are (T, H, W[, C]) arrays, any dtype cv2.resize takes (uint8 images, uint8 masks); sizes in pixels.
"""

from __future__ import annotations

import cv2
import numpy as np


def resize(frames: np.ndarray, size: int, interpolation: int) -> np.ndarray:
    """(T, H, W[, C]) frames resized to (T, size, size[, C]) with cv2's `interpolation` (e.g. cv2.INTER_AREA)."""
    return np.stack([cv2.resize(f, (size, size), interpolation=interpolation) for f in frames])


def square_resize(frames: np.ndarray, size: int, interpolation: int) -> np.ndarray:
    """(T, H, W[, C]) frames centre-cropped to (T, S, S[, C]), S = min(H, W), then resized to `size` px."""
    height, width = frames.shape[1:3]
    side = min(height, width)
    top, left = (height - side) // 2, (width - side) // 2
    frames = frames[:, top: top + side, left: left + side]
    return frames if side == size else resize(frames, size, interpolation)
