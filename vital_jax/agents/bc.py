"""Visuotactile behaviour cloning — BAKU, ViSk and ViTaL-BC are one agent with three configs.

  baku           wrist image only
  visk           wrist image + tactile
  vital_bc       wrist image + tactile + semantic background augmentation
  baku_semantic  wrist image only + semantic background augmentation (the paper's Table 4 ablation,
                 "visual BC + Aug."; its visuotactile twin, "visuo-tactile BC + Aug.", is vital_bc)

All three use the random shift and colour jitter of the paper. The agent is two pure functions:
`init(rng, config, normaliser) -> BCState` and `update(config, state, batch) -> (state, metrics)`;
`train_step` samples the batch from the dataset on the device and updates, in one jit.
Losses are the MSE between the predicted and the demonstrated action chunk, in normalised action units.
`BCConfig` and `bc_preset` live in `vital_jax.agents.config` (importable without JAX) and are named here too.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from vital_jax import parallel, spaces
from vital_jax.agents.config import BC_METHODS, SEMANTIC_METHODS, TACTILE_METHODS, BCConfig, bc_preset  # noqa: F401
from vital_jax.augment import AugmentConfig, augment
from vital_jax.config import from_dict
from vital_jax.data import DatasetArrays, Normaliser, sample_batch
from vital_jax.models import BCModelConfig, BCPolicy
from vital_jax.runs import Checkpointer, read_run_json

METHODS = BC_METHODS


class BCState(struct.PyTreeNode):
    """Everything a BC run carries between updates (and checkpoints)."""

    step: jnp.ndarray
    params: dict
    opt_state: optax.OptState
    rng: jnp.ndarray
    normaliser: Normaliser


def _optimizer(config: BCConfig) -> optax.GradientTransformation:
    return optax.adam(config.learning_rate)


@functools.cache  # one compiled initialiser per network
def _initialiser(model: BCModelConfig):
    return jax.jit(BCPolicy(model).init)  # jit: op-by-op init of a ResNet is slow


def init(rng: jax.Array, config: BCConfig, normaliser: Normaliser) -> BCState:
    """Fresh parameters and optimiser state.

    The parameters are drawn with JAX's non-partitionable threefry: XLA compiles the partitionable one's bits
    for every parameter tensor apart, and the initialiser took 12 s to compile for the cpu network (15 s for
    the tests' tiny one) against 6 s (5 s); the draws are as random either way."""
    k_params, rng = jax.random.split(rng)
    c = config.model
    wrist = jnp.zeros((1, c.history, c.image_size, c.image_size, 3))
    tactile = jnp.zeros((1, c.history, c.tactile_input_dim)) if c.use_tactile else None
    with jax.threefry_partitionable(False):
        params = _initialiser(c)(k_params, wrist, tactile)
    opt_state = jax.jit(_optimizer(config).init)(params)
    return BCState(jnp.array(0, jnp.int32), params, opt_state, rng, normaliser)


def model_inputs(config: BCConfig, normaliser: Normaliser, wrist_rgb: jax.Array, tactile: jax.Array,
                 touch: jax.Array, relevance: jax.Array | None = None, key: jax.Array | None = None,
                 augment_config: AugmentConfig | None = None) -> dict:
    """Network inputs from raw observations (B, history, ...): images as float in [0, 1], augmented when a
    key is given (training; with `augment_config`, default config.augment: the images, and the tactile
    readings by `tactile_noise_std` of fresh noise); tactile (µT) normalised, followed
    with model.touch_memory by the touch memory `touch` (B, history, 4) with its moves in units of
    `spaces.TOUCH_MEMORY_SCALE`. The one preprocessing shared by training, evaluation, the RL replay and
    deployment."""
    batch, history = wrist_rgb.shape[:2]
    flat = wrist_rgb.reshape((batch * history,) + wrist_rgb.shape[2:])
    augment_config = augment_config or config.augment
    if key is None:
        images = flat.astype(jnp.float32) / 255.0
    else:
        if config.model.use_tactile and augment_config.tactile_noise_std > 0:  # the images' key is left as it is
            noise = jax.random.normal(jax.random.fold_in(key, 1), tactile.shape)
            tactile = tactile + augment_config.tactile_noise_std * noise
        mask = None if relevance is None else relevance.reshape((batch * history,) + relevance.shape[2:])
        images = augment(key, flat, mask, augment_config)
    inputs = {"wrist_rgb": images.reshape(wrist_rgb.shape[:2] + images.shape[1:])}
    if config.model.use_tactile:
        inputs["tactile"] = normaliser.tactile(tactile)
        if config.model.touch_memory:
            scale = jnp.asarray([1.0] + [1.0 / spaces.TOUCH_MEMORY_SCALE] * 3, jnp.float32)
            inputs["tactile"] = jnp.concatenate([inputs["tactile"], touch * scale], axis=-1)
    return inputs


def loss_fn(config: BCConfig, params, inputs: dict, target: jax.Array, weights: jax.Array,
            dropout_rng: jax.Array) -> jax.Array:
    """Weighted MSE of the last history step's chunk against `target` (B, chunk, A), normalised units.
    `weights` (B, chunk) is 0 on the steps of a chunk that runs past its episode's end — padding
    (`vital_jax.data.loader`), not demonstrated actions, which do not count (as in the original ViTaL code) —
    and otherwise the sample's weight (`sample_weights`); a boolean `chunk_valid` weighs all real steps alike."""
    chunks = BCPolicy(config.model).apply(params, **inputs, deterministic=False, rngs={"dropout": dropout_rng})
    weights = weights.astype(target.dtype)[..., None]
    return jnp.sum(weights * jnp.square(chunks[:, -1] - target)) / (jnp.sum(weights) * target.shape[-1])


def sample_weights(config: BCConfig, batch: dict) -> jax.Array:
    """(B, chunk) loss weights of a raw batch: its `chunk_valid`, times `config.contact_weight` where the
    sample's (last) observation has felt contact (the touch memory's flag)."""
    touched = batch["touch"][:, -1, 0]
    return batch["chunk_valid"] * (1.0 + (config.contact_weight - 1.0) * touched)[:, None]


def _update(config: BCConfig, state: BCState, batch: dict) -> tuple[BCState, dict]:
    """One Adam step on a raw batch from `sample_batch` (augmentation and normalisation happen here)."""
    rng, k_augment, k_dropout = jax.random.split(state.rng, 3)
    inputs = model_inputs(config, state.normaliser, batch["wrist_rgb"], batch["tactile"], batch["touch"],
                          batch["relevance"], k_augment)
    target = state.normaliser.actions(batch["actions"])
    loss, grads = jax.value_and_grad(functools.partial(loss_fn, config))(state.params, inputs, target,
                                                                        sample_weights(config, batch), k_dropout)
    updates, opt_state = _optimizer(config).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, updates)
    metrics = {"loss": loss, "grad_norm": optax.tree.norm(grads)}
    return state.replace(step=state.step + 1, params=params, opt_state=opt_state, rng=rng), metrics


update = jax.jit(_update, static_argnums=0, donate_argnums=1)


def _train_step(config: BCConfig, state: BCState, arrays: DatasetArrays) -> tuple[BCState, dict]:
    rng, k_sample = jax.random.split(state.rng)
    batch = parallel.shard_batch(sample_batch(k_sample, arrays, config.batch_size))  # split over the mesh
    return _update(config, state.replace(rng=rng), batch)


@functools.partial(jax.jit, static_argnums=0, donate_argnums=1)
def train_step(config: BCConfig, state: BCState, arrays: DatasetArrays) -> tuple[BCState, dict]:
    """Samples a batch from the on-device dataset with the state's rng, then `update` — one compiled step."""
    return _train_step(config, state, arrays)


@functools.partial(jax.jit, static_argnums=0, donate_argnums=1)
def train_step_seeds(config: BCConfig, states: BCState, arrays: DatasetArrays) -> tuple[BCState, dict]:
    """`train_step` vmapped over independent seeds: `states` stacked on a leading seed axis (each with its own
    parameters, optimiser state and rng, so its own batches, augmentation and dropout), the dataset shared.
    Vmapped seeds turn every convolution into a grouped one (the seeds' kernels side by side), which XLA runs
    far below a plain convolution's speed on a CPU; there, groups of one seed (`train_bc`'s seed_batch 1) are
    fastest, on a GPU all seeds at once (README, "Behaviour cloning", seeds in one process). A group of one
    steps the plain program."""
    if jax.tree.leaves(states)[0].shape[0] == 1:
        state, metrics = _train_step(config, unstack_state(states, 0), arrays)
        return stack_states([state]), jax.tree.map(lambda m: m[None], metrics)
    return jax.vmap(functools.partial(_train_step, config), in_axes=(0, None))(states, arrays)


def stack_states(states: list[BCState]) -> BCState:
    """Independent states on a leading seed axis (for `train_step_seeds`)."""
    return parallel.stack_seeds(states)


def unstack_state(states: BCState, index: int) -> BCState:
    return parallel.seed_slice(states, index)


def predict_chunks(config: BCConfig, params, normaliser: Normaliser, wrist_rgb: jax.Array,
                   tactile: jax.Array, touch: jax.Array) -> jax.Array:
    """Action chunks in the data's units (m, rad, 0..1): (B, chunk, A) from uint8 wrist images
    (B, history, H, W, 3), raw baseline-subtracted tactile (B, history, D) in µT and the touch memory
    (B, history, 4). No augmentation."""
    inputs = model_inputs(config, normaliser, wrist_rgb, tactile, touch)
    chunks = BCPolicy(config.model).apply(params, **inputs)
    return normaliser.unnormalise_actions(chunks[:, -1])


def load(run_dir) -> tuple[BCConfig, dict, Normaliser, dict]:
    """Loads a BC run for inference or the residual phase: (config, params, normaliser, run metadata).

    Reads RUN/config.json (the resolved BCConfig and the dataset's metadata) and RUN/stats.json, builds the
    abstract state from them and restores the latest checkpoint against it; the normaliser returned is the
    checkpoint's (the one the network was trained with)."""
    run = read_run_json(run_dir, "config.json")
    config = from_dict(BCConfig, run["bc"])
    normaliser = Normaliser.from_stats(read_run_json(run_dir, "stats.json"))
    template = jax.eval_shape(lambda: init(jax.random.PRNGKey(0), config, normaliser))
    checkpointer = Checkpointer(run_dir)
    state = checkpointer.restore({"state": template})["state"]
    checkpointer.close()
    return config, state.params, state.normaliser, run
