"""A trained run's policy, loaded once for evaluation, export and the robot bridge.

`load_policy(RUN)` reads a BC run (train_bc) or an RL run (train_rl: its BC base, frozen, plus the residual
actor; for RLPD the base action is zero and the actor is the whole policy) and returns a `LoadedPolicy`:
what the policy is (task, method, configs, normaliser, the env it was trained for), its parameters, and the
one-world actor `act` / `init` with its `params`, as `vital_jax.envs.rollout` and the deploy bridge call it.
`make_actor` builds that actor from parts; the deploy bridge calls it on an export's parameters, so the
simulator evaluation, the export and the robot run the same composition. Simulator-free.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Callable

from vital_jax import config as config_io
from vital_jax.agents import bc, residual
from vital_jax.data import Normaliser
from vital_jax.policy.ensemble import DEFAULT_M
from vital_jax.policy.residual import make_frozen, residual_actor
from vital_jax.policy.visuotactile import bc_actor
from vital_jax.runs import Checkpointer, read_run_json, resolve_path


def make_actor(bc_config: bc.BCConfig, bc_params, normaliser: Normaliser, rl_config: residual.RLConfig | None = None,
               actor_params=None, ensemble: bool | None = None, m: float = DEFAULT_M
               ) -> tuple[Callable, Callable, Any]:
    """(act, init_policy, params) of the one-world policy: the BC actor (chunk -> temporal ensemble, or the
    newest chunk's first action: `ensemble`, default the config's), or with `rl_config` and the residual
    actor's parameters the final base + residual policy (its base acts as the BC config says, as in training)."""
    if rl_config is None:
        act, init = bc_actor(bc_config, ensemble=ensemble, m=m)
        return act, init, (bc_params, normaliser)
    if actor_params is None:
        raise ValueError("an RL policy needs its actor's parameters")
    if (ensemble is not None and ensemble != bc_config.ensemble) or m != DEFAULT_M:
        raise ValueError(f"an RL policy runs its base as it was trained (ensemble={bc_config.ensemble}, "
                         f"m={DEFAULT_M}); got ensemble={ensemble}, m={m}")
    act, init = residual_actor(bc_config)
    return act, init, (actor_params, make_frozen(bc_config, rl_config, bc_params, normaliser))


@dataclasses.dataclass(frozen=True)
class LoadedPolicy:
    """A run's policy. `act(params, obs, state) -> (action, state)` and `init(rng) -> state` are the one-world
    actor; `params` its parameters as `act` takes them.

    Attributes:
      run_dir: the run directory; record: its config.json; checkpoint_step: the restored checkpoint.
      task, method ("baku", "visk", "vital_bc", "baku_semantic", "vital", "rlpd", or "visual_residual": ViTaL's residual RL on a
        base without touch, the paper's tactile ablation), preset.
      env: the EnvConfig the policy is evaluated in, as JSON-able data (`vital_jax.envs.EnvConfig` fields).
      dataset: the BC training data's metadata (less its episode list): action and tactile specs.
      bc_config, bc_params, normaliser: the BC network (the base of an RL policy).
      rl_config, actor_params: the RL part (None for a BC run).
    """

    run_dir: Path
    record: dict
    checkpoint_step: int
    task: str
    method: str
    preset: str
    env: dict
    dataset: dict
    bc_config: bc.BCConfig
    bc_params: Any
    normaliser: Normaliser
    rl_config: residual.RLConfig | None
    actor_params: Any
    act: Callable
    init: Callable
    params: Any

    @property
    def image_size(self) -> int:
        return self.bc_config.model.image_size


def load_policy(run_dir: Path, ensemble: bool | None = None) -> LoadedPolicy:
    """The latest checkpoint of a BC or an RL run. `ensemble` turns a BC run's temporal ensembling on or off
    (default: as its config says; an RL policy's base always acts as it was trained)."""
    run_dir = Path(run_dir)
    record = read_run_json(run_dir, "config.json")
    if "env" not in record:
        raise ValueError(f"{run_dir / 'config.json'}: no 'env' entry (the EnvConfig the run was trained for); "
                         f"the run was written by an older version — train it again")
    rl_config = config_io.from_dict(residual.RLConfig, record["rl"]) if "rl" in record else None
    bc_dir = resolve_path(run_dir, record["bc_run"]) if rl_config is not None else run_dir
    bc_config, bc_params, normaliser, bc_record = bc.load(bc_dir)
    actor_params = None
    if rl_config is not None:
        actor_params = residual.load_actor(run_dir, rl_config, bc_config.model.feature_dim,
                                           bc_config.model.action_dim)
    method, preset = (rl_config or bc_config).method, (rl_config or bc_config).preset
    if method == "vital" and not bc_config.model.use_tactile:
        method = "visual_residual"
    act, init, params = make_actor(bc_config, bc_params, normaliser, rl_config, actor_params, ensemble)
    checkpointer = Checkpointer(run_dir)
    step = checkpointer.latest_step()
    checkpointer.close()
    return LoadedPolicy(run_dir.resolve(), record, step, bc_record["task"], method, preset, record["env"],
                        bc_record["dataset"], bc_config, bc_params, normaliser, rl_config, actor_params, act, init,
                        params)

