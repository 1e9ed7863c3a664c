"""ResNet image encoder with GroupNorm (He et al. 2016, BasicBlock variant as in ResNet-18).

GroupNorm instead of BatchNorm keeps the encoder a pure function of its parameters: the residual RL phase freezes
it and maps it over batches and worlds, where running statistics would be state to thread and to keep frozen.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn

# Per-channel statistics used to centre [0, 1] RGB images (the usual ImageNet values). The encoder is trained
# from scratch, so any fixed affine map would do; these keep inputs near zero mean and unit variance.
RGB_MEAN = (0.485, 0.456, 0.406)
RGB_STD = (0.229, 0.224, 0.225)

# GroupNorm uses up to this many groups; fewer when a layer has fewer channels or the count does not divide.
MAX_GROUPS = 32


def group_norm(channels: int, name: str | None = None) -> nn.GroupNorm:
    """A GroupNorm for `channels` with gcd(MAX_GROUPS, channels) groups (so any width works)."""
    return nn.GroupNorm(num_groups=math.gcd(MAX_GROUPS, channels), epsilon=1e-5, name=name)


class BasicBlock(nn.Module):
    """Two 3x3 convolutions with a residual connection; a 1x1 projection on the shortcut when the shape changes.

    Input (N, H, W, C_in) -> output (N, H / strides, W / strides, channels).
    """

    channels: int
    strides: int = 1

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        residual = x
        y = nn.Conv(self.channels, (3, 3), self.strides, padding=1, use_bias=False)(x)
        y = nn.relu(group_norm(self.channels)(y))
        y = nn.Conv(self.channels, (3, 3), padding=1, use_bias=False)(y)
        y = group_norm(self.channels)(y)
        if self.strides != 1 or x.shape[-1] != self.channels:
            residual = nn.Conv(self.channels, (1, 1), self.strides, use_bias=False, name="shortcut_conv")(x)
            residual = group_norm(self.channels, name="shortcut_norm")(residual)
        return nn.relu(y + residual)


def _stem_pool(x: jnp.ndarray) -> jnp.ndarray:
    return nn.max_pool(x, (3, 3), (2, 2), padding=((1, 1), (1, 1)))


@jax.custom_vjp
def stem_max_pool(x: jnp.ndarray) -> jnp.ndarray:
    """ResNet's 3x3 / 2 max-pool with padding 1: (N, H, W, C) -> (N, ceil(H / 2), ceil(W / 2), C).

    The forward pass is `nn.max_pool`; the backward pass is written out because XLA's CPU gradient of a
    pooling window (select-and-scatter) took 49 ms of the cpu preset's 176 ms encoder step at batch 64, and
    nine masked strided adds take 10 (README, "Behaviour cloning": the step profile). Where a window's
    maximum is tied, every tied input gets the gradient (a subgradient as valid as picking one); after the
    stem's ReLU the ties are zeros, whose gradient the ReLU stops anyway."""
    return _stem_pool(x)


def _stem_max_pool_fwd(x):
    y = _stem_pool(x)
    return y, (x, y)


def _stem_max_pool_bwd(residuals, grad):
    x, y = residuals
    padded = jnp.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=-jnp.inf)
    rows, cols = y.shape[1], y.shape[2]
    grad_padded = jnp.zeros_like(padded)
    for i in range(3):
        for j in range(3):
            window = (slice(None), slice(i, i + 2 * rows, 2), slice(j, j + 2 * cols, 2))
            grad_padded = grad_padded.at[window].add(jnp.where(padded[window] == y, grad, 0.0))
    return (grad_padded[:, 1:1 + x.shape[1], 1:1 + x.shape[2]],)


stem_max_pool.defvjp(_stem_max_pool_fwd, _stem_max_pool_bwd)

POOLS = ("mean", "spatial_softmax")


def spatial_softmax(x: jnp.ndarray, temperature: jnp.ndarray) -> jnp.ndarray:
    """Expected image coordinates of each channel's softmax over space (Levine et al. 2016's keypoints).

    x (N, H, W, C) -> (N, 2 C): per channel, softmax(x / temperature) over the H x W cells weights the cell
    centres, in [-1, 1] (x then y; -1 is the left / top edge of the map)."""
    n, h, w, c = x.shape
    weights = jax.nn.softmax(x.reshape(n, h * w, c) / temperature, axis=1)
    xs = (jnp.arange(w) + 0.5) / w * 2 - 1
    ys = (jnp.arange(h) + 0.5) / h * 2 - 1
    grid_x = jnp.tile(xs, h)  # row-major cells: x varies fastest
    grid_y = jnp.repeat(ys, w)
    return jnp.concatenate([jnp.einsum("nkc,k->nc", weights, grid_x),
                            jnp.einsum("nkc,k->nc", weights, grid_y)], axis=-1)


class ResNetEncoder(nn.Module):
    """ResNet image encoder: 7x7/2 stem, 3x3/2 max-pool, BasicBlock stages, a pooling readout, linear.

    Stage k has `width * 2**k` channels and, except the first, starts with a stride-2 block; stage_sizes
    (2, 2, 2, 2) with width 64 and mean pooling is ResNet-18 (with GroupNorm). Randomly initialised.

    The readout is torchvision's global average pool ("mean") or a spatial softmax ("spatial_softmax"): the
    expected (x, y) of every channel over the last feature map, with a learned temperature. Averaging over
    space throws away where things are, and a wrist-camera insertion policy must servo the tool onto a
    target a few pixels across; keypoints keep the position, at sub-cell resolution, which is why
    robomimic and Diffusion Policy read their ResNets out this way.

    Attributes:
      stage_sizes: BasicBlocks per stage.
      width: channels of the stem and the first stage.
      features: size of the output feature vector.
      pool: "mean" or "spatial_softmax".
      stem_patch: 0 for ResNet's stem (7x7 / 2 convolution, 3x3 / 2 max-pool: the map a quarter of the
        image's side); p > 0 for one p x p convolution of stride p (ConvNeXt's "patchify" stem: side / p).
    """

    stage_sizes: Sequence[int] = (2, 2, 2, 2)
    width: int = 64
    features: int = 256
    pool: str = "mean"
    stem_patch: int = 0

    @nn.compact
    def __call__(self, rgb: jnp.ndarray) -> jnp.ndarray:
        """rgb: float32 (..., H, W, 3) in [0, 1] -> features (..., features)."""
        if rgb.ndim < 3 or rgb.shape[-1] != 3:
            raise ValueError(f"ResNetEncoder: rgb must have shape (..., H, W, 3), got {rgb.shape}")
        leading = rgb.shape[:-3]
        x = rgb.reshape((-1,) + rgb.shape[-3:])
        x = (x - jnp.asarray(RGB_MEAN)) / jnp.asarray(RGB_STD)
        p = self.stem_patch
        if p and (p < 0 or x.shape[1] % p or x.shape[2] % p):
            raise ValueError(f"ResNetEncoder: stem_patch {p} must be positive and divide the image's sides "
                             f"{x.shape[1:3]} (no pixel left out)")
        if p:
            x = nn.Conv(self.width, (p, p), p, padding="VALID", use_bias=False, name="stem_conv")(x)
        else:
            x = nn.Conv(self.width, (7, 7), 2, padding=3, use_bias=False, name="stem_conv")(x)
        x = nn.relu(group_norm(self.width, name="stem_norm")(x))
        if not p:
            x = stem_max_pool(x)
        for stage, blocks in enumerate(self.stage_sizes):
            for block in range(blocks):
                strides = 2 if stage > 0 and block == 0 else 1
                x = BasicBlock(self.width * 2**stage, strides, name=f"stage{stage}_block{block}")(x)
        if self.pool == "mean":
            x = jnp.mean(x, axis=(1, 2))
        elif self.pool == "spatial_softmax":
            log_temperature = self.param("log_temperature", nn.initializers.zeros, ())
            x = spatial_softmax(x, jnp.exp(log_temperature))
        else:
            raise ValueError(f"ResNetEncoder: unknown pool {self.pool!r}; known: {', '.join(POOLS)}")
        x = nn.Dense(self.features, name="projection")(x)
        return x.reshape(leading + (self.features,))
