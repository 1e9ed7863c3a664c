"""Evaluates a trained policy in the simulator: vectorised closed-loop episodes in the EnvConfig the run
records (its training data's rate: 6 Hz for the pipeline's policies).

  python experiments/eval.py --run runs/usb/bc|runs/usb/rl --setting in_domain --episodes 50 --json FILE
      [--worlds 25] [--seed 1000] [--no-ensemble] [--video DIR]

The JSON holds task, method, setting, episodes, successes, success_rate (and the episode lengths). Several
settings are evaluated by one process (the policy loaded once) into one JSON each: --json then names them with
{setting}, e.g. --setting in_domain scene --json runs/usb/eval/vital_{setting}.json.
--video writes an mp4 per episode (the first --video-episodes; a GIF without PyAV) of the wrist view beside the
tactile traces.

With --reach oracle|learned|molmo the episodes are reach-then-execute (`vital_jax.reach.execute`): localise the
target in the third-person view, deproject, move to a start sampled above it, run the policy; the JSON adds
the localiser and the localisation and reach errors in mm. Use it with --setting far.
  python experiments/eval.py --run runs/usb/rl --setting far --reach learned --localiser runs/usb/localiser
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import setup_logging

from vital_jax.envs.names import SETTING_NAMES
from vital_jax.reach.config import LOCALISERS


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True,
                        help="a run directory (train_bc.py or train_rl.py --out)")
    parser.add_argument("--setting", nargs="+", default=["in_domain"], choices=SETTING_NAMES,
                        help="one or more settings, each evaluated in turn (several: --json must contain {setting})")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--worlds", type=int, default=25, help="worlds simulated at once")
    parser.add_argument("--seed", type=int, default=1000,
                        help="evaluation seed; keep it away from collect.py's --seed (default 0): the same seed "
                             "draws the same starts as the demonstrations")
    parser.add_argument("--no-ensemble", action="store_true",
                        help="execute the newest chunk's first action even if the BC config ensembles (BC runs; an RL "
                             "policy's base acts as it was trained)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--video", type=Path, default=None, help="write videos (mp4) of a few episodes here")
    parser.add_argument("--video-episodes", type=int, default=3)
    parser.add_argument("--reach", default=None, choices=LOCALISERS,
                        help="reach-then-execute with this localiser")
    parser.add_argument("--localiser", type=Path, default=None, help="a train_localiser.py run (--reach learned)")
    parser.add_argument("--molmo-path", type=Path, default=None, help="a local Molmo model (--reach molmo)")
    parser.add_argument("--molmo-url", default=None, help="a Molmo-compatible server (--reach molmo)")
    parser.add_argument("--molmo-trust-remote-code", action="store_true",
                        help="let a local Molmo checkpoint (--molmo-path) run its own Python code, as it needs")
    parser.add_argument("--sigma-px", type=float, default=0.0, help="oracle pixel noise")
    parser.add_argument("--outlier-prob", type=float, default=0.0, help="oracle outlier probability")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if len(set(args.setting)) != len(args.setting):
        parser.error(f"--setting {' '.join(args.setting)}: a setting named twice")
    if len(args.setting) > 1 and args.json is not None and "{setting}" not in str(args.json):
        parser.error(f"--json {args.json}: with several settings it must contain {{setting}}, one file each")
    from vital_jax import parallel
    from vital_jax.data import write_json
    from vital_jax.policy.evaluate import eval_env, evaluate, policy_env_config
    from vital_jax.policy.load import load_policy
    from vital_jax.policy.video import write_episode_video
    from vital_jax.reach.execute import evaluate_reach

    log = setup_logging()
    worlds = min(args.worlds, args.episodes)
    parallel.check_divisible("--worlds (at most --episodes)", worlds)  # the worlds split over the mesh
    policy = load_policy(args.run, ensemble=False if args.no_ensemble else None)
    options = {"oracle": {"sigma_px": args.sigma_px, "outlier_prob": args.outlier_prob},
               "learned": {"learned_dir": args.localiser},
               "molmo": {"molmo_path": args.molmo_path, "molmo_url": args.molmo_url,
                         "molmo_trust_remote_code": args.molmo_trust_remote_code}}.get(args.reach, {})
    for setting in args.setting:  # one after another, the policy loaded once
        json_path = None if args.json is None else Path(str(args.json).replace("{setting}", setting))
        if args.reach:
            result = evaluate_reach(policy.task, policy.act, policy.init, policy.params, setting=setting,
                                    localiser=args.reach, episodes=args.episodes,
                                    num_worlds=worlds, seed=args.seed,
                                    config=policy_env_config(policy),
                                    **{k: v for k, v in options.items() if v is not None})
            result.pop("groups")
            summary = {**result, "method": policy.method, "preset": policy.preset,
                       "checkpoint": str(args.run)}
            log.info("%s %s %s, %s localiser: %d/%d successes, localisation error median %.1f mm", policy.task,
                     policy.method, setting, args.reach, result["successes"], result["episodes"],
                     result["localisation_error_mm"]["median"])
            if json_path:
                write_json(json_path, summary)
            continue
        env = eval_env(policy.task, setting, policy_env_config(policy), worlds)
        result = evaluate(env, policy.act, policy.init, args.episodes, args.seed, params=policy.params)
        summary = {"task": policy.task, "method": policy.method, "preset": policy.preset, "setting": setting,
                   "episodes": result["episodes"], "successes": result["successes"],
                   "success_rate": result["success_rate"], "ensemble": policy.bc_config.ensemble and not args.no_ensemble,
                   "lengths": result["lengths"], "checkpoint": str(args.run)}
        log.info("%s %s %s: %d/%d successes", policy.task, policy.method, setting, result["successes"],
                 result["episodes"])
        if json_path:
            write_json(json_path, summary)
            log.info("wrote %s", json_path)
        if args.video:
            for index, episode in enumerate(result["episodes_data"][: args.video_episodes]):
                path = write_episode_video(args.video / f"{setting}_{index:02d}", episode, env.config.control_hz)
                log.info("wrote %s", path)


if __name__ == "__main__":
    main()
