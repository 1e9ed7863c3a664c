"""Records scripted expert demonstrations at 30 Hz.

  python experiments/collect.py --task usb --out runs/usb/demos_30hz [--episodes 32] [--setting in_domain]
      [--background IMAGE] [--preset cpu] [--seed 0] [--worlds 16] [--dart-mm 0.15]

Writes a dataset in the format of vital_jax/data/format.py (at 30 Hz; `subsample.py` makes the 6 Hz
training data from it) and DIR/summary.json.

--dart-mm S executes every expert command with extra Gaussian noise of std S mm per 30 Hz step on x, y, z
and records the command (DART, `vital_jax.envs.ActionNoise`): demonstrations of the expert's corrections
from where the noise pushes it, on top of its own teleoperation jitter.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from common import EXPERT_HZ, expert_env, setup_logging

import numpy as np

from vital_jax.envs.names import SETTING_NAMES, TASKS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--episodes", type=int, default=32, help="32, as in the paper")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--worlds", type=int, default=16, help="worlds simulated at once")
    parser.add_argument("--setting", default="in_domain", choices=SETTING_NAMES)
    parser.add_argument("--background", default=None, help="an image file replacing the green mat and backdrop")
    parser.add_argument("--image-size", type=int, default=None,
                        help="wrist image side in pixels (default: the preset's); small for success-rate tables")
    parser.add_argument("--supersample", type=int, default=None,
                        help="rays per pixel side, each pixel their mean (EnvConfig.supersample; default: the "
                             "preset's)")
    parser.add_argument("--max-force-z", type=float, default=None,
                        help="the hand's z force limit, N (EnvConfig.max_force_z; default: the preset's)")
    parser.add_argument("--wrist-crop", type=float, nargs=2, default=None, metavar=("SIDE", "DOWN"),
                        help="the square of the wrist camera's frame its images show (EnvConfig.wrist_crop; "
                             "default: the preset's whole frame)")
    parser.add_argument("--dart-mm", type=float, default=0.0,
                        help="extra executed-action noise, mm per step on x, y, z (DART); the command is recorded")
    parser.add_argument("--keep-failures", action="store_true",
                        help="also write the expert's failed episodes (by default only successes are demonstrations)")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    import jax
    from vital_jax.data import DatasetWriter, write_json
    from vital_jax.data.sim import episode_from_rollout, sim_metadata
    from vital_jax.envs import experts
    from vital_jax.envs.rollout import jit_rollout, split_episodes

    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if args.dart_mm < 0:
        parser.error(f"--dart-mm must be >= 0, got {args.dart_mm}")
    log = setup_logging()
    num_worlds = min(args.worlds, args.episodes)
    env, act, num_steps = expert_env(args.task, args.preset, num_worlds, image_size=args.image_size,
                                     setting=args.setting, background=args.background,
                                     supersample=args.supersample, max_force_z=args.max_force_z,
                                     wrist_crop=None if args.wrist_crop is None else tuple(args.wrist_crop))
    if args.dart_mm > 0:
        from vital_jax.envs import ActionNoise, Batched
        env = Batched(ActionNoise(env.env, args.dart_mm / 1000))
    writer = DatasetWriter(args.out, sim_metadata(env, args.setting, args.background))
    rng = jax.random.PRNGKey(args.seed)
    attempts, written, successes, lengths, start = 0, 0, 0, [], time.time()
    while written < args.episodes:
        if attempts >= 3 * args.episodes:
            raise SystemExit(f"the {args.task} expert failed {attempts - successes} of {attempts} episodes; "
                             f"stopping with {written} written")
        rng, key = jax.random.split(rng)
        for episode in split_episodes(jit_rollout(env, act, experts.init, key, num_steps)):
            if written == args.episodes:
                break
            attempts += 1
            successes += episode["success"]
            if episode["success"] or args.keep_failures:
                writer.add(episode_from_rollout(episode, EXPERT_HZ))
                written += 1
                lengths.append(episode["length"] / EXPERT_HZ)
        log.info("%d/%d episodes written, %d/%d attempts succeeded, %.0f s", written, args.episodes, successes,
                 attempts, time.time() - start)
    writer.close()
    summary = {"task": args.task, "setting": args.setting, "dart_mm": args.dart_mm, "episodes": written,
               "attempts": attempts, "successes": int(successes), "success_rate": successes / attempts,
               "mean_length_s": float(np.mean(lengths)), "seconds": time.time() - start}
    write_json(args.out / "summary.json", summary)
    log.info("expert success %d/%d (%.1f%%); wrote %d episodes to %s", successes, attempts,
             100 * summary["success_rate"], written, args.out)


if __name__ == "__main__":
    main()
