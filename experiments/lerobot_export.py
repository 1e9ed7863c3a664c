"""Writes a dataset (format.py) as a LeRobot v3.0 dataset: parquet + mp4 + meta, without torch.

  python experiments/lerobot_export.py runs/usb/demos --out runs/usb/lerobot [--pix-fmt yuv444p] [--crf 0]

The layout, the feature mapping and the extras (the segmentation or mask, the recorded timestamps, the
simulator state, meta/vital_metadata.json) are documented in vital_jax/data/lerobot.py. Load the result with
LeRobot as `LeRobotDataset(repo_id, root=LRDIR)`. Exits non-zero naming the file and the field on bad input.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from vital_jax.data import DatasetError
from vital_jax.data.lerobot import VideoOptions, export_lerobot


def build_parser() -> argparse.ArgumentParser:
    defaults = VideoOptions()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=Path, help="a dataset directory (metadata.json, episode_*.npz)")
    parser.add_argument("--out", type=Path, required=True, help="the new LeRobot dataset directory")
    parser.add_argument("--codec", default=defaults.codec, help="the wrist camera's video encoder (PyAV name)")
    parser.add_argument("--pix-fmt", default=defaults.pix_fmt, choices=("yuv444p", "yuv420p"),
                        help="yuv444p keeps every pixel's colour; yuv420p is what browsers play")
    parser.add_argument("--crf", type=int, default=defaults.crf, help="0 is x264's lossless mode")
    parser.add_argument("--gop", type=int, default=defaults.gop, help="frames between keyframes")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    try:
        video = VideoOptions(codec=args.codec, pix_fmt=args.pix_fmt, crf=args.crf, gop=args.gop)
    except ValueError as error:
        parser.error(str(error))
    # Not experiments/common.setup_logging: it imports JAX (for the process index), a second of start-up a
    # conversion does not need.
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    log = logging.getLogger("lerobot_export")
    try:
        info = export_lerobot(args.dataset, args.out, video)
    except DatasetError as error:
        log.error("%s", error)
        sys.exit(1)
    log.info("wrote %d episodes, %d frames at %d fps (LeRobot %s, %s %s crf %d) to %s", info["total_episodes"],
             info["total_frames"], info["fps"], info["codebase_version"], video.codec, video.pix_fmt, video.crf,
             args.out)


if __name__ == "__main__":
    main()
