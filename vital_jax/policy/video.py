"""Episode videos: the wrist view beside the 15 tactile traces, as an mp4 (H.264 through PyAV, the `lerobot`
extra's video writer) or, without PyAV, a GIF (Pillow)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import cv2
import numpy as np

PANEL = 256  # pixels per side of each half of a frame


def _tactile_panel(tactile: np.ndarray, upto: int) -> np.ndarray:
    """The traces of (T, 15) tactile readings up to step `upto`, with a cursor, as an RGB image."""
    panel = np.full((PANEL, PANEL, 3), 255, np.uint8)
    scale = max(np.abs(tactile).max(), 1e-6)
    steps = tactile.shape[0]
    xs = (np.arange(steps) / max(steps - 1, 1) * (PANEL - 1)).astype(np.int32)
    for channel in range(tactile.shape[1]):
        colour = tuple(int(c) for c in (np.array(cv2.applyColorMap(np.uint8([[channel * 17]]),
                                                                   cv2.COLORMAP_TURBO))[0, 0][::-1]))
        ys = (PANEL / 2 - tactile[: upto + 1, channel] / scale * (PANEL / 2 - 8)).astype(np.int32)
        points = np.stack([xs[: upto + 1], ys], axis=1).reshape(-1, 1, 2)
        cv2.polylines(panel, [points], False, colour, 1, cv2.LINE_AA)
    cv2.line(panel, (int(xs[upto]), 0), (int(xs[upto]), PANEL - 1), (0, 0, 0), 1)
    cv2.putText(panel, f"tactile, |max| {scale:.0f} uT", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    return panel


def episode_frames(episode: dict) -> np.ndarray:
    """uint8 (T, PANEL, 2 PANEL, 3): each step's wrist view (episode["wrist_rgb"] (T, H, W, 3)) beside the
    tactile traces (episode["tactile"] (T, 15), µT) up to that step."""
    return np.stack([np.concatenate([cv2.resize(episode["wrist_rgb"][t], (PANEL, PANEL),
                                                interpolation=cv2.INTER_NEAREST),
                                     _tactile_panel(episode["tactile"], t)], axis=1)
                     for t in range(episode["wrist_rgb"].shape[0])])


def write_episode_video(stem: Path, episode: dict, control_hz: float) -> Path:
    """Writes `episode` at its control rate to stem.mp4 (H.264, yuv420p: what browsers play) when PyAV is
    installed, else to stem.gif; returns the path written."""
    frames, stem = episode_frames(episode), Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    if importlib.util.find_spec("av") is not None:
        from vital_jax.data.lerobot import VideoOptions, VideoWriter

        path = stem.with_suffix(".mp4")
        writer = VideoWriter(path, frames.shape[1:3], int(round(control_hz)),
                             VideoOptions(pix_fmt="yuv420p", crf=18, gop=int(round(control_hz))))
        writer.add(frames)
        writer.close()
        return path
    from PIL import Image  # matplotlib's dependency

    path = stem.with_suffix(".gif")
    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / control_hz), loop=0)
    return path
