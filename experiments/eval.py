"""Evaluates a trained policy in the simulator: vectorised closed-loop episodes in the EnvConfig the run
records (its training data's rate: 6 Hz for the pipeline's policies).

  python experiments/eval.py --run runs/usb/bc|runs/usb/rl --setting in_domain --episodes 50 --json FILE
      [--worlds 25] [--seed 1000] [--no-ensemble] [--video DIR]

The JSON holds task, method, setting, episodes, successes, success_rate, the episode lengths and `success`,
each episode's outcome in the order of the starts: episode i of two runs at the same --seed and --worlds
starts from the same state, so runs can be compared start by start (paper_tables.py does). One process
evaluates several settings, and several runs (--run A B C with one --json each, in the same order):
each run's policy is loaded once, each setting's rollout compiled once and shared by the runs that act
alike (the seeds of a method), and every run and setting gets a JSON of its own: --json then names them
with {setting}, e.g.
  python experiments/eval.py --run runs/paper/usb/visk/seed0 runs/paper/usb/visk/seed1 --setting in_domain scene \
      --json runs/paper/usb/eval/visk_seed0_{setting}.json runs/paper/usb/eval/visk_seed1_{setting}.json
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
    parser.add_argument("--run", type=Path, nargs="+", required=True,
                        help="one or more run directories (train_bc.py or train_rl.py --out), evaluated in turn")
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
    parser.add_argument("--json", type=Path, nargs="+", default=None,
                        help="the result's file, one per --run ({setting} in it with several settings)")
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


def evaluate_setting(args, policy, setting: str, worlds: int, log) -> tuple[dict, list]:
    """One run's policy in one setting: (the JSON's summary, the recorded episodes for videos)."""
    from vital_jax.policy.evaluate import eval_env, evaluate, policy_env_config
    from vital_jax.reach.execute import evaluate_reach

    if args.reach:
        options = {"oracle": {"sigma_px": args.sigma_px, "outlier_prob": args.outlier_prob},
                   "learned": {"learned_dir": args.localiser},
                   "molmo": {"molmo_path": args.molmo_path, "molmo_url": args.molmo_url,
                             "molmo_trust_remote_code": args.molmo_trust_remote_code}}[args.reach]
        result = evaluate_reach(policy.task, policy.act, policy.init, policy.params, setting=setting,
                                localiser=args.reach, episodes=args.episodes, num_worlds=worlds, seed=args.seed,
                                config=policy_env_config(policy), **{k: v for k, v in options.items() if v is not None})
        result.pop("groups")
        log.info("%s %s %s, %s localiser: %d/%d successes, localisation error median %.1f mm", policy.task,
                 policy.method, setting, args.reach, result["successes"], result["episodes"],
                 result["localisation_error_mm"]["median"])
        return {**result, "method": policy.method, "preset": policy.preset, "checkpoint": str(policy.run_dir)}, []
    env = eval_env(policy.task, setting, policy_env_config(policy), worlds)
    result = evaluate(env, policy.act, policy.init, args.episodes, args.seed, params=policy.params)
    log.info("%s %s %s: %d/%d successes", policy.task, policy.method, setting, result["successes"],
             result["episodes"])
    return {"task": policy.task, "method": policy.method, "preset": policy.preset, "setting": setting,
            "episodes": result["episodes"], "successes": result["successes"],
            "success_rate": result["success_rate"], "ensemble": policy.bc_config.ensemble and not args.no_ensemble,
            "lengths": result["lengths"], "success": [bool(e["success"]) for e in result["episodes_data"]],
            "checkpoint": str(policy.run_dir)}, result["episodes_data"]


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    if len(set(args.setting)) != len(args.setting):
        parser.error(f"--setting {' '.join(args.setting)}: a setting named twice")
    if args.json is not None and len(args.json) != len(args.run):
        parser.error(f"--json: {len(args.json)} files for {len(args.run)} runs; give one per --run")
    for path in args.json or ():
        if len(args.setting) > 1 and "{setting}" not in str(path):
            parser.error(f"--json {path}: with several settings it must contain {{setting}}, one file each")
    if args.video is not None and len(args.run) > 1:
        parser.error("--video: with one --run only (each run's videos would share the directory's names)")
    from vital_jax import parallel
    from vital_jax.data import write_json
    from vital_jax.policy.load import load_policy
    from vital_jax.policy.video import write_episode_video

    log = setup_logging()
    worlds = min(args.worlds, args.episodes)
    parallel.check_divisible("--worlds (at most --episodes)", worlds)  # the worlds split over the mesh
    for index, run in enumerate(args.run):  # one after another, each policy loaded once
        policy = load_policy(run, ensemble=False if args.no_ensemble else None)
        for setting in args.setting:
            summary, episodes = evaluate_setting(args, policy, setting, worlds, log)
            if args.json:
                path = Path(str(args.json[index]).replace("{setting}", setting))
                write_json(path, summary)
                log.info("wrote %s", path)
            for number, episode in enumerate(episodes[: args.video_episodes] if args.video else ()):
                video = write_episode_video(args.video / f"{setting}_{number:02d}", episode, policy.env["control_hz"])
                log.info("wrote %s", video)

if __name__ == "__main__":
    main()
