"""Trains a visuotactile BC policy (BAKU, ViSk or ViTaL-BC) on a dataset, with simulator evaluations.

  python experiments/train_bc.py --task usb --method vital_bc --preset cpu --data runs/usb/demos \
      --out runs/usb/bc [--set iterations=500 model.layers=2 ...] [--eval-setting in_domain]
      [--seeds 0 1 2 [--seed-batch 1]]

Writes RUN/config.json, RUN/stats.json, RUN/metrics.jsonl and RUN/checkpoints/. Run the same command
again after an interruption and it resumes from the last checkpoint, with the same subsequent losses.
With --seeds, the seeds train in one compiled program into RUN/seed0, RUN/seed1, ... (each a whole run);
--seed-batch of them are vmapped at a time (1, one after another, is the fastest on a CPU; on a GPU, all).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import add_distributed_arguments, check_seeds, setup_logging, start_processes

from vital_jax import config as config_io
from vital_jax.agents.config import BC_METHODS, bc_preset
from vital_jax.envs.names import SETTING_NAMES, TASKS


def build_parser() -> argparse.ArgumentParser:
    fields = config_io.describe(bc_preset("cpu", "vital_bc", 4), bc_preset("paper", "vital_bc", 4))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="--set fields (the cpu preset's values for vital_bc, the paper's where "
                                            "they differ; other methods change the model's inputs):\n" + fields)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--method", default="vital_bc", choices=BC_METHODS)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--data", type=Path, required=True, help="a 6 Hz dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="the run directory")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. iterations=500 model.layers=2 augment.crop_pad=0")
    parser.add_argument("--eval-setting", nargs="*", default=["in_domain"], choices=SETTING_NAMES)
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="train these seeds at once, into OUT/seed<S> (default: the config's seed, into OUT)")
    parser.add_argument("--seed-batch", type=int, default=1, help="seeds vmapped at a time (with --seeds)")
    add_distributed_arguments(parser)
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    check_seeds(parser, args.seeds)
    if args.seed_batch < 1:
        parser.error(f"--seed-batch {args.seed_batch}: at least 1")
    from vital_jax.data import read_metadata
    from vital_jax.train import train_bc

    start_processes(args)
    log = setup_logging()
    config = bc_preset(args.preset, args.method, len(read_metadata(args.data)["action_names"]))
    config = config_io.override(config, args.set)
    train_bc(config, args.task, args.data, args.out, tuple(args.eval_setting), seeds=args.seeds,
             seed_batch=args.seed_batch)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
