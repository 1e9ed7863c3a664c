"""Latency of the deploy bridge: `Policy.act` for the cpu and paper presets, through a real export.

  python experiments/bench_deploy.py --json runs/bench_deploy.json [--calls 300] [--presets cpu paper]

For each preset it exports randomly initialised parameters (the timing does not depend on training), loads the
export with `Policy.load` once per runtime (`vital_jax.deploy.policy.RUNTIMES`: the ONNX graph run by
onnxruntime, act "onnx", once with 2 intra-op threads and once with 1; the ahead-of-time jax.export
artefact, act "jax.export"; the actor traced and jit-compiled at load, act "jit"), times the first `act`
(compilation included: first_call_s; load_s is Policy.load itself), warms up, then times `calls` more `act`
calls on fresh images at the training size and at a 480 x 640 camera frame (which adds the crop and resize),
the runtimes taking turns in blocks of 30 calls so that all meet the same load. Each record: act (the
runtime) and runtime_settings (its versions and, for onnxruntime, the session options), preset, input,
image_size, p50_ms, p99_ms, mean_ms, max_ms, first_call_s, calls, gflop_per_act (XLA's count for the
compiled step), the achieved GFLOP/s at the median and as a fraction of this run's measured peak (a 2048^3
float32 matmul), and the 1-minute load average (mean and max over the blocks), since other processes share
the CPU.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from common import setup_logging

import numpy as np

if TYPE_CHECKING:
    from vital_jax.deploy import Policy


ACTION_DIM = 4
CAMERA_FRAME = (480, 640)
WARM_UP_CALLS = 20
ONNX_THREADS = (2, 1)  # onnxruntime's intra-op threads, one set of rows each
BLOCK = 30  # calls a runtime makes before the next takes its turn
FRAMES = 16  # distinct frames cycled through, so no two consecutive inputs are equal (the stale-sensor check)


def _stats(dim: int) -> dict:
    return {"mean": [0.0] * dim, "std": [1.0] * dim, "min": [-1.0] * dim, "max": [1.0] * dim,
            "max_abs": [1.0] * dim, "count": 1}


def initialised_export(preset: str, directory: Path) -> Path:
    """A policy directory of `preset`'s ViTaL-BC network with freshly initialised parameters."""
    import jax
    from vital_jax.agents import bc
    from vital_jax.data import Normaliser
    from vital_jax.deploy.export import export_policy

    config = bc.bc_preset(preset, "vital_bc", ACTION_DIM)
    stats = {"actions": _stats(ACTION_DIM), "tactile": _stats(config.model.tactile_dim)}
    state = bc.init(jax.random.PRNGKey(0), config, Normaliser.from_stats(stats))
    step = 0.01  # m or rad per step
    actions = {"names": ["dx", "dy", "dz", "dyaw"], "units": ["m", "m", "m", "rad"], "relative": [True] * 4,
               "low": [-step] * ACTION_DIM, "high": [step] * ACTION_DIM, "per_step_at_hz": 6.0, "frame": "EE"}
    export_policy(directory, config, state.params, state.normaliser, actions, "bench", source={"bench": preset},
                  onnx=True)
    return directory


def matmul_peak_gflop_s(size: int = 2048, repeats: int = 5) -> float:
    """The best of `repeats` float32 size^3 matmuls through XLA, GFLOP/s: the peak to quote fractions of."""
    import jax

    a = jax.random.normal(jax.random.PRNGKey(0), (size, size), jax.numpy.float32)
    matmul = jax.jit(lambda x: x @ x)
    matmul(a).block_until_ready()
    best = min(_seconds(lambda: matmul(a).block_until_ready()) for _ in range(repeats))
    return 2 * size ** 3 / best / 1e9


def _seconds(function) -> float:
    start = time.perf_counter()
    function()
    return time.perf_counter() - start


def act_gflop(policy: Policy) -> float:
    """XLA's FLOP count of the compiled step `act` runs (bc_actor: forward pass + temporal ensemble), GFLOP."""
    import jax
    from vital_jax.agents import bc
    from vital_jax.data import Normaliser
    from vital_jax.deploy.aot import observation_example
    from vital_jax.models import compiled_cost
    from vital_jax.policy.visuotactile import bc_actor

    act, init_policy = bc_actor(policy.config, policy.spec["ensemble"]["enabled"], policy.spec["ensemble"]["m"])
    config = policy.config
    normaliser = Normaliser.from_stats(policy.spec["normalisation"])
    params = jax.eval_shape(lambda: bc.init(jax.random.PRNGKey(0), config, normaliser)).params
    compiled = jax.jit(act).lower((params, normaliser), observation_example(config.model), init_policy(None)).compile()
    return compiled_cost(compiled)[0] / 1e9


def time_calls(policies: list[Policy], shape: tuple[int, int], calls: int, rng: np.random.Generator
               ) -> tuple[list[np.ndarray], list[float]]:
    """Seconds per `act` of each policy over `calls` calls on images of `shape` (after reset, calibration and
    warm-up), the policies taking turns in blocks of BLOCK calls so that all see the same drift of the other
    processes' load; and the 1-minute load average at each block."""
    frames = rng.integers(0, 256, (FRAMES,) + shape + (3,), dtype=np.uint8)
    readings = rng.normal(0.0, 2.0, (FRAMES, policies[0].tactile_dim)).astype(np.float32)
    # Calibration readings apart from the cycled ones, and one cycle through warm-up and timing: the
    # stale-sensor check refuses a reading that repeats one of the last few.
    calibration = rng.normal(0.0, 2.0, (policies[0].baseline_readings, policies[0].tactile_dim)).astype(np.float32)
    for policy in policies:
        policy.reset()
        for reading in calibration:
            policy.calibrate(reading)
        for i in range(WARM_UP_CALLS):
            policy.act(frames[i % FRAMES], readings[i % FRAMES])
    seconds, loads = [np.empty(calls) for _ in policies], []
    for block in range(0, calls, BLOCK):
        loads.append(os.getloadavg()[0])
        for policy, times in zip(policies, seconds):
            for i in range(block, min(block + BLOCK, calls)):
                j = WARM_UP_CALLS + i
                start = time.perf_counter()
                policy.act(frames[j % FRAMES], readings[j % FRAMES])
                times[i] = time.perf_counter() - start
    return seconds, loads


def runtime_settings(policy: Policy) -> dict:
    """What ran the network: versions, and onnxruntime's session options (vital_jax.deploy.onnx_act)."""
    import jax

    if policy.runtime == "onnx":
        import onnxruntime
        return {"onnxruntime": onnxruntime.__version__, "intra_op_threads": policy.threads,
                "graph_optimization": "ORT_ENABLE_ALL", "execution_mode": "ORT_SEQUENTIAL", "allow_spinning": False}
    return {"jax": jax.__version__, "backend": jax.default_backend()}


def bench_preset(preset: str, calls: int, peak: float) -> list[dict]:
    """The records of one preset: every runtime (onnx on each of ONNX_THREADS) loaded from one export, its first
    call timed, then all timed together (`time_calls`) at the training size and on a camera frame."""
    from vital_jax.deploy import Policy
    from vital_jax.deploy.policy import RUNTIMES

    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        directory = initialised_export(preset, Path(tmp))
        # onnxruntime on both cores and on one: with other work on the machine, one thread may wait less.
        runs = [("onnx", threads) for threads in ONNX_THREADS] + [(r, None) for r in RUNTIMES if r != "onnx"]
        policies, loaded = [], []
        for runtime, threads in runs:
            start = time.perf_counter()
            policy = Policy.load(directory, runtime=runtime, threads=threads)
            load_s = time.perf_counter() - start
            policies.append(policy)
            loaded.append({"act": runtime, "runtime_settings": runtime_settings(policy), "load_s": load_s,
                           "first_call_s": first_call_seconds(policy, rng)})
    gflop = act_gflop(policies[0])
    size = policies[0].image_size
    records = []
    for label, shape in ((f"{size}x{size}", (size, size)), ("480x640 camera frame", CAMERA_FRAME)):
        seconds, loads = time_calls(policies, shape, calls, rng)
        for policy, head, times in zip(policies, loaded, seconds):
            ms = 1e3 * times
            records.append({**head, "preset": preset, "input": label, "image_size": size,
                            "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
                            "mean_ms": float(ms.mean()), "max_ms": float(ms.max()), "calls": calls,
                            "gflop_per_act": gflop, "gflop_s_at_p50": gflop / (np.percentile(ms, 50) / 1e3),
                            "peak_gflop_s": peak, "fraction_of_peak": gflop / (np.percentile(ms, 50) / 1e3) / peak,
                            "load_average_1min": float(np.mean(loads)), "load_average_1min_max": float(max(loads)),
                            "cpu_count": os.cpu_count(), "model": dataclasses.asdict(policy.config.model)})
    return records


def first_call_seconds(policy: Policy, rng: np.random.Generator) -> float:
    """Seconds of the first `act` after load (compilation included, for the XLA runtimes)."""
    size = policy.image_size
    policy.reset()
    for reading in rng.normal(0.0, 2.0, (policy.baseline_readings, policy.tactile_dim)).astype(np.float32):
        policy.calibrate(reading)
    start = time.perf_counter()
    policy.act(rng.integers(0, 256, (size, size, 3), dtype=np.uint8), np.zeros(policy.tactile_dim, np.float32))
    return time.perf_counter() - start


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", type=Path, required=True, help="where to write the records")
    parser.add_argument("--calls", type=int, default=300)
    parser.add_argument("--presets", nargs="*", default=["cpu", "paper"], choices=("cpu", "paper"))
    return parser


def main() -> None:
    args = build_parser().parse_args()
    log = setup_logging()
    peak = matmul_peak_gflop_s()
    records = [record for preset in args.presets for record in bench_preset(preset, args.calls, peak)]
    print(f"matmul peak {peak:.0f} GFLOP/s")
    print(f"{'preset':8} {'act':12} {'input':22} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'load s':>7} "
          f"{'first call s':>13} {'GFLOP':>6} {'of peak':>8} {'load':>6}")
    for r in records:
        threads = r["runtime_settings"].get("intra_op_threads")
        act = r["act"] + (f" ×{threads}" if threads else "")
        print(f"{r['preset']:8} {act:12} {r['input']:22} {r['p50_ms']:8.2f} {r['p99_ms']:8.2f} {r['max_ms']:8.2f} "
              f"{r['load_s']:7.2f} {r['first_call_s']:13.2f} {r['gflop_per_act']:6.2f} {r['fraction_of_peak']:8.0%} "
              f"{r['load_average_1min']:6.2f}")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(records, indent=2) + "\n")
    log.info("wrote %s", args.json)


if __name__ == "__main__":
    main()
