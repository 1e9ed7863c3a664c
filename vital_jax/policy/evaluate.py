"""Closed-loop evaluation in the simulator: N episodes of a one-world actor, vectorised over worlds (split over
the device mesh by `Batched`: each device steps its own worlds; the parameters replicated)."""

from __future__ import annotations

import dataclasses
import functools

import jax

from vital_jax import config as config_io
from vital_jax import parallel
from vital_jax.envs import Batched, EnvConfig, episode_steps, registry
from vital_jax.envs.rollout import jit_rollout, split_episodes
from vital_jax.policy.load import LoadedPolicy


@functools.cache
def eval_env(task: str, setting: str, config: EnvConfig, num_worlds: int) -> Batched:
    """The batched env of `task` in `setting` under `config` (a run's recorded EnvConfig). The same object
    for the same arguments: a compiled rollout takes its env as a static argument, so the runs a process
    evaluates in one setting (seeds of a method, or a trainer's repeated evaluations) share it."""
    return Batched(registry.load(task, config, num_worlds, setting))


def policy_env_config(policy: LoadedPolicy, **changes) -> EnvConfig:
    """The EnvConfig a loaded run was trained for (its record's `env`), with `changes` applied."""
    return dataclasses.replace(config_io.from_dict(EnvConfig, policy.env), **changes)


def evaluate(env: Batched, act, init_policy, episodes: int, seed: int = 0, params=None,
             keep=("wrist_rgb", "tactile")) -> dict:
    """Runs `episodes` episodes (in rounds of env.num_worlds) and counts the successes; `act` and `params`
    as in `vital_jax.envs.rollout.rollout`.

    Returns {episodes, successes, success_rate, lengths (steps to success, or the full episode),
    episodes_data (the recorded episodes, numpy, for videos)}."""
    steps = episode_steps(env.env)
    params = parallel.replicate(params)  # beside the worlds on every device, wherever they were
    rng = jax.random.PRNGKey(seed)
    recorded = []
    while len(recorded) < episodes:
        rng, key = jax.random.split(rng)
        recorded += split_episodes(jit_rollout(env, act, init_policy, key, steps, keep, params))
    recorded = recorded[:episodes]
    successes = int(sum(e["success"] for e in recorded))
    return {"episodes": episodes, "successes": successes, "success_rate": successes / episodes,
            "lengths": [int(e["length"]) for e in recorded], "episodes_data": recorded}
