"""A fixed-capacity replay buffer of vectorised-env transitions with n-step sampling, pure and jit-able.

Storage is time-major per world, (capacity, num_worlds, ...), so the transitions of one world's stream are
consecutive and an n-step return is a gather along time. What an observation *is* stays generic (any
pytree): raw pixels for the `paper` preset (augmented and encoded when sampled), or precomputed features
of several augmented copies for the `cpu` preset — the agent chooses; this module only stores and indexes.

A transition at (t, w): obs, the executed `action` data (any pytree), `reward`, `terminated` (the
episode ended in a terminal state: no bootstrap), `done` (terminated or truncated: the stream restarts
after it), and `next_obs` (the observation after the step; the final one when done).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


class Replay(struct.PyTreeNode):
    """The buffer: `data` holds every field with leading (capacity, num_worlds) axes; `size` rows are written."""

    data: dict
    size: jnp.ndarray  # int32 (): rows (batched steps) written

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def replay_init(example: dict, capacity: int) -> Replay:
    """An empty buffer for transitions shaped like `example` (leaves with a leading num_worlds axis)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + x.shape, x.dtype), example)
    return Replay(data=data, size=jnp.array(0, jnp.int32))


def replay_insert(replay: Replay, transition: dict) -> Replay:
    """Writes one batched step. The caller keeps size < capacity (checked on the host by the trainer)."""
    data = jax.tree.map(lambda buffer, x: buffer.at[replay.size].set(x), replay.data, transition)
    return replay.replace(data=data, size=replay.size + 1)


def replay_cut(replay: Replay) -> Replay:
    """Marks the last written row of every world an episode end (`done`, not `terminated`: a truncation, so
    its target still bootstraps from its own stored next_obs). A resumed run restarts its worlds in fresh
    episodes, so the row before the seam is followed by another episode's first: n-step windows must stop
    there. An empty buffer is returned as it is."""
    last = jnp.maximum(replay.size - 1, 0)
    done = replay.data["done"]
    cut = done.at[last].set(jnp.where(replay.size > 0, True, done[last]))
    return replay.replace(data={**replay.data, "done": cut})


def n_step_indices(key: jax.Array, size: jnp.ndarray, num_worlds: int, batch_size: int, n: int):
    """Uniform (t, w) starts with t + n - 1 < size, so every step of the window is written."""
    k_t, k_w = jax.random.split(key)
    t = jax.random.randint(k_t, (batch_size,), 0, jnp.maximum(size - n + 1, 1))
    w = jax.random.randint(k_w, (batch_size,), 0, num_worlds)
    return t, w


def n_step_sample(replay: Replay, key: jax.Array, batch_size: int, n: int, discount: float) -> dict:
    """Samples `batch_size` n-step transitions.

    Returns {every field at the start t, but next_* fields (next_obs, ...) at the bootstrap step t + j;
    "return": sum_{k<=j} discount^k r_{t+k}; "bootstrap": discount^(j+1) * (1 - terminated_{t+j})}, where
    j is the first k < n with done_{t+k}, else n - 1. The target is return + bootstrap * Q(next_obs).
    """
    num_worlds = replay.data["reward"].shape[1]
    t, w = n_step_indices(key, replay.size, num_worlds, batch_size, n)
    reward, done, terminated = (replay.data[k] for k in ("reward", "done", "terminated"))
    total = jnp.zeros(batch_size)
    bootstrap = jnp.zeros(batch_size)
    alive = jnp.ones(batch_size, bool)
    last = t
    for k in range(n):
        row = t + k
        total = total + jnp.where(alive, discount**k * reward[row, w], 0.0)
        bootstrap = jnp.where(alive, discount ** (k + 1) * (1.0 - terminated[row, w]), bootstrap)
        last = jnp.where(alive, row, last)
        alive = alive & ~done[row, w]
    # Fields named next_* (next_obs, and e.g. the base action there) are read at the bootstrap step.
    rows = {k: (last if k.startswith("next_") else t) for k in replay.data}
    sampled = {k: jax.tree.map(lambda x: x[rows[k], w], v) for k, v in replay.data.items()}
    return {**sampled, "return": total, "bootstrap": bootstrap}
