"""The `learned` localiser: a small heatmap network, trained on the simulator's third-person renders.

The network reads one RGB image, float (B, S, S, 3) in [0, 1] (S = `image_size`, the simulator's
third-person camera), folds each `patch` x `patch` block of pixels into one cell of a (G, G) grid, G = S /
patch, and answers per cell a logit (the target's point lies in this cell) and a sub-cell offset (du, dv), in
cells, from the cell's centre to the point. The detection is the most probable cell's centre plus its offset,
in pixels; the confidence is the probability mass of the 3 x 3 cells around that cell (in [0, 1]: near 1 when
the network is sure of one place, low when it sees no target or hesitates between several).

Training (`init`, `train_step`): a soft cross-entropy on the cells against a Gaussian of `heatmap_sigma`
cells around the true point, plus an L1 loss on the offsets of the 3 x 3 cells nearest it (the argmax may
land on a neighbour of the true cell, whose offset must then be right too); colour jitter on the images.
The images and true pixels come from `vital_jax.reach.execute.render_scenes` (the projection of the target's
top centre, the point the reach aims at); `experiments/train_localiser.py` is the training command.

Why cells rather than a full-resolution U-Net: on 2 CPU cores, convolutions with few channels at full
resolution are slow (measured side by side on this shared machine: a 4-level U-Net trained at 14-22
images/s at 64-96 px, this network at 96 px on 4 px cells at 120); the offsets give back the sub-pixel
precision the grid gives up.

A run directory holds RUN/config.json ({"localiser": LocaliserConfig, ...}) and the parameters as an Orbax
checkpoint in RUN/checkpoints/; `LearnedLocaliser.load(RUN)` rebuilds the network from the JSON alone.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import linen as nn
from flax import struct

from vital_jax import parallel
from vital_jax.runs import Checkpointer, read_run_json
from vital_jax.augment import colour_jitter
from vital_jax.config import from_dict, to_dict
from vital_jax.data import write_json
from vital_jax.models.resnet import RGB_MEAN, RGB_STD, group_norm
from vital_jax.reach.config import TARGET_PROMPTS, LocaliserConfig, TrainConfig
from vital_jax.reach.localisers import Detection, NotFound, check_prompt, check_rgb

NEIGHBOURHOOD = 1  # cells on each side of the best cell that count towards the confidence and get offsets


class HeatmapNet(nn.Module):
    """Images float (B, S, S, 3) in [0, 1] -> (logits (B, G, G), offsets (B, G, G, 2) in cells, (du, dv))."""

    patch: int
    width: int
    layers: int

    @nn.compact
    def __call__(self, images: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = (images - jnp.asarray(RGB_MEAN)) / jnp.asarray(RGB_STD)
        batch, height, width, channels = x.shape
        p = self.patch
        # Space to depth: each p x p block of pixels becomes one cell with p * p * 3 channels.
        x = x.reshape(batch, height // p, p, width // p, p, channels).transpose(0, 1, 3, 2, 4, 5)
        x = x.reshape(batch, height // p, width // p, p * p * channels)
        x = nn.relu(nn.Conv(self.width, (1, 1), name="embed")(x))
        for layer in range(self.layers):
            dilation = 1 + layer % 2  # alternating dilation widens the context without striding
            y = nn.Conv(self.width, (3, 3), padding=dilation, kernel_dilation=dilation, use_bias=False)(x)
            x = x + nn.relu(group_norm(self.width)(y))
        out = nn.Conv(3, (1, 1), name="head")(x)
        return out[..., 0], out[..., 1:]


def make_net(config: LocaliserConfig) -> HeatmapNet:
    return HeatmapNet(config.patch, config.width, config.layers)


@functools.partial(jax.jit, static_argnums=1)
def init_params(rng: jax.Array, config: LocaliserConfig) -> dict:
    """Fresh network parameters."""
    return make_net(config).init(rng, jnp.zeros((1, config.image_size, config.image_size, 3)))


def _cell_offsets(config: LocaliserConfig, pixels: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(du (B, 1, G), dv (B, G, 1)): from each cell's centre to `pixels` (B, 2) (u, v), in cells."""
    centres = jnp.arange(config.grid) + 0.5
    cells = pixels / config.patch
    return cells[:, 0, None, None] - centres[None, None, :], cells[:, 1, None, None] - centres[None, :, None]


def loss_fn(config: LocaliserConfig, params, images: jax.Array, pixels: jax.Array) -> tuple[jax.Array, dict]:
    """Soft cross-entropy on the cells + offset_weight * L1 on the neighbourhood's offsets.

    images float (B, S, S, 3) in [0, 1]; pixels (B, 2) the true (u, v) in pixels."""
    logits, offsets = make_net(config).apply(params, images)
    du, dv = _cell_offsets(config, pixels)
    heat = jnp.exp(-(du ** 2 + dv ** 2) / (2.0 * config.heatmap_sigma ** 2))
    target = heat / jnp.sum(heat, axis=(1, 2), keepdims=True)
    batch = logits.shape[0]
    cross_entropy = jnp.mean(optax.softmax_cross_entropy(logits.reshape(batch, -1), target.reshape(batch, -1)))
    reach = NEIGHBOURHOOD + 0.5
    near = ((jnp.abs(du) <= reach) & (jnp.abs(dv) <= reach)).astype(jnp.float32)  # (B, G, G)
    wanted = jnp.stack(jnp.broadcast_arrays(du, dv), axis=-1)
    offset_l1 = jnp.sum(near[..., None] * jnp.abs(offsets - wanted)) / jnp.maximum(jnp.sum(near), 1.0)
    return cross_entropy + config.offset_weight * offset_l1, {"cross_entropy": cross_entropy,
                                                              "offset_l1": offset_l1}


def decode(config: LocaliserConfig, logits: jax.Array, offsets: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(pixels (B, 2) (u, v) in pixels, inside the image; confidence (B,) in [0, 1]) from the net's outputs."""
    batch, grid = logits.shape[:2]
    probs = jax.nn.softmax(logits.reshape(batch, -1), axis=-1).reshape(batch, grid, grid)
    best = jnp.argmax(probs.reshape(batch, -1), axis=-1)
    row, column = best // grid, best % grid
    offset = offsets[jnp.arange(batch), row, column]
    pixels = (jnp.stack([column, row], axis=-1) + 0.5 + offset) * config.patch
    n = NEIGHBOURHOOD
    padded = jnp.pad(probs, ((0, 0), (n, n), (n, n)))
    mass = jax.vmap(lambda p, i, j: jax.lax.dynamic_slice(p, (i, j), (2 * n + 1, 2 * n + 1)).sum())(
        padded, row, column)
    return jnp.clip(pixels, 0.0, config.image_size), mass


@functools.partial(jax.jit, static_argnums=0)
def predict(config: LocaliserConfig, params, rgb: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(pixels (B, 2) in pixels, confidence (B,)) for uint8 images (B, S, S, 3)."""
    return decode(config, *make_net(config).apply(params, rgb.astype(jnp.float32) / 255.0))


class LocaliserState(struct.PyTreeNode):
    """A training run's state between updates."""

    step: jax.Array
    params: dict
    opt_state: optax.OptState
    rng: jax.Array


def _optimizer(config: TrainConfig) -> optax.GradientTransformation:
    schedule = optax.warmup_cosine_decay_schedule(0.0, config.learning_rate, min(100, config.steps // 10 + 1),
                                                  max(config.steps, 1))
    return optax.adam(schedule)


def init(rng: jax.Array, config: TrainConfig) -> LocaliserState:
    """Fresh parameters and optimiser state."""
    k_params, rng = jax.random.split(rng)
    params = init_params(k_params, config.localiser)
    return LocaliserState(jnp.array(0, jnp.int32), params, _optimizer(config).init(params), rng)


@functools.partial(jax.jit, static_argnums=0, donate_argnums=1)
def train_step(config: TrainConfig, state: LocaliserState, rgb: jax.Array,
               pixels: jax.Array) -> tuple[LocaliserState, dict]:
    """Samples a batch from the on-device training set (rgb uint8 (N, S, S, 3), pixels (N, 2)), jitters its
    colours and takes one Adam step — one compiled step. The batch is split over the device mesh (the state
    and the training set replicated: `place_training`), so the gradient is all-reduced."""
    rng, k_sample, k_jitter = jax.random.split(state.rng, 3)
    index = jax.random.randint(k_sample, (config.batch_size,), 0, rgb.shape[0])
    images, targets = parallel.shard_batch((rgb[index].astype(jnp.float32) / 255.0, pixels[index]))
    if config.jitter.colour_jitter:
        images = colour_jitter(k_jitter, images, config.jitter)
    (loss, metrics), grads = jax.value_and_grad(functools.partial(loss_fn, config.localiser), has_aux=True)(
        state.params, images, targets)
    updates, opt_state = _optimizer(config).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics = {"loss": loss, **metrics}
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state, rng=rng), metrics


def place_training(config: TrainConfig, state: LocaliserState, rgb: np.ndarray, pixels: np.ndarray):
    """(state, rgb, pixels) replicated over the mesh for `train_step`; a batch_size that does not divide by
    the device count is refused (ValueError)."""
    parallel.check_divisible("batch_size", config.batch_size)
    return parallel.replicate((state, rgb, pixels))


def predict_batched(config: LocaliserConfig, params, rgb: np.ndarray, batch_size: int = 256):
    """`predict` over many uint8 images (N, S, S, 3) in fixed-size batches (one compile): numpy (pixels (N, 2),
    confidence (N,))."""
    count = len(rgb)
    padded = -(-count // batch_size) * batch_size
    rgb = np.concatenate([np.asarray(rgb), np.zeros((padded - count,) + rgb.shape[1:], np.uint8)])
    outputs = [jax.device_get(predict(config, params, rgb[i: i + batch_size])) for i in range(0, padded, batch_size)]
    pixels, confidence = (np.concatenate(parts)[:count] for parts in zip(*outputs))
    return pixels, confidence


def save(run_dir: Path, params, config: LocaliserConfig, extra: dict | None = None) -> None:
    """Writes RUN/config.json ({"localiser": config, **extra}) and the parameters to RUN/checkpoints/."""
    run_dir = Path(run_dir)
    write_json(run_dir / "config.json", {"localiser": to_dict(config), **(extra or {})})
    checkpointer = Checkpointer(run_dir, max_to_keep=1)
    checkpointer.save(0, params)
    checkpointer.close()


class LearnedLocaliser:
    """The trained heatmap network as a `Localiser` for its task's prompt.

    Args:
      config: the network and its confidence threshold.
      params: its parameters.
      min_confidence: overrides config.min_confidence.
    """

    def __init__(self, config: LocaliserConfig, params, min_confidence: float | None = None):
        if min_confidence is not None:
            config = dataclasses.replace(config, min_confidence=float(min_confidence))
        self.config, self.params = config, params
        self.prompt = TARGET_PROMPTS[config.task]

    @classmethod
    def load(cls, run_dir, min_confidence: float | None = None) -> LearnedLocaliser:
        """From a run directory of `experiments/train_localiser.py` (RUN/config.json, RUN/checkpoints/)."""
        run = read_run_json(run_dir, "config.json")
        if "localiser" not in run:
            raise ValueError(f"{Path(run_dir) / 'config.json'}: no 'localiser' entry — not a localiser run")
        config = from_dict(LocaliserConfig, run["localiser"])
        template = jax.eval_shape(lambda: init_params(jax.random.PRNGKey(0), config))
        checkpointer = Checkpointer(run_dir)
        params = checkpointer.restore(template)
        checkpointer.close()
        return cls(config, params, min_confidence)

    def locate(self, rgb: np.ndarray, prompt: str) -> Detection:
        """The target's pixel in `rgb`, uint8 (S, S, 3) of the simulator's third-person camera; NotFound below
        the confidence threshold. ValueError for another image size or another task's prompt."""
        height, width = check_rgb(rgb)
        size = self.config.image_size
        if (height, width) != (size, size):
            raise ValueError(f"the learned localiser was trained on {size}x{size} images, got {width}x{height} "
                             "(render the third-person camera at that size: EnvConfig.third_person_size)")
        if check_prompt(prompt) != self.prompt:
            raise ValueError(f"the learned localiser finds {self.prompt!r} (task {self.config.task!r}), not "
                             f"{prompt!r}")
        pixels, confidence = jax.device_get(predict(self.config, self.params, rgb[None]))
        (u, v), confidence = pixels[0], float(confidence[0])
        if confidence < self.config.min_confidence:
            raise NotFound(f"the learned localiser's confidence {confidence:.2f} is below "
                           f"{self.config.min_confidence:.2f} (its best guess: ({u:.1f}, {v:.1f}))")
        return Detection(float(u), float(v), confidence)
