"""Does the search by feel survive a press that is not regulated, and does a z force limit give it back?

The insertion experts search on the rim pressing by touch: they hold the skin at 25 µT (about 1 N) and move
up when it reads more. The cloned policies do not regulate: they press at the skin's stop (peaks of
180-250 µT, README "Why, as far as measured"). This isolates that one habit. Each task's expert runs, at the
recording's 30 Hz from the same starts, in two forms:

  - `regulated`: the expert as it is;
  - `unregulated`: the same expert, but while it searches on the rim (its phase 2) its dz is a constant
    push down of `--push-mm` per 30 Hz step instead of its press by touch; the spiral is unchanged;

in worlds whose hand has each z force limit of `--forces` (`EnvConfig.max_force_z`, N; 0: none but the
lead's 36 N). Records per task, force and form: successes of `--worlds` episodes and the median over
episodes of the strongest tactile channel's peak (µT).

    experiments/press_limit.py [--tasks usb plug key] [--forces 0 3] [--worlds 32] [--json FILE]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from common import expert_env, setup_logging

import numpy as np


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["usb", "plug", "key"], choices=("usb", "plug", "key"))
    parser.add_argument("--forces", nargs="+", type=float, default=[0.0, 3.0], help="z force limits, N (0: none)")
    parser.add_argument("--push-mm", type=float, default=0.05, help="the unregulated search's dz per 30 Hz step")
    parser.add_argument("--worlds", type=int, default=32, help="episodes per cell, one world each")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--json", type=Path, default=None)
    return parser


def unregulated(act, push: float):
    """The insertion expert `act` with its dz replaced by -push (m) while it searches on the rim (phase 2)."""
    import jax.numpy as jnp

    def act_unregulated(obs, state):
        action, new = act(obs, state)
        return action.at[2].set(jnp.where(state.phase == 2, -push, action[2])), new

    return act_unregulated


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if args.worlds < 1 or args.push_mm <= 0 or any(f < 0 for f in args.forces):
        parser.error("--worlds must be >= 1, --push-mm > 0 and every force >= 0")
    import jax
    from vital_jax.data import write_json
    from vital_jax.envs import experts
    from vital_jax.envs.rollout import jit_rollout

    log = setup_logging()
    records = []
    for task in args.tasks:
        for force in args.forces:
            env, act, num_steps = expert_env(task, "cpu", args.worlds, image_size=16, max_force_z=force)
            for form, policy in (("regulated", act), ("unregulated", unregulated(act, args.push_mm / 1000))):
                start = time.time()
                out = jit_rollout(env, policy, experts.init, jax.random.PRNGKey(args.seed), num_steps, keep=("tactile",))
                success = np.asarray(out["success"]).any(axis=0)
                peak = np.abs(np.asarray(out["tactile"])).max(axis=(0, 2))
                records.append({"task": task, "max_force_z": force, "form": form, "episodes": args.worlds,
                                "successes": int(success.sum()), "median_peak_uT": float(np.median(peak))})
                log.info("%s, limit %g N, %s: %d/%d, median peak %.0f µT (%.0f s)", task, force, form,
                         records[-1]["successes"], args.worlds, records[-1]["median_peak_uT"], time.time() - start)
    print("| task | z force limit | regulated press (median peak) | unregulated press (median peak) |")
    print("|---|---|---|---|")
    for r, u in zip(records[::2], records[1::2]):
        limit = f"{r['max_force_z']:g} N" if r["max_force_z"] else "none (36 N)"
        print(f"| {r['task']} | {limit} | {r['successes']}/{r['episodes']} ({r['median_peak_uT']:.0f} µT) | "
              f"{u['successes']}/{u['episodes']} ({u['median_peak_uT']:.0f} µT) |")
    if args.json:
        write_json(args.json, {"push_mm_per_30hz_step": args.push_mm, "seed": args.seed, "records": records})


if __name__ == "__main__":
    main()
