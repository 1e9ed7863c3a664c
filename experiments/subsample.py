"""Resamples a dataset to a lower control rate, composing the relative actions exactly (30 Hz -> 6 Hz).

  python experiments/subsample.py --data runs/usb/demos_30hz --hz 6 --out runs/usb/demos
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="the source dataset directory")
    parser.add_argument("--hz", type=float, default=6.0, help="the new control rate (the paper's 6 Hz)")
    parser.add_argument("--out", type=Path, required=True)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    from vital_jax.data import subsample_dataset

    log = setup_logging()
    metadata = subsample_dataset(args.data, args.out, args.hz)
    steps = sum(e["length"] for e in metadata["episodes"])
    log.info("wrote %d episodes, %d steps at %g Hz to %s", len(metadata["episodes"]), steps, args.hz, args.out)


if __name__ == "__main__":
    main()
