"""Wrappers, each doing one thing: episode length, batching over worlds, auto-reset, action noise.

Compose them as `AutoReset(Batched(EpisodeLimit(env, length)))` — `registry.load_batched` does exactly that.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from vital_jax import parallel
from vital_jax.envs.core import State


class EpisodeLimit:
    """Truncates an episode after `length` control steps: info["truncated"], done = terminated | truncated."""

    def __init__(self, env, length: int):
        self.env, self.length = env, length

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        state = self.env.step(state, action)
        truncated = (state.info["steps"] >= self.length) & ~state.info["terminated"]
        return state.replace(done=state.info["terminated"] | truncated, info={**state.info, "truncated": truncated})


class ActionNoise:
    """Executes each action with independent Gaussian noise (std `std`, metres) on its first `dims` values
    (the translation), drawn from the world's rng, which it does not advance: the world runs as it would
    under the noisy actions alone. A policy or expert acting through it is recorded with the action it chose,
    not the one executed — DART's demonstrations (Laskey et al., 2017): the expert's corrections from the
    states the noise pushes it to (collect.py --dart-mm). One world; wrap it inside `Batched`."""

    SALT = 0x0DA27  # the noise's stream of the world's rng

    def __init__(self, env, std: float, dims: int = 3):
        if std < 0:
            raise ValueError(f"ActionNoise: std must be >= 0, got {std}")
        self.env, self.std, self.dims = env, std, dims

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        noise = jax.random.normal(jax.random.fold_in(state.info["rng"], self.SALT), action.shape, action.dtype)
        mask = (jnp.arange(action.shape[-1]) < self.dims).astype(action.dtype)
        return self.env.step(state, action + self.std * mask * noise)


class Batched:
    """Runs `num_worlds` worlds with jax.vmap and renders their cameras as one batch.

    reset takes (num_worlds,) keys, step (num_worlds, A) actions; the returned State has a leading world axis.
    The worlds are split over the device mesh (`parallel.split`: each device steps its own, its host callbacks
    receive its slice) and rendered on the first device, where the Warp renderer's buffers are; on one device
    both are the identity. `num_worlds` must divide by the device count (a ValueError names it).
    """

    def __init__(self, env):
        parallel.check_divisible("num_worlds", env.num_worlds)
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rngs: jax.Array) -> State:
        if rngs.shape[0] != self.env.num_worlds:
            raise ValueError(f"reset: got {rngs.shape[0]} keys for an env built for {self.env.num_worlds} worlds")
        return parallel.split(lambda k: self._render(jax.vmap(self.env.reset)(k)))(rngs)

    def step(self, state: State, actions: jax.Array) -> State:
        if actions.shape != (self.env.num_worlds, self.env.action_size):
            raise ValueError(f"actions must have shape ({self.env.num_worlds}, {self.env.action_size}), "
                             f"got {actions.shape}")
        return parallel.split(lambda s, a: self._render(jax.vmap(self.env.step)(s, a)))(state, actions)

    def _render(self, state: State) -> State:
        """Inside `parallel.split`: this device's worlds with their cameras rendered."""
        return state.replace(obs={**state.obs, **parallel.on_first_device(self.env.render, state.data)})


class AutoReset:
    """Resets the worlds that are done after a batched step.

    The finished episode's last observation stays available as info["final_obs"] (for bootstrapping at time
    limits), and reward / done / terminated / truncated are those of the finished step. New starts are drawn
    from each world's own rng; the reset (and its rendering) is only computed on steps where a world is done.
    """

    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rngs: jax.Array) -> State:
        state = self.env.reset(rngs)
        return state.replace(info={**state.info, "final_obs": state.obs})

    def step(self, state: State, actions: jax.Array) -> State:
        state = self.env.step(state.replace(info={k: v for k, v in state.info.items() if k != "final_obs"}), actions)

        def reset_done(state):
            rngs = jax.vmap(lambda k: jax.random.split(k))(state.info["rng"])
            fresh = self.env.reset(rngs[:, 0])
            fresh = fresh.replace(info={**fresh.info, "rng": rngs[:, 1]})

            def pick(new, old):
                mask = state.done.reshape(state.done.shape + (1,) * (new.ndim - 1))
                return jnp.where(mask, new, old)

            fresh = fresh.replace(reward=state.reward, done=state.done, metrics=state.metrics)
            kept = jax.tree.map(pick, fresh.replace(data=None), state.replace(data=None))
            kept = kept.replace(data=jax.vmap(lambda d_old, d_new, done: d_old.where(done, d_new))(
                state.data, fresh.data, state.done))
            finished = {k: state.info[k] for k in ("terminated", "truncated", "failed")}
            return kept.replace(info={**kept.info, **finished})

        final_obs = state.obs
        state = jax.lax.cond(jnp.any(state.done), reset_done, lambda s: s, state)
        return state.replace(info={**state.info, "final_obs": final_obs})
