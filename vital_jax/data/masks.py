"""Task-relevance masks for real recordings, in the dataset's binary kind: uint8 (T, size, size), 1 = relevant.

Real wrist frames come without simulator segmentation, so the pixels that semantic augmentation keeps (target,
held object, gripper) come from one of:

  * a folder of PNGs per episode, as SAM2 / XMem write them (`masks_from_png_folder`): one file per frame, in
    the order of the number in the file name; palette PNGs hold object ids (0 = background), greyscale and
    RGB PNGs hold 0 for background; any nonzero pixel is relevant;
  * an `.npz` of integer masks (T, H, W) or (T, H, W, 1), nonzero = relevant (`masks_from_npz`);
  * a green screen (`chroma_key_mask`): green pixels are background, everything else is relevant.

Frames that are not square are centre-cropped to a square before resizing, exactly as the wrist images are
(`vital_jax.images.square_resize`), so a mask stays aligned with its frame.
"""

from __future__ import annotations

import re
import zipfile
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np
from PIL import Image

from vital_jax.data.errors import DatasetError
from vital_jax.images import square_resize
from vital_jax.npz import npz_headers

# The largest side a mask file's frames may declare (a 4K camera's frames are 3840 x 2160).
MAX_MASK_SIDE = 4096

_NUMBER = re.compile(r"\d+")


def sort_numbered(paths: Iterable[Path], where: str) -> list[Path]:
    """`paths` ordered by the last number in each name ("frame_10.png" after "frame_9.png").

    Raises DatasetError naming `where` when a name holds no number or two names hold the same one.
    """
    numbered = {}
    for path in paths:
        found = _NUMBER.findall(path.stem)
        if not found:
            raise DatasetError(f"{where}: {path.name!r} has no frame or episode number in its name")
        number = int(found[-1])
        if number in numbered:
            raise DatasetError(f"{where}: {numbered[number].name!r} and {path.name!r} have the same number {number}")
        numbered[number] = path
    return [numbered[n] for n in sorted(numbered)]


def binary_masks(masks: np.ndarray, num_frames: int, size: int, where: str) -> np.ndarray:
    """uint8 (T, size, size), 1 where `masks` (T, H, W) or (T, H, W, 1) of integers or bools is nonzero.

    Resized with nearest neighbour after the centre crop of `square_resize`. Raises DatasetError naming `where`
    on a wrong shape or dtype (floats are refused: a soft mask has no single right threshold) or frame count.
    """
    masks = np.asarray(masks)
    if masks.ndim == 4 and masks.shape[-1] == 1:
        masks = masks[..., 0]
    if masks.ndim != 3:
        raise DatasetError(f"{where}: masks have shape {masks.shape}, expected (T, H, W) or (T, H, W, 1)")
    if masks.dtype.kind not in "biu":
        raise DatasetError(f"{where}: masks have dtype {masks.dtype}, expected uint8 (or another integer or bool)")
    if masks.shape[0] != num_frames:
        raise DatasetError(f"{where}: {masks.shape[0]} masks for {num_frames} frames")
    return square_resize((masks != 0).astype(np.uint8), size, cv2.INTER_NEAREST)


def _read_png(path: Path) -> np.ndarray:
    """One mask PNG as (H, W): palette indices, grey levels, or the largest colour channel (alpha dropped)."""
    try:
        with Image.open(path) as image:
            image.load()
            mode, pixels = image.mode, np.asarray(image)
    except (OSError, ValueError, SyntaxError) as error:
        raise DatasetError(f"{path}: unreadable mask PNG ({type(error).__name__}: {error})") from None
    if mode in ("RGB", "RGBA", "LA"):  # colour masks: any nonzero colour channel; alpha says nothing
        pixels = pixels[..., :1 if mode == "LA" else 3].max(axis=-1)
    return pixels


def masks_from_png_folder(folder: Path, num_frames: int, size: int) -> np.ndarray:
    """uint8 (num_frames, size, size) from one episode's folder of mask PNGs (one per frame, numbered).

    Raises DatasetError naming the folder when it is missing, its PNG count is not `num_frames` or the frames
    differ in size, and naming the file when one is unreadable.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"{folder}: mask folder not found")
    files = sort_numbered([p for p in folder.iterdir() if p.suffix.lower() == ".png"], str(folder))
    if len(files) != num_frames:
        raise DatasetError(f"{folder}: {len(files)} mask PNGs for {num_frames} frames")
    frames = [_read_png(path) for path in files]
    shapes = {frame.shape for frame in frames}
    if len(shapes) > 1:
        raise DatasetError(f"{folder}: mask PNGs differ in size {sorted(shapes)}")
    return binary_masks(np.stack(frames), num_frames, size, str(folder))


def masks_from_npz(path: Path, key: str | None = None, *, num_frames: int, size: int) -> np.ndarray:
    """uint8 (num_frames, size, size) from an `.npz` holding one episode's masks (T, H, W) or (T, H, W, 1).

    key: the array to read; None reads the only array in the file. Read with allow_pickle=False, and only that
    array, after its header (`vital_jax.npz.npz_headers`) has said it is (num_frames, H, W[, 1]) of at most
    MAX_MASK_SIDE px a side. Raises DatasetError naming the file on a missing or ambiguous key, a wrong shape
    or dtype, a wrong count, or a member that would inflate past its header.
    """
    path = Path(path)
    where = f"{path} [{key!r}]" if key is not None else str(path)
    try:
        headers = npz_headers(path)
        if key is None and len(headers) != 1:
            raise DatasetError(f"{path}: holds arrays {sorted(headers)}; name the mask array (key)")
        name = next(iter(headers)) if key is None else key
        if name not in headers:
            raise DatasetError(f"{path}: no array {name!r} (it holds {sorted(headers)})")
        where = f"{path} [{name!r}]"
        shape, _ = headers[name]
        if len(shape) not in (3, 4) or shape[0] != num_frames or max(shape[1:3]) > MAX_MASK_SIDE:
            raise DatasetError(f"{where}: masks have shape {shape} in the file's header, expected "
                               f"({num_frames}, H, W) or ({num_frames}, H, W, 1), H and W <= {MAX_MASK_SIDE}")
        with np.load(path, allow_pickle=False) as data:
            masks = data[name]
    except DatasetError:
        raise
    except FileNotFoundError:
        raise DatasetError(f"{path}: mask file not found") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise DatasetError(f"{where}: unreadable mask file ({type(error).__name__}: {error})") from None
    return binary_masks(masks, num_frames, size, where)


def chroma_key_mask(rgb: np.ndarray, hue_range: tuple[float, float] = (35, 85), min_saturation: float = 60,
                    min_value: float = 40, kernel_size: int = 3) -> np.ndarray:
    """uint8 (T, H, W), 1 = relevant, from RGB frames uint8 (T, H, W, 3) shot in front of a green screen.

    A pixel is background when its HSV colour (OpenCV scales: hue 0..180, so green is about 60; saturation and
    value 0..255) has hue in `hue_range` (inclusive), saturation >= `min_saturation` and value >= `min_value`:
    the saturation and value floors keep grey, white and dark objects relevant. The relevant mask is then
    opened (removes isolated relevant specks in the screen: sensor noise, seams) and closed (fills small holes
    where green light spills onto the object) with a `kernel_size` square.
    """
    rgb = np.asarray(rgb)
    if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"chroma_key_mask takes uint8 (T, H, W, 3) RGB frames, got {rgb.dtype} {rgb.shape}")
    kernel = np.ones((kernel_size, kernel_size), np.uint8)
    masks = []
    for frame in rgb:
        hue, saturation, value = np.moveaxis(cv2.cvtColor(frame, cv2.COLOR_RGB2HSV), -1, 0)
        green = ((hue >= hue_range[0]) & (hue <= hue_range[1]) & (saturation >= min_saturation)
                 & (value >= min_value))
        relevant = cv2.morphologyEx((~green).astype(np.uint8), cv2.MORPH_OPEN, kernel)
        masks.append(cv2.morphologyEx(relevant, cv2.MORPH_CLOSE, kernel))
    return np.stack(masks)
