"""The learned localiser's configs and the targets' prompts, importable without JAX or OpenCV (the command
lines list the fields in `--help`)."""

from __future__ import annotations

import dataclasses

from vital_jax.augment.config import AugmentConfig

# The localisers the reaching phase can ask (`vital_jax.reach.execute.make_localiser`).
LOCALISERS = ("oracle", "learned", "molmo")

# What each task's reaching phase points at. The paper names the object ("localize target objects specified
# via natural language"), not the words; these follow Molmo's pointing requests ("Point to the ...").
TARGET_PROMPTS = {
    "usb": "Point to the USB port.",
    "plug": "Point to the power socket.",
    "key": "Point to the lock.",
    "card": "Point to the card reader.",
    "pick": "Point to the red block.",
}


@dataclasses.dataclass(frozen=True)
class LocaliserConfig:
    """The network and how it answers. Saved in RUN/config.json under "localiser".

    Attributes:
      task: the task whose target it finds (its prompt is TARGET_PROMPTS[task]).
      image_size: side of the square RGB images, pixels (the env's `third_person_size`).
      patch: pixels per cell side; image_size must be a multiple.
      width: channels of every layer.
      layers: residual 3 x 3 convolution layers on the cell grid (dilations alternate 1, 2: a receptive
        field of 1 + 2 * 1.5 * layers cells).
      heatmap_sigma: spread of the soft target around the true point, cells.
      offset_weight: weight of the offset L1 loss (cells) against the cross-entropy (nats).
      min_confidence: below this confidence `locate` raises NotFound.
    """

    task: str = "usb"
    image_size: int = 96
    patch: int = 4
    width: int = 32
    layers: int = 4
    heatmap_sigma: float = 0.7
    offset_weight: float = 1.0
    min_confidence: float = 0.25

    def __post_init__(self):
        if self.task not in TARGET_PROMPTS:
            raise ValueError(f"LocaliserConfig.task must be one of {sorted(TARGET_PROMPTS)}, got {self.task!r}")
        if self.image_size <= 0 or self.patch <= 0 or self.image_size % self.patch:
            raise ValueError(f"LocaliserConfig: image_size ({self.image_size}) must be a positive multiple of "
                             f"patch ({self.patch})")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ValueError(f"LocaliserConfig.min_confidence must be in [0, 1], got {self.min_confidence}")

    @property
    def grid(self) -> int:
        """Cells per side of the heatmap."""
        return self.image_size // self.patch


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """One training run of the learned localiser (`experiments/train_localiser.py`). Saved under "train".

    Attributes:
      scenes: rendered scenes in all, half with the hand far away (`far`), half above the target
        (`spatial_scene`), at random target positions.
      heldout_fraction: share of the scenes held out for the error report.
      steps, batch_size, learning_rate: Adam updates, images per update, peak step size (cosine decay).
      jitter: colour jitter of the training images: only its colour fields are read (colour_jitter,
        brightness, contrast, saturation, hue); shifting an image would move its label.
      seed: seeds the scenes, the split, initialisation and sampling.
    """

    localiser: LocaliserConfig = LocaliserConfig()
    scenes: int = 1024
    heldout_fraction: float = 0.125
    steps: int = 800
    batch_size: int = 32
    learning_rate: float = 2e-3
    jitter: AugmentConfig = AugmentConfig(semantic=False, crop_pad=0)
    seed: int = 0
