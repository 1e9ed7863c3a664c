"""Converts a demonstration pickle in the original ViTaL / Open-Teach layout into a dataset (format.py).

  python experiments/import_vital.py --pickle demos/usb_insertion.pkl --camera pixels52 \\
      --out runs/usb/real_demos [--masks pickle|chroma|MASK_DIR] [--image-size 128] [--control-hz 6]

The pickle is read with a restricted unpickler that builds only builtins and numpy arrays (what a recording
holds) and refuses anything else, naming it; --trust-pickle unpickles a file you trust whole. The layout, the unit
conventions and what is dropped are documented in vital_jax/data/vital_pickle.py. Exits non-zero naming the
episode and the key on malformed input.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

from vital_jax.data import DatasetError
from vital_jax.data.vital_pickle import ImportOptions, import_vital_pickle


def build_parser() -> argparse.ArgumentParser:
    defaults = ImportOptions()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pickle", type=Path, required=True, help="the ViTaL / Open-Teach .pkl file")
    parser.add_argument("--out", type=Path, required=True, help="the new dataset directory")
    parser.add_argument("--trust-pickle", action="store_true",
                        help="unpickle the file whole, any class in it (it can execute arbitrary code: only for "
                             "files you trust); without it only builtins and numpy arrays are reconstructed")
    parser.add_argument("--task", default=defaults.task, help="task name (default: the pickle's file name)")
    parser.add_argument("--camera", default=defaults.camera,
                        help="pixels<k> key of the wrist camera (default: the only one; ViTaL's is pixels52)")
    parser.add_argument("--masks", default=defaults.masks,
                        help="pickle (bitwise_masks), chroma (green screen), or a directory holding one folder "
                             "of mask PNGs or one .npz per episode")
    parser.add_argument("--mask-key", default=defaults.mask_key, help="the array name in the mask .npz files")
    parser.add_argument("--image-size", type=int, default=defaults.image_size, help="square image side, px")
    parser.add_argument("--recorded-hz", type=float, default=defaults.recorded_hz, help="the pickle's frame rate")
    parser.add_argument("--control-hz", type=float, default=defaults.control_hz, help="the dataset's rate")
    parser.add_argument("--position-units", default=defaults.position_units, choices=["mm", "m"])
    parser.add_argument("--channel-order", default=defaults.channel_order, choices=["bgr", "rgb"],
                        help="the pickle's image channel order (the original converter stores BGR)")
    parser.add_argument("--gripper-open", type=float, default=defaults.gripper_open,
                        help="gripper_states value when open")
    parser.add_argument("--gripper-closed", type=float, default=defaults.gripper_closed,
                        help="gripper_states value when closed")
    parser.add_argument("--sensor", type=int, default=defaults.sensor,
                        help="keep only this 15-column AnySkin block of sensor_states (default: all columns)")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    try:
        options = ImportOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(ImportOptions)})
    except ValueError as error:
        parser.error(str(error))
    # Not experiments/common.setup_logging: it imports JAX (for the process index), a second of start-up a
    # conversion does not need.
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    log = logging.getLogger("import_vital")
    try:
        metadata = import_vital_pickle(args.pickle, args.out, options, trust_pickle=args.trust_pickle)
    except DatasetError as error:
        log.error("%s", error)
        sys.exit(1)
    source = metadata["source"]
    if source["skipped_empty_episodes"]:
        log.warning("skipped empty episodes %s", source["skipped_empty_episodes"])
    log.info("largest roll/pitch change in an episode: %.3f rad (not representable, dropped)",
             source["max_roll_pitch_change_rad"])
    steps = sum(e["length"] for e in metadata["episodes"])
    log.info("wrote %d episodes, %d steps at %g Hz (%s masks) to %s", len(metadata["episodes"]), steps,
             metadata["control_hz"], metadata["mask"]["source"], args.out)


if __name__ == "__main__":
    main()
