"""Pictures of one expert episode: wrist RGB + segmentation at the start, at first contact and at the end,
and the 15 tactile channels over the episode; and a contact sheet of every setting (settings.png): for a
few resets, the wrist view (RGB | segmentation) and the third-person view.

  python experiments/show.py --task usb --out runs/usb/show [--preset cpu] [--seed 0] [--image-size N]

It simulates --worlds expert episodes and shows the one whose skin felt the most before the end (a USB
plug that drops straight into the port touches nothing until the bottom). First contact is the first step
whose largest baseline-subtracted tactile channel exceeds --contact-uT. With --wrist-crop the wrist images
are those of that EnvConfig.wrist_crop. summary.json also holds, per setting, the share of the wrist view's
pixels of each segmentation class at reset, over --count-worlds resets (what a setting changes in view).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from common import EXPERT_HZ, expert_env, pyplot, setup_logging

import numpy as np

from vital_jax.envs.names import TASKS



SEG_COLOURS = {"BACKGROUND": (0, 0, 0), "TARGET": (230, 60, 50), "HELD": (60, 110, 240), "GRIPPER": (170, 170, 170),
               "DISTRACTOR": (240, 210, 40)}  # RGB of each `vital_jax.envs.world.Semantic` class


def frame_picture(rgb: np.ndarray, seg: np.ndarray, scale: int) -> np.ndarray:
    """RGB and colour-coded segmentation side by side, upscaled by `scale` (nearest), as BGR for OpenCV."""
    import cv2
    from vital_jax.envs.world import Semantic

    palette = np.zeros((len(Semantic), 3), np.uint8)
    for name, colour in SEG_COLOURS.items():
        palette[Semantic[name]] = colour
    both = np.concatenate([rgb, palette[seg]], axis=1)
    both = cv2.resize(both, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    return both[..., ::-1]


def tactile_plot(tactile: np.ndarray, marks: dict[str, int], path: Path) -> None:
    plt = pyplot()
    from vital_jax.envs.tactile import CHIP_NAMES

    t = np.arange(tactile.shape[0]) / EXPERT_HZ
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for axis, ax in enumerate(axes):
        for chip, name in enumerate(CHIP_NAMES):
            ax.plot(t, tactile[:, 3 * chip + axis], label=f"chip {name}")
        ax.set_ylabel(f"B{'xyz'[axis]} (µT)")
        for label, step in marks.items():
            ax.axvline(step / EXPERT_HZ, color="k", lw=0.8, ls="--")
            ax.text(step / EXPERT_HZ, ax.get_ylim()[1], label, fontsize=8, va="top")
    axes[0].legend(ncol=5, fontsize=7, loc="upper left")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle("AnySkin readings (baseline-subtracted) over an expert episode")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def settings_sheet(task: str, config, seed: int, worlds: int, count_worlds: int, path: Path) -> dict:
    """One row per setting: the wrist view (RGB | segmentation) and the third-person view of the first `worlds`
    of `count_worlds` resets; returns per setting the share of the wrist pixels of each segmentation class
    over all `count_worlds` resets."""
    import cv2
    import jax
    from vital_jax.envs import Batched, SETTINGS, registry
    from vital_jax.envs.world import Semantic

    if not 1 <= worlds <= count_worlds:
        raise ValueError(f"--sheet-worlds {worlds} must be between 1 and --count-worlds {count_worlds}")
    config = dataclasses.replace(config, third_person_size=128)
    rows, shares = [], {}
    for setting in SETTINGS:
        env = Batched(registry.load(task, config, count_worlds, setting))
        state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(seed), count_worlds))
        seg = np.asarray(state.obs["wrist_seg"])
        shares[setting] = {c.name: round(float(np.mean(seg == c)), 4) for c in Semantic}
        tiles = []
        for world in range(worlds):
            wrist = frame_picture(np.asarray(state.obs["wrist_rgb"][world]), seg[world], 128 // config.image_size)
            tiles += [wrist, np.asarray(state.obs["third_rgb"][world])[..., ::-1]]
        row = np.concatenate(tiles, axis=1)
        label = np.full((18, row.shape[1], 3), 255, np.uint8)
        cv2.putText(label, setting, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
        rows.append(np.concatenate([label, row]))
    cv2.imwrite(str(path), np.concatenate(rows))
    return shares


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--image-size", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--contact-uT", type=float, default=20.0)
    parser.add_argument("--worlds", type=int, default=4)
    parser.add_argument("--sheet-worlds", type=int, default=3, help="resets per setting on the contact sheet")
    parser.add_argument("--count-worlds", type=int, default=32,
                        help="resets per setting the wrist view's class shares are counted over")
    parser.add_argument("--wrist-crop", type=float, nargs=2, default=None, metavar=("SIDE", "DOWN"),
                        help="the square of the wrist camera's frame its images show (EnvConfig.wrist_crop)")
    return parser


def main() -> None:
    args = build_parser().parse_args()
    import cv2
    import jax
    from vital_jax.data import write_json
    from vital_jax.envs import env_preset, experts
    from vital_jax.envs.rollout import jit_rollout, split_episodes

    log = setup_logging()
    env, act, num_steps = expert_env(args.task, args.preset, args.worlds, args.image_size,
                                     wrist_crop=None if args.wrist_crop is None else tuple(args.wrist_crop))
    episodes = split_episodes(jit_rollout(env, act, experts.init, jax.random.PRNGKey(args.seed), num_steps))
    episode = max(episodes, key=lambda e: (e["success"], np.abs(e["tactile"][:-1]).max()))
    tactile = episode["tactile"]
    touching = np.abs(tactile).max(axis=1) > args.contact_uT
    marks = {"start": 0, "contact": int(np.argmax(touching)) if touching.any() else None,
             "end": episode["length"] - 1}
    args.out.mkdir(parents=True, exist_ok=True)
    scale = max(1, 256 // env.config.image_size)
    for label, step in marks.items():
        if step is None:
            log.warning("no step exceeded %.0f µT: no contact picture", args.contact_uT)
            continue
        cv2.imwrite(str(args.out / f"wrist_{label}.png"),
                    frame_picture(episode["wrist_rgb"][step], episode["wrist_seg"][step], scale))
    tactile_plot(tactile, {k: v for k, v in marks.items() if v is not None}, args.out / "tactile.png")
    policy_rate = dataclasses.replace(env.config, control_hz=env_preset(args.preset).control_hz)
    shares = settings_sheet(args.task, policy_rate, args.seed, args.sheet_worlds, args.count_worlds,
                            args.out / "settings.png")
    write_json(args.out / "summary.json", {"task": args.task, "wrist_crop": list(env.config.wrist_crop),
                                          "success": episode["success"], "length_s": episode["length"] / EXPERT_HZ,
                                          "frames": marks, "max_tactile_uT": float(np.abs(tactile).max()),
                                          "wrist_class_share": shares})
    log.info("wrote %s (success=%s, contact at step %s)", args.out, episode["success"], marks["contact"])


if __name__ == "__main__":
    main()
