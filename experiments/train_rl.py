"""Online RL on top of a BC run: ViTaL's residual n-step DDPG, or the RLPD baseline.

  python experiments/train_rl.py --task usb --method vital --bc runs/usb/bc --out runs/usb/rl [--preset cpu]
      [--data runs/usb/demos (RLPD's demonstrations; default: the BC run's dataset)] [--set env_steps=4000 ...]

Writes RUN/config.json, RUN/stats.json (the BC run's), RUN/metrics.jsonl and RUN/checkpoints/ (networks,
optimisers, replay buffer, counters, rng). Run the same command again after an interruption and it
resumes from the last checkpoint (the worlds start fresh episodes; the learner continues where it was).

Seeds in one process, each on its own BC seed:
  python experiments/train_rl.py --task usb --method vital --bc runs/usb/vital_bc --out runs/usb/vital --seeds 0 1 2
reads the BC runs BC/seed{S} (train_bc.py --seeds) and writes OUT/seed{S}, each the run `--set seed=S` would be.
--seed-batch of them at a time are one compiled iteration vmapped over the seeds, their worlds one batch of the
env (default: all of them); the groups run one after another and share the compiled programs (seeds do not
enter programs: `config_io.without_seed`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common import add_distributed_arguments, check_seeds, setup_logging, start_processes

from vital_jax import config as config_io
from vital_jax.agents.config import RL_METHODS, rl_preset
from vital_jax.envs.names import TASKS


def build_parser() -> argparse.ArgumentParser:
    fields = config_io.describe(rl_preset("cpu", "vital"), rl_preset("paper", "vital"))
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="--set fields (the cpu preset's values for vital, the paper's where "
                                            "they differ):\n" + fields)
    parser.add_argument("--task", required=True, choices=TASKS)
    parser.add_argument("--method", default="vital", choices=RL_METHODS)
    parser.add_argument("--preset", default="cpu", choices=("cpu", "paper"))
    parser.add_argument("--bc", type=Path, required=True, help="the BC run directory (train_bc.py --out)")
    parser.add_argument("--data", type=Path, default=None, help="demonstrations for RLPD (default: the BC data)")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=None,
                        help="train these seeds: BC/seed{S} -> OUT/seed{S} (instead of --set seed=S)")
    parser.add_argument("--seed-batch", type=int, default=None,
                        help="seeds trained together, vmapped (with --seeds; default: all)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="config overrides (fields below)")
    add_distributed_arguments(parser)
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    check_seeds(parser, args.seeds)
    if args.seeds is not None:
        if any(assignment.split("=")[0] == "seed" for assignment in args.set):
            parser.error("--seeds and --set seed=...: give one of them")
        missing = [str(args.bc / f"seed{s}") for s in args.seeds if not (args.bc / f"seed{s}" / "config.json").is_file()]
        if missing:
            parser.error(f"--seeds: no BC run at {', '.join(missing)} (train_bc.py --seeds writes BC/seed{{S}})")
    if args.seed_batch is not None and (args.seeds is None or args.seed_batch < 1):
        parser.error(f"--seed-batch {args.seed_batch}: at least 1, with --seeds")
    from vital_jax.train import train_rl

    start_processes(args)
    log = setup_logging()
    config = config_io.override(rl_preset(args.preset, args.method), args.set)
    train_rl(config, args.task, args.bc, args.out, args.data, seeds=args.seeds, seed_batch=args.seed_batch)
    for out in [args.out] if args.seeds is None else [args.out / f"seed{s}" for s in args.seeds]:
        log.info("wrote %s", out)


if __name__ == "__main__":
    main()
