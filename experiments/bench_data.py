"""Data throughput: the loader (sampling training batches) and the augmentation, at 64 and 128 px.

  python experiments/bench_data.py [--data DIR] [--resolutions 64 128] [--batch 256] [--json FILE]

Without --data it writes a synthetic dataset (32 episodes x 60 steps, the size of the paper's 6 Hz data)
through the real writer first. Records: `name` (`loader`, `augment`, `loader+augment`), `resolution`
(pixels per side), `batch`, `samples_per_s`, and the dataset's `load_s` (disk to memory, validated).
The loader keeps the dataset on the device and samples inside jit, as training does.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from common import setup_logging

import numpy as np


def synthetic_dataset(directory: Path, size: int, episodes: int = 32, steps: int = 60) -> Path:
    """Writes smooth random frames with a random relevant square, like a wrist view, at `size` px."""
    from vital_jax.data import DatasetWriter
    from vital_jax.spaces import TACTILE_DIM, TACTILE_UNITS

    rng = np.random.default_rng(0)
    writer = DatasetWriter(directory, {
        "task": "usb", "setting": "in_domain", "source": {"kind": "synthetic benchmark"}, "control_hz": 6.0,
        "image_size": size, "wrist_intrinsics": {"fx": size, "fy": size, "cx": size / 2, "cy": size / 2},
        "action_names": ["dx", "dy", "dz", "dyaw"], "action_units": ["m", "m", "m", "rad"],
        "action_relative": [True] * 4, "action_low": [-0.01] * 4, "action_high": [0.01] * 4,
        "tactile_dim": TACTILE_DIM, "tactile_units": TACTILE_UNITS, "mask": {"kind": "binary"}})
    ramp = np.linspace(0, 255, size, dtype=np.float32)
    for _ in range(episodes):
        colour = rng.uniform(0.3, 1.0, 3)
        frames = (ramp[None, :, None, None] * colour + rng.normal(0, 8, (steps, size, size, 3))).clip(0, 255)
        mask = np.zeros((steps, size, size), np.uint8)
        mask[:, size // 3: 2 * size // 3, size // 4: 3 * size // 4] = 1
        writer.add({"wrist_rgb": frames.astype(np.uint8), "wrist_mask": mask,
                    "tactile": rng.normal(size=(steps, TACTILE_DIM)).astype(np.float32),
                    "tactile_baseline": np.zeros(TACTILE_DIM, np.float32),
                    "actions": rng.uniform(-0.01, 0.01, (steps, 4)).astype(np.float32),
                    "timestamps": np.arange(steps) / 6.0, "success": True})
    writer.close()
    return directory


def rate(fn, batch: int, repeats: int) -> float:
    """Samples per second of `fn(key)` after one warm-up call."""
    import jax

    jax.block_until_ready(fn(jax.random.PRNGKey(0)))
    start = time.perf_counter()
    for i in range(repeats):
        jax.block_until_ready(fn(jax.random.PRNGKey(i + 1)))
    return batch * repeats / (time.perf_counter() - start)


def bench(path: Path, size: int, batch: int, repeats: int) -> list[dict]:
    import jax
    from vital_jax.augment import AugmentConfig, augment
    from vital_jax.data import load_dataset, sample_batch

    start = time.perf_counter()
    data = load_dataset(path, chunk=10, history=1, image_size=size)
    load_s = time.perf_counter() - start
    arrays = jax.device_put(data.arrays)
    config = AugmentConfig()

    @jax.jit
    def loader(key):
        return sample_batch(key, arrays, batch)

    frames = loader(jax.random.PRNGKey(0))
    images, masks = frames["wrist_rgb"][:, 0], frames["relevance"][:, 0]
    augment_only = jax.jit(lambda key: augment(key, images, masks, config))

    @jax.jit
    def both(key):
        k_sample, k_augment = jax.random.split(key)
        sampled = sample_batch(k_sample, arrays, batch)
        return augment(k_augment, sampled["wrist_rgb"][:, 0], sampled["relevance"][:, 0], config)

    common = {"resolution": size, "batch": batch, "dataset_steps": data.num_steps, "load_s": load_s}
    return [{"name": name, **common, "samples_per_s": rate(fn, batch, repeats)}
            for name, fn in (("loader", loader), ("augment", augment_only), ("loader+augment", both))]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, default=None, help="a dataset directory (default: synthetic)")
    parser.add_argument("--resolutions", type=int, nargs="+", default=[64, 128])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--json", type=Path, default=None)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    from vital_jax.data import write_json

    log = setup_logging()
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for size in args.resolutions:
            path = args.data or synthetic_dataset(Path(tmp) / f"synthetic_{size}", size)
            records += bench(path, size, args.batch, args.repeats)
    print(f"{'name':16s} {'px':>5s} {'batch':>6s} {'samples/s':>11s}")
    for r in records:
        print(f"{r['name']:16s} {r['resolution']:5d} {r['batch']:6d} {r['samples_per_s']:11.0f}")
    if args.json:
        write_json(args.json, {"records": records, "devices": [str(d) for d in jax.devices()]})
        log.info("wrote %s", args.json)


if __name__ == "__main__":
    main()
