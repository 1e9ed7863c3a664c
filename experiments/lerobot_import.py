"""Reads a LeRobot v3.0 dataset into a dataset of ours (format.py, every episode validated), without torch.

  python experiments/lerobot_import.py runs/usb/lerobot --out runs/usb/demos_back
  python experiments/lerobot_import.py ~/lerobot/someone/recording --out runs/real/demos \\
      --image-key observation.images.wrist --tactile-key observation.force --action-key action \\
      --action-convention vital --mask all [--image-size 128] [--success-key next.success]

An export of ours (experiments/lerobot_export.py) comes back as it was, with no flags. Anyone else's recording
needs its features named and its actions' convention stated: only "vital" (already dx, dy, dz in m, dyaw in
rad, relative in the heading frame, then the gripper 0 open .. 1 closed) is accepted; anything else is
refused, not guessed. vital_jax/data/lerobot.py documents the mapping. Exits non-zero naming the file and the
feature on malformed or missing input.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from vital_jax.data import DatasetError
from vital_jax.data.lerobot import ACTION_CONVENTIONS, ImportOptions, import_lerobot


def build_parser() -> argparse.ArgumentParser:
    defaults = ImportOptions()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("root", type=Path, help="the LeRobot dataset directory (meta/info.json, data/, videos/)")
    parser.add_argument("--out", type=Path, required=True, help="the new dataset directory")
    parser.add_argument("--image-key", default=defaults.image_key, help="the wrist camera (video or image feature)")
    parser.add_argument("--tactile-key", default=defaults.tactile_key, help="the skin's or force sensor's feature")
    parser.add_argument("--action-key", default=defaults.action_key, help="the action feature")
    parser.add_argument("--action-convention", default=None, choices=sorted(ACTION_CONVENTIONS),
                        help="what the action feature holds: " + ACTION_CONVENTIONS["vital"])
    parser.add_argument("--mask", default=None,
                        help="a uint8 feature (H, W) of task-relevant pixels, 'chroma' (green screen) or 'all'")
    parser.add_argument("--image-size", type=int, default=None, help="square side, px (default: the shorter side)")
    parser.add_argument("--tactile-baseline", default=defaults.tactile_baseline, choices=("first", "none"),
                        help="first: subtract each episode's median of its first 5 readings; none: keep as is")
    parser.add_argument("--tactile-units", default=None, help="what the tactile values are, for metadata")
    parser.add_argument("--success-key", default=None, help="a per-frame bool feature (default: all succeed)")
    parser.add_argument("--task", default=None, help="task name (default: the first of meta/tasks.parquet)")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    try:
        options = ImportOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(ImportOptions)})
    except ValueError as error:
        parser.error(str(error))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    log = logging.getLogger("lerobot_import")
    try:
        metadata = import_lerobot(args.root, args.out, options)
    except DatasetError as error:
        log.error("%s", error)
        sys.exit(1)
    if metadata["source"].get("features_not_imported"):
        log.warning("features not imported (no field of ours holds them): %s",
                    metadata["source"]["features_not_imported"])
    steps = sum(e["length"] for e in metadata["episodes"])
    log.info("wrote %d episodes, %d steps at %g Hz from %s to %s", len(metadata["episodes"]), steps,
             metadata["control_hz"], args.root, args.out)


if __name__ == "__main__":
    main()
