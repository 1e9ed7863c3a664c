"""The online RL loop on top of a BC run: ViTaL's residual n-step DDPG, or the RLPD baseline.

RUN/config.json records the task, the BC run and the demonstrations (paths relative to the run), the
resolved RLConfig and the EnvConfig the worlds ran in (reward scales included); RUN/stats.json is the BC
run's; then RUN/metrics.jsonl, RUN/tensorboard/ (the same scalars) and RUN/checkpoints/ (networks,
optimisers, replay buffer, counters, rng).
Running it again on the same directory resumes from the last checkpoint (the worlds start fresh episodes;
the learner continues where it was).

With `eval_every` > 0 the run selects its policy: before the first iteration (the base policy: a fresh
residual is zero) and every `eval_every` iterations it evaluates the deterministic policy for `eval_episodes`
in-domain episodes from validation starts (seed EVAL_SEED_OFFSET + seed, which neither the demonstrations
nor eval.py's default use), and the checkpoint's `actor` — what `load_policy` and the evaluations act
with — is the best evaluated so far (a tie keeps the earlier). The learner trains on regardless. This keeps
a run that unlearns from ending below what it reached; it does not remove what makes it unlearn.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from vital_jax import config as config_io
from vital_jax import parallel
from vital_jax.agents import bc, residual
from vital_jax.data import load_dataset
from vital_jax.data.replay import replay_cut
from vital_jax.envs import AutoReset, Batched, EnvConfig, EpisodeLimit, episode_steps, registry
from vital_jax.models import param_count
from vital_jax.policy.evaluate import eval_env, evaluate
from vital_jax.policy.load import make_actor
from vital_jax.policy.residual import make_frozen
from vital_jax.runs import Checkpointer, MetricsLog, relative_path, resolve_path, start_run
from vital_jax.train import online
from vital_jax.train.bc import EVAL_SEED_OFFSET, EVAL_WORLDS, check_seeds

log = logging.getLogger(__name__)


@functools.cache  # one env per configuration: a resumed or repeated run in the process reuses its compiled iteration
def rl_env(task: str, config: EnvConfig, num_worlds: int, setting: str = "in_domain") -> AutoReset:
    """The online worlds: `num_worlds` auto-resetting worlds of `task`, episodes of the task's length."""
    env = registry.load(task, config, num_worlds, setting)
    return AutoReset(Batched(EpisodeLimit(env, episode_steps(env))))


def train_rl(rl_config: residual.RLConfig, task: str, bc_dir: Path, run_dir: Path, data_dir: Path | None = None,
             stop_after: int | None = None, seeds: tuple[int, ...] | None = None, seed_batch: int | None = None):
    """Trains (or resumes) the run at `run_dir` on the BC run at `bc_dir`; returns (RLState, Replay).
    `data_dir`: RLPD's demonstrations (default: the BC run's dataset). `stop_after` ends after that many
    iterations without a final checkpoint (as a kill would).

    `seeds`: independent seeds, seed S on the BC run BC_DIR/seed{S} (train_bc's `seeds`) into RUN/seed{S}, a
    complete run whose config's seed is S, as if trained alone; `seed_batch` of them at a time (default: all)
    in one compiled iteration vmapped over them, their worlds one batch of the env (`online`); the groups one
    after another. Returns their (RLState, Replay) in a list."""
    if seeds is None:
        return _train_seeds([rl_config], task, [Path(bc_dir)], [Path(run_dir)], data_dir, stop_after)[0]
    seed_batch = len(seeds) if seed_batch is None else seed_batch
    check_seeds(seeds, seed_batch)
    learners = []
    for i in range(0, len(seeds), seed_batch):
        group = seeds[i:i + seed_batch]
        learners += _train_seeds([dataclasses.replace(rl_config, seed=s) for s in group], task,
                                 [Path(bc_dir) / f"seed{s}" for s in group], [Path(run_dir) / f"seed{s}" for s in group],
                                 data_dir, stop_after)
    return learners


def _train_seeds(configs: list[residual.RLConfig], task: str, bc_dirs: list[Path], run_dirs: list[Path],
                 data_dir: Path | None, stop_after: int | None) -> list:
    """Trains the runs `run_dirs` (configs that differ in their seeds alone, on the BC runs `bc_dirs`, of one
    config but their seeds) together: one env of all their worlds, one compiled iteration over them."""
    rl_config = configs[0]
    if rl_config.eval_every > 0 and jax.process_count() > 1:
        # Each validation's rollout would span every process's devices and be gathered by all of them; that
        # path is not built (a two-process test run of the cpu preset's validation failed to fetch it).
        raise ValueError(f"eval_every={rl_config.eval_every}: validation selection runs in one process, this run "
                         f"has {jax.process_count()}; pass --set eval_every=0 (the paper preset's)")
    if any(config_io.without_seed(c) != config_io.without_seed(rl_config) for c in configs):
        raise ValueError("seeds trained together must share their RL config but for the seed")
    frozens, env_configs, data_dirs = [], [], []
    for config, bc_dir, run_dir in zip(configs, bc_dirs, run_dirs):
        bc_config, bc_params, normaliser, bc_run = bc.load(bc_dir)
        if bc_run["task"] != task:
            raise ValueError(f"{bc_dir} is a BC run of {bc_run['task']!r}, not {task!r}")
        data = Path(data_dir) if data_dir is not None else resolve_path(bc_dir, bc_run["data"])
        env_config = config_io.from_dict(EnvConfig, bc_run["env"])
        frozen = make_frozen(bc_config, config, bc_params, normaliser)
        if frozens and (frozen.bc_config, env_config) != (frozens[0].bc_config, env_configs[0]):
            raise ValueError(f"{bc_dir}: another BC config or env than {bc_dirs[0]}'s (seeds trained together "
                             "must share them but for the seed)")
        record = {"task": task, "bc_run": relative_path(run_dir, bc_dir), "data": relative_path(run_dir, data),
                  "rl": config_io.to_dict(config), "env": config_io.to_dict(env_config)}
        start_run(run_dir, record, ("task", "rl", "bc_run", "data"), bc_dir / "stats.json")
        frozens.append(frozen)
        env_configs.append(env_config)
        data_dirs.append(data)
    env_config, count = env_configs[0], len(configs)
    parallel.check_divisible("num_worlds", rl_config.num_worlds)
    parallel.check_divisible("batch_size", rl_config.batch_size)
    env = rl_env(task, env_config, rl_config.num_worlds * count)
    iterations = -(-rl_config.env_steps // rl_config.num_worlds)
    keys = [jax.random.split(jax.random.PRNGKey(c.seed), 3) for c in configs]  # k_init, k_start, k_demo a seed
    k_start = jnp.stack([k[1] for k in keys])
    frozen = parallel.stack_seeds(frozens)
    carry = online.start(env, frozen, k_start)
    model = frozens[0].bc_config.model
    fresh = [residual.init(k[0], rl_config, model.feature_dim, model.action_dim) for k in keys]
    replay = online.empty_replay(env, frozen, carry, iterations)
    demos = None
    if rl_config.demo_fraction > 0:
        demos = parallel.stack_seeds([online.demo_replay(load_dataset(d, chunk=1, image_size=model.image_size), f, env_config,
                                                 k[2]) for d, f, k in zip(data_dirs, frozens, keys)])
    checkpointers = [Checkpointer(d) for d in run_dirs]
    # A kill between the seeds' saves leaves some a checkpoint ahead of the others: all resume from the
    # iteration they share (a run keeps its last two checkpoints), and the ones ahead drop what they will redo.
    done_iterations = min(c.latest_step() or 0 for c in checkpointers)
    learners = [(state, parallel.seed_slice(replay, 0)) for state in fresh]
    if done_iterations:
        # What a resume restores: the learner (actor, critics, optimiser states, update count) and the replay
        # up to the checkpoint. What restarts: the worlds, in fresh episodes from a key folded with the
        # iteration, so the replay's last row is cut as an episode end (replay_cut) and no n-step window
        # crosses the seam; the exploration schedule continues from the iteration.
        for checkpointer in checkpointers:
            checkpointer.drop_after(done_iterations)
        learners = [checkpointer.restore({"learner": learner}, done_iterations)["learner"]
                    for checkpointer, learner in zip(checkpointers, learners)]
        learners = [(state, replay_cut(replay)) for state, replay in learners]
        carry = online.start(env, frozen, jax.vmap(lambda k: jax.random.fold_in(k, done_iterations))(k_start))
        log.info("resumed at iteration %d (the replay cut at row %d)", done_iterations,
                 int(learners[0][1].size) - 1)
    learner = parallel.stack_seeds(learners)
    del learners, fresh, replay
    log.info("%s %s: actor %.2fM, critics %.2fM parameters; %d worlds x %d iterations, UTD %d per batched step, "
             "x %d seeds; worlds and batch split over %d devices", rl_config.method, rl_config.preset,
             param_count(parallel.seed_slice(learner[0].actor, 0)) / 1e6,
             param_count(parallel.seed_slice(learner[0].critic, 0)) / 1e6, rl_config.num_worlds, iterations,
             rl_config.utd, count, parallel.mesh().size)
    select = rl_config.eval_every > 0
    # The best actor of each seed is kept on the host: the iteration donates the learner's buffers.
    best = [{"actor": jax.device_get(parallel.seed_slice(learner[0].actor, i)), "success": np.array(-1.0, np.float32),
             "iteration": np.array(0, np.int32)} for i in range(count)]
    if select and done_iterations:
        best = [c.restore({"best": b}, done_iterations)["best"] for c, b in zip(checkpointers, best)]
    frozen, demos, carry, learner = online.place(frozen, demos, carry, learner)
    if select:
        devices = parallel.mesh().size  # the validation's worlds: no more than its episodes need
        validation = eval_env(task, "in_domain", env_config,
                              min(EVAL_WORLDS, -(-rl_config.eval_episodes // devices) * devices))
        act, init_policy, _ = make_actor(frozens[0].bc_config, frozens[0].bc_params, frozens[0].normaliser,
                                         rl_config, parallel.seed_slice(learner[0].actor, 0))

    def consider(iteration: int) -> None:
        """Evaluates each seed's actor; keeps it as the run's policy when it beats its best so far."""
        for i, config in enumerate(configs):
            actor = parallel.seed_slice(learner[0].actor, i)
            result = evaluate(validation, act, init_policy, rl_config.eval_episodes,
                              seed=EVAL_SEED_OFFSET + config.seed, params=(actor, parallel.seed_slice(frozen, i)))
            logs[i].write({"iteration": iteration, "eval_setting": "in_domain",
                           "eval_success_rate": result["success_rate"]})
            if result["success_rate"] > float(best[i]["success"]):
                best[i] = {"actor": jax.device_get(actor), "success": np.array(result["success_rate"], np.float32),
                           "iteration": np.array(iteration, np.int32)}
            log.info("iteration %d, seed %d: validation success %d/%d; the run's policy is iteration %d's (%.0f %%)",
                     iteration, config.seed, result["successes"], result["episodes"], int(best[i]["iteration"]),
                     100 * float(best[i]["success"]))

    main = parallel.is_main()  # of several processes, the first writes the metrics
    bar = tqdm(range(done_iterations, iterations), initial=done_iterations, total=iterations, desc=rl_config.method,
               disable=not main)
    windows = [{"reward": [], "episodes": 0.0, "successes": 0.0} for _ in configs]
    tick = time.perf_counter()
    with contextlib.ExitStack() as stack:  # metrics.jsonl and TensorBoard per seed
        logs = [stack.enter_context(MetricsLog(d, "iteration", done_iterations, write=main)) for d in run_dirs]
        if select and not done_iterations:
            consider(0)
        for it in bar:
            carry, learner, metrics = online.iteration(env, frozen, demos, carry, learner, it * rl_config.num_worlds)
            metrics = jax.device_get(metrics)
            for i, window in enumerate(windows):
                window["reward"].append(float(metrics["reward"][i]))
                window["episodes"] += float(metrics["episodes_done"][i])
                window["successes"] += float(metrics["successes"][i])
            done = it + 1
            if done % rl_config.log_every == 0 or done == iterations:
                elapsed = time.perf_counter() - tick
                tick = time.perf_counter()
                records = []
                for i, window in enumerate(windows):
                    record = {"iteration": done, "env_steps": done * rl_config.num_worlds,
                              "mean_reward": float(np.mean(window["reward"])), "episodes": window["episodes"],
                              "success_rate": window["successes"] / max(window["episodes"], 1.0),
                              "updates_per_s": rl_config.utd * len(window["reward"]) / elapsed,  # a seed's
                              **{k: float(metrics[k][i]) for k in ("critic_loss", "actor_loss", "q", "noise_std")}}
                    if not np.isfinite(record["critic_loss"]):
                        raise FloatingPointError(f"iteration {done}, seed {configs[i].seed}: the critic loss is "
                                                 f"{record['critic_loss']}")
                    logs[i].write(record)
                    records.append(record)
                bar.set_postfix(ret=f"{np.mean([r['mean_reward'] for r in records]):.2f}",
                                success=f"{np.mean([r['success_rate'] for r in records]):.2f}",
                                updates_per_s=f"{sum(r['updates_per_s'] for r in records):.0f}")
                windows = [{"reward": [], "episodes": 0.0, "successes": 0.0} for _ in configs]
            if select and (done % rl_config.eval_every == 0 or done == iterations):
                consider(done)
                tick = time.perf_counter()
            if stop_after is not None and done - done_iterations >= stop_after:
                break
            if done % rl_config.checkpoint_every == 0 or done == iterations:
                for i, checkpointer in enumerate(checkpointers):
                    own = parallel.seed_slice(learner, i)
                    policy = {"actor": best[i]["actor"], "best": best[i]} if select else {"actor": own[0].actor}
                    checkpointer.save(done, {"learner": own, **policy})
    for checkpointer in checkpointers:
        checkpointer.close()
    return [parallel.seed_slice(learner, i) for i in range(count)]
