"""Reports what a dataset holds and whether it is valid; exits non-zero naming the problem when it is not.

  python experiments/inspect_data.py --data runs/usb/demos [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax.data import DatasetError, read_metadata, read_stats, write_json
from vital_jax.data.format import read_episode


def inspect(directory: Path) -> dict:
    """Reads every episode (validating it); returns the report. Raises DatasetError on the first problem."""
    metadata = read_metadata(directory)
    read_stats(directory / "stats.json", {"actions": len(metadata["action_names"]), "tactile": metadata["tactile_dim"]})
    fields, lengths, successes = {}, [], 0
    for entry in metadata["episodes"]:
        episode = read_episode(directory, entry, metadata)
        lengths.append(int(episode["actions"].shape[0]))
        successes += bool(episode["success"])
        for name, value in episode.items():
            shape = ["T" if i == 0 and value.ndim and value.shape[0] == lengths[-1] else n
                     for i, n in enumerate(value.shape)]
            fields.setdefault(name, {"shape": shape, "dtype": str(value.dtype)})
    return {"path": str(directory), "valid": True, "task": metadata["task"], "setting": metadata["setting"],
            "control_hz": metadata["control_hz"], "image_size": metadata["image_size"],
            "episodes": len(lengths), "successes": successes, "steps": int(np.sum(lengths)),
            "steps_per_episode": {"min": min(lengths), "mean": float(np.mean(lengths)), "max": max(lengths)},
            "lengths": lengths, "fields": fields}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True, help="a dataset directory")
    parser.add_argument("--json", type=Path, default=None, help="write the report here")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    log = setup_logging()
    try:
        report = inspect(args.data)
    except DatasetError as error:
        report = {"path": str(args.data), "valid": False, "error": str(error)}
    if args.json:
        write_json(args.json, report)
    if not report["valid"]:
        log.error("invalid dataset: %s", report["error"])
        sys.exit(1)
    summary = {k: v for k, v in report.items() if k not in ("lengths", "fields")}
    print(json.dumps(summary, indent=2))
    for name, spec in report["fields"].items():
        print(f"  {name:24s} {spec['dtype']:8s} {tuple(spec['shape'])}")


if __name__ == "__main__":
    main()
