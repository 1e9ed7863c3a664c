"""The BC training loop: a dataset and a BCConfig in, a run directory out.

RUN/config.json records the task, the dataset (its path relative to the run, and its metadata), the
resolved BCConfig and the EnvConfig the policy is evaluated in; RUN/stats.json is the dataset's; then
RUN/metrics.jsonl, RUN/tensorboard/ (the same scalars) and RUN/checkpoints/. Running it again on the same
directory resumes from the last checkpoint with the same subsequent losses (the whole state, rng included, is checkpointed).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from vital_jax import config as config_io
from vital_jax import parallel
from vital_jax.agents import bc
from vital_jax.data import load_dataset, read_metadata
from vital_jax.envs import EnvConfig, env_preset
from vital_jax.models import param_count
from vital_jax.policy.evaluate import eval_env, evaluate
from vital_jax.policy.visuotactile import bc_actor
from vital_jax.runs import Checkpointer, MetricsLog, relative_path, start_run

log = logging.getLogger(__name__)

EVAL_WORLDS = 16
# Evaluation episodes must not start where the demonstrations did: collect.py draws its starts from
# PRNGKey(seed) exactly as evaluate() does, so the same seed would replay the training starts.
EVAL_SEED_OFFSET = 10_000


def dataset_env_config(metadata: dict, image_size: int) -> EnvConfig:
    """The EnvConfig a policy trained on a dataset is evaluated in: the one the dataset was recorded in
    (its metadata's `env`; the "cpu" preset for data from elsewhere, such as a real robot), at the dataset's
    control rate and the policy's image size."""
    recorded = config_io.from_dict(EnvConfig, metadata["env"]) if "env" in metadata else env_preset("cpu")
    return dataclasses.replace(recorded, control_hz=float(metadata["control_hz"]), image_size=image_size)


def check_seeds(seeds: tuple[int, ...] | None, seed_batch: int) -> None:
    """ValueError unless `seeds` (None: the config's own) are one or more distinct seeds and `seed_batch` >= 1."""
    if seeds is not None and (not seeds or len(set(seeds)) != len(seeds)):
        raise ValueError(f"seeds {seeds}: give one or more distinct seeds")
    if seed_batch < 1:
        raise ValueError(f"seed_batch {seed_batch}: at least 1")


def train_bc(config: bc.BCConfig, task: str, data_dir: Path, run_dir: Path, eval_settings=("in_domain",),
             stop_after: int | None = None, seeds: tuple[int, ...] | None = None, seed_batch: int = 1) -> bc.BCState:
    """Trains (or resumes) the run at `run_dir`; returns the final state. Evaluates in the simulator every
    `config.eval_every` updates in each of `eval_settings`. `stop_after` ends the process's work after that
    many updates without a final checkpoint, as a kill would (for the resume tests).

    `seeds`: independent seeds trained in one process by one compiled step (`bc.train_step_seeds`, vmapped over
    groups of `seed_batch` seeds, the groups stepped one after another), each into a run of its own,
    RUN/seed{S}: a complete run whose config's seed is S, as if trained alone; returns their states stacked
    on a leading axis. Default: the one seed `config.seed`, into RUN itself, through the same step."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    metadata = read_metadata(data_dir)
    if metadata["task"] != task:
        raise ValueError(f"{data_dir} holds {metadata['task']!r} demonstrations, not {task!r}")
    check_seeds(seeds, seed_batch)
    runs = {config.seed: run_dir} if seeds is None else {seed: run_dir / f"seed{seed}" for seed in seeds}
    env_config = dataset_env_config(metadata, config.model.image_size)
    for seed, directory in runs.items():
        record = {"task": task, "data": relative_path(directory, data_dir),
                  "bc": config_io.to_dict(dataclasses.replace(config, seed=seed)), "env": config_io.to_dict(env_config),
                  "dataset": {k: v for k, v in metadata.items() if k != "episodes"}}
        start_run(directory, record, ("task", "bc", "data"), data_dir / "stats.json")
    data = load_dataset(data_dir, chunk=config.model.chunk, history=config.model.history,
                        image_size=config.model.image_size)
    parallel.check_divisible("batch_size", config.batch_size)
    arrays = parallel.replicate(data.arrays)
    checkpointers = {seed: Checkpointer(directory) for seed, directory in runs.items()}
    # A kill between the seeds' saves leaves some a checkpoint ahead of the others: all resume from the step
    # they share (a run keeps its last two checkpoints), and the ones ahead drop what they will redo.
    start_step = min(checkpointer.latest_step() or 0 for checkpointer in checkpointers.values())
    states = []
    for seed, checkpointer in checkpointers.items():
        state = bc.init(jax.random.PRNGKey(seed), config, data.normaliser())
        checkpointer.drop_after(start_step)
        states.append(checkpointer.restore({"state": state}, start_step)["state"] if start_step else state)
    log.info("%s %s preset: %.2fM parameters x %d seeds, %d steps of data, batch split over %d devices%s",
             config.method, config.preset, param_count(states[0].params) / 1e6, len(runs), data.num_steps,
             parallel.mesh().size, f"; resumed from step {start_step}" if start_step else "")
    # The seeds in groups of seed_batch, each group's states stacked and stepped by one call of the vmapped
    # step (groups of one size share one executable); `where[i]`: seed i's group and place in it.
    groups = [parallel.replicate(bc.stack_states(states[i:i + seed_batch])) for i in range(0, len(states), seed_batch)]
    where = [divmod(i, seed_batch) for i in range(len(states))]

    def seed_state(i: int) -> bc.BCState:
        return bc.unstack_state(groups[where[i][0]], where[i][1])

    envs = {s: eval_env(task, s, env_config, EVAL_WORLDS) for s in eval_settings}
    act, init_policy = bc_actor(config)
    main = parallel.is_main()  # of several processes, the first writes the metrics
    bar = tqdm(range(start_step, config.iterations), initial=start_step, total=config.iterations, desc="bc",
               disable=not main)
    tick, since = time.perf_counter(), 0
    with contextlib.ExitStack() as stack:
        # metrics.jsonl and TensorBoard per seed, from the resume step on (the first process alone writes)
        logs = {seed: stack.enter_context(MetricsLog(directory, "step", start_step, write=main))
                for seed, directory in runs.items()}

        for step in bar:
            groups, metrics = map(list, zip(*[bc.train_step_seeds(config, group, arrays) for group in groups]))
            since += 1
            done = step + 1
            if done % config.log_every == 0 or done == config.iterations:
                losses, grad_norms = (np.concatenate([np.asarray(m[key]) for m in metrics])
                                      for key in ("loss", "grad_norm"))
                rate = since * config.batch_size / (time.perf_counter() - tick)  # samples per second, per seed
                tick, since = time.perf_counter(), 0
                for i, seed in enumerate(runs):
                    if not np.isfinite(losses[i]):
                        raise FloatingPointError(f"step {done}, seed {seed}: the loss is {losses[i]}")
                    logs[seed].write({"step": done, "loss": float(losses[i]), "grad_norm": float(grad_norms[i]),
                                      "samples_per_s": rate})
                bar.set_postfix(loss=f"{float(np.mean(losses)):.4f}", samples_per_s=f"{rate * len(runs):.0f}")
            if config.eval_every and (done % config.eval_every == 0 or done == config.iterations):
                for i, seed in enumerate(runs):
                    state = seed_state(i)  # replicated: the evaluation's worlds split over the mesh
                    for setting, env in envs.items():
                        result = evaluate(env, act, init_policy, config.eval_episodes, seed=EVAL_SEED_OFFSET + seed,
                                          params=(state.params, state.normaliser))
                        logs[seed].write({"step": done, "eval_setting": setting,
                                          "eval_success_rate": result["success_rate"]})
                        log.info("step %d, seed %d: %s success %d/%d", done, seed, setting, result["successes"],
                                 result["episodes"])
                tick, since = time.perf_counter(), 0
            if stop_after is not None and done - start_step >= stop_after:
                break
            if done % config.checkpoint_every == 0 or done == config.iterations:
                for i, checkpointer in enumerate(checkpointers.values()):
                    checkpointer.save(done, {"state": seed_state(i)})
    for checkpointer in checkpointers.values():
        checkpointer.close()
    return bc.stack_states([seed_state(i) for i in range(len(runs))]) if seeds is not None else seed_state(0)
