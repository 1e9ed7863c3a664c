"""The training layer: one online RL iteration on a tiny env, the demonstrations' reward against the env's, a
SIGKILLed train_rl.py process that resumes, and a moved tree of runs that still evaluates and exports."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import EXPERT_HZ, host_devices_env, run_processes
from test_data import synthetic_episode, synthetic_metadata
from vital_jax import config as config_io
from vital_jax import parallel
from vital_jax.agents import bc, residual
from vital_jax.data import DatasetWriter, load_dataset
from vital_jax.data.sim import episode_from_rollout, sim_metadata
from vital_jax.deploy import Policy
from vital_jax.deploy.export import export_run
from vital_jax.envs import env_preset
from vital_jax.envs.rollout import jit_rollout
from vital_jax.policy.evaluate import eval_env, evaluate, policy_env_config
from vital_jax.policy.load import load_policy
from vital_jax.policy.residual import residual_actor
from vital_jax.runs import Checkpointer
from vital_jax.train import online, rl_env, train_bc, train_rl

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import chaos  # noqa: E402

SIZE = 16


def tiny_bc(method: str, action_dim: int, image_size: int) -> bc.BCConfig:
    config = bc.bc_preset("cpu", method, action_dim)
    model = dataclasses.replace(config.model, image_size=image_size, encoder_width=4, stage_sizes=(1, 1), hidden=16,
                                layers=1, heads=2, transformer_width=16, chunk=4)
    return dataclasses.replace(config, model=model, batch_size=4, iterations=2, log_every=1, checkpoint_every=2,
                               eval_every=0)


# The tiny learner as train_rl.py overrides of the cpu preset, and the length of the runs fixture's run.
TINY_RL = ["num_worlds=4", "warmup_steps=2", "actor_warmup_steps=4", "critic_hidden=16,16", "actor_hidden=16",
           "batch_size=8", "utd=2", "log_every=1"]
RUN_RL = ["env_steps=80", "checkpoint_every=4", "eval_every=10", "eval_episodes=1"]


def bc_tree(root: Path, **metadata) -> None:
    """root/{data, bc}: two synthetic pick episodes at 6 Hz (`metadata` added to the dataset's) and a tiny
    ViSk run on them (the BC step the whole module shares)."""
    writer = DatasetWriter(root / "data", {**synthetic_metadata(), "control_hz": 6.0, **metadata})
    rng = np.random.default_rng(1)
    for length in (9, 6):
        writer.add(synthetic_episode(rng, length))
    writer.close()
    train_bc(tiny_bc("visk", 5, SIZE), "pick", root / "data", root / "bc", eval_settings=())


def train_rl_command(bc_dir: Path, out: Path, overrides: list[str]) -> list[str]:
    """The train_rl.py command of a ViTaL run of pick on the BC run at bc_dir."""
    return [sys.executable, str(Path(chaos.__file__).with_name("train_rl.py")), "--task", "pick", "--method", "vital",
            "--bc", str(bc_dir), "--out", str(out), "--set", *overrides]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A tree root/{data, bc, rl}: a tiny ViSk run on synthetic pick data, and a ViTaL run on it by a real
    train_rl.py process, SIGKILLed as soon as its checkpoint at iteration 8 of 20 was written, then resumed."""
    root = tmp_path_factory.mktemp("runs") / "tree"
    bc_tree(root)
    overrides = TINY_RL + RUN_RL
    command = train_rl_command(root / "bc", root / "rl", overrides)
    rl_dir = root / "rl"
    assert chaos.run_killed(command, root.parent / "train_rl.log", lambda: 8 in chaos.checkpoint_steps(rl_dir), 0.0)
    killed, seam = chaos.logged_steps(rl_dir, "iteration", having="mean_reward"), chaos.checkpoint_steps(rl_dir)[-1]
    rl_config = config_io.override(residual.rl_preset("cpu", "vital"), overrides)
    learner = train_rl(rl_config, "pick", root / "bc", rl_dir)  # the same run, resumed in this process
    return SimpleNamespace(root=root, killed=killed, seam=seam, learner=learner, rl_config=rl_config)


def _frozen(run_dir):
    """The Frozen base (with its configs) of the RL run at run_dir, and the EnvConfig it ran in."""
    policy = load_policy(run_dir)
    return policy.params[1], policy_env_config(policy)


def test_one_iteration_stores_the_env_transition_and_learns(runs):
    """One iteration in the run's own worlds: the same env object and the run's replay capacity, so the
    iteration the resumed run compiled in this process is reused, not compiled again."""
    frozen, config = _frozen(runs.root / "rl")
    env = rl_env("pick", config, runs.rl_config.num_worlds)
    assert env.impl == "native"  # the cpu preset's backend for pick: the compiled iteration steps MuJoCo C
    frozen = parallel.stack_seeds([frozen])  # one seed
    carry = online.start(env, frozen, jax.random.PRNGKey(1)[None])
    model = frozen.bc_config.model
    rl_state = parallel.stack_seeds([residual.init(jax.random.PRNGKey(2), frozen.rl_config, model.feature_dim,
                                           model.action_dim)])
    capacity = runs.learner[1].data["obs"].shape[0]  # the run's: 20 iterations
    learner = (rl_state, online.empty_replay(env, frozen, carry, capacity))
    frozen, carry, learner = jax.device_put((frozen, carry, learner), jax.devices()[0])  # as train_rl commits them
    critic_before = jax.tree.map(np.asarray, rl_state.critic)
    start = jax.device_get(carry)  # the iteration donates its carry
    carry, learner, metrics = online.iteration(env, frozen, None, carry, learner, 0)
    replay, after = parallel.seed_slice(jax.device_get(learner[1]), 0), jax.device_get(carry.env)
    assert int(replay.size) == 1
    offset = replay.data["offset"][0]
    assert np.all(np.abs(offset) <= 1.0) and np.any(offset != 0.0)  # a zero residual plus exploration noise
    action_scale, offset_scale = np.asarray(frozen.action_scale[0]), np.asarray(frozen.offset_scale[0])
    np.testing.assert_allclose(replay.data["base"][0], start.base[0] / action_scale, rtol=1e-6)
    np.testing.assert_array_equal(replay.data["reward"][0], after.reward)  # the transition is the env's step
    np.testing.assert_array_equal(replay.data["done"][0], after.done)
    # The world executed base + offset * offset_scale: its Cartesian target moved by that delta, turned from
    # the heading frame into the world by the target's yaw (a closed form, not the env's code).
    action = start.base[0] + offset * offset_scale
    limit = np.array([config.max_speed] * 3 + [config.max_yaw_speed]) / config.control_hz
    step = np.clip(action[:, :4], -limit, limit)
    yaw = start.env.info["ee_target"][:, 3]
    world = np.stack([np.cos(yaw) * step[:, 0] - np.sin(yaw) * step[:, 1],
                      np.sin(yaw) * step[:, 0] + np.cos(yaw) * step[:, 1], step[:, 2], step[:, 3]], axis=1)
    np.testing.assert_allclose(after.info["ee_target"] - start.env.info["ee_target"], world, atol=2e-7)
    assert replay.data["obs"].shape == (capacity, env.num_worlds, frozen.rl_config.feature_copies, model.feature_dim)
    assert float(metrics["reward"][0]) == pytest.approx(float(np.mean(after.reward)), rel=1e-6)
    moved = jax.tree.map(lambda a, b: not np.array_equal(a, b), critic_before, jax.device_get(learner[0].critic))
    assert all(jax.tree.leaves(moved)), "warm-up is 2 transitions: the critics learn in the first iteration"
    assert int(learner[0].updates[0]) == frozen.rl_config.utd


def test_another_seed_in_the_process_reuses_the_compiled_programs(runs, tmp_path, caplog):
    """Seeds do not enter programs (`config_io.without_seed`): seed 1 of the fixture's run, trained in this
    process after it, compiles no new iteration and no new validation rollout, and is another run: its own
    initial networks, exploration and worlds. Then seeds 2 and 1 trained together (`seeds`, item 2 of the
    tables issue: one iteration vmapped over them, their worlds one batch of the env, seed 1 the second of
    it): one new iteration, no new rollout, and seed 1 the run it was alone, step by step and to its last
    checkpoint."""
    compiled, rollouts = online.iteration._cache_size(), jit_rollout._cache_size()
    alone = train_rl(dataclasses.replace(runs.rl_config, seed=1), "pick", runs.root / "bc", tmp_path / "seed1")
    assert (online.iteration._cache_size(), jit_rollout._cache_size()) == (compiled, rollouts)
    # Iterations 1-8, which the fixture's seed 0 ran before its kill, from the same worlds' config:
    # the same losses would mean the seed never reached the programs.
    losses = [{r["iteration"]: r["critic_loss"] for r in map(json.loads, (d / "metrics.jsonl").read_text().splitlines())
               if "critic_loss" in r and r["iteration"] <= runs.seam} for d in (runs.root / "rl", tmp_path / "seed1")]
    assert sorted(losses[0]) == sorted(losses[1]) == list(range(1, runs.seam + 1))
    assert not np.allclose([losses[0][i] for i in losses[0]], [losses[1][i] for i in losses[0]])

    bc_seeds = tmp_path / "bc"  # BC/seed{S}, as train_bc's seeds write them: here the fixture's one BC run
    bc_seeds.mkdir()
    for seed in (1, 2):
        (bc_seeds / f"seed{seed}").symlink_to(runs.root / "bc", target_is_directory=True)
    jax.config.update("jax_log_compiles", True)
    try:
        together = train_rl(runs.rl_config, "pick", bc_seeds, tmp_path / "together", seeds=(2, 1))
    finally:
        jax.config.update("jax_log_compiles", False)
    assert caplog.text.count("Compiling jit(iteration)") == 1 and jit_rollout._cache_size() == rollouts
    # Batched over two seeds, the BC encoder's convolutions sum in another order: the losses agree to 1e-4
    # at every iteration, but by the last step one world's contact has amplified the differences to 3e-5 in
    # its base action and 1e-3 in its stored features (12 of 10,240 values).
    check_same_run(tmp_path / "together" / "seed1", tmp_path / "seed1", alone, 20, atol=1e-4, features_atol=2e-3)
    for a, b in zip(jax.tree.leaves(together[1][0].actor), jax.tree.leaves(alone[0].actor)):  # seeds' order kept
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)
    seed2 = [r["critic_loss"] for r in map(json.loads, (tmp_path / "together" / "seed2" / "metrics.jsonl")
                                           .read_text().splitlines()) if "critic_loss" in r]
    assert not np.allclose(seed2, [r["critic_loss"] for r in map(json.loads, (tmp_path / "seed1" / "metrics.jsonl")
                                                                 .read_text().splitlines()) if "critic_loss" in r])


def test_a_run_that_never_beats_its_base_keeps_the_base_as_its_policy(runs):
    """The runs fixture validates (eval_every) the base before iteration 0 and then every 10 iterations, across
    its kill and resume; on the synthetic pick data no validation succeeds, so a tie keeps the earliest: the
    run's policy (what load_policy acts with) is the zero residual, the base policy, while the learner's
    own actor has moved."""
    records = [json.loads(line) for line in (runs.root / "rl" / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records if "eval_success_rate" in r] == [0, 10, 20]
    policy = load_policy(runs.root / "rl")
    model = policy.bc_config.model
    features = jax.random.normal(jax.random.PRNGKey(1), (32, model.feature_dim))
    base = jax.random.normal(jax.random.PRNGKey(2), (32, model.action_dim))
    kept = residual.policy_offset(runs.rl_config, jax.device_get(policy.actor_params), features, base)
    learned = residual.policy_offset(runs.rl_config, jax.device_get(runs.learner[0].actor), features, base)
    assert float(jnp.abs(kept).max()) == 0 and float(jnp.abs(learned).max()) > 0


@pytest.fixture(scope="module")
def pick_demos(expert_runs, tmp_path_factory):
    """Two of the pick experts' episodes (longer than 2 steps) written as a dataset: (the expert run, those
    episodes, the dataset's path)."""
    run = expert_runs("pick")
    path = tmp_path_factory.mktemp("pick_demos") / "demos"
    writer = DatasetWriter(path, sim_metadata(run.env, "in_domain"))
    episodes = [e for e in run.episodes if e["length"] > 2][:2]
    for episode in episodes:
        writer.add(episode_from_rollout(episode, EXPERT_HZ))
    writer.close()
    return run, episodes, path


def test_demo_reward_equals_the_env_reward(pick_demos, runs):
    """The demonstration stream recomputes the reward from the recorded poses: it must be the reward the
    env gave for the same steps (dense term every step, the success bonus on a successful episode's last)."""
    run, episodes, path = pick_demos  # the run's frozen policy acts for pick
    frozen, _ = _frozen(runs.root / "rl")  # any frozen encoder will do: the rewards do not depend on it
    dataset = load_dataset(path, chunk=1, image_size=frozen.bc_config.model.image_size)
    replay = online.demo_replay(dataset, frozen, run.env.config, jax.random.PRNGKey(0))
    env_rewards = np.concatenate([e["reward"][1:] for e in episodes])  # the step into obs t+1
    np.testing.assert_allclose(np.asarray(replay.data["reward"][:, 0]), env_rewards, rtol=1e-5, atol=1e-5)
    ends = np.cumsum([e["length"] - 1 for e in episodes]) - 1
    assert list(np.flatnonzero(np.asarray(replay.data["done"][:, 0]))) == list(ends)
    assert [bool(replay.data["terminated"][i, 0]) for i in ends] == [e["success"] for e in episodes]
    assert any(e["success"] for e in episodes) and float(np.max(env_rewards)) > 5.0  # the bonus is in there


def test_demo_bases_are_the_base_policy_acting_step_by_step(pick_demos, runs):
    """ViTaL's demonstration stream: the base action of a step is the one the evaluated policy (its residual
    zeroed) takes there, acting step by step through the episode's ensemble, with and without the temporal
    ensemble; the offset is the demonstrated action less that base, in units of the bound, clipped to it."""
    run, episodes, path = pick_demos
    frozen, _ = _frozen(runs.root / "rl")
    assert frozen.rl_config.method == "vital"
    dataset = load_dataset(path, chunk=1, image_size=frozen.bc_config.model.image_size)
    arrays = dataset.arrays
    zero_actor = jax.tree.map(jnp.zeros_like, residual.init(jax.random.PRNGKey(0), frozen.rl_config,
                                                            frozen.bc_config.model.feature_dim,
                                                            frozen.bc_config.model.action_dim).actor)
    found = {}
    for ensemble in (False, True):
        base = frozen.replace(bc_config=dataclasses.replace(frozen.bc_config, ensemble=ensemble))
        act, init_policy = residual_actor(base.bc_config)
        act = jax.jit(act)
        expected = []
        for index in range(len(episodes)):
            state = init_policy(None)
            for row in np.flatnonzero(np.asarray(arrays.episode) == index):
                obs = {k: getattr(arrays, k)[row] for k in ("wrist_rgb", "tactile", "touch")}
                action, state = act((zero_actor, base), obs, state)
                expected.append(np.asarray(action))
        found[ensemble] = np.asarray(online.demo_bases(base, dataset))
        np.testing.assert_allclose(found[ensemble], np.stack(expected), rtol=1e-5, atol=1e-5)
    assert not np.allclose(found[False], found[True], atol=1e-4)  # the ensemble path is a different one
    replay = online.demo_replay(dataset, frozen, run.env.config, jax.random.PRNGKey(0))
    steps = np.concatenate([np.arange(e["length"] - 1) + start
                            for e, start in zip(episodes, np.cumsum([0] + [e["length"] for e in episodes[:-1]]))])
    bases = found[frozen.bc_config.ensemble][steps]
    np.testing.assert_allclose(np.asarray(replay.data["base"][:, 0]), bases / np.asarray(frozen.action_scale),
                               rtol=1e-5, atol=1e-6)
    mask = np.asarray(residual.offset_mask(frozen.rl_config, bases.shape[-1]))
    wanted = np.clip((arrays.action_chunks[steps, 0] - bases) / np.asarray(frozen.offset_scale), -1, 1) * mask
    np.testing.assert_allclose(np.asarray(replay.data["offset"][:, 0]), wanted, rtol=1e-5, atol=1e-6)


def test_a_sigkilled_rl_process_resumes_without_crossing_its_seam(runs):
    assert runs.seam >= 8 and runs.killed == list(range(1, len(runs.killed) + 1)) and runs.killed[-1] >= runs.seam
    records = [json.loads(line) for line in (runs.root / "rl" / "metrics.jsonl").read_text().splitlines()]
    records = [r for r in records if "mean_reward" in r]  # the training records (validations aside)
    assert [r["iteration"] for r in records] == list(range(1, 21))  # contiguous: redone from the checkpoint
    assert int(runs.learner[0].updates) == 20 * runs.rl_config.utd
    assert int(runs.learner[1].size) == 20
    # The seam: the row before the checkpoint it resumed from ends its episode in every world, so no n-step
    # window runs from it into the fresh episodes the resumed worlds started; a cut, not a termination.
    done, terminated = (np.asarray(runs.learner[1].data[k]) for k in ("done", "terminated"))
    assert done[runs.seam - 1].all() and not terminated[runs.seam - 1].any()
    assert not np.delete(done, runs.seam - 1, axis=0).any()  # nothing else ended (pick episodes last 48 steps)
    record = json.loads((runs.root / "rl" / "config.json").read_text())
    assert (record["bc_run"], record["data"]) == ("../bc", "../data")  # relative: the tree can move
    assert record["env"]["success_bonus"] == 10.0 and record["env"]["image_size"] == SIZE


def test_rl_on_four_host_devices_equals_one_and_restores_on_one(runs, tmp_path):
    """The mesh: train_rl.py on 4 forced host devices (the 4 worlds stepped one a device, the native physics'
    callback on each device's world; the replay split by world; each learner batch split 4 ways, the
    gradients all-reduced) against the same run on this process's one device, whose compiled iteration the
    runs fixture already built. The 4-device checkpoint restores here, on one device: its replay holds the
    same trajectories and its learner the same networks."""
    command = train_rl_command(runs.root / "bc", tmp_path / "four", TINY_RL + RUN_RL)
    done = subprocess.run(command, env=host_devices_env(4, JAX_LOG_COMPILES="1"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "split over 4 devices" in done.stderr
    assert done.stderr.count("Compiling jit(iteration)") == 1  # the placements hold from one iteration to the next
    compiled = online.iteration._cache_size()
    learner = train_rl(runs.rl_config, "pick", runs.root / "bc", tmp_path / "one")
    assert online.iteration._cache_size() == compiled  # the fixture's executable, reused
    check_same_run(tmp_path / "four", tmp_path / "one", learner, 20)


def check_same_run(run_dir: Path, reference_dir: Path, learner, iterations: int, atol: float = 1e-6,
                   features_atol: float = 1e-4) -> None:
    """The RL run at run_dir (on a mesh of several devices) is the run at reference_dir, which ended with
    `learner` (on this process's one device): the same metrics, iteration by iteration, and its last
    checkpoint restores here, on one device, to the same trajectories in the replay (to `atol`; the stored
    features to `features_atol`) and the same networks."""
    lines = [[json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
             for d in (run_dir, reference_dir)]
    validations = [[(r["iteration"], r["eval_success_rate"]) for r in run if "eval_success_rate" in r] for run in lines]
    assert validations[0] == validations[1]
    records = [[r for r in run if "mean_reward" in r] for run in lines]
    assert [r["iteration"] for r in records[0]] == [r["iteration"] for r in records[1]] == list(
        range(1, iterations + 1))
    for key in ("mean_reward", "critic_loss", "actor_loss", "q"):
        np.testing.assert_allclose([r[key] for r in records[0]], [r[key] for r in records[1]], rtol=1e-4, atol=1e-6,
                                   err_msg=key)
    rl_state, replay = learner
    checkpointer = Checkpointer(run_dir)
    restored_state, restored_replay = checkpointer.restore({"learner": learner})["learner"]
    checkpointer.close()
    assert all(leaf.devices() == {jax.devices()[0]} for leaf in jax.tree.leaves((restored_state, restored_replay)))
    assert int(restored_replay.size) == int(replay.size) == iterations
    for key in ("reward", "done", "base", "offset"):  # the trajectories of the worlds, step by step
        np.testing.assert_allclose(restored_replay.data[key], replay.data[key], rtol=1e-5, atol=atol, err_msg=key)
    # The stored features: the BC encoder on each device's worlds (its convolutions summed in another order).
    np.testing.assert_allclose(restored_replay.data["obs"], replay.data["obs"], rtol=1e-3, atol=features_atol)
    for a, b in zip(jax.tree.leaves(restored_state), jax.tree.leaves(rl_state)):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5)


def test_rl_on_two_processes_of_two_devices_equals_one_device(tmp_path):
    """The online loop across hosts: train_rl.py as two CPU processes of 2 forced host devices each (a mesh of
    4, collectives over gloo: one world a device, each process stepping its own two, the replay split by
    world, each learner batch split 4 ways) against the same run on this process's one device. On MJX-Warp,
    the backend of the paper preset and of accelerators, whose model the compiled programs close over: built
    on MJX's default device, the first process's, it stopped the second in its first compile. Only the first
    process wrote the run (its metrics once, one TensorBoard file, the logs) and Orbax each checkpoint once."""
    bc_tree(tmp_path, env=config_io.to_dict(dataclasses.replace(env_preset("cpu"), impl="warp")))
    overrides = TINY_RL + ["env_steps=12", "checkpoint_every=2", "eval_every=0"]  # 3 iterations of 4 worlds; no
    # validation selection, which runs in one process (train_rl refuses it in more)
    errors = run_processes(train_rl_command(tmp_path / "bc", tmp_path / "two", overrides), tmp_path / "logs",
                           JAX_LOG_COMPILES="1")
    assert "split over 4 devices" in errors[0] and "wrote" in errors[0]
    assert "split over" not in errors[1] and "wrote" not in errors[1]  # warnings only from the second
    assert [e.count("Compiling jit(iteration)") for e in errors] == [1, 1]
    rl_config = config_io.override(residual.rl_preset("cpu", "vital"), overrides)
    learner = train_rl(rl_config, "pick", tmp_path / "bc", tmp_path / "one")
    assert json.loads((tmp_path / "two" / "config.json").read_text())["env"]["impl"] == "warp"
    check_same_run(tmp_path / "two", tmp_path / "one", learner, 3)  # each iteration's metrics written once
    assert sorted(p.name for p in (tmp_path / "two" / "checkpoints").iterdir()) == ["2", "3"]
    assert len(list((tmp_path / "two" / "tensorboard").iterdir())) == 1


def test_a_moved_tree_of_runs_evaluates_and_exports(runs, tmp_path):
    actor = jax.device_get(load_policy(runs.root / "rl").actor_params)  # the run's policy, in its place
    moved = tmp_path / "elsewhere"
    shutil.copytree(runs.root, moved)
    hidden = runs.root.with_name("hidden")
    runs.root.rename(hidden)  # nothing may still point at the old place
    try:
        check_moved_tree(runs, moved, tmp_path, actor)
    finally:
        hidden.rename(runs.root)


def check_moved_tree(runs, moved, tmp_path, actor):
    policy = load_policy(moved / "rl")
    assert (policy.task, policy.method, policy.run_dir) == ("pick", "vital", (moved / "rl").resolve())
    assert all(jax.tree.leaves(jax.tree.map(np.array_equal, actor, jax.device_get(policy.actor_params))))
    config = policy_env_config(policy)
    assert (config.image_size, config.control_hz) == (SIZE, 6.0)
    result = evaluate(eval_env(policy.task, "in_domain", config, 2), policy.act, policy.init, 2, seed=3,
                      params=policy.params)
    assert result["episodes"] == 2 and len(result["lengths"]) == 2
    path = export_run(moved / "rl", tmp_path / "export")
    exported = Policy.load(path.parent)
    assert exported.spec["method"] == "vital" and exported.spec["source"]["run"] == str((moved / "rl").resolve())
    observation = {"wrist_rgb": np.zeros((SIZE, SIZE, 3), np.uint8), "tactile": jnp.zeros(15), "touch": jnp.zeros(4)}
    action, _ = jax.jit(policy.act)(policy.params, observation, policy.init(None))
    exported.reset()
    for offset in (-2.0, 1.0, 0.0, 2.0, -1.0):  # per-axis median 3 µT
        exported.calibrate(np.full(15, 3.0 + offset, np.float32))
    # Through the default runtime on a CPU, onnxruntime: the deploy tests' 1e-5 (XLA's runtimes match to 1e-6).
    assert exported.runtime == "onnx"
    np.testing.assert_allclose(exported.act(observation["wrist_rgb"], np.full(15, 3.0, np.float32)),
                               np.clip(np.asarray(action), exported.action_low, exported.action_high), atol=1e-5)
