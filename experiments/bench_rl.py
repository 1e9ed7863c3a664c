"""RL update throughput: the compiled `residual.update` (UTD critic updates as one lax.scan, then the actor).

  python experiments/bench_rl.py [--presets cpu paper] [--methods vital rlpd] [--json FILE]

Batches come from a filled feature replay through the same n-step sampler as training (`replay="features"`,
the cpu preset's replay). For the paper preset's pixel replay, each sampled batch is also augmented and
encoded by the frozen ResNet; that cost is not in these numbers (see bench_bc.py for the encoder's).
Records: `preset`, `method`, `utd`, `batch`, `critic_members`, `updates_per_s` (critic updates per second),
`compile_s`, `devices` (the mesh each batch is split over; `--host-devices N` forces N CPU host devices).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

from common import add_device_arguments, setup_logging, use_host_devices

from vital_jax.agents.config import RL_METHODS, RLConfig

if TYPE_CHECKING:
    from vital_jax.data.replay import Replay


ACTIONS, CAPACITY, WORLDS = 4, 1000, 8


def filled_replay(config: RLConfig, feature_dim: int) -> Replay:
    import jax
    import jax.numpy as jnp
    from vital_jax.data.replay import Replay

    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    shape = (CAPACITY, WORLDS)
    copies = (config.feature_copies, feature_dim)
    data = {"obs": jax.random.normal(keys[0], shape + copies), "next_obs": jax.random.normal(keys[1], shape + copies),
            "base": jax.random.uniform(keys[2], shape + (ACTIONS,), minval=-1, maxval=1),
            "next_base": jax.random.uniform(keys[3], shape + (ACTIONS,), minval=-1, maxval=1),
            "offset": jax.random.uniform(keys[4], shape + (ACTIONS,), minval=-1, maxval=1),
            "reward": jax.random.normal(keys[5], shape), "terminated": jnp.zeros(shape, bool),
            "done": jnp.zeros(shape, bool)}
    return Replay(data=data, size=jnp.array(CAPACITY, jnp.int32))


def bench(preset: str, method: str, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    from vital_jax import parallel
    from vital_jax.agents import residual
    from vital_jax.data.replay import n_step_sample
    from vital_jax.models import bc_model_preset

    config = residual.rl_preset(preset, method)
    feature_dim = 2 * bc_model_preset(preset).hidden
    replay = filled_replay(config, feature_dim)

    def sample_fn(key):
        k_sample, k_obs, k_next = jax.random.split(key, 3)
        batch = n_step_sample(replay, k_sample, config.batch_size, config.n_step, config.discount)
        rows = jnp.arange(config.batch_size)
        pick = jax.random.randint(k_obs, (config.batch_size,), 0, config.feature_copies)
        pick_next = jax.random.randint(k_next, (config.batch_size,), 0, config.feature_copies)
        return parallel.shard_batch({"features": batch["obs"][rows, pick],
                                     "next_features": batch["next_obs"][rows, pick_next],
                                     **{k: batch[k] for k in ("base", "next_base", "offset", "return", "bootstrap")}})

    update = jax.jit(lambda state: residual.update(config, state, sample_fn, jnp.array(10 ** 6)))
    state = parallel.replicate(residual.init(jax.random.PRNGKey(1), config, feature_dim, ACTIONS))
    start = time.perf_counter()
    state, metrics = update(state)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(repeats):
        state, metrics = update(state)
    jax.block_until_ready(metrics)
    rate = repeats * config.utd / (time.perf_counter() - start)
    return {"preset": preset, "method": method, "utd": config.utd, "batch": config.batch_size,
            "critic_members": config.critic_members, "critic_hidden": list(config.critic_hidden),
            "updates_per_s": rate, "compile_s": compile_s, "devices": jax.device_count()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=("cpu", "paper"))
    parser.add_argument("--methods", nargs="+", default=list(RL_METHODS), choices=RL_METHODS)
    parser.add_argument("--repeats", type=int, default=10, help="timed update calls (each utd critic updates)")
    parser.add_argument("--json", type=Path, default=None)
    add_device_arguments(parser)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    from vital_jax.data import write_json

    use_host_devices(args)
    log = setup_logging()
    records = [bench(p, m, args.repeats) for p in args.presets for m in args.methods]
    print(f"{'preset':6s} {'method':6s} {'utd':>4s} {'batch':>5s} {'critics':>14s} {'updates/s':>10s}")
    for r in records:
        critics = f"{r['critic_members']}x{tuple(r['critic_hidden'])}"
        print(f"{r['preset']:6s} {r['method']:6s} {r['utd']:4d} {r['batch']:5d} {critics:>14s} "
              f"{r['updates_per_s']:10.1f}")
    if args.json:
        write_json(args.json, {"records": records, "devices": [str(d) for d in jax.devices()]})
        log.info("wrote %s", args.json)


if __name__ == "__main__":
    main()
