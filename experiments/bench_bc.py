"""BC training throughput per preset and method, against this machine's matmul peak.

  python experiments/bench_bc.py [--presets cpu paper] [--methods baku visk vital_bc] [--seeds 3] [--json FILE]

Times the whole compiled `train_step` (sampling from the on-device dataset, augmentation, forward,
backward, Adam) at each preset's batch size and image size. Records: `preset`, `method`, `batch`,
`image_size`, `params`, `seeds` (0: the plain step), `seed_batch`, `samples_per_s` (of all seeds),
`flops_per_sample` (XLA's count for the network's forward + backward; augmentation and the optimiser
excluded), `peak_fraction` (achieved FLOP/s over the measured fp32 matmul peak), `compile_s`, `devices` (the
mesh each batch is split over, as in train_bc; `--host-devices N` forces N CPU host devices).

`--parts` also profiles the cpu preset's step part by part, each part jit-compiled and timed alone at the
preset's batch: sampling the batch, augmentation, the image encoder's forward + backward, the tactile MLP's,
the transformer and action head's, and the Adam update. Each part record carries XLA's FLOPs and bytes
accessed, the time, and the achieved GFLOP/s as a fraction of the peak: where the step's time goes.
"""

from __future__ import annotations

import argparse
import functools
import tempfile
import time
from pathlib import Path

from common import add_device_arguments, matmul_gflops, setup_logging, use_host_devices

from vital_jax.agents.config import BC_METHODS


def bench(preset: str, method: str, data_dir: Path, steps: int, seeds: int = 0, seed_batch: int = 1) -> dict:
    """The plain `train_step` (seeds 0), or `train_step_seeds` on `seeds` states in groups of `seed_batch`;
    `samples_per_s` counts the samples of all seeds."""
    import jax
    from vital_jax import parallel
    from vital_jax.agents import bc
    from vital_jax.data import load_dataset
    from vital_jax.models import param_count, train_step_flops_per_sample

    config = bc.bc_preset(preset, method, action_dim=4)
    data = load_dataset(data_dir, chunk=config.model.chunk, image_size=config.model.image_size)
    arrays = parallel.replicate(data.arrays)  # as train_bc places them: the batch split over the mesh
    states = parallel.replicate([bc.init(jax.random.PRNGKey(seed), config, data.normaliser())
                                 for seed in range(max(seeds, 1))])
    params = param_count(states[0].params)
    if seeds:  # as train_bc steps them: groups of seed_batch stacked states, one call of the vmapped step each
        state = [bc.stack_states(states[i:i + seed_batch]) for i in range(0, seeds, seed_batch)]

        def step(config, groups, arrays):
            return map(list, zip(*[bc.train_step_seeds(config, group, arrays) for group in groups]))
    else:
        state, step = states[0], bc.train_step
    start = time.perf_counter()
    state, metrics = step(config, state, arrays)
    jax.block_until_ready(metrics)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    for _ in range(steps):
        state, metrics = step(config, state, arrays)
    jax.block_until_ready(metrics)
    rate = steps * config.batch_size * max(seeds, 1) / (time.perf_counter() - start)
    return {"preset": preset, "method": method, "batch": config.batch_size, "image_size": config.model.image_size,
            "params": params, "samples_per_s": rate, "flops_per_sample": train_step_flops_per_sample(config.model),
            "compile_s": compile_s, "steps": steps, "seeds": seeds, "seed_batch": seed_batch if seeds else 0,
            "devices": jax.device_count()}


def _time_part(name: str, function, args: tuple, repeats: int, peak: float) -> dict:
    import jax
    from vital_jax.models import compiled_cost

    compiled = jax.jit(function).lower(*args).compile()
    flops, bytes_accessed = compiled_cost(compiled)
    jax.block_until_ready(compiled(*args))
    start = time.perf_counter()
    for _ in range(repeats):
        out = compiled(*args)
    jax.block_until_ready(out)
    seconds = (time.perf_counter() - start) / repeats
    return {"part": name, "ms": 1e3 * seconds, "gflop": flops / 1e9, "mbytes": bytes_accessed / 1e6,
            "gflop_s": flops / seconds / 1e9, "peak_fraction": flops / seconds / (peak * 1e9)}


def profile_parts(method: str, data_dir: Path, peak: float, repeats: int = 10) -> list[dict]:
    """The cpu preset's train step of `method`, part by part (see the module docstring)."""
    import jax
    import jax.numpy as jnp
    import optax
    from vital_jax.agents import bc
    from vital_jax.data import load_dataset, sample_batch
    from vital_jax.models import BCPolicy

    config = bc.bc_preset("cpu", method, action_dim=4)
    c = config.model
    data = load_dataset(data_dir, chunk=c.chunk, image_size=c.image_size)
    arrays = jax.device_put(data.arrays)
    state = bc.init(jax.random.PRNGKey(0), config, data.normaliser())
    key = jax.random.PRNGKey(1)
    batch = jax.jit(sample_batch, static_argnums=2)(key, arrays, config.batch_size)
    augment = functools.partial(bc.model_inputs, config, state.normaliser)
    inputs = jax.jit(augment)(batch["wrist_rgb"], batch["tactile"], batch["touch"], batch["relevance"], key)
    model = BCPolicy(c)
    params = state.params

    def image_part(params, images):
        def loss(p):
            return jnp.sum(model.apply(p, images, method=lambda m, x: m.image_encoder(x)))
        return jax.grad(loss)(params)

    def tactile_part(params, tactile):
        def loss(p):
            return jnp.sum(model.apply(p, tactile, method=lambda m, x: m.tactile_encoder(x)))
        return jax.grad(loss)(params)

    image_features, tactile_features = model.apply(params, **inputs, method=BCPolicy.encode)

    def transformer_part(params, image_features, tactile_features, rng):
        def loss(p, i, t):
            chunks = model.apply(p, i, t, deterministic=False, rngs={"dropout": rng},
                                 method=BCPolicy.actions_from_features)
            return jnp.mean(jnp.square(chunks))
        return jax.grad(loss, argnums=(0, 1, 2))(params, image_features, tactile_features)

    grads = jax.tree.map(jnp.ones_like, params)
    optimizer = optax.adam(config.learning_rate)

    def adam_part(params, opt_state, grads):
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state

    parts = [("sample batch", functools.partial(sample_batch, batch_size=config.batch_size), (key, arrays)),
             ("augment + normalise", augment, (batch["wrist_rgb"], batch["tactile"], batch["touch"],
                                               batch["relevance"], key)),
             ("image encoder fwd+bwd", image_part, (params, inputs["wrist_rgb"])),
             ("transformer + head fwd+bwd", transformer_part, (params, image_features, tactile_features, key)),
             ("adam", adam_part, (params, state.opt_state, grads))]
    if c.use_tactile:
        parts.insert(3, ("tactile MLP fwd+bwd", tactile_part, (params, inputs["tactile"])))
    records = [{"preset": "cpu", "method": method, "batch": config.batch_size, **_time_part(n, f, a, repeats, peak)}
               for n, f, a in parts]
    whole = _time_part("whole train step", lambda s, a: bc.train_step.__wrapped__(config, s, a), (state, arrays),
                       repeats, peak)
    return records + [{"preset": "cpu", "method": method, "batch": config.batch_size, **whole}]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"], choices=("cpu", "paper"))
    parser.add_argument("--methods", nargs="+", default=list(BC_METHODS), choices=BC_METHODS)
    parser.add_argument("--steps", type=int, nargs=2, default=[20, 2], metavar=("CPU", "PAPER"),
                        help="timed steps per preset")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--parts", action="store_true", help="also profile the cpu preset's step part by part")
    parser.add_argument("--seeds", type=int, default=0,
                        help="also time bc.train_step_seeds: one seed, and this many in groups of one and "
                             "all in one group")
    add_device_arguments(parser)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    from bench_data import synthetic_dataset
    from vital_jax.agents import bc
    from vital_jax.data import write_json

    use_host_devices(args)
    log = setup_logging()
    peak = matmul_gflops()
    log.info("fp32 matmul peak: %.0f GFLOP/s", peak)
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            size = bc.bc_preset(preset, "baku", 4).model.image_size
            data_dir = synthetic_dataset(Path(tmp) / preset, size)
            # The plain step; train_bc's one seed (a group of 1); N seeds in groups of 1; N in one group.
            variants = [(0, 1)] + sorted({(1, 1), (args.seeds, 1), (args.seeds, args.seeds)}) * (args.seeds > 0)
            for method in args.methods:
                for seeds, seed_batch in variants:
                    record = bench(preset, method, data_dir, args.steps[preset == "paper"], seeds, seed_batch)
                    record["peak_fraction"] = record["flops_per_sample"] * record["samples_per_s"] / (peak * 1e9)
                    record["peak_gflops"] = peak
                    records.append(record)
                    log.info("%s", record)
    print(f"{'preset':6s} {'method':9s} {'params':>8s} {'batch':>5s} {'px':>4s} {'seeds':>9s} {'samples/s':>10s} "
          f"{'MFLOP/sample':>12s} {'of peak':>8s}")
    for r in records:
        seeds = f"{r['seeds']} by {r['seed_batch']}" if r["seeds"] else "plain"
        print(f"{r['preset']:6s} {r['method']:9s} {r['params'] / 1e6:7.2f}M {r['batch']:5d} {r['image_size']:4d} "
              f"{seeds:>9s} {r['samples_per_s']:10.1f} {r['flops_per_sample'] / 1e6:12.1f} "
              f"{100 * r['peak_fraction']:7.1f}%")
    parts = []
    if args.parts:
        with tempfile.TemporaryDirectory() as tmp:
            data_dir = synthetic_dataset(Path(tmp) / "cpu", bc.bc_preset("cpu", "baku", 4).model.image_size)
            for method in args.methods:
                parts += profile_parts(method, data_dir, peak)
        print(f"{'method':9s} {'part':28s} {'ms':>8s} {'GFLOP':>7s} {'MB':>8s} {'GFLOP/s':>8s} {'of peak':>8s}")
        for r in parts:
            print(f"{r['method']:9s} {r['part']:28s} {r['ms']:8.2f} {r['gflop']:7.3f} {r['mbytes']:8.1f} "
                  f"{r['gflop_s']:8.1f} {100 * r['peak_fraction']:7.1f}%")
    if args.json:
        write_json(args.json, {"records": records, "parts": parts, "peak_gflops": peak,
                               "devices": [str(d) for d in jax.devices()]})
        log.info("wrote %s", args.json)


if __name__ == "__main__":
    main()
