"""Trains a visuotactile BC policy (BAKU, ViSk or ViTaL-BC) on a dataset, with simulator evaluations.

  python experiments/train_bc.py --task usb --method vital_bc --preset cpu --data runs/usb/demos \
      --out runs/usb/bc [--set iterations=500 model.layers=2 ...] [--eval-setting in_domain]

Writes RUN/config.json, RUN/stats.json, RUN/metrics.jsonl and RUN/checkpoints/. Run the same command
again after an interruption and it resumes from the last checkpoint, with the same subsequent losses.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging

from vital_jax import config as config_io
from vital_jax.agents import bc
from vital_jax.data import read_metadata
from vital_jax.envs import SETTINGS, TASKS
from vital_jax.train import train_bc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--method", default="vital_bc", choices=bc.METHODS)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--data", type=Path, required=True, help="a 6 Hz dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="the run directory")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. iterations=500 model.layers=2 augment.crop_pad=0")
    parser.add_argument("--eval-setting", nargs="*", default=["in_domain"], choices=tuple(SETTINGS))
    args = parser.parse_args()
    log = setup_logging()
    config = bc.bc_preset(args.preset, args.method, len(read_metadata(args.data)["action_names"]))
    config = config_io.override(config, args.set)
    train_bc(config, args.task, args.data, args.out, tuple(args.eval_setting))
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
