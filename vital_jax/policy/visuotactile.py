"""The BC policy as a one-world actor: observation -> action chunk -> temporal ensemble -> action.

The same composition serves the simulator evaluation (`vital_jax.envs.rollout`, vmapped over worlds) and
the deploy bridge, so deployment cannot drift from evaluation.
"""

from __future__ import annotations

import dataclasses
import functools

import jax

from vital_jax import config as config_io
from vital_jax.agents import bc
from vital_jax.data import Normaliser
from vital_jax.policy.ensemble import DEFAULT_M, EnsembleState, ensemble_init, temporal_ensemble


def bc_chunk(config: bc.BCConfig, params, normaliser: Normaliser, obs: dict) -> jax.Array:
    """(chunk, A) actions in data units for one world's observation (wrist_rgb uint8 (H, W, 3), tactile µT,
    touch: the touch memory (4,))."""
    return bc.predict_chunks(config, params, normaliser, obs["wrist_rgb"][None, None], obs["tactile"][None, None],
                             obs["touch"][None, None])[0]


def bc_actor(config: bc.BCConfig, ensemble: bool | None = None, m: float = DEFAULT_M):
    """Returns (act, init_policy) for `vital_jax.envs.rollout` with params = (network params, Normaliser):
    act(params, obs, EnsembleState) -> (action, state). `ensemble`: temporal ensembling on or off (default:
    the config's `ensemble`).

    The same functions for every seed of a config (`config_io.without_seed`), so the seeds of a method share
    one compiled rollout per setting (`eval.py --run A B C` compiles each setting once)."""
    ensemble = config.ensemble if ensemble is None else ensemble
    return _bc_actor(dataclasses.replace(config_io.without_seed(config), ensemble=ensemble), m)


@functools.cache
def _bc_actor(config: bc.BCConfig, m: float):
    def act(params, obs: dict, state: EnsembleState):
        network, normaliser = params
        return temporal_ensemble(state, bc_chunk(config, network, normaliser, obs), m=m, enabled=config.ensemble)

    def init_policy(rng: jax.Array) -> EnsembleState:
        del rng  # the BC policy is deterministic
        return ensemble_init(config.model.chunk, config.model.action_dim)

    return act, init_policy
