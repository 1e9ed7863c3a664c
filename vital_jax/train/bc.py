"""The BC training loop: a dataset and a BCConfig in, a run directory out.

RUN/config.json records the task, the dataset (its path relative to the run, and its metadata), the
resolved BCConfig and the EnvConfig the policy is evaluated in; RUN/stats.json is the dataset's; then
RUN/metrics.jsonl and RUN/checkpoints/. Running it again on the same directory resumes from the last
checkpoint with the same subsequent losses (the whole state, rng included, is checkpointed).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

from vital_jax import config as config_io
from vital_jax.agents import bc
from vital_jax.data import load_dataset, read_metadata
from vital_jax.envs import EnvConfig, env_preset
from vital_jax.models import param_count
from vital_jax.policy.evaluate import eval_env, evaluate
from vital_jax.policy.visuotactile import bc_actor
from vital_jax.runs import Checkpointer, relative_path, start_run, truncate_metrics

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


def train_bc(config: bc.BCConfig, task: str, data_dir: Path, run_dir: Path, eval_settings=("in_domain",),
             stop_after: int | None = None) -> bc.BCState:
    """Trains (or resumes) the run at `run_dir`; returns the final state. Evaluates in the simulator every
    `config.eval_every` updates in each of `eval_settings`. `stop_after` ends the process's work after that
    many updates without a final checkpoint, as a kill would (for the resume test)."""
    data_dir, run_dir = Path(data_dir), Path(run_dir)
    metadata = read_metadata(data_dir)
    if metadata["task"] != task:
        raise ValueError(f"{data_dir} holds {metadata['task']!r} demonstrations, not {task!r}")
    env_config = dataset_env_config(metadata, config.model.image_size)
    record = {"task": task, "data": relative_path(run_dir, data_dir), "bc": config_io.to_dict(config),
              "env": config_io.to_dict(env_config),
              "dataset": {k: v for k, v in metadata.items() if k != "episodes"}}
    start_run(run_dir, record, ("task", "bc", "data"), data_dir / "stats.json")
    data = load_dataset(data_dir, chunk=config.model.chunk, history=config.model.history,
                        image_size=config.model.image_size)
    arrays = jax.device_put(data.arrays)
    checkpointer = Checkpointer(run_dir)
    state = bc.init(jax.random.PRNGKey(config.seed), config, data.normaliser())
    log.info("%s %s preset: %.2fM parameters, %d steps of data", config.method, config.preset,
             param_count(state.params) / 1e6, data.num_steps)
    start_step = checkpointer.latest_step() or 0
    if start_step:
        state = checkpointer.restore({"state": state})["state"]
        log.info("resumed from step %d", start_step)
    metrics_path = run_dir / "metrics.jsonl"
    truncate_metrics(metrics_path, "step", start_step)
    envs = {s: eval_env(task, s, env_config, EVAL_WORLDS) for s in eval_settings}
    act, init_policy = bc_actor(config)
    bar = tqdm(range(start_step, config.iterations), initial=start_step, total=config.iterations, desc="bc")
    tick, since = time.perf_counter(), 0
    with metrics_path.open("a") as metrics_file:
        def write(record: dict) -> None:
            metrics_file.write(json.dumps(record) + "\n")
            metrics_file.flush()

        for step in bar:
            state, metrics = bc.train_step(config, state, arrays)
            since += 1
            done = step + 1
            if done % config.log_every == 0 or done == config.iterations:
                loss = float(metrics["loss"])
                if not np.isfinite(loss):
                    raise FloatingPointError(f"step {done}: the loss is {loss}")
                rate = since * config.batch_size / (time.perf_counter() - tick)
                tick, since = time.perf_counter(), 0
                bar.set_postfix(loss=f"{loss:.4f}", samples_per_s=f"{rate:.0f}")
                write({"step": done, "loss": loss, "grad_norm": float(metrics["grad_norm"]), "samples_per_s": rate})
            if config.eval_every and (done % config.eval_every == 0 or done == config.iterations):
                for setting, env in envs.items():
                    result = evaluate(env, act, init_policy, config.eval_episodes,
                                      seed=EVAL_SEED_OFFSET + config.seed, params=(state.params, state.normaliser))
                    write({"step": done, "eval_setting": setting, "eval_success_rate": result["success_rate"]})
                    log.info("step %d: %s success %d/%d", done, setting, result["successes"], result["episodes"])
                tick, since = time.perf_counter(), 0
            if stop_after is not None and done - start_step >= stop_after:
                break
            if done % config.checkpoint_every == 0 or done == config.iterations:
                checkpointer.save(done, {"state": state})
    checkpointer.close()
    return state
