"""Temporal ensembling of action chunks (ACT, Zhao et al. 2023; the paper's appendix A1).

At every step the policy predicts a chunk of the next `chunk` actions. The action executed at step t is the
weighted average of every stored prediction for step t: the chunk predicted `age` steps ago contributes its
entry `age`, for age = 0 .. chunk - 1. The weights are w_i = exp(-m * i) with i = 0 for the OLDEST of those
predictions, so a small m (0.01 in the paper) averages almost uniformly and a large m favours old predictions.

Predictions older than the chunk cover no future step, so the state is a fixed (chunk, chunk, A) buffer
indexed by age; memory is bounded by the chunk length, not the episode length. All functions are pure,
handle one world, and are batched over worlds with `jax.vmap`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# The paper's ensembling rate, used in all its experiments.
DEFAULT_M = 0.01


@struct.dataclass
class EnsembleState:
    """Past chunk predictions of one world, by age.

    Attributes:
      buffer: float32 (chunk, chunk, A); buffer[age] is the chunk predicted `age` steps before the latest.
      valid: bool (chunk,); whether buffer[age] holds a prediction of the current episode.
    """

    buffer: jax.Array
    valid: jax.Array


def ensemble_init(chunk: int, action_dim: int) -> EnsembleState:
    """An empty ensemble for chunks of `chunk` actions of `action_dim` values."""
    return EnsembleState(buffer=jnp.zeros((chunk, chunk, action_dim), jnp.float32),
                         valid=jnp.zeros((chunk,), bool))


def empty_ensembles(chunk: int, action_dim: int, num_worlds: int) -> EnsembleState:
    """One empty ensemble per world: `ensemble_init` with a leading world axis of `num_worlds`."""
    one = ensemble_init(chunk, action_dim)
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (num_worlds,) + x.shape), one)


def ensemble_reset(state: EnsembleState, reset: jax.Array | bool = True) -> EnsembleState:
    """Forgets all predictions where `reset` (a scalar bool, e.g. the world's `done`), else returns `state`."""
    return EnsembleState(buffer=jnp.where(reset, jnp.zeros_like(state.buffer), state.buffer),
                         valid=jnp.where(reset, jnp.zeros_like(state.valid), state.valid))


def temporal_ensemble(state: EnsembleState, chunk_prediction: jax.Array, m: float = DEFAULT_M,
                      enabled: jax.Array | bool = True) -> tuple[jax.Array, EnsembleState]:
    """Stores the latest prediction and returns the action to execute now.

    Args:
      state: the ensemble of this world (from `ensemble_init`, `ensemble_reset` or a previous call).
      chunk_prediction: (chunk, A), the actions predicted at this step for this and the next chunk - 1 steps.
      m: ensembling rate of the weights exp(-m * i), i = 0 for the oldest prediction.
      enabled: False returns chunk_prediction[0] (no ensembling); the prediction is stored either way, so
        switching it on mid-episode ensembles over the steps already seen.
    Returns:
      (action (A,), float32, in the units of the predictions; the updated state).
    """
    if chunk_prediction.shape != state.buffer.shape[1:]:
        raise ValueError(f"temporal_ensemble: chunk_prediction must have shape {state.buffer.shape[1:]}, "
                         f"got {chunk_prediction.shape}")
    chunk_prediction = chunk_prediction.astype(state.buffer.dtype)
    # Every stored prediction ages by one step; the one that was chunk - 1 steps old no longer covers a step.
    buffer = jnp.concatenate([chunk_prediction[None], state.buffer[:-1]])
    valid = jnp.concatenate([jnp.ones((1,), bool), state.valid[:-1]])
    ages = jnp.arange(buffer.shape[0])
    for_now = buffer[ages, ages]
    # i = the number of valid predictions older than this one (ages above it).
    older = jnp.cumsum(valid[::-1])[::-1] - valid
    weights = jnp.where(valid, jnp.exp(-m * older.astype(jnp.float32)), 0.0)
    ensembled = jnp.sum(weights[:, None] * for_now, axis=0) / jnp.sum(weights)
    action = jnp.where(enabled, ensembled, chunk_prediction[0])
    return action, EnsembleState(buffer=buffer, valid=valid)
