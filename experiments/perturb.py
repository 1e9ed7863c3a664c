"""What a residual changes, and how much a small change does: an RL run's policy with its residual scaled,
and its base with random per-step action noise, from the starts of the sweep's evaluations.

  python experiments/perturb.py --run runs/paper/usb/vital/seed0 --json FILE
      [--alphas 0 0.25 0.5 1] [--noise-mm 0.21 0.52] [--noise-axes xyz] [--noise-seeds 1 2]
      [--setting in_domain] [--episodes 50] [--seed 1000] [--worlds 25]

Every evaluation starts from eval.py's states for the same --seed and --worlds, so each variant is compared
with the base (the residual scaled by 0) start by start: the starts only the variant succeeds from, the
starts only the base does (`paper_tables.paired`). Variants:
- `alpha A`: the executed action is base + A x the residual's offset. A = 0 is the base policy, A = 1 the RL
  run's own. They are compiled into another program than eval.py's (the noise's ops), so they match
  eval.py's outcomes start for start only where outcomes do not turn on rounding: on usb and plug they do,
  on the key 5 and 10 of 50 starts differ (README, "What the residual changes").
- `noise S mm, seed K`: the base with independent Gaussian noise of std S mm per control step on the
  --noise-axes of the translation (the exploration noise the residual trains under is
  noise_std x offset bound, 0.1-0.25 x 2.1 mm in the cpu preset): how brittle the base policy is to the
  jitter a learner's offsets add, when nothing is learned.
The JSON also keeps the offsets the full residual applies: replaying an A = 1 episode's observations through
the base gives its base actions, and the executed action minus the base is the offset (mean and 90th
percentile of |offset| per action dimension, metres or radians per step, beside the bound and the base's
mean |action|). It is resumable: variants already in FILE are kept.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from common import setup_logging
from paper_tables import paired, sign_test

from vital_jax.envs.names import SETTING_NAMES


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a train_rl.py run of method vital")
    parser.add_argument("--json", type=Path, required=True)
    parser.add_argument("--alphas", nargs="*", type=float, default=[0.0, 0.25, 0.5, 1.0])
    parser.add_argument("--noise-mm", nargs="*", type=float, default=[], help="std of the base's action noise")
    parser.add_argument("--noise-axes", default="xyz", help="the translation axes the noise is on")
    parser.add_argument("--noise-seeds", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--setting", default="in_domain", choices=SETTING_NAMES)
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=1000, help="eval.py's: the starts")
    parser.add_argument("--worlds", type=int, default=25, help="eval.py's: the starts depend on it too")
    return parser


def main() -> None:
    parser = build_parser()
    args = parser.parse_args()
    if not args.noise_axes or set(args.noise_axes) - set("xyz"):
        parser.error(f"--noise-axes {args.noise_axes!r}: name some of x, y, z")
    if any(s <= 0 for s in args.noise_mm):
        parser.error("--noise-mm: each std must be > 0")
    import jax
    import jax.numpy as jnp

    from vital_jax.policy import residual as pr
    from vital_jax.policy.evaluate import eval_env, evaluate, policy_env_config
    from vital_jax.policy.load import load_policy

    log = setup_logging()
    policy = load_policy(args.run)
    if policy.rl_config is None or policy.method not in ("vital", "visual_residual"):
        parser.error(f"--run {args.run}: a residual RL run (vital or visual_residual), not {policy.method!r}")
    actor_params, frozen = policy.params
    env = eval_env(policy.task, args.setting, policy_env_config(policy), min(args.worlds, args.episodes))
    axes = jnp.asarray([i < 3 and "xyz"[i] in args.noise_axes for i in range(policy.bc_config.model.action_dim)],
                       jnp.float32)

    def act(params, obs, state):
        """base + alpha * offset + std * axes * noise; the policy state carries the noise's key."""
        (alpha, std), (ensemble, key) = params, state
        features = pr.encode(frozen, obs["wrist_rgb"][None], obs["tactile"][None], obs["touch"][None])
        base, ensemble = pr.base_actions(frozen, features, jax.tree.map(lambda x: x[None], ensemble))
        action = pr.compose(frozen, base, alpha * pr.actor_offset(frozen, actor_params, features, base))[0]
        key, k_noise = jax.random.split(key)
        action = action + std * axes * jax.random.normal(k_noise, action.shape)
        return action, (jax.tree.map(lambda x: x[0], ensemble), key)

    def run(alpha: float, std: float, noise_seed: int) -> list[int]:
        def init(rng):  # eval's per-world policy key, folded with the noise seed
            return policy.init(rng), jax.random.fold_in(rng, noise_seed)
        result = evaluate(env, act, init, args.episodes, seed=args.seed, params=(jnp.float32(alpha), jnp.float32(std)),
                          keep=("wrist_rgb", "tactile", "touch"))
        return [int(e["success"]) for e in result["episodes_data"]], result["episodes_data"]

    out = json.loads(args.json.read_text()) if args.json.exists() else {
        "run": str(args.run.resolve()), "task": policy.task, "setting": args.setting, "episodes": args.episodes,
        "seed": args.seed, "worlds": args.worlds, "variants": {}}
    asked = {"run": str(args.run.resolve()), "setting": args.setting, "episodes": args.episodes, "seed": args.seed,
             "worlds": args.worlds}
    if {k: out.get(k) for k in asked} != asked:
        raise SystemExit(f"--json {args.json} holds another evaluation ({ {k: out.get(k) for k in asked} }); "
                         f"asked for {asked}: give another file")
    variants = out["variants"]
    base, _ = (variants["alpha 0"]["outcomes"], None) if "alpha 0" in variants else run(0.0, 0.0, 0)
    todo = [(f"alpha {a:g}", a, 0.0, 0) for a in sorted(set(args.alphas) | {0.0})]
    todo += [(f"noise {s:g} mm {args.noise_axes}, seed {k}", 0.0, s / 1000, k) for s in args.noise_mm
             for k in args.noise_seeds]
    for name, alpha, std, noise_seed in todo:
        if name in variants:
            continue
        outcomes, episodes = (base, None) if name == "alpha 0" else run(alpha, std, noise_seed)
        wins, losses = paired(outcomes, base)
        entry = {"successes": sum(outcomes), "outcomes": outcomes, "only_it": wins, "only_the_base": losses,
                 "sign_test_p": sign_test(wins, losses)}
        if alpha == 1.0 and std == 0.0:
            entry.update(offsets(policy, frozen, episodes))
        variants[name] = entry
        log.info("%s %s: %d/%d; %d starts only it, %d only the base", policy.task, name, entry["successes"],
                 args.episodes, wins, losses)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))


def offsets(policy, frozen, episodes) -> dict:
    """The offsets the residual applied in `episodes` (recorded at alpha 1): each episode's observations
    replayed through the base policy (its ensemble state depends on the observations alone) give the base
    actions; the executed actions minus those are the offsets."""
    import jax

    from vital_jax.policy import residual as pr

    @jax.jit
    def replay(wrist, tactile, touch):
        def body(state, x):
            features = pr.encode(frozen, x[0][None], x[1][None], x[2][None])
            base, state = pr.base_actions(frozen, features, jax.tree.map(lambda y: y[None], state))
            return jax.tree.map(lambda y: y[0], state), base[0]
        return jax.lax.scan(body, policy.init(jax.random.PRNGKey(0)), (wrist, tactile, touch))[1]

    applied, bases = [], []
    for e in episodes:
        n = len(e["actions"]) - 1  # the last recorded action is the rollout's zero pad
        base = np.asarray(replay(e["wrist_rgb"][:n], e["tactile"][:n], e["touch"][:n]))
        applied.append(np.asarray(e["actions"][:n]) - base)
        bases.append(base)
    applied, bases = np.abs(np.concatenate(applied)), np.abs(np.concatenate(bases))
    return {"offset_abs_mean": applied.mean(0).tolist(), "offset_abs_p90": np.percentile(applied, 90, 0).tolist(),
            "offset_bound": np.broadcast_to(np.asarray(frozen.offset_scale), applied.shape[1:]).tolist(),
            "base_abs_mean": bases.mean(0).tolist()}


if __name__ == "__main__":
    main()
