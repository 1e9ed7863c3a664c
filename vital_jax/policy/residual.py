"""Base + residual composition on the frozen BC policy, shared by RL training, evaluation and deployment.

  features      = the frozen BC encoders' image and tactile features, concatenated (B, F)
  base action   = the BC action as its config acts: the temporal ensemble of its chunks or the newest chunk's
                  first (data units; zero for RLPD, which has no base policy)
  offset        = actor(features, base / action_scale) in [-1, 1]^A, times offset_scale
  action        = base + offset * offset_scale
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct

from vital_jax import config as config_io
from vital_jax.agents import bc, residual
from vital_jax.data import Normaliser
from vital_jax.models import BCPolicy
from vital_jax.policy.ensemble import DEFAULT_M, EnsembleState, ensemble_init, temporal_ensemble


class Frozen(struct.PyTreeNode):
    """The frozen base policy of the RL phase, as one object (Octo's model-object pattern): the BC network
    and its normaliser, the action scales, and the configs that say how to run them. The configs are static
    (part of the tree's structure), so a jit-compiled function taking a Frozen retraces only for new configs.

    Attributes:
      bc_config: the BC run's config (the network, its inputs and augmentation).
      rl_config: the RL run's config (the method: "vital" composes base + residual, "rlpd" has no base).
      bc_params, normaliser: the BC network's parameters and the data's normalisation.
      action_scale: (A,) the data's largest absolute action; base actions are divided by it.
      offset_scale: (A,) the residual bound (vital) or the whole action range (rlpd), data units.
    """

    bc_config: bc.BCConfig = struct.field(pytree_node=False)
    rl_config: residual.RLConfig = struct.field(pytree_node=False)
    bc_params: dict
    normaliser: Normaliser
    action_scale: jnp.ndarray
    offset_scale: jnp.ndarray


def make_frozen(bc_config: bc.BCConfig, rl_config: residual.RLConfig, bc_params, normaliser: Normaliser) -> Frozen:
    """The frozen base of a BC run for an RL run of `rl_config`: offset_scale = offset_fraction x the data's
    largest absolute action (vital), or that whole range (rlpd). Its static configs carry no seeds
    (`config_io.without_seed`: the seeds reach the programs as rng), so the seeds of a method share compiled
    programs."""
    action_scale = jnp.maximum(jnp.asarray(normaliser.action_max_abs, jnp.float32), 1e-6)
    fraction = rl_config.offset_fraction if rl_config.method == "vital" else 1.0
    return Frozen(config_io.without_seed(bc_config), config_io.without_seed(rl_config), bc_params, normaliser,
                  action_scale, fraction * action_scale)


def encode(frozen: Frozen, wrist_rgb, tactile, touch, relevance=None, key=None, semantic: bool = True) -> jax.Array:
    """Features (B, F) of observations wrist_rgb uint8 (B, H, W, 3), tactile µT (B, D) and the touch memory
    (B, 4); augmented when a
    key is given (the BC run's shift and colour jitter, plus background replacement if `semantic`)."""
    bc_config = frozen.bc_config
    augment_config = dataclasses.replace(bc_config.augment, semantic=semantic)
    inputs = bc.model_inputs(bc_config, frozen.normaliser, wrist_rgb[:, None], tactile[:, None], touch[:, None],
                             None if relevance is None else relevance[:, None], key, augment_config)
    image, touch = BCPolicy(bc_config.model).apply(frozen.bc_params, **inputs, method=BCPolicy.encode)
    return jnp.concatenate([image[:, 0]] + ([] if touch is None else [touch[:, 0]]), -1)


def base_chunk(frozen: Frozen, features: jax.Array) -> jax.Array:
    """BC action chunks (B, chunk, A) in data units from features (B, F)."""
    model = frozen.bc_config.model
    image = features[:, None, :model.hidden]
    touch = features[:, None, model.hidden:] if model.use_tactile else None
    chunks = BCPolicy(model).apply(frozen.bc_params, image, touch, method=BCPolicy.actions_from_features)
    return frozen.normaliser.unnormalise_actions(chunks[:, -1])


def actor_offset(frozen: Frozen, actor_params, features, base) -> jax.Array:
    """The actor's offset in [-1, 1]^A (deterministic) for features (B, F) and base actions (B, A), data units."""
    return residual.policy_offset(frozen.rl_config, actor_params, features, base / frozen.action_scale)


def compose(frozen: Frozen, base, offset) -> jax.Array:
    """The executed action (B, A), data units: base + offset * offset_scale, offset in [-1, 1]^A."""
    return base + offset * frozen.offset_scale


def base_actions(frozen: Frozen, features, ensemble: EnsembleState, m: float = DEFAULT_M):
    """The base action per world (zeros for RLPD) and the updated ensembles: the temporal ensemble of the BC
    chunks, or the newest chunk's first action, as the BC config's `ensemble` says."""
    if frozen.rl_config.method == "rlpd":
        return jnp.zeros((features.shape[0], frozen.bc_config.model.action_dim)), ensemble
    chunks = base_chunk(frozen, features)
    return jax.vmap(functools.partial(temporal_ensemble, m=m, enabled=frozen.bc_config.ensemble))(ensemble, chunks)


def residual_actor(bc_config: bc.BCConfig):
    """(act, init_policy) for `vital_jax.envs.rollout` with params = (actor params, Frozen of `bc_config`):
    the final policy base + residual, deterministic. The same functions for every seed of a config
    (`config_io.without_seed`): one compiled rollout per setting for the seeds of a method."""
    return _residual_actor(config_io.without_seed(bc_config))


@functools.cache
def _residual_actor(bc_config: bc.BCConfig):

    def act(params, obs: dict, state: EnsembleState):
        actor_params, frozen = params
        features = encode(frozen, obs["wrist_rgb"][None], obs["tactile"][None], obs["touch"][None])
        batched = jax.tree.map(lambda x: x[None], state)
        base, batched = base_actions(frozen, features, batched)
        action = compose(frozen, base, actor_offset(frozen, actor_params, features, base))
        return action[0], jax.tree.map(lambda x: x[0], batched)

    def init_policy(rng):
        del rng
        return ensemble_init(bc_config.model.chunk, bc_config.model.action_dim)

    return act, init_policy
