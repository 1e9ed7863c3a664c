"""Shared, compiled-once fixtures: jit compile time dominates this suite, so every test reuses these."""

from __future__ import annotations

import atexit
import dataclasses
import functools
import os
import shutil
import socket
import subprocess
import tempfile
import time
from pathlib import Path

# The suite's programs are tiny and compiled once each, so compiling is most of its time: LLVM's backend at
# optimisation level 0 compiles them about a third faster (the runs fixture of test_train.py: 97 s -> 66 s)
# and runs them a little slower. Only the tests set it (users and benchmarks compile at XLA's default); XLA's
# own passes, which decide what is computed, are the same. Set before JAX starts its backend; the tests'
# subprocesses inherit it (`host_devices_env` keeps it).
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0"
if TEST_XLA_FLAGS not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAGS}".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

from vital_jax.envs import AutoReset, Batched, EpisodeLimit, env_preset, experts, registry
from vital_jax.envs.rollout import jit_rollout, split_episodes

# The suite compiles the same program many times over: in new jit wrappers (a config that differs only in
# its iteration count, a resumed run), and in the subprocesses of the CLI tests. JAX's persistent cache, in a
# directory of this session (so a fresh clone starts empty), compiles each once. Executables with host
# callbacks (the native backend's) are never written, so those still compile per process. The suite's
# pytest-xdist workers inherit the directory from the process that made it (and only that one removes it).
_JIT_CACHE = os.environ.get("JAX_COMPILATION_CACHE_DIR", "")
if "vital_jax_jit_cache_" not in _JIT_CACHE:
    _JIT_CACHE = tempfile.mkdtemp(prefix="vital_jax_jit_cache_")
    atexit.register(shutil.rmtree, _JIT_CACHE, ignore_errors=True)
os.environ["JAX_COMPILATION_CACHE_DIR"] = _JIT_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0.5"
jax.config.update("jax_compilation_cache_dir", _JIT_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

def host_devices_env(devices: int = 4, **variables: str) -> dict[str, str]:
    """The environment of a subprocess whose CPU is split into `devices` host devices (XLA's
    --xla_force_host_platform_device_count): a mesh of several devices on this machine; `variables` added."""
    return {**os.environ, **variables,
            "XLA_FLAGS": f"{os.environ['XLA_FLAGS']} --xla_force_host_platform_device_count={devices}"}


def run_processes(command: list[str], logs: Path, processes: int = 2, devices: int = 2, timeout: float = 400.0,
                  **variables: str) -> list[str]:
    """Runs `command` as the `processes` processes of one multi-process run on this machine, each on `devices`
    forced host devices (one mesh of processes x devices; collectives over gloo, the coordinator on a free
    local port). They join it as a user's would, through JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES and
    JAX_PROCESS_ID (`parallel.initialize`), with `variables` added to their environment. Returns each
    process's stderr (kept in logs/process{i}.log). Fails the test, after ending the others, as soon as one
    exits with an error (the others would wait for it), or after `timeout` seconds (a process that raised
    waits for the others at JAX's shutdown barrier)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    logs.mkdir(parents=True, exist_ok=True)
    paths = [logs / f"process{i}.log" for i in range(processes)]
    running = []
    for i, path in enumerate(paths):
        with path.open("w") as stderr:  # a file, not a pipe: nothing blocks on a full pipe while the others run
            running.append(subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=stderr, env=host_devices_env(
                devices, **variables, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES=str(processes),
                JAX_PROCESS_ID=str(i))))
    deadline = time.monotonic() + timeout
    try:
        while (any(p.poll() is None for p in running) and not any(p.poll() for p in running)
               and time.monotonic() < deadline):
            time.sleep(0.2)
    finally:  # killed at the deadline, or when another failed (one killed reads -9)
        for p in running:
            p.kill()
            p.wait()
    errors = [path.read_text() for path in paths]
    assert [p.returncode for p in running] == [0] * processes, errors
    return errors


TEST_IMAGE = 32
TEST_WORLDS = 2
EXPERT_WORLDS = 4
EXPERT_HZ = 30.0
EXPERT_SECONDS = {"usb": 12.0, "pick": 6.0, "card": 10.0}
EXPERT_KEY = 7


@dataclasses.dataclass
class CompiledEnv:
    env: object  # the one-world VisuotactileEnv
    batched: AutoReset
    reset: object
    step: object


def _compiled(task: str, episode_length: int) -> CompiledEnv:
    config = dataclasses.replace(env_preset("cpu"), image_size=TEST_IMAGE)
    env = registry.load(task, config, TEST_WORLDS)
    batched = AutoReset(Batched(EpisodeLimit(env, episode_length)))
    return CompiledEnv(env, batched, jax.jit(batched.reset), jax.jit(batched.step))


@pytest.fixture(scope="session")
def usb():
    """USB task, 2 worlds, 32 px, 6 Hz, auto-reset after 4 steps."""
    return _compiled("usb", episode_length=4)


@dataclasses.dataclass
class ExpertRun:
    env: object  # the one-world VisuotactileEnv at 30 Hz
    key: jax.Array  # the rollout's key (its first split seeds the resets)
    episodes: list  # split_episodes of the rollout


@functools.cache
def _expert_run(task: str) -> ExpertRun:
    config = dataclasses.replace(env_preset("cpu"), image_size=TEST_IMAGE, control_hz=EXPERT_HZ)
    env = registry.load(task, config, EXPERT_WORLDS)
    key = jax.random.PRNGKey(EXPERT_KEY)
    out = jit_rollout(Batched(env), experts.make_expert(env), experts.init, key,
                      int(EXPERT_SECONDS[task] * EXPERT_HZ))
    return ExpertRun(env, key, split_episodes(out))


@pytest.fixture(scope="session")
def expert_runs():
    """`expert_runs(task)`: 4 expert episodes of `task` at 30 Hz, 32 px, simulated once per session."""
    return _expert_run
