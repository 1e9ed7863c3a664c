"""`AugmentConfig`, importable without JAX (the command lines list its fields in `--help`)."""

from __future__ import annotations

import dataclasses

# The background families of `vital_jax.augment.backgrounds.FAMILIES`, in its order.
FAMILY_NAMES = ("fractal_noise", "stripes_checkers", "voronoi_cells", "colour_field", "distractor_shapes")


@dataclasses.dataclass(frozen=True)
class AugmentConfig:
    """What `augment` does. Pixel amounts marked "at 128 px" scale with the image height (rounded, at least 1
    unless 0); colour strengths are the half-widths of uniform ranges around no change."""

    semantic: bool = True  # replace the background outside the relevance mask
    semantic_prob: float = 1.0  # the fraction of images (drawn per image) whose background is replaced
    crop_pad: int = 4  # random shift: replicate-pad this many pixels (at 128 px) and take a random window
    colour_jitter: bool = True
    brightness: float = 0.3  # scale colours by U[1 - b, 1 + b]
    contrast: float = 0.3  # blend with the mean grey by a factor U[1 - c, 1 + c]
    saturation: float = 0.3  # blend with per-pixel grey by a factor U[1 - s, 1 + s]
    hue: float = 0.05  # rotate colours about the grey axis by U[-h, h] turns
    mask_jitter: int = 1  # erode or dilate the mask by up to this many pixels (at 128 px); 0 keeps it exact
    background_size: int = 32  # side of the grid the backgrounds are drawn on before bilinear upsampling, px
    family_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0)  # relative odds of FAMILY_NAMES, in its order
    lighting: float = 0.4  # a linear gradient scales the background by up to 1 -/+ this across the image
    blur_prob: float = 0.3  # probability of blurring the background
    blur_sigma: float = 1.0  # largest Gaussian blur sigma, in background-grid pixels
    # Fresh Gaussian noise (µT, per axis) added to each training sample's tactile reading each time it is drawn:
    # a dataset keeps one draw of the sensor's noise per reading, which a network can learn each sample by; 0: none.
    tactile_noise_std: float = 0.0

    def __post_init__(self):
        if len(self.family_weights) != len(FAMILY_NAMES):
            raise ValueError(f"family_weights: expected {len(FAMILY_NAMES)} weights for {FAMILY_NAMES}, "
                             f"got {len(self.family_weights)}")
        if min(self.family_weights) < 0 or sum(self.family_weights) <= 0:
            raise ValueError(f"family_weights: must be non-negative with a positive sum, got {self.family_weights}")
        for name in ("crop_pad", "mask_jitter"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.background_size < 1:
            raise ValueError(f"background_size: must be >= 1, got {self.background_size}")
        if not 0.0 <= self.semantic_prob <= 1.0:
            raise ValueError(f"semantic_prob: must be in [0, 1], got {self.semantic_prob}")
        if not (self.tactile_noise_std >= 0.0 and self.tactile_noise_std < float("inf")):
            raise ValueError(f"tactile_noise_std: must be finite and >= 0, got {self.tactile_noise_std}")
        if not 0.0 <= self.blur_prob <= 1.0:
            raise ValueError(f"blur_prob: must be in [0, 1], got {self.blur_prob}")
