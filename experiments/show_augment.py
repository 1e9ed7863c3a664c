"""Pictures of the training augmentation: for a few frames of a dataset, the wrist image, its relevance mask
and eight augmented versions (semantic background, random shift, colour jitter), one PNG per dataset.

  python experiments/show_augment.py --data runs/usb/demos --out runs/usb/augment [--data DIR ...]
      [--rows 3] [--seed 0] [--no-semantic] [--scale N]

The frames are spread evenly over the dataset's steps. Writes OUT/augment_<task>.png per dataset (the
dataset's directory name is appended when two share a task) and OUT/config.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
from pathlib import Path

from common import setup_logging

import numpy as np


AUGMENTED_PER_FRAME = 8
GAP = 2  # px between cells
HEADER = 18  # px of column labels


def mask_picture(relevance: np.ndarray) -> np.ndarray:
    """The relevance mask (H, W) bool as a white-on-black RGB image."""
    return np.repeat(relevance[..., None], 3, axis=-1).astype(np.uint8) * 255


def grid_picture(frames: np.ndarray, relevance: np.ndarray, augmented: np.ndarray, scale: int) -> np.ndarray:
    """One row per frame: frame, mask, then its augmented versions; cells upscaled by `scale` (nearest).

    frames uint8 (R, H, W, 3); relevance bool (R, H, W); augmented float (R, K, H, W, 3) in [0, 1].
    Returns a BGR uint8 image for OpenCV, with column labels on top."""
    import cv2

    rows, per_frame, height, width, _ = augmented.shape
    cell_h, cell_w = height * scale, width * scale
    labels = ["frame", "relevance"] + [f"augmented {k + 1}" for k in range(per_frame)]
    canvas = np.full((HEADER + rows * (cell_h + GAP), len(labels) * (cell_w + GAP), 3), 255, np.uint8)
    for column, label in enumerate(labels):
        cv2.putText(canvas, label, (column * (cell_w + GAP) + 2, HEADER - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 0, 0), 1, cv2.LINE_AA)
    for row in range(rows):
        cells = [frames[row], mask_picture(relevance[row])]
        cells += [np.round(image * 255.0).astype(np.uint8) for image in augmented[row]]
        top = HEADER + row * (cell_h + GAP)
        for column, cell in enumerate(cells):
            left = column * (cell_w + GAP)
            big = cv2.resize(cell, (cell_w, cell_h), interpolation=cv2.INTER_NEAREST)
            canvas[top:top + cell_h, left:left + cell_w] = big[..., ::-1]
    return canvas


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, action="append", required=True, help="a dataset directory")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--rows", type=int, default=3, help="frames per picture")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-semantic", action="store_true", help="only the shift and colour jitter")
    parser.add_argument("--scale", type=int, default=None, help="upscaling of each cell (default: to ~128 px)")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import cv2
    import jax
    from vital_jax.augment import AugmentConfig, augment
    from vital_jax.data import load_dataset, write_json

    log = setup_logging()

    config = AugmentConfig(semantic=not args.no_semantic)
    run = jax.jit(functools.partial(augment, config=config))
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "config.json", {"datasets": [str(d) for d in args.data], "rows": args.rows,
                                          "seed": args.seed, "augment": dataclasses.asdict(config)})
    written = set()
    for index, directory in enumerate(args.data):
        dataset = load_dataset(directory)
        steps = dataset.wrist_rgb.shape[0]
        frames = np.linspace(0, steps - 1, args.rows).round().astype(int)
        wrist_rgb, relevance = dataset.wrist_rgb[frames], dataset.relevance[frames]
        repeated_rgb = np.repeat(wrist_rgb, AUGMENTED_PER_FRAME, axis=0)
        repeated_relevance = np.repeat(relevance, AUGMENTED_PER_FRAME, axis=0)
        key = jax.random.fold_in(jax.random.key(args.seed), index)
        augmented = np.asarray(run(key, repeated_rgb, repeated_relevance))
        augmented = augmented.reshape(args.rows, AUGMENTED_PER_FRAME, *augmented.shape[1:])
        scale = args.scale or max(1, round(128 / wrist_rgb.shape[1]))
        task = dataset.metadata["task"]
        path = args.out / (f"augment_{task}.png" if task not in written else f"augment_{task}_{directory.name}.png")
        written.add(task)
        cv2.imwrite(str(path), grid_picture(wrist_rgb, relevance, augmented, scale))
        log.info("%s: frames %s of %d (relevant %.0f%% of pixels) -> %s", directory, frames.tolist(), steps,
                 100.0 * relevance.mean(), path)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
