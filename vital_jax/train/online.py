"""Online RL in vectorised worlds: one jit-compiled iteration = one batched env step + UTD updates.

The replay keeps either raw observations (`replay="pixels"`: augmented and encoded when sampled, the
paper's way) or the features of `feature_copies` augmented copies of each observation, encoded once when
inserted (`replay="features"`, the cpu preset: re-encoding 16 x 256 augmented images per env step is far
beyond 2 CPU cores). Both sit behind `sample_fn`, which returns feature batches for the update.

Seeds: everything here runs S independent seeds at once, S >= 1 (one run is S = 1; one code path). The
frozen bases, the learners and the replays carry a leading seed axis and the policy side is `jax.vmap`-ed
over it; the worlds of all seeds are one batch of the env (`num_worlds` = W x S), interleaved: world w of
seed s is the env's world w * S + s, so a device's contiguous slice of the env's worlds holds the same
worlds of every seed, the slice the seed-major policy arrays (S, W, ...) split over the mesh put there.
A seed's worlds, noise and updates are its own: it is the run that seed would be alone (tests/test_train.py).
"""

from __future__ import annotations

import functools
import logging

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vital_jax import parallel, spaces
from vital_jax.agents import residual
from vital_jax.data import Dataset, iter_episodes
from vital_jax.data.replay import Replay, n_step_sample, replay_init, replay_insert
from vital_jax.data.sim import RELEVANT_CLASSES
from vital_jax.envs import EnvConfig, State
from vital_jax.policy.ensemble import EnsembleState, empty_ensembles
from vital_jax.policy.residual import Frozen, actor_offset, base_actions, compose, encode

log = logging.getLogger(__name__)


class Carry(struct.PyTreeNode):
    """The interaction state between iterations: the env's worlds (W x S, interleaved) and per seed (S, W, ...)
    each world's policy state."""

    env: State
    ensemble: EnsembleState     # (S, W, ...) per world
    base: jnp.ndarray           # (S, W, A) the base action for the current observation
    features: jnp.ndarray       # (S, W, F) un-augmented features of the current observation (for acting)


def seed_map(fn, *args):
    """fn(*args) on each seed's slice of args (a leading seed axis on every leaf), stacked: `jax.vmap`, but on a
    CPU one seed after another (`lax.map`). For the BC networks, whose parameters differ by seed: vmapped, a
    convolution's kernels gain a batch axis and XLA's CPU backend runs it as a grouped convolution, 12x slower
    than the seeds' convolutions one after another (usb's cpu encoder on 3 seeds x 8 worlds: 55.6 ms against
    3 x 4.5 ms; the actors and critics, dense layers alone, run vmapped as fast as one after another)."""
    if jax.default_backend() == "cpu":
        return jax.lax.map(lambda a: fn(*a), args)
    return jax.vmap(fn)(*args)


def by_seed(tree, seeds: int):
    """The env's worlds (W x S, ...) of a tree as (S, W, ...): world w of seed s is the env's world w * S + s."""
    return jax.tree.map(lambda x: jnp.swapaxes(x.reshape((-1, seeds) + x.shape[1:]), 0, 1), tree)


def by_world(tree):
    """(S, W, ...) as the env's worlds (W x S, ...), the inverse of `by_seed`."""
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:]), tree)


def stored_obs(frozen: Frozen, key, wrist_rgb, tactile, touch, relevance):
    """What the replay keeps of observations (W, ...): raw pixels, or (W, K, F) augmented features."""
    rl_config = frozen.rl_config
    if rl_config.replay == "pixels":
        return {"wrist_rgb": wrist_rgb, "tactile": tactile, "touch": touch, "relevance": relevance}
    keys = jax.random.split(key, rl_config.feature_copies)
    feats = jax.vmap(lambda k: encode(frozen, wrist_rgb, tactile, touch, relevance, k, rl_config.semantic))(keys)
    return jnp.swapaxes(feats, 0, 1)


def featurise(frozen: Frozen, key, stored) -> jax.Array:
    """Features (B, F) of sampled stored observations: one random copy, or augment + encode pixels."""
    if frozen.rl_config.replay == "pixels":
        return encode(frozen, stored["wrist_rgb"], stored["tactile"], stored["touch"], stored["relevance"], key,
                      frozen.rl_config.semantic)
    pick = jax.random.randint(key, (stored.shape[0],), 0, stored.shape[1])
    return stored[jnp.arange(stored.shape[0]), pick]


def _fresh_start(frozen: Frozen, obs: dict, num_worlds: int):
    """(features, base actions, ensembles) of worlds that start an episode at observation `obs`."""
    features = encode(frozen, obs["wrist_rgb"], obs["tactile"], obs["touch"])
    ensemble = empty_ensembles(frozen.bc_config.model.chunk, frozen.bc_config.model.action_dim, num_worlds)
    base, ensemble = base_actions(frozen, features, ensemble)
    return features, base, ensemble


@functools.partial(jax.jit, static_argnums=0)  # one compiled reset per env (op by op it took 7 s a call)
def start(env, frozen: Frozen, rngs) -> Carry:
    """Resets every world and computes the first base actions: seed s's W worlds from its key rngs[s]
    (S keys; `frozen` stacked over the S seeds, the env's worlds W x S)."""
    seeds = rngs.shape[0]
    worlds = env.num_worlds // seeds
    state = env.reset(by_world(jax.vmap(lambda k: jax.random.split(k, worlds))(rngs)))
    features, base, ensemble = seed_map(lambda f, obs: _fresh_start(f, obs, worlds), frozen, by_seed(state.obs, seeds))
    return Carry(state, ensemble, base, features)


def interact(env, frozen: Frozen, actor_params, carry: Carry, keys, std):
    """One batched env step with exploration, the seeds' actions in one batch; returns (next carry, the
    transitions for the seeds' replays, (S, W, ...)). keys: one per seed (S, 2)."""
    seeds = keys.shape[0]
    k_noise, k_obs, k_next = jnp.swapaxes(jax.vmap(lambda k: jax.random.split(k, 3))(keys), 0, 1)

    def act(frozen, actor_params, features, base, key):
        offset = residual.explore(frozen.rl_config, key, actor_offset(frozen, actor_params, features, base), std)
        return offset, compose(frozen, base, offset)

    offset, action = jax.vmap(act)(frozen, actor_params, carry.features, carry.base, k_noise)
    obs = carry.env.obs
    state = env.step(carry.env, by_world(action))
    step = by_seed({"obs": obs, "final": state.info["final_obs"], "reset": state.obs, "reward": state.reward,
                    "terminated": state.info["terminated"], "done": state.done, "success": state.metrics["success"]},
                   seeds)

    def record(frozen, ensemble, base, offset, step, k_obs, k_next):
        """One seed's transitions (W, ...) and its worlds' next policy state."""
        obs, final = step["obs"], step["final"]
        final_features = encode(frozen, final["wrist_rgb"], final["tactile"], final["touch"])
        final_base, continued = base_actions(frozen, final_features, ensemble)
        transition = {
            "obs": stored_obs(frozen, k_obs, obs["wrist_rgb"], obs["tactile"], obs["touch"], _relevance(obs)),
            "next_obs": stored_obs(frozen, k_next, final["wrist_rgb"], final["tactile"], final["touch"],
                                   _relevance(final)),
            "base": base / frozen.action_scale, "next_base": final_base / frozen.action_scale, "offset": offset,
            **{k: step[k] for k in ("reward", "terminated", "done", "success")}}
        # Worlds that finished start a new episode: fresh ensemble, base action of the reset observation.
        done = step["done"]
        fresh_features, fresh_base, fresh = _fresh_start(frozen, step["reset"], done.shape[0])

        def pick(new, old):
            return jnp.where(done.reshape(done.shape + (1,) * (new.ndim - 1)), new, old)

        return (jax.tree.map(pick, fresh, continued), pick(fresh_base, final_base),
                pick(fresh_features, final_features)), transition

    (ensemble, base, features), transition = seed_map(record, frozen, carry.ensemble, carry.base, offset, step,
                                                      k_obs, k_next)
    return Carry(state, ensemble, base, features), transition


def _relevance(obs: dict) -> jax.Array:
    """The pixels semantic augmentation keeps (target, held object, gripper), as in the demonstrations."""
    return jnp.isin(obs["wrist_seg"], jnp.asarray([int(c) for c in RELEVANT_CLASSES]))


def make_sample_fn(frozen: Frozen, online: Replay, demos: Replay | None):
    """sample_fn(key) -> an n-step feature batch of one seed; with demos, `demo_fraction` of it from the demos."""
    rl_config = frozen.rl_config

    def from_replay(key, replay, size):
        k_sample, k_obs, k_next = jax.random.split(key, 3)
        batch = n_step_sample(replay, k_sample, size, rl_config.n_step, rl_config.discount)
        return {"features": featurise(frozen, k_obs, batch["obs"]),
                "next_features": featurise(frozen, k_next, batch["next_obs"]),
                **{k: batch[k] for k in ("base", "next_base", "offset", "return", "bootstrap")}}

    demo_size = int(round(rl_config.batch_size * rl_config.demo_fraction)) if demos is not None else 0

    def sample_fn(key):
        k_online, k_demo = jax.random.split(key)
        batch = from_replay(k_online, online, rl_config.batch_size - demo_size)
        if demo_size:
            demo = from_replay(k_demo, demos, demo_size)
            batch = jax.tree.map(lambda a, b: jnp.concatenate([a, b]), batch, demo)
        return parallel.shard_batch(batch)  # the learner's batch split over the mesh

    return sample_fn


@functools.partial(jax.jit, static_argnums=0, donate_argnums=(3, 4))
def iteration(env, frozen: Frozen, demos: Replay | None, carry: Carry, learner, transitions):
    """One env step in every world, then in each seed `utd` critic updates and one actor update (after warm-up).

    frozen, demos, learner = (RLState, Replay): stacked over the seeds; `transitions` collected by each seed
    before this iteration. Returns (carry, learner, metrics), each metric (S,)."""
    rl_config = frozen.rl_config
    rl_state, replay = learner
    rng, k_step = jnp.swapaxes(jax.vmap(jax.random.split)(rl_state.rng), 0, 1)
    std = residual.noise_std(rl_config, transitions)
    carry, transition = interact(env, frozen, rl_state.actor, carry, k_step, std)
    replay = jax.vmap(replay_insert)(replay, transition)
    rl_state = rl_state.replace(rng=rng)
    warm = transitions + rl_config.num_worlds >= rl_config.warmup_steps

    def learn(frozen, state, replay, demos):
        return residual.update(rl_config, state, make_sample_fn(frozen, replay, demos), transitions)

    def learn_seeds(state):
        return jax.vmap(learn)(frozen, state, replay, demos)

    metrics_shape = jax.eval_shape(learn_seeds, rl_state)[1]
    rl_state, metrics = jax.lax.cond(warm, learn_seeds, lambda s: (s, jax.tree.map(
        lambda x: jnp.zeros(x.shape, x.dtype), metrics_shape)), rl_state)
    metrics = {**metrics, "reward": transition["reward"].mean(1), "episodes_done": transition["done"].sum(1),
               "successes": transition["success"].sum(1), "noise_std": jnp.full(carry.base.shape[:1], std)}
    # The placements of `place`, kept: the next iteration's inputs lower to this same executable.
    carry, (rl_state, replay) = jax.lax.with_sharding_constraint((carry, (rl_state, replay)),
                                                                 _placements(carry, (rl_state, replay)))
    return carry, (rl_state, replay), metrics


def _placements(carry: Carry, learner):
    """Shardings of the interaction state and the learner: the worlds split over the mesh (the env's along
    its leading world axis, the seeds' policy state along its second, the replay (S, capacity, W, ...) along
    its third: a world's stream stays on its device), the learner's networks, optimisers and counters replicated. An empty leaf (MuJoCo's `act` of a model without
    activations) is replicated: XLA returns it so whatever it was given, which would compile the iteration twice."""
    rl_state, replay = learner

    def split(axis):
        return lambda x: parallel.batch_sharded(axis) if x.size else parallel.replicated()

    data = jax.tree.map(split(2), replay.data)
    policy = jax.tree.map(split(1), (carry.ensemble, carry.base, carry.features))
    return (Carry(jax.tree.map(split(0), carry.env), *policy),
            (jax.tree.map(lambda _: parallel.replicated(), rl_state),
             replay.replace(data=data, size=parallel.replicated())))


def place(frozen: Frozen, demos: Replay | None, carry: Carry, learner):
    """(frozen, demos, carry, learner) committed to the mesh as `iteration` keeps them: the frozen BC
    networks and the demonstrations (one stream) replicated, the worlds and the learner by `_placements`.
    Every input committed, as the iteration's outputs are: a mix of fresh (uncommitted) and computed arrays
    lowers to another executable than the all-committed carry of the second iteration, which compiled the
    iteration twice per run (15 s each for the test's tiny networks)."""
    frozen, demos = parallel.replicate((frozen, demos))
    carry, learner = jax.device_put((carry, learner), _placements(carry, learner))
    return frozen, demos, carry, learner


def empty_replay(env, frozen: Frozen, carry: Carry, capacity: int) -> Replay:
    """Each seed's replay sized for `capacity` batched steps (stacked), shaped from one (abstract) interaction."""
    model = frozen.bc_config.model
    seeds = carry.base.shape[0]
    actor = jax.eval_shape(jax.vmap(lambda k: residual.init(k, frozen.rl_config, model.feature_dim,
                                                            model.action_dim).actor),
                           jax.random.split(jax.random.PRNGKey(0), seeds))
    example = jax.eval_shape(lambda a, c: interact(env, frozen, a, c, jax.random.split(jax.random.PRNGKey(0), seeds),
                                                   0.0)[1], actor, carry)
    return jax.vmap(lambda x: replay_init(x, capacity))(jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), example))


@jax.jit
def _episode_bases(frozen: Frozen, wrist_rgb, tactile, touch) -> jax.Array:
    """Base actions (T, E, A) of E episodes stepped together, observations step-major (T, E, ...)."""
    model = frozen.bc_config.model

    def step(ensemble, obs):
        base, ensemble = base_actions(frozen, encode(frozen, *obs), ensemble)
        return ensemble, base

    ensemble = empty_ensembles(model.chunk, model.action_dim, wrist_rgb.shape[1])
    return jax.lax.scan(step, ensemble, (wrist_rgb, tactile, touch))[1]


def _episode_spans(dataset: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """(first row, length) of each of the dataset's episodes, whose rows are contiguous and in order."""
    episodes = np.asarray(dataset.arrays.episode)
    starts = np.flatnonzero(np.r_[True, episodes[1:] != episodes[:-1]])
    return starts, np.diff(np.r_[starts, len(episodes)])


def demo_bases(frozen: Frozen, dataset: Dataset) -> jax.Array:
    """(N, A) the base action the frozen policy takes at each of the dataset's N steps, data units, as it acts
    online: on the step's un-augmented features, through the episode's own ensemble (fresh at its first step);
    zeros for RLPD. The episodes are padded to the longest and stepped together."""
    starts, lengths = _episode_spans(dataset)
    # (T, E): the row of episode e's step t; past its end its last row again (padding, dropped below)
    rows = np.minimum(starts[None] + np.arange(lengths.max())[:, None], (starts + lengths - 1)[None])
    arrays = dataset.arrays
    bases = np.asarray(_episode_bases(frozen, *(jnp.asarray(x[rows]) for x in (arrays.wrist_rgb, arrays.tactile,
                                                                               arrays.touch))))
    return jnp.asarray(np.concatenate([bases[:n, e] for e, n in enumerate(lengths)]))


def demo_replay(dataset: Dataset, frozen: Frozen, env_config: EnvConfig, rng) -> Replay:
    """The demonstrations as one replay stream (RLPD's offline half, ViTaL's with `demo_fraction` > 0): the
    base action the frozen policy would take at each step (`demo_bases`; 0 for RLPD) and as the offset the
    demonstrated action's difference from it, in units of the offset bound and clipped to it (a clipped step
    records the offset the residual would have had to go beyond its bound for; the log says how many are);
    rewards recomputed as the env computes them (`spaces.reward_terms`, with `env_config`'s scales) from the
    recorded tool and goal positions; the success bonus on an episode's last transition if it succeeded."""
    arrays, metadata = dataset.arrays, dataset.metadata
    rows, rewards, terminated, done, nxt = [], [], [], [], []
    for episode, start_row, length in zip(iter_episodes(dataset.path, metadata), *_episode_spans(dataset)):
        steps = np.arange(length - 1)
        last = steps == length - 2
        success = last & bool(episode["success"])
        terms = spaces.reward_terms(episode["privileged_tool_pos"][1:], episode["privileged_goal_pos"][1:], success,
                                    env_config.success_bonus, env_config.dense_scale)
        rows.append(start_row + steps)
        nxt.append(start_row + steps + 1)
        rewards.append(terms["reward_success"] + terms["reward_distance"])
        terminated.append(success)
        done.append(last)
    rows, nxt = np.concatenate(rows), np.concatenate(nxt)
    rewards, terminated, done = (np.concatenate(x) for x in (rewards, terminated, done))
    k_obs, k_next = jax.random.split(rng)
    wrist, tactile, touch, relevance = (jnp.asarray(x) for x in (arrays.wrist_rgb, arrays.tactile, arrays.touch,
                                                                  arrays.relevance))
    actions = jnp.asarray(arrays.action_chunks[:, 0])
    bases = demo_bases(frozen, dataset)
    mask = residual.offset_mask(frozen.rl_config, actions.shape[-1])
    wanted = (actions[rows] - bases[rows]) / frozen.offset_scale
    offset = jnp.clip(wanted, -1.0, 1.0) * mask
    outside = np.asarray(jnp.any(jnp.abs(wanted * mask) > 1.0, -1)).mean()
    log.info("demonstrations in the replay: %d transitions, %.0f %% of them beyond the offset bound (clipped)",
             len(rows), 100 * outside)
    store = jax.jit(stored_obs)  # one compiled encoder pass, not an op-by-op one, over every demonstration step
    data = {"obs": store(frozen, k_obs, wrist[rows], tactile[rows], touch[rows], relevance[rows]),
            "next_obs": store(frozen, k_next, wrist[nxt], tactile[nxt], touch[nxt], relevance[nxt]),
            "base": bases[rows] / frozen.action_scale, "next_base": bases[nxt] / frozen.action_scale,
            "offset": offset, "reward": jnp.asarray(rewards, jnp.float32),
            "terminated": jnp.asarray(terminated), "done": jnp.asarray(done),
            "success": jnp.asarray(terminated, jnp.float32)}
    data = jax.tree.map(lambda x: x[:, None], data)  # one stream: (steps, 1 world, ...)
    return Replay(data=data, size=jnp.array(len(rows), jnp.int32))
