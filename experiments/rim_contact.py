"""How often do demonstrations touch the rim, and how hard do they press?

  python experiments/rim_contact.py --data DIR [DIR ...] [--threshold 20] [--json FILE]

An episode has rim contact when the skin reads more than `--threshold` µT (|B| over the 15 baseline-subtracted
axes) while the tool point is still above the target's opening (less than 0.5 mm below it): the tool met the
target's face (a hole's rim, the top of a card reader's walls) before it went in. Also reports the strongest
single channel per episode (median, p90), µT. Reads the privileged tool and goal positions the simulator
records; the opening is the goal plus `Task.entrance_height()`. For a task without one (pick) only the
peaks are reported.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax.data import iter_episodes, read_metadata, write_json


BELOW_ENTRANCE = 0.0005  # m: a tool point this far below the entrance is in the hole


def rim_contact(path: Path, threshold: float) -> dict:
    """{task, episodes, rim_contact, share, peak_median_uT, peak_p90_uT} of the dataset at `path`
    (rim_contact and share None for a task without an opening)."""
    from vital_jax.envs import make_task

    metadata = read_metadata(path)
    depth = make_task(metadata["task"]).entrance_height()
    touched, peaks = [], []
    for episode in iter_episodes(path, metadata):
        peaks.append(float(np.abs(episode["tactile"]).max()))
        if depth is not None:
            entrance = episode["privileged_goal_pos"][:, 2] + depth
            above = episode["privileged_tool_pos"][:, 2] > entrance - BELOW_ENTRANCE
            touched.append(bool(np.any((np.linalg.norm(episode["tactile"], axis=1) > threshold) & above)))
    return {"task": metadata["task"], "episodes": len(peaks),
            "rim_contact": int(sum(touched)) if depth is not None else None,
            "share": float(np.mean(touched)) if depth is not None else None,
            "peak_median_uT": float(np.median(peaks)), "peak_p90_uT": float(np.percentile(peaks, 90))}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, nargs="+", required=True, help="dataset directories (collect.py --out)")
    parser.add_argument("--threshold", type=float, default=20.0, help="µT of |B| that counts as a touch")
    parser.add_argument("--json", type=Path, default=None)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    log = setup_logging()
    results = [rim_contact(path, args.threshold) for path in args.data]
    for r in results:
        contact = (f"rim contact in {r['rim_contact']}/{r['episodes']} episodes ({100 * r['share']:.0f} %)"
                   if r["share"] is not None else f"{r['episodes']} episodes, no opening")
        log.info("%s: %s, strongest channel median %.0f µT, p90 %.0f µT", r["task"], contact, r["peak_median_uT"],
                 r["peak_p90_uT"])
    if args.json:
        write_json(args.json, results)


if __name__ == "__main__":
    main()
