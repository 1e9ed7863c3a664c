"""Exports a trained BC or RL run as a self-contained policy directory for the robot computer.

  python experiments/export.py --run runs/usb/bc --out exports/usb

Writes OUT/policy.json (config, observation and action specs with limits, normalisation, chunk, ensembling)
OUT/base_params.npz and, for an RL run, OUT/residual_params.npz (named arrays, no pickle), the actor compiled
ahead of time (OUT/act.jaxexport) and as an ONNX graph (OUT/act.onnx, with the `onnx` extra installed); load it
with `vital_jax.deploy.Policy.load(OUT)`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a BC or RL run directory (train_bc.py / train_rl.py --out)")
    parser.add_argument("--out", type=Path, required=True, help="the policy directory to write")
    parser.add_argument("--onnx", action=argparse.BooleanOptionalAction, default=None,
                        help="write act.onnx (default: when the onnx package is installed)")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    from vital_jax.deploy.export import export_run

    log = setup_logging()
    path = export_run(args.run, args.out, onnx=args.onnx)
    log.info("wrote %s", path.parent)


if __name__ == "__main__":
    main()
