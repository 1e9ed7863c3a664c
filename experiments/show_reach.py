"""Pictures of reach-then-execute episodes: per episode group, a PNG with each world's third-person view as
the localiser saw it (true aim point, localised point) and at handover (the start region around the
localised point, the sampled start, the reached start site and the reach's path).

  python experiments/show_reach.py --task usb --out runs/usb/show_reach [--reach oracle|learned|molmo] \
      [--localiser runs/usb/localiser] [--sigma-px 0] [--outlier-prob 0] [--worlds 4] [--groups 1]

The local policy is the task's scripted expert at 30 Hz (it needs no training); `reach_figure` is the
picture, for eval.py's groups too. Writes RUN/reach_group<i>.png and RUN/summary.json.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from common import EXPERT_HZ, pyplot, setup_logging

import numpy as np

from vital_jax.envs.names import SETTING_NAMES, TASKS
from vital_jax.reach.config import LOCALISERS


def _pixels(points: np.ndarray, calibration: dict) -> np.ndarray:
    """Third-person pixels (N, 2) of world points (N, 3)."""
    from vital_jax.reach import project

    return np.stack([project(p, calibration["intrinsics"], calibration["extrinsics"]) for p in points])


def _region_outline(centre: np.ndarray, half: np.ndarray, calibration: dict) -> np.ndarray:
    """Pixels (5, 2) of the start box's horizontal rectangle through its centre (closed)."""
    signs = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]])
    corners = np.concatenate([centre[:2] + signs * half[:2], np.full((5, 1), centre[2])], axis=1)
    return _pixels(corners, calibration)


def reach_figure(group: dict, path: Path, title: str = "") -> None:
    """One row per world of a `reach_then_execute` result: the localiser's view and the view at handover."""
    plt = pyplot()

    calibration = group["calibration"]
    worlds = len(group["success"])
    size = group["third_rgb"].shape[1]
    fig, axes = plt.subplots(worlds, 2, figsize=(7.2, 3.5 * worlds), squeeze=False)
    extent = (0, size, size, 0)  # pixel (row i, column j) covers [j, j+1) x [i, i+1), as the camera's pixels
    for world, (left, right) in enumerate(axes):
        true_pixel, pixel = group["true_pixel"][world], group["pixel"][world]
        left.imshow(group["third_rgb"][world], extent=extent, interpolation="nearest")
        left.plot(*true_pixel, "o", mfc="none", mec="lime", ms=12, mew=1.5, label="true aim point")
        if np.all(np.isfinite(pixel)):
            left.plot(*pixel, "x", color="red", ms=10, mew=2, label="localised")
        confidence = group["confidence"][world]
        found = (f"error {group['error_mm'][world]:.1f} mm" if group["found"][world]
                 else group["reason"][world][:40])
        left.set_title(f"world {world}: {found}" + ("" if np.isnan(confidence) else f", conf {confidence:.2f}"),
                       fontsize=9)
        right.imshow(group["handover_rgb"][world], extent=extent, interpolation="nearest")
        right.plot(*_pixels(group["path"][:, world], calibration).T, "-", color="white", lw=1, label="reach path")
        if group["found"][world]:
            right.plot(*_region_outline(group["region_centre"][world], group["region_half"], calibration).T, "-",
                       color="yellow", lw=1, label="start region")
        right.plot(*_pixels(group["site_goal"][world][None], calibration)[0], "+", color="yellow", ms=12, mew=1.5,
                   label="sampled start")
        right.plot(*_pixels(group["reached"][world][None], calibration)[0], "o", mfc="none", mec="cyan", ms=8,
                   mew=1.5, label="reached")
        right.plot(*true_pixel, "o", mfc="none", mec="lime", ms=12, mew=1.5)
        pose = group["reached_pose"][world]
        right.set_title(f"handover: {group['reach_error_mm'][world]:.2f} mm from the start, yaw "
                        f"{np.degrees(pose[3]):.1f}°; {'success' if group['success'][world] else 'failure'}",
                        fontsize=9)
        for axis in (left, right):
            axis.set_xlim(0, size)
            axis.set_ylim(size, 0)
            axis.set_xticks([])
            axis.set_yticks([])
    axes[0, 0].legend(fontsize=7, loc="lower left")
    axes[0, 1].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.25 / (3.5 * worlds)))  # room for the title above the first row
    fig.savefig(path, dpi=110)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--reach", default="oracle", choices=LOCALISERS)
    parser.add_argument("--localiser", type=Path, default=None, help="a train_localiser.py run (--reach learned)")
    parser.add_argument("--molmo-path", type=Path, default=None)
    parser.add_argument("--molmo-url", default=None)
    parser.add_argument("--molmo-trust-remote-code", action="store_true",
                        help="let a local Molmo checkpoint (--molmo-path) run its own Python code, as it needs")
    parser.add_argument("--sigma-px", type=float, default=0.0, help="oracle pixel noise")
    parser.add_argument("--outlier-prob", type=float, default=0.0, help="oracle outlier probability")
    parser.add_argument("--setting", default="far", choices=SETTING_NAMES)
    parser.add_argument("--third-person-size", type=int, default=96, help="px (the learned localiser's own size wins)")
    parser.add_argument("--worlds", type=int, default=4)
    parser.add_argument("--groups", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    return parser


def main() -> None:
    args = build_parser().parse_args()
    from vital_jax.data import write_json
    from vital_jax.envs import env_preset, experts, registry
    from vital_jax.reach.execute import evaluate_reach

    log = setup_logging()
    config = dataclasses.replace(env_preset("cpu"), control_hz=EXPERT_HZ, third_person_size=args.third_person_size)
    options = {"oracle": {"sigma_px": args.sigma_px, "outlier_prob": args.outlier_prob},
               "learned": {"learned_dir": args.localiser},
               "molmo": {"molmo_path": args.molmo_path, "molmo_url": args.molmo_url,
                             "molmo_trust_remote_code": args.molmo_trust_remote_code}}[args.reach]
    expert = experts.make_expert(registry.load(args.task, config))
    result = evaluate_reach(args.task, expert, experts.init, setting=args.setting, localiser=args.reach,
                            episodes=args.worlds * args.groups, num_worlds=args.worlds, seed=args.seed, config=config,
                            **options)
    args.out.mkdir(parents=True, exist_ok=True)
    for index, group in enumerate(result.pop("groups")):
        reach_figure(group, args.out / f"reach_group{index}.png",
                     f"{args.task}, {args.setting}, {args.reach} localiser, scripted expert: group {index}")
    write_json(args.out / "summary.json", result)
    log.info("wrote %s: %d/%d successes, localisation error median %s mm", args.out, result["successes"],
                result["episodes"], result["localisation_error_mm"]["median"])


if __name__ == "__main__":
    main()
