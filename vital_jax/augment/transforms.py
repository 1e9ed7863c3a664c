"""The image augmentations of training: semantic background replacement, random shift, colour jitter.

All functions take a batch (B, H, W, 3) and one PRNG key, are pure, and jit/vmap as they are; `config` is
static (a frozen, hashable dataclass): `jax.jit(augment, static_argnames="config")`. Shapes and dtypes are
checked in Python at trace time and raise ValueError naming the argument.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from vital_jax.augment.backgrounds import FAMILIES, Draws, Family, interpolation_matrix, num_uniforms, unflatten
from vital_jax.augment.config import AugmentConfig

REFERENCE_SIZE = 128  # the image size at which pixel amounts in AugmentConfig are given (the paper's)
LUMA = (0.299, 0.587, 0.114)  # ITU-R 601 weights of R, G, B in grey


def scaled_pixels(pixels_at_128: int, size: int) -> int:
    """`pixels_at_128` rescaled to an image of height `size`: rounded, and at least 1 unless it is 0."""
    if pixels_at_128 == 0:
        return 0
    return max(1, round(pixels_at_128 * size / REFERENCE_SIZE))


def _check_batch(name: str, images: jax.Array, float_only: bool = True) -> None:
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (B, H, W, 3), got {tuple(images.shape)}")
    if float_only and images.dtype != jnp.float32:
        raise ValueError(f"{name}: expected float32 in [0, 1], got {images.dtype}")


def _check_relevance(relevance: jax.Array, images: jax.Array) -> None:
    if relevance.shape != images.shape[:3] or relevance.dtype != jnp.bool_:
        raise ValueError(f"relevance: expected bool of shape {tuple(images.shape[:3])}, "
                         f"got {relevance.dtype} {tuple(relevance.shape)}")


def _lighting_gradient(image: jax.Array, angle: jax.Array, amount: jax.Array) -> jax.Array:
    """Scales `image` (h, w, 3) by a linear ramp from 1 - amount to 1 + amount along `angle` (rad)."""
    h, w, _ = image.shape
    v = jnp.linspace(-1.0, 1.0, h)[:, None]
    u = jnp.linspace(-1.0, 1.0, w)[None, :]
    ramp = u * jnp.cos(angle) + v * jnp.sin(angle)
    # Normalised so that the ramp reaches -1 and 1 at opposite corners whatever the direction.
    gain = 1.0 + amount * ramp / (jnp.abs(jnp.cos(angle)) + jnp.abs(jnp.sin(angle)))
    return jnp.clip(image * gain[..., None], 0.0, 1.0)


def _blur(image: jax.Array, sigma: jax.Array, max_sigma: float) -> jax.Array:
    """Separable Gaussian blur of `image` (h, w, 3) by `sigma` <= `max_sigma` px, edges replicated."""
    radius = math.ceil(2.0 * max_sigma)
    offsets = jnp.arange(-radius, radius + 1, dtype=jnp.float32)
    # A sigma near zero puts all the weight on the centre tap, which is the identity.
    weights = jnp.exp(-0.5 * (offsets / jnp.maximum(sigma, 1e-3)) ** 2)
    weights = weights / weights.sum()
    h, w, _ = image.shape
    padded = jnp.pad(image, ((radius, radius), (radius, radius), (0, 0)), mode="edge")
    rows = sum(weights[i] * padded[i:i + h] for i in range(2 * radius + 1))
    return sum(weights[i] * rows[:, i:i + w] for i in range(2 * radius + 1))


def _enabled_families(config: AugmentConfig) -> list[tuple[str, Family, float]]:
    """(name, family, weight) of the families with a positive weight: the others are not even traced."""
    return [(name, family, weight) for (name, family), weight in zip(FAMILIES.items(), config.family_weights)
            if weight > 0]


def _one_background(r: dict[str, jax.Array], shape: tuple[int, int], config: AugmentConfig) -> jax.Array:
    """One coarse background (h, w, 3) in [0, 1] from its numbers `r` (scene draws and "<family>.<name>"):
    a family drawn by `family_weights`, lit by a gradient and maybe blurred."""
    enabled = _enabled_families(config)
    # Every enabled family is painted (a vmapped choice is a select), which the coarse grid keeps cheap.
    candidates = jnp.stack([family.paint(_unprefixed(name, r), shape) for name, family, _ in enabled])
    weights = np.array([weight for _, _, weight in enabled])
    bounds = np.cumsum(weights)[:-1] / weights.sum()
    image = candidates[jnp.sum(r["family"] >= bounds)]
    image = _lighting_gradient(image, 2.0 * jnp.pi * r["light_angle"], config.lighting * r["light_amount"])
    if config.blur_prob > 0.0 and config.blur_sigma > 0.0:
        sigma = jnp.where(r["blur"] < config.blur_prob, config.blur_sigma * r["blur_sigma"], 0.0)
        image = _blur(image, sigma, config.blur_sigma)
    return image


def _bilinear_upsample(images: jax.Array, shape: tuple[int, int]) -> jax.Array:
    """Bilinear resize of `images` (B, h, w, C) to (B, *shape, C), pixel centres aligned, edges replicated.

    Rows first, as a matmul with a constant matrix (the array stays in its layout); columns then as two
    gathers at constant indices, which XLA fuses into the composite that consumes them. (Fused gathers for
    both axes made XLA recompute the whole coarse background for every full-resolution pixel.)"""
    if images.shape[1] != shape[0]:
        images = jnp.einsum("hi,bijc->bhjc", interpolation_matrix(shape[0], images.shape[1], cubic=False), images)
    if images.shape[2] == shape[1]:
        return images
    matrix = interpolation_matrix(shape[1], images.shape[2], cubic=False)
    # Linear weights have at most two taps per output column: the first and the last non-zero one.
    nonzero = matrix > 0
    low = nonzero.argmax(axis=1)
    high = matrix.shape[1] - 1 - nonzero[:, ::-1].argmax(axis=1)
    weight_high = np.where(high > low, matrix[np.arange(shape[1]), high], 0.0).astype(np.float32)[:, None]
    return images[:, :, low] * (1.0 - weight_high) + images[:, :, high] * weight_high


def jitter_mask(relevance: jax.Array, radius: jax.Array, pixels: int) -> jax.Array:
    """Erodes (radius < 0) or dilates (radius > 0) each mask of `relevance` (B, H, W) by |radius| (B,) int px,
    at most `pixels`, with a square window. Pixels beyond the border count as relevant for erosion, so masks
    touching the border keep it."""
    radius = radius[:, None, None]
    # Erosion is the dilation of the complement, so one (separable) max filter serves both: complement the
    # masks that erode, dilate everything, complement back. reduce_window pads with its init value, 0.
    erode = radius < 0
    flipped = (relevance ^ erode).astype(jnp.uint8)
    jittered = relevance
    for r in range(1, pixels + 1):
        dilated = lax.reduce_window(flipped, jnp.uint8(0), lax.max, (1, 2 * r + 1, 1), (1, 1, 1), "SAME")
        dilated = lax.reduce_window(dilated, jnp.uint8(0), lax.max, (1, 1, 2 * r + 1), (1, 1, 1), "SAME")
        jittered = jnp.where(jnp.abs(radius) == r, (dilated == 1) ^ erode, jittered)
    return jittered


def _uniforms(key: jax.Array, batch: int, draws: Draws) -> dict[str, jax.Array]:
    """The per-image U[0, 1) numbers of `draws` for a batch, each (batch, *shape), from one draw: every
    random call is a threefry hash that XLA compiles on its own (about half a second each on this CPU)."""
    return unflatten(jax.random.uniform(key, (batch, num_uniforms(draws))), draws)


def _prefixed(prefix: str, draws: Draws) -> dict[str, tuple[int, ...]]:
    return {f"{prefix}.{name}": shape for name, shape in draws.items()}


def _unprefixed(prefix: str, r: dict[str, jax.Array]) -> dict[str, jax.Array]:
    return {name[len(prefix) + 1:]: value for name, value in r.items() if name.startswith(prefix + ".")}


def _semantic_draws(config: AugmentConfig) -> dict[str, tuple[int, ...]]:
    """The per-image numbers of the semantic background: the scene's and those of each enabled family."""
    draws = {"family": (), "light_angle": (), "light_amount": (), "blur": (), "blur_sigma": (), "mask": ()}
    for name, family, _ in _enabled_families(config):
        draws.update(_prefixed(name, family.draws))
    if config.semantic_prob < 1.0:  # only then: the draws of the default configuration stay as they were
        draws["apply"] = ()
    return draws


def _replace_background(r: dict[str, jax.Array], images: jax.Array, relevance: jax.Array,
                        config: AugmentConfig) -> jax.Array:
    """`semantic_background` given its numbers `r` (`_semantic_draws`, each (B, *shape))."""
    _, height, width, _ = images.shape
    coarse = (min(height, config.background_size), min(width, config.background_size))
    backgrounds = jax.vmap(_one_background, in_axes=(0, None, None))(r, coarse, config)
    backgrounds = _bilinear_upsample(backgrounds, (height, width))
    keep = relevance
    pixels = scaled_pixels(config.mask_jitter, height)
    if pixels > 0:
        radius = jnp.floor(r["mask"] * (2 * pixels + 1)).astype(jnp.int32) - pixels  # uniform in [-p, p]
        keep = jitter_mask(relevance, radius, pixels)
    replaced = jnp.where(keep[..., None], images, jnp.clip(backgrounds, 0.0, 1.0))
    if config.semantic_prob < 1.0:
        replaced = jnp.where((r["apply"] < config.semantic_prob)[:, None, None, None], replaced, images)
    return replaced


def semantic_background(key: jax.Array, images_float: jax.Array, relevance: jax.Array,
                        config: AugmentConfig) -> jax.Array:
    """Keeps the pixels where `relevance` is true and replaces the rest with a procedural background.

    images_float: float32 (B, H, W, 3) in [0, 1]; relevance: bool (B, H, W) (gripper, held object, target).
    Each image gets its own background family (`config.family_weights`), drawn on a grid of at most
    `config.background_size` px, lit by a random gradient, maybe blurred, and bilinearly upsampled to H x W;
    the mask is first eroded or dilated by up to `config.mask_jitter` px (at 128 px). Returns float32
    (B, H, W, 3) in [0, 1]; with `mask_jitter=0` the relevant pixels are the input's, bit for bit."""
    _check_batch("images_float", images_float)
    _check_relevance(relevance, images_float)
    r = _uniforms(key, images_float.shape[0], _semantic_draws(config))
    return _replace_background(r, images_float, relevance, config)


def translate(images: jax.Array, offsets: jax.Array, pad: int) -> jax.Array:
    """Replicate-pads `images` (B, H, W, C) by `pad` px and takes, per image, the H x W window whose top-left
    corner is at `offsets` (B, 2) int (row, column), each in [0, 2 * pad]. Returns (B, H, W, C)."""
    batch, height, width, _ = images.shape
    # Clamped indices into the unpadded image are the replicate padding, in one gather that can fuse.
    rows = jnp.clip(jnp.arange(height) + offsets[:, :1] - pad, 0, height - 1)
    cols = jnp.clip(jnp.arange(width) + offsets[:, 1:] - pad, 0, width - 1)
    return images[jnp.arange(batch)[:, None, None], rows[:, :, None], cols[:, None, :]]


_SHIFT_DRAWS = {"offset": (2,)}


def _shift(r: dict[str, jax.Array], images: jax.Array, pad: int) -> jax.Array:
    """`random_shift` given its numbers `r` (`_SHIFT_DRAWS`, each (B, *shape))."""
    offsets = jnp.floor(r["offset"] * (2 * pad + 1)).astype(jnp.int32)  # uniform in [0, 2 * pad]
    return translate(images, offsets, pad)


def random_shift(key: jax.Array, images: jax.Array, pad: int) -> jax.Array:
    """DrQ's random shift: each image of `images` (float32 (B, H, W, 3) in [0, 1]) moved by a uniform integer
    offset in [-pad, pad] px along each axis, the edge pixels replicated into the gap. Returns the same shape."""
    _check_batch("images", images)
    if pad < 0:
        raise ValueError(f"pad: must be >= 0, got {pad}")
    if pad == 0:
        return images
    return _shift(_uniforms(key, images.shape[0], _SHIFT_DRAWS), images, pad)


def _hue_rotation(angle: jax.Array) -> jax.Array:
    """Rotation matrices (B, 3, 3) about the grey axis (1, 1, 1) by `angle` (B,) rad (Rodrigues' formula).
    Greys stay put and the chroma turns; an angle of 0 gives the identity exactly."""
    axis = jnp.full((3,), 1.0 / math.sqrt(3.0))
    cross = jnp.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    cos, sin = jnp.cos(angle)[:, None, None], jnp.sin(angle)[:, None, None]
    return cos * jnp.eye(3) + sin * cross + (1.0 - cos) * jnp.outer(axis, axis)


_COLOUR_DRAWS = {"brightness": (), "contrast": (), "saturation": (), "hue": ()}


def _jitter_colours(r: dict[str, jax.Array], images: jax.Array, config: AugmentConfig) -> jax.Array:
    """`colour_jitter` given its numbers `r` (`_COLOUR_DRAWS`, each (B,))."""
    # Uniform in [-1, 1] per image.
    spread = {name: 2.0 * value - 1.0 for name, value in r.items()}
    brightness = jnp.maximum(1.0 + config.brightness * spread["brightness"], 0.0)
    contrast = jnp.maximum(1.0 + config.contrast * spread["contrast"], 0.0)
    saturation = jnp.maximum(1.0 + config.saturation * spread["saturation"], 0.0)
    luma = jnp.array(LUMA)
    # Saturation blends each pixel with its grey: s * I + (1 - s) * ones luma^T.
    desaturate = (saturation[:, None, None] * jnp.eye(3)
                  + (1.0 - saturation)[:, None, None] * jnp.outer(jnp.ones(3), luma))
    matrix = _hue_rotation(2.0 * jnp.pi * config.hue * spread["hue"]) @ desaturate
    matrix = matrix * (brightness * contrast)[:, None, None]
    # Contrast blends with the mean grey of the brightened image; saturation and hue leave greys unchanged.
    # The mean grey as one matrix-vector product with the luma weights tiled over the pixels: it reads the
    # batch at memory speed, where XLA's reduction over (H, W) per channel ran about 5x slower on the CPU.
    batch, height, width, _ = images.shape
    mean_grey = images.reshape(batch, -1) @ jnp.tile(luma, height * width) / (height * width)
    offset = (1.0 - contrast) * brightness * mean_grey
    # Three broadcast multiply-adds rather than an einsum: a K=3 contraction runs as a slow batched matmul on
    # the CPU.
    matrix = matrix[:, None, None]  # (B, 1, 1, out, in)
    out = sum(matrix[..., c] * images[..., c:c + 1] for c in range(3)) + offset[:, None, None, None]
    return jnp.clip(out, 0.0, 1.0)


def colour_jitter(key: jax.Array, images: jax.Array, config: AugmentConfig) -> jax.Array:
    """Random brightness, contrast, saturation and hue per image of `images` (float32 (B, H, W, 3) in [0, 1]).

    Applied in that order, like torchvision's ColorJitter but with hue as a rotation about the grey axis and
    one clip at the end: the four steps are linear in the colour, so they fold into one 3x3 matrix and one
    grey offset per image. Returns float32 (B, H, W, 3) in [0, 1]; with all strengths 0 it is the identity."""
    _check_batch("images", images)
    return _jitter_colours(_uniforms(key, images.shape[0], _COLOUR_DRAWS), images, config)


def augment(key: jax.Array, wrist_rgb: jax.Array, relevance: jax.Array | None,
            config: AugmentConfig) -> jax.Array:
    """The training augmentation of a batch of wrist images.

    wrist_rgb: uint8 (B, H, W, 3) in [0, 255] or float (B, H, W, 3) in [0, 1]; relevance: bool (B, H, W),
    true on the gripper, the held object and the target (may be None when `config.semantic` is False).
    Semantic background replacement if `config.semantic`, then the random shift (every method), then colour
    jitter if `config.colour_jitter`. Returns float32 (B, H, W, 3) in [0, 1]."""
    _check_batch("wrist_rgb", wrist_rgb, float_only=False)
    if wrist_rgb.dtype != jnp.uint8 and not jnp.issubdtype(wrist_rgb.dtype, jnp.floating):
        raise ValueError(f"wrist_rgb: expected uint8 or float, got {wrist_rgb.dtype}")
    if config.semantic:
        if relevance is None:
            raise ValueError("relevance: required when config.semantic is True")
        _check_relevance(relevance, wrist_rgb)
    batch, height = wrist_rgb.shape[:2]
    pad = scaled_pixels(config.crop_pad, height)
    draws = _prefixed("shift", _SHIFT_DRAWS) if pad > 0 else {}
    if config.semantic:
        draws.update(_prefixed("semantic", _semantic_draws(config)))
    if config.colour_jitter:
        draws.update(_prefixed("colour", _COLOUR_DRAWS))
    scale = 1.0 / 255.0 if wrist_rgb.dtype == jnp.uint8 else 1.0
    # One draw for every number of the batch (see `_uniforms`).
    r = _uniforms(key, batch, draws)
    # The conversion is fused by XLA into the first full-resolution pass.
    images = jnp.asarray(wrist_rgb, jnp.float32) * scale
    if config.semantic:
        images = _replace_background(_unprefixed("semantic", r), images, relevance, config)
    if pad > 0:
        images = _shift(_unprefixed("shift", r), images, pad)
    if config.colour_jitter:
        images = _jitter_colours(_unprefixed("colour", r), images, config)
    return images
