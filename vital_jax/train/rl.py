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

import functools
import logging
import time
from pathlib import Path

import jax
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
from vital_jax.train.bc import EVAL_SEED_OFFSET, EVAL_WORLDS

log = logging.getLogger(__name__)


@functools.cache  # one env per configuration: a resumed or repeated run in the process reuses its compiled iteration
def rl_env(task: str, config: EnvConfig, num_worlds: int, setting: str = "in_domain") -> AutoReset:
    """The online worlds: `num_worlds` auto-resetting worlds of `task`, episodes of the task's length."""
    env = registry.load(task, config, num_worlds, setting)
    return AutoReset(Batched(EpisodeLimit(env, episode_steps(env))))


def train_rl(rl_config: residual.RLConfig, task: str, bc_dir: Path, run_dir: Path, data_dir: Path | None = None,
             stop_after: int | None = None):
    """Trains (or resumes) the run at `run_dir` on the BC run at `bc_dir`; returns (RLState, Replay).
    `data_dir`: RLPD's demonstrations (default: the BC run's dataset). `stop_after` ends after that many
    iterations without a final checkpoint (as a kill would)."""
    bc_dir, run_dir = Path(bc_dir), Path(run_dir)
    bc_config, bc_params, normaliser, bc_run = bc.load(bc_dir)
    if bc_run["task"] != task:
        raise ValueError(f"{bc_dir} is a BC run of {bc_run['task']!r}, not {task!r}")
    data_dir = Path(data_dir) if data_dir is not None else resolve_path(bc_dir, bc_run["data"])
    env_config = config_io.from_dict(EnvConfig, bc_run["env"])
    record = {"task": task, "bc_run": relative_path(run_dir, bc_dir), "data": relative_path(run_dir, data_dir),
              "rl": config_io.to_dict(rl_config), "env": config_io.to_dict(env_config)}
    start_run(run_dir, record, ("task", "rl", "bc_run", "data"), bc_dir / "stats.json")
    frozen = make_frozen(bc_config, rl_config, bc_params, normaliser)
    parallel.check_divisible("num_worlds", rl_config.num_worlds)
    parallel.check_divisible("batch_size", rl_config.batch_size)
    env = rl_env(task, env_config, rl_config.num_worlds)
    iterations = -(-rl_config.env_steps // rl_config.num_worlds)
    k_init, k_start, k_demo = jax.random.split(jax.random.PRNGKey(rl_config.seed), 3)
    carry = online.start(env, frozen, k_start)
    model = bc_config.model
    learner = (residual.init(k_init, rl_config, model.feature_dim, model.action_dim),
               online.empty_replay(env, frozen, carry, iterations))
    demos = None
    if rl_config.demo_fraction > 0:
        dataset = load_dataset(data_dir, chunk=1, image_size=model.image_size)
        demos = online.demo_replay(dataset, frozen, env_config, k_demo)
    checkpointer = Checkpointer(run_dir)
    done_iterations = checkpointer.latest_step() or 0
    if done_iterations:
        # What a resume restores: the learner (actor, critics, optimiser states, update count) and the replay
        # up to the checkpoint. What restarts: the worlds, in fresh episodes from a key folded with the
        # iteration, so the replay's last row is cut as an episode end (replay_cut) and no n-step window
        # crosses the seam; the exploration schedule continues from the iteration.
        rl_state, replay = checkpointer.restore({"learner": learner})["learner"]
        learner = (rl_state, replay_cut(replay))
        carry = online.start(env, frozen, jax.random.fold_in(k_start, done_iterations))
        log.info("resumed at iteration %d (the replay cut at row %d)", done_iterations, int(replay.size) - 1)
    log.info("%s %s: actor %.2fM, critics %.2fM parameters; %d worlds x %d iterations, UTD %d per batched step; "
             "worlds and batch split over %d devices", rl_config.method, rl_config.preset,
             param_count(learner[0].actor) / 1e6, param_count(learner[0].critic) / 1e6, rl_config.num_worlds,
             iterations, rl_config.utd, parallel.mesh().size)
    select = rl_config.eval_every > 0
    # The best actor is kept on the host: the iteration donates the learner's buffers.
    best = {"actor": jax.device_get(learner[0].actor), "success": np.array(-1.0, np.float32),
            "iteration": np.array(0, np.int32)}
    if select and done_iterations:
        best = checkpointer.restore({"best": best})["best"]
    frozen, demos, carry, learner = online.place(frozen, demos, carry, learner)
    if select:
        devices = parallel.mesh().size  # the validation's worlds: no more than its episodes need
        validation = eval_env(task, "in_domain", env_config,
                              min(EVAL_WORLDS, -(-rl_config.eval_episodes // devices) * devices))
        act, init_policy, _ = make_actor(bc_config, bc_params, normaliser, rl_config, learner[0].actor)

    def consider(iteration: int, metrics_log: MetricsLog) -> None:
        """Evaluates the learner's actor; keeps it as the run's policy when it beats the best so far."""
        nonlocal best
        result = evaluate(validation, act, init_policy, rl_config.eval_episodes,
                          seed=EVAL_SEED_OFFSET + rl_config.seed, params=(learner[0].actor, frozen))
        metrics_log.write({"iteration": iteration, "eval_setting": "in_domain",
                           "eval_success_rate": result["success_rate"]})
        if result["success_rate"] > float(best["success"]):
            best = {"actor": jax.device_get(learner[0].actor), "success": np.array(result["success_rate"], np.float32),
                    "iteration": np.array(iteration, np.int32)}
        log.info("iteration %d: validation success %d/%d; the run's policy is iteration %d's (%.0f %%)",
                 iteration, result["successes"], result["episodes"], int(best["iteration"]),
                 100 * float(best["success"]))

    main = parallel.is_main()  # of several processes, the first writes the metrics
    bar = tqdm(range(done_iterations, iterations), initial=done_iterations, total=iterations, desc=rl_config.method,
               disable=not main)
    window = {"reward": [], "episodes": 0.0, "successes": 0.0}
    tick = time.perf_counter()
    with MetricsLog(run_dir, "iteration", done_iterations, write=main) as metrics_log:  # and TensorBoard
        if select and not done_iterations:
            consider(0, metrics_log)
        for it in bar:
            carry, learner, metrics = online.iteration(env, frozen, demos, carry, learner, it * rl_config.num_worlds)
            metrics = jax.device_get(metrics)
            window["reward"].append(float(metrics["reward"]))
            window["episodes"] += float(metrics["episodes_done"])
            window["successes"] += float(metrics["successes"])
            done = it + 1
            if done % rl_config.log_every == 0 or done == iterations:
                elapsed = time.perf_counter() - tick
                tick = time.perf_counter()
                record = {"iteration": done, "env_steps": done * rl_config.num_worlds,
                          "mean_reward": float(np.mean(window["reward"])), "episodes": window["episodes"],
                          "success_rate": window["successes"] / max(window["episodes"], 1.0),
                          "updates_per_s": rl_config.utd * len(window["reward"]) / elapsed,
                          **{k: float(metrics[k]) for k in ("critic_loss", "actor_loss", "q", "noise_std")}}
                if not np.isfinite(record["critic_loss"]):
                    raise FloatingPointError(f"iteration {done}: the critic loss is {record['critic_loss']}")
                metrics_log.write(record)
                bar.set_postfix(ret=f"{record['mean_reward']:.2f}", success=f"{record['success_rate']:.2f}",
                                updates_per_s=f"{record['updates_per_s']:.0f}")
                window = {"reward": [], "episodes": 0.0, "successes": 0.0}
            if select and (done % rl_config.eval_every == 0 or done == iterations):
                consider(done, metrics_log)
                tick = time.perf_counter()
            if stop_after is not None and done - done_iterations >= stop_after:
                break
            if done % rl_config.checkpoint_every == 0 or done == iterations:
                policy = {"actor": best["actor"], "best": best} if select else {"actor": learner[0].actor}
                checkpointer.save(done, {"learner": learner, **policy})
    checkpointer.close()
    return learner
