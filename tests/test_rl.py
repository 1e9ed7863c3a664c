"""The RL pieces on synthetic features (no physics): n-step targets, the critic ensemble, the residual
bound, and the update."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vital_jax.agents import residual
from vital_jax.data.replay import n_step_sample, replay_init, replay_insert
from vital_jax.models.rl import CriticEnsemble

FEATURES, ACTIONS = 6, 3


def small(method: str = "vital") -> residual.RLConfig:
    return dataclasses.replace(residual.rl_preset("cpu", method), critic_hidden=(16, 16), batch_size=8, utd=3,
                               actor_warmup_steps=50,
                               actor_hidden=(16,) * (4 if method == "rlpd" else 1))


def test_n_step_target_matches_hand_computation():
    """One world, 7 steps: a terminal end at t=2, a time-limit truncation at t=5."""
    rewards = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0], np.float32)
    terminated = np.array([0, 0, 1, 0, 0, 0, 0], bool)
    done = np.array([0, 0, 1, 0, 0, 1, 0], bool)
    replay = replay_init({"obs": jnp.zeros((1, 1)), "next_obs": jnp.zeros((1, 1)), "reward": jnp.zeros(1),
                          "terminated": jnp.zeros(1, bool), "done": jnp.zeros(1, bool)}, capacity=10)
    for t in range(7):
        replay = replay_insert(replay, {"obs": jnp.full((1, 1), t, jnp.float32),
                                        "next_obs": jnp.full((1, 1), t + 1, jnp.float32),
                                        "reward": jnp.asarray(rewards[t:t + 1]),
                                        "terminated": jnp.asarray(terminated[t:t + 1]),
                                        "done": jnp.asarray(done[t:t + 1])})
    g, n = 0.9, 3
    # By hand: (return, bootstrap factor, bootstrap state) for each start t (t + n - 1 < 7 -> t <= 4).
    expected = {0: (1 + g * 2 + g * g * 3, 0.0, 3),       # ends terminally at t=2: no bootstrap
                1: (2 + g * 3, 0.0, 3),
                2: (3.0, 0.0, 3),
                3: (4 + g * 5 + g * g * 6, g ** 3, 6),    # truncated at t=5: bootstrap from its final obs
                4: (5 + g * 6, g ** 2, 6)}
    batch = jax.jit(lambda k: n_step_sample(replay, k, 256, n, g))(jax.random.PRNGKey(0))
    starts = np.asarray(batch["obs"][:, 0]).astype(int)
    assert set(starts) == set(expected)  # every valid start is drawn, and no other
    for i, t in enumerate(starts):
        total, bootstrap, state = expected[t]
        assert float(batch["return"][i]) == pytest.approx(total, rel=1e-6)
        assert float(batch["bootstrap"][i]) == pytest.approx(bootstrap, rel=1e-6)
        assert int(batch["next_obs"][i, 0]) == state


def test_critic_ensemble_members_are_independent():
    critic = CriticEnsemble(members=3, hidden=(8, 8))
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 4))
    params = critic.init(jax.random.PRNGKey(1), x)
    q = critic.apply(params, x)
    assert q.shape == (3, 5)
    assert not np.allclose(q[0], q[1])  # differently initialised members
    kernel = params["params"]["critic"]["Dense_0"]["kernel"]
    assert kernel.shape == (3, 4, 8)  # stacked along the ensemble axis, one module
    grads = jax.grad(lambda p: critic.apply(p, x)[0].sum())(params)
    member_grads = jax.tree.map(lambda g: np.abs(np.asarray(g)).reshape(3, -1).sum(1), grads)
    for leaf in jax.tree.leaves(member_grads):
        assert leaf[0] > 0 and leaf[1] == 0 and leaf[2] == 0  # member 0's Q depends on member 0 only


def _fake_sample_fn(key):
    keys = jax.random.split(key, 6)
    return {"features": jax.random.normal(keys[0], (8, FEATURES)),
            "next_features": jax.random.normal(keys[1], (8, FEATURES)),
            "base": jax.random.uniform(keys[2], (8, ACTIONS), minval=-1, maxval=1),
            "next_base": jax.random.uniform(keys[3], (8, ACTIONS), minval=-1, maxval=1),
            "offset": jax.random.uniform(keys[4], (8, ACTIONS), minval=-1, maxval=1),
            "return": jax.random.normal(keys[5], (8,)), "bootstrap": jnp.full((8,), 0.99 ** 3)}


def randomised(params, key):
    """Params with every leaf redrawn from N(0, 1): a trained-looking actor (a fresh one outputs zero)."""
    leaves, tree = jax.tree.flatten(params)
    keys = jax.random.split(key, len(leaves))
    return jax.tree.unflatten(tree, [jax.random.normal(k, x.shape) for k, x in zip(keys, leaves)])


def test_fresh_residual_is_zero_and_offsets_are_bounded():
    config = small()
    state = residual.init(jax.random.PRNGKey(0), config, FEATURES, ACTIONS)
    features = jax.random.normal(jax.random.PRNGKey(1), (64, FEATURES))
    assert float(jnp.abs(residual.policy_offset(config, state.actor, features, jnp.ones((64, ACTIONS)))).max()) == 0
    big = 1e3 * features
    offset = residual.policy_offset(config, randomised(state.actor, jax.random.PRNGKey(3)), big,
                                    jnp.ones((64, ACTIONS)))
    assert float(jnp.abs(offset).max()) <= 1.0 and float(jnp.abs(offset).max()) > 0.9
    explored = residual.explore(config, jax.random.PRNGKey(2), offset, 5.0)
    assert float(jnp.abs(explored).max()) <= 1.0
    scale = jnp.array([0.002, 0.002, 0.004])  # 20 % of the largest absolute actions, m
    assert np.all(np.abs(np.asarray(explored * scale)) <= np.asarray(scale) + 1e-9)
    assert float(residual.noise_std(config, 0)) == pytest.approx(0.25)
    assert float(residual.noise_std(config, config.noise_steps // 2)) == pytest.approx(0.175)
    assert float(residual.noise_std(config, 10 * config.noise_steps)) == pytest.approx(0.1)


def test_offsets_on_the_first_offset_dims_only():
    """offset_dims=2 (of 3 here; the paper preset's 3 of 4 is x, y, z and not yaw): the actor and its exploration
    leave the last value's offset exactly 0 (the critics' target smoothing uses the same mask); RLPD, whose actor is the whole policy, ignores it."""
    config = dataclasses.replace(small(), offset_dims=2)
    state = residual.init(jax.random.PRNGKey(0), config, FEATURES, ACTIONS)
    actor = randomised(state.actor, jax.random.PRNGKey(3))
    features = 1e3 * jax.random.normal(jax.random.PRNGKey(1), (64, FEATURES))
    offset = residual.policy_offset(config, actor, features, jnp.ones((64, ACTIONS)))
    assert float(jnp.abs(offset[:, :2]).max()) > 0.9 and float(jnp.abs(offset[:, 2]).max()) == 0
    assert float(jnp.abs(residual.explore(config, jax.random.PRNGKey(2), offset, 5.0)[:, 2]).max()) == 0
    rlpd = dataclasses.replace(small("rlpd"), offset_dims=2)
    np.testing.assert_array_equal(residual.offset_mask(rlpd, ACTIONS), np.ones(ACTIONS))
    paper, paper_rlpd = residual.rl_preset("paper", "vital"), residual.rl_preset("paper", "rlpd")
    assert (paper.offset_dims, paper.actor_q, paper_rlpd.actor_q) == (3, "min", "mean")
    np.testing.assert_array_equal(residual.offset_mask(paper, 4), [1, 1, 1, 0])


@pytest.mark.parametrize("method", residual.METHODS)
def test_update_changes_params_and_is_deterministic(method):
    config = small(method)
    update = jax.jit(lambda s, n: residual.update(config, s, _fake_sample_fn, n))
    frozen_actor = update(residual.init(jax.random.PRNGKey(4), config, FEATURES, ACTIONS), jnp.array(10))[0]
    assert all(jax.tree.leaves(jax.tree.map(np.array_equal, frozen_actor.actor,
                                            residual.init(jax.random.PRNGKey(4), config, FEATURES, ACTIONS).actor)))
    runs = []
    for _ in range(2):
        state = residual.init(jax.random.PRNGKey(4), config, FEATURES, ACTIONS)
        new, metrics = update(state, jnp.array(100))
        runs.append(jax.device_get(metrics))
        for name in ("critic", "target_critic"):
            moved = jax.tree.map(lambda a, b: not np.array_equal(a, b), getattr(state, name), getattr(new, name))
            assert all(jax.tree.leaves(moved)), f"{name} did not change"
        # The actor's output layer starts at zero, so its first step moves that layer (the rest next time).
        out = lambda p: p["params"]["out"]  # noqa: E731
        assert all(jax.tree.leaves(jax.tree.map(lambda a, b: not np.array_equal(a, b), out(state.actor),
                                                out(new.actor))))
        assert int(new.updates) == config.utd
    assert runs[0] == runs[1] and np.isfinite(runs[0]["critic_loss"])


@pytest.mark.parametrize("actor_q, penalty", [("min", 0.0), ("mean", 0.0), ("min", 0.4)])
def test_actor_objective_is_the_critics_minimum_or_mean_less_the_offset_penalty(actor_q, penalty):
    """The actor's objective, recomputed from the critic ensemble applied directly: the batch mean of the
    members' minimum (DrQ-v2, ViTaL) or mean (RLPD) at the actor's offset, less penalty * mean|Q| * offset^2."""
    config = dataclasses.replace(small(), actor_q=actor_q, offset_penalty=penalty, actor_l2=0.0)
    state = residual.init(jax.random.PRNGKey(0), config, FEATURES, ACTIONS)
    # The actor's output layer starts at zero (offset 0); move every weight so the offset is not.
    leaves, tree = jax.tree.flatten(state.actor)
    keys = jax.random.split(jax.random.PRNGKey(2), len(leaves))
    state = state.replace(actor=jax.tree.unflatten(tree, [x + 0.3 * jax.random.normal(k, x.shape)
                                                          for x, k in zip(leaves, keys)]))
    keys = jax.random.split(jax.random.PRNGKey(1), 2)
    batch = {"features": jax.random.normal(keys[0], (8, FEATURES)), "base": jax.random.normal(keys[1], (8, ACTIONS))}
    _, metrics = residual._actor_step(config, state, batch)
    offset = np.asarray(residual.policy_offset(config, state.actor, batch["features"], batch["base"]))
    critic = CriticEnsemble(config.critic_members, config.critic_hidden)
    qs = np.asarray(critic.apply(state.critic, jnp.concatenate([batch["features"], batch["base"], offset], -1)))
    assert qs.shape == (2, 8) and np.abs(qs[0] - qs[1]).max() > 1e-3 and np.abs(offset).mean() > 0.05
    q = qs.min(0) if actor_q == "min" else qs.mean(0)
    expected_loss = -q.mean() + penalty * np.abs(q).mean() * np.square(offset).mean()
    assert float(metrics["actor_q"]) == pytest.approx(float(q.mean()), rel=1e-5)
    assert float(metrics["actor_loss"]) == pytest.approx(float(expected_loss), rel=1e-5)
