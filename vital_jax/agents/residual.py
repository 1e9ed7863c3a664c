"""Residual n-step DDPG (ViTaL) and the RLPD baseline: one actor-critic on frozen BC features.

ViTaL: the BC encoders and base policy are frozen; the actor maps (image features, tactile features,
base action) to an offset in [-1, 1]^A (tanh), scaled by `offset_scale` (20 % of the largest absolute
action in the training data); the executed action is base + offset. The critic ensemble scores
(features, base action, offset). RLPD: the same machinery with no base policy (base action 0) and the
offset scale set to the full action range, so the actor is the whole policy; its batches are half
demonstrations, half online data, and its actor has four hidden layers.

Both take the frozen BC encoders' features as the observation: learning a ResNet from scratch at an
update-to-data ratio of 16 is out of reach of a 2-core CPU, and the paper gives both methods "identical
visual and tactile observations". The README says so beside the RLPD numbers.

Everything here is pure: `init(rng, config, feature_dim, action_dim) -> RLState` and
`update(config, state, sample_fn, offset_scale) -> (state, metrics)`, where the UTD critic updates run as
one `lax.scan` and the actor is updated once after them. `RLConfig` and `rl_preset` live in
`vital_jax.agents.config` (importable without JAX) and are named here too.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optax
from flax import struct

from vital_jax.agents.config import RL_METHODS, RLConfig, rl_preset  # noqa: F401
from vital_jax.models.rl import CriticEnsemble, SquashedActor
from vital_jax.runs import Checkpointer

METHODS = RL_METHODS


class RLState(struct.PyTreeNode):
    """Networks, optimisers and counters of an RL run."""

    updates: jnp.ndarray
    actor: dict
    critic: dict
    target_critic: dict
    actor_opt: optax.OptState
    critic_opt: optax.OptState
    rng: jnp.ndarray


def networks(config: RLConfig, action_dim: int) -> tuple[SquashedActor, CriticEnsemble]:
    return (SquashedActor(action_dim, config.actor_hidden),
            CriticEnsemble(config.critic_members, config.critic_hidden))


def _actor_optimizer(config: RLConfig):
    return optax.adam(config.actor_lr)


def _critic_optimizer(config: RLConfig):
    return optax.adam(config.critic_lr)


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _init_params(rng: jax.Array, config: RLConfig, feature_dim: int, action_dim: int):
    actor, critic = networks(config, action_dim)
    k_actor, k_critic = jax.random.split(rng)
    return (actor.init(k_actor, jnp.zeros((1, feature_dim + action_dim)), jnp.ones(action_dim)),
            critic.init(k_critic, jnp.zeros((1, feature_dim + 2 * action_dim))))


def init(rng: jax.Array, config: RLConfig, feature_dim: int, action_dim: int) -> RLState:
    """Fresh networks for `feature_dim` observation features and `action_dim` actions: one compiled
    initialiser, drawn with the non-partitionable threefry as `vital_jax.agents.bc.init` explains."""
    k_params, rng = jax.random.split(rng)
    with jax.threefry_partitionable(False):
        actor_params, critic_params = _init_params(k_params, config, feature_dim, action_dim)
    target_params = jax.tree.map(jnp.copy, critic_params)  # its own buffers: the update donates both
    return RLState(jnp.array(0, jnp.int32), actor_params, critic_params, target_params,
                   _actor_optimizer(config).init(actor_params), _critic_optimizer(config).init(critic_params), rng)


def noise_std(config: RLConfig, transitions: jax.Array) -> jax.Array:
    """linear(noise_start, noise_end, noise_steps) at `transitions` collected."""
    fraction = jnp.clip(transitions / config.noise_steps, 0.0, 1.0)
    return config.noise_start + fraction * (config.noise_end - config.noise_start)


def offset_mask(config: RLConfig, action_dim: int) -> jax.Array:
    """(A,) 1 on the action values the residual may offset, 0 elsewhere: the first `offset_dims` for ViTaL
    (3: x, y, z, as the original code), every value when it is 0 and for RLPD (whose actor is the policy)."""
    dims = config.offset_dims if config.method == "vital" and config.offset_dims > 0 else action_dim
    return (jnp.arange(action_dim) < dims).astype(jnp.float32)


def policy_offset(config: RLConfig, actor_params, features: jax.Array, base_scaled: jax.Array) -> jax.Array:
    """The actor's offset in [-1, 1]^A (tanh; 0 outside `offset_mask`) for features (B, F) and the base
    action / action scale (B, A)."""
    actor, _ = networks(config, base_scaled.shape[-1])
    return actor.apply(actor_params, jnp.concatenate([features, base_scaled], -1),
                       offset_mask(config, base_scaled.shape[-1]))


def explore(config: RLConfig, key: jax.Array, offset: jax.Array, std: jax.Array) -> jax.Array:
    """Gaussian exploration around an offset in [-1, 1], kept in [-1, 1] (and at 0 outside `offset_mask`)."""
    noise = std * jax.random.normal(key, offset.shape) * offset_mask(config, offset.shape[-1])
    return jnp.clip(offset + noise, -1.0, 1.0)


def _q(config: RLConfig, critic_params, features, base_scaled, offset) -> jax.Array:
    _, critic = networks(config, base_scaled.shape[-1])
    return critic.apply(critic_params, jnp.concatenate([features, base_scaled, offset], -1))


def _critic_step(config: RLConfig, state: RLState, batch: dict, std: jax.Array):
    """One critic update on an n-step batch, then Polyak averaging of the target critics."""
    rng, k_noise, k_members = jax.random.split(state.rng, 3)
    next_offset = policy_offset(config, state.actor, batch["next_features"], batch["next_base"])
    smoothing = jnp.clip(std * jax.random.normal(k_noise, next_offset.shape), -config.noise_clip, config.noise_clip)
    smoothing = smoothing * offset_mask(config, next_offset.shape[-1])
    next_offset = jnp.clip(next_offset + smoothing, -1.0, 1.0)
    next_q = _q(config, state.target_critic, batch["next_features"], batch["next_base"], next_offset)
    members = jax.random.choice(k_members, config.critic_members, (config.target_members,), replace=False)
    target = batch["return"] + batch["bootstrap"] * next_q[members].min(0)
    target = jax.lax.stop_gradient(target)

    def loss_fn(params):
        q = _q(config, params, batch["features"], batch["base"], batch["offset"])
        return jnp.mean(jnp.square(q - target[None])) * config.critic_members, q

    (loss, q), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.critic)
    updates, critic_opt = _critic_optimizer(config).update(grads, state.critic_opt, state.critic)
    critic = optax.apply_updates(state.critic, updates)
    target_critic = optax.incremental_update(critic, state.target_critic, config.tau)
    state = state.replace(critic=critic, target_critic=target_critic, critic_opt=critic_opt, rng=rng)
    return state, {"critic_loss": loss, "q": q.mean(), "target": target.mean()}


def _actor_step(config: RLConfig, state: RLState, batch: dict):
    """One actor update: maximise the critics' Q of the actor's offset (their minimum or mean, `actor_q`), less
    `offset_penalty` times mean|Q| times the squared offset, with an L2 weight penalty."""

    def loss_fn(params):
        offset = policy_offset(config, params, batch["features"], batch["base"])
        qs = _q(config, state.critic, batch["features"], batch["base"], offset)
        q = qs.min(0) if config.actor_q == "min" else qs.mean(0)
        l2 = sum(jnp.sum(jnp.square(w)) for w in jax.tree.leaves(params))
        penalty = config.offset_penalty * jax.lax.stop_gradient(jnp.abs(q).mean()) * jnp.mean(jnp.square(offset))
        return -q.mean() + penalty + config.actor_l2 * l2, q.mean()

    (loss, q), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.actor)
    updates, actor_opt = _actor_optimizer(config).update(grads, state.actor_opt, state.actor)
    return state.replace(actor=optax.apply_updates(state.actor, updates), actor_opt=actor_opt), {
        "actor_loss": loss, "actor_q": q}


def update(config: RLConfig, state: RLState, sample_fn, transitions: jax.Array) -> tuple[RLState, dict]:
    """`config.utd` critic updates (a lax.scan), then one actor update, on batches from `sample_fn(key)`.

    sample_fn returns {features, base, offset, return, bootstrap, next_features, next_base} (the base
    actions divided by the action scale, offsets in [-1, 1]); `transitions` collected so far set the
    target smoothing noise."""
    std = noise_std(config, transitions)

    def body(state, _):
        rng, key = jax.random.split(state.rng)
        batch = sample_fn(key)
        return _critic_step(config, state.replace(rng=rng), batch, std)

    state, metrics = jax.lax.scan(body, state, length=config.utd)
    rng, key = jax.random.split(state.rng)
    state = state.replace(rng=rng)
    stepped, actor_metrics = _actor_step(config, state, sample_fn(key))
    learn_actor = transitions >= config.actor_warmup_steps
    state = jax.tree.map(lambda new, old: jnp.where(learn_actor, new, old), stepped, state)
    metrics = {k: v.mean() for k, v in metrics.items()}
    return state.replace(updates=state.updates + config.utd), {**metrics, **actor_metrics}


def load_actor(run_dir, config: RLConfig, feature_dim: int, action_dim: int):
    """The actor's parameters from the latest checkpoint of the RL run at `run_dir` (the learner and the
    replay stay on disk), restored against the shapes `config` gives for `feature_dim` and `action_dim`."""
    template = jax.eval_shape(lambda: init(jax.random.PRNGKey(0), config, feature_dim, action_dim).actor)
    checkpointer = Checkpointer(run_dir)
    actor = checkpointer.restore({"actor": template})["actor"]
    checkpointer.close()
    return actor
