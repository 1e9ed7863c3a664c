"""Whole-episode rollouts of a one-world policy in a batch of worlds, as one jit-compiled `lax.scan`."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from vital_jax.envs.wrappers import Batched


def rollout(env: Batched, act, init_policy, rng: jax.Array, num_steps: int,
            keep=("wrist_rgb", "wrist_seg", "tactile", "touch"),
            params=None):
    """Runs `num_steps` control steps of `act` in env.num_worlds worlds (no auto-reset).

    Args:
      env: a `Batched` env.
      act: one-world policy `(obs, policy_state) -> (action, policy_state)`, or, when `params` is given,
        `(params, obs, policy_state) -> ...` with the same params for every world (network weights: passing
        them as an argument, not in a closure, lets one compiled rollout serve every evaluation of a run).
      init_policy: `rng -> policy_state`.
      keep: observation keys to record (privileged is always recorded).
    Returns:
      A dict of arrays with a leading (num_steps + 1) time axis then the world axis: the observations
      (index 0 is after reset), `actions` (index t is the action taken at obs t; the last is zero),
      `reward`, `success` and `done` (index t is the outcome of the step into obs t), and the world's
      `tactile_baseline` (raw µT, constant within an episode).
    """
    k_env, k_pol = jax.random.split(rng)
    n = env.num_worlds
    state = env.reset(jax.random.split(k_env, n))
    policy = jax.vmap(init_policy)(jax.random.split(k_pol, n))

    def record(state):
        return {**{k: state.obs[k] for k in keep}, "privileged": state.obs["privileged"], "reward": state.reward,
                "success": state.metrics["success"], "done": state.done,
                "tactile_baseline": state.info["tactile_baseline"]}

    def body(carry, _):
        state, policy = carry
        if params is None:
            action, policy = jax.vmap(act)(state.obs, policy)
        else:
            action, policy = jax.vmap(act, in_axes=(None, 0, 0))(params, state.obs, policy)
        state = env.step(state, action)
        return (state, policy), (action, record(state))

    _, (actions, trajectory) = jax.lax.scan(body, (state, policy), length=num_steps)
    first = record(state)
    out = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, trajectory)
    out["actions"] = jnp.concatenate([actions, jnp.zeros_like(actions[:1])])
    return out


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 4, 5))
def jit_rollout(env, act, init_policy, rng, num_steps, keep=("wrist_rgb", "wrist_seg", "tactile", "touch"), params=None):
    """`rollout`, jit-compiled (env, act and init_policy are static: keep the same objects to reuse it)."""
    return rollout(env, act, init_policy, rng, num_steps, keep, params)


def split_episodes(trajectory: dict, stop_on_success: bool = True) -> list[dict]:
    """Splits a `rollout` output into one dict of numpy arrays per world, cut after its first success.

    Each episode holds the recorded observations and actions for steps 0..L-1 (L = first success + 1, or
    the whole rollout), `success` (bool) and `length` (L).
    """
    host = jax.tree.map(np.asarray, trajectory)
    episodes = []
    for world in range(host["success"].shape[1]):
        success = host["success"][:, world] > 0
        length = int(np.argmax(success)) + 1 if (stop_on_success and success.any()) else success.shape[0]
        episode = jax.tree.map(lambda x: x[:length, world], host)
        episode["success"] = bool(success.any())
        episode["length"] = length
        episodes.append(episode)
    return episodes
