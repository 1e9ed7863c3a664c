"""Shared bits of the entry scripts: logging, quiet Warp, building the expert env."""

from __future__ import annotations

import dataclasses
import logging
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from vital_jax.envs import Batched, env_preset, episode_steps, experts, registry# noqa: E402

EXPERT_HZ = 30.0
MATMUL_SIZE, MATMUL_REPEATS = 2048, 3


def setup_logging() -> logging.Logger:
    # force: importing Orbax installs a root handler that would swallow this configuration.
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s", force=True)
    logging.getLogger("absl").setLevel(logging.WARNING)  # Orbax logs every save and restore at INFO
    return logging.getLogger(Path(sys.argv[0]).stem)


def expert_env(task: str, preset: str, num_worlds: int, image_size: int | None = None, setting: str = "in_domain",
               background: str | None = None):
    """Returns (Batched env at the expert rate, the one-world expert policy, the number of steps per episode)."""
    config = dataclasses.replace(env_preset(preset), control_hz=EXPERT_HZ)
    if image_size is not None:
        config = dataclasses.replace(config, image_size=image_size)
    env = registry.load(task, config, num_worlds, setting, background)
    return Batched(env), experts.make_expert(env), episode_steps(env)


def timed(fn, *args):
    """Returns (fn(*args) with its arrays ready, wall seconds)."""
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def matmul_gflops() -> float:
    """Best fp32 (precision "highest") GFLOP/s of a jit-compiled MATMUL_SIZE^3 matmul: the peak that
    benchmarks quote their throughput against."""
    ka, kb = jax.random.split(jax.random.key(0))
    a, b = (jax.random.normal(k, (MATMUL_SIZE, MATMUL_SIZE), jnp.float32) for k in (ka, kb))
    matmul = jax.jit(lambda x, y: jnp.matmul(x, y, precision="highest"))
    timed(matmul, a, b)
    best = min(timed(matmul, a, b)[1] for _ in range(MATMUL_REPEATS))
    return 2 * MATMUL_SIZE**3 / best / 1e9
