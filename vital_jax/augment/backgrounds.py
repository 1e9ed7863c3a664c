"""Procedural background families, one image at a time, on a coarse grid.

A family is a `Family`: the U[0, 1) arrays it needs (`draws`, name -> shape) and `paint(r, shape)`, which
turns them into one image (h, w, 3) float32 in [0, 1]; `family(key, shape)` draws and paints.
`semantic_background` draws the numbers of every family for the whole batch in one `jax.random.uniform`
call (each call is a threefry hash that XLA compiles separately, about half a second each on this CPU),
vmaps the painters and upsamples the result. Painting happens on a coarse grid (`AugmentConfig.
background_size`, 32 px by default) because under `vmap` every family is painted for every image (a
per-image choice is a select, not a branch): the cost per image is the sum over the families, about 650
flops per coarse pixel, 0.66 MFLOP per image at 32 px (XLA's cost analysis), where the full-resolution
passes of the pipeline do about 100 flops per 128 px pixel.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from vital_jax.augment.config import FAMILY_NAMES

NOISE_OCTAVES = 4
VORONOI_MAX_CELLS = 12
MAX_SHAPES = 6

Draws = Mapping[str, tuple[int, ...]]


def num_uniforms(draws: Draws) -> int:
    """How many scalars the arrays of `draws` hold together."""
    return sum(math.prod(shape) for shape in draws.values())


def unflatten(flat: jax.Array, draws: Draws) -> dict[str, jax.Array]:
    """Cuts `flat` (..., num_uniforms(draws)) into the named arrays of `draws`, each (..., *shape)."""
    sizes = [math.prod(shape) for shape in draws.values()]
    parts = jnp.split(flat, np.cumsum(sizes)[:-1], axis=-1)
    return {name: part.reshape(flat.shape[:-1] + shape) for (name, shape), part in zip(draws.items(), parts)}


@dataclasses.dataclass(frozen=True)
class Family:
    """A background family: the U[0, 1) arrays it needs and the painter that turns them into an image."""

    draws: Draws
    paint: Callable[[dict[str, jax.Array], tuple[int, int]], jax.Array]

    def __call__(self, key: jax.Array, shape: tuple[int, int]) -> jax.Array:
        """One image (h, w, 3) float32 in [0, 1] of this family, `shape` = (h, w)."""
        flat = jax.random.uniform(key, (num_uniforms(self.draws),))
        return self.paint(unflatten(flat, self.draws), shape)


def interpolation_matrix(size_out: int, size_in: int, cubic: bool) -> np.ndarray:
    """The (size_out, size_in) matrix that resamples a signal of `size_in` samples to `size_out` (pixel
    centres aligned, edges replicated), with Keys' cubic (a = -1/2) or linear weights. Built in numpy at trace
    time, so a resize is a small constant matmul per axis."""
    source = (np.arange(size_out) + 0.5) * size_in / size_out - 0.5
    first = np.floor(source).astype(int)
    matrix = np.zeros((size_out, size_in), np.float32)
    for tap in (range(-1, 3) if cubic else range(2)):
        distance = np.abs(source - (first + tap))
        if cubic:
            weight = np.where(distance <= 1.0, 1.5 * distance**3 - 2.5 * distance**2 + 1.0,
                              -0.5 * distance**3 + 2.5 * distance**2 - 4.0 * distance + 2.0)
        else:
            weight = 1.0 - distance
        np.add.at(matrix, (np.arange(size_out), np.clip(first + tap, 0, size_in - 1)), weight)
    return matrix


def _upsample(grid: jax.Array, shape: tuple[int, int]) -> jax.Array:
    """Bicubic resize of `grid` (gh, gw[, C]) to `shape` (h, w): (h, w[, C])."""
    rows = interpolation_matrix(shape[0], grid.shape[0], cubic=True)
    cols = interpolation_matrix(shape[1], grid.shape[1], cubic=True)
    return jnp.einsum("hi,ij...,wj->hw...", rows, grid, cols)


def _coords(shape: tuple[int, int]) -> tuple[jax.Array, jax.Array]:
    """Pixel-centre coordinates (v down, u right), each (h, w) in [0, 1)."""
    h, w = shape
    v = (jnp.arange(h, dtype=jnp.float32) + 0.5) / h
    u = (jnp.arange(w, dtype=jnp.float32) + 0.5) / w
    return jnp.meshgrid(v, u, indexing="ij")


def _between(colours: jax.Array, blend: jax.Array) -> jax.Array:
    """Maps a scalar field (h, w) in [0, 1] onto the segment between `colours` (2, 3): (h, w, 3)."""
    return colours[0] + blend[..., None] * (colours[1] - colours[0])


def _fractal_noise(r: dict[str, jax.Array], shape: tuple[int, int]) -> jax.Array:
    """Multi-octave value noise between two random colours.

    Octave k is a (2^(k+1) + 1)^2 lattice of uniform values, bicubically upsampled; octaves are summed with a
    random persistence (the amplitude ratio between octaves, 0.35 to 0.75) and the sum is stretched to [0, 1]."""
    persistence = 0.35 + 0.4 * r["persistence"]
    total = sum(persistence**k * _upsample(r[f"octave{k}"], shape) for k in range(NOISE_OCTAVES))
    stretched = (total - total.min()) / (total.max() - total.min() + 1e-6)
    return _between(r["colours"], stretched)


def _stripes_checkers(r: dict[str, jax.Array], shape: tuple[int, int]) -> jax.Array:
    """Stripes or (with probability 1/2) checkers at a random angle, frequency and edge sharpness.

    The frequency is 1.5 to min(h, w)/4 periods across the image (at least 4 coarse pixels per period, so
    upsampling does not alias); the sharpness goes from a sinusoid to a near-square wave."""
    v, u = _coords(shape)
    angle = jnp.pi * r["angle"]
    freq = 1.5 + (max(2.0, min(shape) / 4.0) - 1.5) * r["freq"]
    phase = 2.0 * jnp.pi * r["phase"]
    along = u * jnp.cos(angle) + v * jnp.sin(angle)
    across = v * jnp.cos(angle) - u * jnp.sin(angle)
    wave = jnp.sin(2.0 * jnp.pi * freq * along + phase[0])
    checker = wave * jnp.sin(2.0 * jnp.pi * freq * across + phase[1])
    field = jnp.where(r["checker"] < 0.5, checker, wave)
    sharpness = 30.0 ** r["sharpness"]
    return _between(r["colours"], jax.nn.sigmoid(sharpness * field))


def _voronoi_cells(r: dict[str, jax.Array], shape: tuple[int, int]) -> jax.Array:
    """Flat-coloured Voronoi cells around 3 to VORONOI_MAX_CELLS random seeds."""
    v, u = _coords(shape)
    count = 3 + jnp.floor(r["count"] * (VORONOI_MAX_CELLS - 2))
    # A running nearest seed (elementwise, so it fuses) rather than an argmin over a (h, w, cells) array.
    # Seeds past `count` never win, so the number of cells varies under a static shape.
    nearest = jnp.full(shape, jnp.inf)
    image = jnp.zeros((*shape, 3))
    for i in range(VORONOI_MAX_CELLS):
        distance2 = (v - r["seeds"][i, 0]) ** 2 + (u - r["seeds"][i, 1]) ** 2
        closer = (distance2 < nearest) & (i < count)
        nearest = jnp.where(closer, distance2, nearest)
        image = jnp.where(closer[..., None], r["colours"][i], image)
    return image


def _colour_field(r: dict[str, jax.Array], shape: tuple[int, int]) -> jax.Array:
    """A smooth colour field: a random 3x3 grid of colours, bicubically upsampled."""
    return jnp.clip(_upsample(r["grid"], shape), 0.0, 1.0)


def _distractor_shapes(r: dict[str, jax.Array], shape: tuple[int, int]) -> jax.Array:
    """Up to MAX_SHAPES flat-coloured ellipses and rotated rectangles over a smooth colour field.

    Each shape is present with probability 0.8, has half-axes of 4% to 30% of the image and is painted over
    the earlier ones."""
    v, u = _coords(shape)
    half_axes = 0.04 + 0.26 * r["half_axes"]
    image = _colour_field(r, shape)
    for i in range(MAX_SHAPES):
        dv, du = v - r["centre"][i, 0], u - r["centre"][i, 1]
        cos, sin = jnp.cos(jnp.pi * r["angle"][i]), jnp.sin(jnp.pi * r["angle"][i])
        a = (du * cos + dv * sin) / half_axes[i, 0]
        b = (dv * cos - du * sin) / half_axes[i, 1]
        inside = jnp.where(r["disc"][i] < 0.5, a**2 + b**2 <= 1.0, (jnp.abs(a) <= 1.0) & (jnp.abs(b) <= 1.0))
        image = jnp.where((inside & (r["present"][i] < 0.8))[..., None], r["colours"][i], image)
    return image


# The order of `AugmentConfig.family_weights`.
FAMILIES = {
    "fractal_noise": Family(
        {"persistence": (), "colours": (2, 3)} | {f"octave{k}": (2 ** (k + 1) + 1,) * 2 for k in range(NOISE_OCTAVES)},
        _fractal_noise),
    "stripes_checkers": Family(
        {"angle": (), "freq": (), "phase": (2,), "checker": (), "sharpness": (), "colours": (2, 3)},
        _stripes_checkers),
    "voronoi_cells": Family(
        {"seeds": (VORONOI_MAX_CELLS, 2), "colours": (VORONOI_MAX_CELLS, 3), "count": ()}, _voronoi_cells),
    "colour_field": Family({"grid": (3, 3, 3)}, _colour_field),
    "distractor_shapes": Family(
        {"grid": (3, 3, 3), "centre": (MAX_SHAPES, 2), "half_axes": (MAX_SHAPES, 2), "angle": (MAX_SHAPES,),
         "disc": (MAX_SHAPES,), "present": (MAX_SHAPES,), "colours": (MAX_SHAPES, 3)},
        _distractor_shapes),
}
assert tuple(FAMILIES) == FAMILY_NAMES, "vital_jax.augment.config.FAMILY_NAMES must name FAMILIES in order"
