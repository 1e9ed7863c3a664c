"""How well a BC run predicts the demonstrator's next action, on its training data and on held-out data.

  python experiments/heldout_bc.py --run runs/usb/bc --data runs/usb/demos DIR_HELD_OUT [--json FILE]

For each dataset: the RMS error of the first action of every predicted chunk against the demonstrated one,
per action dimension in the data's units, and R^2 = 1 - error^2 / variance of the labels. A policy that
memorised its demonstrations has R^2 near 1 on them and much lower on new demonstrations from new starts
(make one with `collect.py --seed 1000` and `subsample.py`). No augmentation, no ensembling.
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax.agents.config import BCConfig


BATCH = 128


def score(config: BCConfig, predict, path: Path) -> dict:
    """{data, steps, names, rms_error, label_std, r2} for one dataset."""
    from vital_jax.data import load_dataset

    c = config.model
    dataset = load_dataset(path, chunk=c.chunk, history=c.history, image_size=c.image_size)
    arrays = dataset.arrays
    history = np.asarray(arrays.history_index)
    wrist, tactile, touch = (np.asarray(x) for x in (arrays.wrist_rgb, arrays.tactile, arrays.touch))
    predicted = np.concatenate([np.asarray(predict(wrist[rows], tactile[rows], touch[rows]))
                                for rows in (history[i:i + BATCH] for i in range(0, len(history), BATCH))])[:, 0]
    labels = np.asarray(arrays.action_chunks)[:, 0]
    rms = np.sqrt(np.mean(np.square(predicted - labels), axis=0))
    std = labels.std(axis=0)
    return {"data": str(path), "steps": len(labels), "names": dataset.metadata["action_names"],
            "rms_error": rms.tolist(), "label_std": std.tolist(),
            "r2": (1 - np.square(rms) / np.maximum(np.square(std), 1e-12)).tolist()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a train_bc.py run directory")
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="6 Hz dataset directories")
    parser.add_argument("--json", type=Path, default=None)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import jax
    from vital_jax.agents import bc
    from vital_jax.data import write_json

    log = setup_logging()
    config, params, normaliser, _ = bc.load(args.run)
    predict = jax.jit(functools.partial(bc.predict_chunks, config, params, normaliser))
    records = []
    for path in args.data:
        record = score(config, predict, path)
        records.append(record)
        log.info("%s (%d steps): " + ", ".join(f"{n} R^2 {r:.3f} (rms {e:.2e})" for n, r, e in
                                                 zip(record["names"], record["r2"], record["rms_error"])),
                 path, record["steps"])
    if args.json:
        write_json(args.json, {"checkpoint": str(args.run), "method": config.method, "results": records})


if __name__ == "__main__":
    main()
