"""Shared bits of the entry scripts: logging, multi-process and device flags, building the expert env.

Every script answers `--help` without importing JAX (over a second here): its `build_parser()` needs only
light modules (argparse, the configs, `vital_jax.envs.names`), and whatever loads JAX, MuJoCo or OpenCV is
imported inside the functions that run after parsing. tests/test_cli.py walks every parser and checks it.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

EXPERT_HZ = 30.0
MATMUL_SIZE, MATMUL_REPEATS = 2048, 3


def check_seeds(parser, seeds) -> None:
    """Refuses (parser.error) a --seeds list with a repeated or negative seed; None (not given) passes."""
    if seeds is not None and (len(set(seeds)) != len(seeds) or min(seeds) < 0):
        parser.error(f"--seeds {' '.join(map(str, seeds))}: give distinct, non-negative seeds")


def add_distributed_arguments(parser) -> None:
    """--coordinator, --num-processes, --process-id: a multi-process run (`start_processes`)."""
    group = parser.add_argument_group("multi-process (one mesh over the devices of every process)")
    group.add_argument("--coordinator", default=None, help="host:port of process 0 (or JAX_COORDINATOR_ADDRESS)")
    group.add_argument("--num-processes", type=int, default=None, help="(or JAX_NUM_PROCESSES)")
    group.add_argument("--process-id", type=int, default=None, help="this process, 0.. (or JAX_PROCESS_ID)")


def start_processes(args) -> None:
    """Joins the multi-process run the arguments of `add_distributed_arguments` name, if any."""
    from vital_jax import parallel
    parallel.initialize(args.coordinator, args.num_processes, args.process_id)


def add_device_arguments(parser) -> None:
    """--host-devices N: split this machine's CPU into N XLA host devices (a mesh of N on one machine, for
    scaling runs and multi-device checks without accelerators; on a CPU it measures the mesh's overhead)."""
    parser.add_argument("--host-devices", type=int, default=None,
                        help="run on N forced CPU host devices (a mesh of N devices on this machine)")


def use_host_devices(args) -> None:
    """Applies --host-devices (before anything touches a device)."""
    if args.host_devices is not None:
        if args.host_devices < 1:
            raise SystemExit(f"--host-devices {args.host_devices}: at least 1")
        import jax
        jax.config.update("jax_platforms", "cpu")
        jax.config.update("jax_num_cpu_devices", args.host_devices)


def setup_logging() -> logging.Logger:
    """INFO logs from the first process, warnings only from the others (`start_processes` first)."""
    from vital_jax import parallel

    # force: importing Orbax installs a root handler that would swallow this configuration.
    level = logging.INFO if parallel.is_main() else logging.WARNING
    logging.basicConfig(level=level, format="%(asctime)s %(name)s: %(message)s", force=True)
    logging.getLogger("absl").setLevel(logging.WARNING)  # Orbax logs every save and restore at INFO
    return logging.getLogger(Path(sys.argv[0]).stem)


def expert_env(task: str, preset: str, num_worlds: int, image_size: int | None = None, setting: str = "in_domain",
               background: str | None = None, supersample: int | None = None, max_force_z: float | None = None,
               wrist_crop: tuple[float, float] | None = None):
    """Returns (Batched env at the expert rate, the one-world expert policy, the number of steps per episode)."""
    from vital_jax.envs import Batched, env_preset, episode_steps, experts, registry
    overrides = {"image_size": image_size, "supersample": supersample, "max_force_z": max_force_z,
                 "wrist_crop": wrist_crop}
    config = dataclasses.replace(env_preset(preset), control_hz=EXPERT_HZ,
                                 **{name: value for name, value in overrides.items() if value is not None})
    env = registry.load(task, config, num_worlds, setting, background)
    return Batched(env), experts.make_expert(env), episode_steps(env)


def pyplot():
    """matplotlib.pyplot on the Agg backend (files, no display), imported when a figure is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def timed(fn, *args):
    """Returns (fn(*args) with its arrays ready, wall seconds)."""
    import jax
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - start


def matmul_gflops() -> float:
    """Best fp32 (precision "highest") GFLOP/s of a jit-compiled MATMUL_SIZE^3 matmul: the peak that
    benchmarks quote their throughput against."""
    import jax
    import jax.numpy as jnp
    ka, kb = jax.random.split(jax.random.key(0))
    a, b = (jax.random.normal(k, (MATMUL_SIZE, MATMUL_SIZE), jnp.float32) for k in (ka, kb))
    matmul = jax.jit(lambda x, y: jnp.matmul(x, y, precision="highest"))
    timed(matmul, a, b)
    best = min(timed(matmul, a, b)[1] for _ in range(MATMUL_REPEATS))
    return 2 * MATMUL_SIZE**3 / best / 1e9
