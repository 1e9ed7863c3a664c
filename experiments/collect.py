"""Records scripted expert demonstrations at 30 Hz.

  python experiments/collect.py --task usb --episodes 32 --out runs/usb/demos [--setting in_domain]
      [--background IMAGE] [--preset cpu] [--seed 0] [--worlds 16]

Writes the dataset described in vital_jax/data/episodes.py and DIR/summary.json.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from common import EXPERT_HZ, expert_env, setup_logging

import jax
import numpy as np

from vital_jax.data.episodes import write_episode, write_json
from vital_jax.envs import SETTINGS, TASKS, experts
from vital_jax.envs.rollout import jit_rollout, split_episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--episodes", type=int, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--worlds", type=int, default=16, help="worlds simulated at once")
    parser.add_argument("--setting", default="in_domain", choices=tuple(SETTINGS))
    parser.add_argument("--background", default=None, help="an image file replacing the green mat and backdrop")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    log = setup_logging()
    num_worlds = min(args.worlds, args.episodes)
    env, act, num_steps = expert_env(args.task, args.preset, num_worlds, setting=args.setting,
                                     background=args.background)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = jax.random.PRNGKey(args.seed)
    written, successes, lengths, start = 0, 0, [], time.time()
    while written < args.episodes:
        rng, key = jax.random.split(rng)
        for episode in split_episodes(jit_rollout(env, act, experts.init, key, num_steps)):
            if written == args.episodes:
                break
            write_episode(args.out / f"episode_{written:05d}.npz", episode, EXPERT_HZ)
            written += 1
            successes += episode["success"]
            lengths.append(episode["length"] / EXPERT_HZ)
        log.info("%d/%d episodes, %d successes, %.0f s", written, args.episodes, successes, time.time() - start)
    write_json(args.out / "metadata.json", {
        "format_version": 1, "task": args.task, "setting": args.setting, "background": args.background, "control_hz": EXPERT_HZ,
        "image_size": env.config.image_size, "wrist_intrinsics": env.intrinsics(), "episodes": written,
        "action_names": ["dx", "dy", "dz", "dyaw", "gripper"][: env.action_size],
        "action_units": ["m", "m", "m", "rad", "0 open .. 1 closed"][: env.action_size],
        "tactile_units": "uT, baseline-subtracted, [Bx, By, Bz] x 5 chips",
        "seg_classes": ["background", "target", "held", "gripper", "distractor"]})
    summary = {"task": args.task, "setting": args.setting, "episodes": written, "successes": int(successes),
               "success_rate": successes / written, "mean_length_s": float(np.mean(lengths)),
               "seconds": time.time() - start}
    write_json(args.out / "summary.json", summary)
    log.info("success %d/%d (%.1f%%); wrote %s", successes, written, 100 * summary["success_rate"], args.out)


if __name__ == "__main__":
    main()
