"""Where an insertion fails: how far from the hole the tool first touches, how far it then searches, how hard
it presses — for a trained policy and for the demonstrations it was cloned from.

  python experiments/landing.py --run runs/usb/bc [--data runs/usb/demos] [--episodes 16] [--json FILE]
      [--ensemble-m off 0.01 -1]

Per episode: `lateral_at_touch_mm`, the tool point's distance from the hole's axis at the first observation
whose touch memory says touched (`vital_jax.spaces.touch_memory_update`); `search_mm`, the largest lateral
move the memory holds after it; `peak_uT`, the strongest tactile channel; `min_height_mm`, the tool point's
lowest height over the hole's bottom (the task's depth: still on the rim; 0: seated); `max_height_mm`, its
highest (pick: the block's highest lift, against -50 mm at rest and 0 at the goal); `final_height_mm`, at the
episode's last observation (its success, or the time limit); `success`. With
--data the same for the demonstrations (their privileged poses). Prints medians and writes every episode.
With --noiseless-skin the worlds' skin reads without noise or drift. With --press-governor UT (an insertion) the
policy is also measured with a light press imposed on it, a diagnostic with privileged knowledge: while the tool
point is above the hole's entrance (on the rim) and the skin reads more than UT µT, the policy's dz is replaced
by a lift of 0.5 mm per UT above it (at most 1 mm a step), as the experts' press regulates (`experts._press`);
what the cloned policy would do if only its press were light. With --ensemble-m (a BC run) the policy
is measured once per rule for acting on its chunks: "off" (the newest chunk's first action) or a temporal
ensemble with that m (README, "BC design choices").
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from common import setup_logging

import numpy as np

from vital_jax import spaces


def episode_record(tactile, touch, tool_pos, goal_pos, success) -> dict:
    lateral = np.linalg.norm(tool_pos[:, :2] - goal_pos[:, :2], axis=1)
    height = 1e3 * (tool_pos[:, 2] - goal_pos[:, 2])  # mm over the goal, per observation
    touched = np.flatnonzero(touch[:, 0] > 0)
    first = int(touched[0]) if len(touched) else None
    return {"touched_at": first, "lateral_at_touch_mm": None if first is None else 1e3 * float(lateral[first]),
            "search_mm": 1e3 * float(np.abs(touch[:, 1:3]).max()), "peak_uT": float(np.abs(tactile).max()),
            "min_height_mm": float(height.min()), "max_height_mm": float(height.max()),
            "final_height_mm": float(height[-1]), "success": bool(success)}


def summary(records: list[dict]) -> dict:
    def median(key):
        values = [r[key] for r in records if r[key] is not None]
        return float(np.median(values)) if values else None
    return {"episodes": len(records), "successes": sum(r["success"] for r in records),
            "touched": sum(r["touched_at"] is not None for r in records),
            **{f"median_{k}": median(k) for k in ("lateral_at_touch_mm", "search_mm", "peak_uT", "min_height_mm",
                                                      "max_height_mm", "final_height_mm")}}


def governed(act, init, params, threshold_uT: float, depth: float):
    """`act` with its dz replaced by a lift while the tool point is above the hole's entrance (`depth` over the
    goal, less 1 mm) and the strongest channel reads above `threshold_uT`: 0.5 mm per threshold above it, at
    most 1 mm a step (a P-press on the skin, as the experts' `_press`)."""
    import jax.numpy as jnp

    def governed_act(params_, obs, state):
        action, state = act(params_, obs, state)
        p = obs["privileged"]
        reading = jnp.max(jnp.abs(obs["tactile"]))
        on_rim = p["tool_pos"][2] - p["goal_pos"][2] > depth - 0.001
        lift = jnp.minimum(0.0005 * (reading - threshold_uT) / threshold_uT, 0.001)
        return action.at[2].set(jnp.where(on_rim & (reading > threshold_uT), lift, action[2])), state
    return governed_act, init, params


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a BC or RL run directory")
    parser.add_argument("--data", type=Path, default=None, help="its 6 Hz demonstrations, for comparison")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--seed", type=int, default=1000, help="evaluation starts (collect.py's demos use 0)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--ensemble-m", nargs="+", default=None, metavar="RULE",
                        help="BC runs: measure under each rule, 'off' or an ensembling rate m")
    parser.add_argument("--press-governor", type=float, default=None, metavar="UT",
                        help="also measure with the press on the rim held near UT µT (privileged; a diagnostic)")
    parser.add_argument("--noiseless-skin", action="store_true",
                        help="evaluate with the skin's noise and drift off (what its noise costs the policy)")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    from vital_jax.data import iter_episodes, read_metadata, write_json
    from vital_jax.policy import DEFAULT_M
    from vital_jax.policy.evaluate import eval_env, evaluate, policy_env_config
    from vital_jax.policy.load import load_policy, make_actor

    log = setup_logging()
    policy = load_policy(args.run)
    rules = {"config": (policy.act, policy.init, policy.params)}
    if args.ensemble_m is not None:
        if policy.rl_config is not None:
            parser.error("--ensemble-m needs a BC run (an RL policy's base acts as it was trained)")
        try:
            ms = {rule: None if rule == "off" else float(rule) for rule in args.ensemble_m}
        except ValueError:
            parser.error(f"--ensemble-m takes 'off' or numbers, got {args.ensemble_m}")
        rules = {rule: make_actor(policy.bc_config, policy.bc_params, policy.normaliser, ensemble=m is not None,
                                  m=DEFAULT_M if m is None else m) for rule, m in ms.items()}
    env_config = policy_env_config(policy)
    if args.noiseless_skin:
        env_config = dataclasses.replace(env_config, tactile=dataclasses.replace(env_config.tactile, noise_std=0.0,
                                                                                 drift_std=0.0))
    env = eval_env(policy.task, "in_domain", env_config, args.episodes)
    if args.press_governor is not None:
        if args.press_governor <= 0 or env.task.name not in ("usb", "plug", "key"):
            parser.error("--press-governor: a threshold > 0 µT, on an insertion (usb, plug, key)")
        rules["press_governor"] = governed(*rules["config"], args.press_governor, env.task.depth)
    out = {"checkpoint": str(args.run), "seed": args.seed, "noiseless_skin": args.noiseless_skin}
    for rule, (act, init, params) in rules.items():
        result = evaluate(env, act, init, args.episodes, args.seed, params=params, keep=("tactile", "touch"))
        name = {"config": "policy", "press_governor": "policy_press_governor"}.get(rule, f"policy_ensemble_{rule}")
        out[name] = [episode_record(e["tactile"], e["touch"], e["privileged"]["tool_pos"],
                                    e["privileged"]["goal_pos"], e["success"]) for e in result["episodes_data"]]
    if args.data is not None:
        metadata = read_metadata(args.data)
        out["data"] = str(args.data)
        out["demonstrations"] = [
            episode_record(e["tactile"], spaces.episode_touch_memory(e["tactile"], e["actions"]),
                           e["privileged_tool_pos"], e["privileged_goal_pos"], e["success"])
            for e in iter_episodes(args.data, metadata)]
    for name in [k for k in out if k.startswith("policy") or k == "demonstrations"]:
        out[f"{name}_summary"] = summary(out[name])
        log.info("%s: %s", name, out[f"{name}_summary"])
    if args.json:
        write_json(args.json, out)
        log.info("wrote %s", args.json)


if __name__ == "__main__":
    main()
