"""Writes an exported policy directory (the layout is `vital_jax.deploy.format`) from a BC run or from
parameters in memory. Runs on the training machine: reading a run restores its Orbax checkpoint.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import logging
from pathlib import Path
from typing import Any

import jax
import numpy as np

from vital_jax import config as config_io
from vital_jax import spaces
from vital_jax.agents import bc
from vital_jax.agents import residual as residual_agent
from vital_jax.data import Normaliser, write_json
from vital_jax.deploy.aot import ACT_FILE, export_act, observation_example
from vital_jax.deploy.format import (BASE_PARAMS, FORMAT_VERSION, POLICY_JSON, RESIDUAL_PARAMS, ExportError,
                                     save_params)
from vital_jax.deploy.onnx_act import ONNX_FILE, OPSET, export_onnx_act
from vital_jax.images import WHOLE_FRAME, crop_fraction
from vital_jax.policy.ensemble import DEFAULT_M
from vital_jax.policy.load import load_policy, make_actor

log = logging.getLogger(__name__)

ACTION_FIELDS = ("action_names", "action_units", "action_relative", "action_low", "action_high", "control_hz")


@dataclasses.dataclass(frozen=True)
class ResidualPart:
    """The residual RL part of a policy (the hook for the residual phase, issue 6; BC runs have none).

    Attributes:
      config: the residual actor's config as JSON-able data (what rebuilds its network).
      params: its parameter pytree (nested dicts of arrays).
      offset_scale: (A,) or a scalar, data units: the executed action is base + offset * offset_scale, with the
        actor's offset in [-1, 1]^A (vital_jax.policy.residual).
    """

    config: dict
    params: Any
    offset_scale: Any


def action_spec(metadata: dict) -> dict:
    """The action spec from a dataset's metadata: names, units, relative dims and the per-step low / high
    limits at the data's (= the policy's) control rate, e.g. dx in m per 1/control_hz s."""
    missing = [k for k in ACTION_FIELDS if k not in metadata]
    if missing:
        raise ExportError(f"dataset metadata: missing {missing}")
    return {"names": list(metadata["action_names"]), "units": list(metadata["action_units"]),
            "relative": list(metadata["action_relative"]), "low": [float(v) for v in metadata["action_low"]],
            "high": [float(v) for v in metadata["action_high"]], "per_step_at_hz": float(metadata["control_hz"]),
            "frame": "relative deltas in the end-effector heading frame (the base frame turned by the tool's yaw "
                     "about the base z axis); absolute dims as their units say"}


def export_policy(out_dir: Path, config: bc.BCConfig, params, normaliser: Normaliser, actions: dict, task: str,
                  residual: ResidualPart | None = None, source: dict | None = None, onnx: bool | None = None,
                  wrist_crop=WHOLE_FRAME) -> Path:
    """Writes a policy directory; returns the path of its policy.json.

    Args:
      config: the BC config (its model config rebuilds the network).
      params: the BC network's parameters.
      normaliser: the normalisation the network was trained with (written as `Normaliser.to_stats`).
      actions: `action_spec(...)` of the training data; its length must be the model's action_dim.
      residual: the residual part, if the policy has one.
      source: provenance, e.g. {"run": ..., "checkpoint_step": ...}.
      wrist_crop: the square of the camera's frame the policy was trained on (the run's `EnvConfig.wrist_crop`),
        which the bridge crops before it resizes.
      onnx: also write the actor as an ONNX graph (act.onnx, `vital_jax.deploy.onnx_act`); None: when the
        `onnx` package is installed (the `onnx` extra), logging that it is not.
    """
    c = config.model
    if len(actions["names"]) != c.action_dim:
        raise ExportError(f"the action spec names {len(actions['names'])} actions, the model predicts {c.action_dim}")
    if c.history != 1:
        # The bridge and the simulator evaluation (`bc_chunk`) feed one observation step.
        raise ExportError(f"only history=1 policies can be exported, this one has history={c.history}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    save_params(out_dir / BASE_PARAMS, params)
    method = residual.config.get("method", config.method) if residual is not None else config.method
    spec = {
        "format_version": FORMAT_VERSION,
        "task": task,
        "method": method,  # what runs: the BC method, or the RL method (vital, rlpd) on top of base_method
        "base_method": config.method,
        "control_hz": actions["per_step_at_hz"],
        "bc": config_io.to_dict(config),
        "observation": {
            "wrist_rgb": {"shape": [c.image_size, c.image_size, 3], "dtype": "uint8", "channels": "RGB",
                          "crop": list(crop_fraction(wrist_crop)),
                          "preprocess": "any H x W: centre-cropped to a square, of which the square `crop` = "
                                        "(side, down) is kept, then resized to the shape with cv2.INTER_AREA "
                                        "(vital_jax.images.square_resize)"},
            "tactile": {"dim": c.tactile_dim, "units": "uT", "used_by_policy": c.use_tactile,
                        "input": "raw AnySkin readings [Bx, By, Bz] x 5 chips",
                        "baseline": "per-axis median of the first readings after reset, subtracted",
                        "baseline_readings": spaces.BASELINE_READINGS},
            "touch": {"dim": spaces.TOUCH_MEMORY_DIM, "names": list(spaces.TOUCH_MEMORY_NAMES),
                      "units": spaces.TOUCH_MEMORY_UNITS, "used_by_policy": c.use_tactile and c.touch_memory,
                      "input": "kept by the bridge from the baseline-subtracted readings and the actions it "
                               "returned (vital_jax.spaces.touch_memory_update)", "threshold_uT": spaces.TOUCH_UT},
        },
        "action": actions,
        "normalisation": normaliser.to_stats(),
        "chunk": c.chunk,
        "ensemble": {"enabled": config.ensemble, "m": DEFAULT_M},
        "parameters": {"base": BASE_PARAMS},
        "source": source or {},
    }
    if residual is not None:
        offset_scale = np.asarray(residual.offset_scale, np.float64)
        if offset_scale.shape not in ((), (c.action_dim,)):
            raise ExportError(f"residual offset_scale must be a scalar or ({c.action_dim},), got {offset_scale.shape}")
        offset_scale = np.broadcast_to(offset_scale, (c.action_dim,))
        save_params(out_dir / RESIDUAL_PARAMS, residual.params)
        spec["residual"] = {"config": residual.config, "offset_scale": offset_scale.tolist()}
        spec["parameters"]["residual"] = RESIDUAL_PARAMS
    rl_config = None if residual is None else config_io.from_dict(residual_agent.RLConfig, residual.config)
    act, init_policy, act_params = make_actor(config, params, normaliser, rl_config,
                                              None if residual is None else residual.params)
    blob, platforms = export_act(act, act_params, observation_example(c), init_policy(None))
    (out_dir / ACT_FILE).write_bytes(blob)
    spec["parameters"]["act"] = ACT_FILE
    spec["act"] = {"kind": "jax.export", "platforms": platforms, "jax_version": jax.__version__,
                   "inputs": "jax.tree.leaves((parameters, observation, ensemble state)); see vital_jax.deploy.aot"}
    if onnx is None:
        onnx = importlib.util.find_spec("onnx") is not None
        if not onnx:
            log.info("the onnx package is not installed: no %s written (pip install -e '.[onnx]')", ONNX_FILE)
    if onnx:
        (out_dir / ONNX_FILE).write_bytes(export_onnx_act(act, act_params, observation_example(c), init_policy(None)))
        spec["parameters"]["act_onnx"] = ONNX_FILE
        spec["act_onnx"] = {"kind": "onnx", "opset": OPSET, "runtime": "onnxruntime (CPU)",
                            "inputs": "params/... (bound at load from the parameter files), observation/..., "
                                      "state/... (the ensembling state); see vital_jax.deploy.onnx_act"}
    write_json(out_dir / POLICY_JSON, spec)
    return out_dir / POLICY_JSON


def export_run(run_dir: Path, out_dir: Path, onnx: bool | None = None) -> Path:
    """Exports the latest checkpoint of a BC run, or of an RL run (train_rl.py: its BC base, frozen, plus the
    residual actor and offset scale; for RLPD the base action is zero and the actor is the whole policy).
    `onnx` as in `export_policy`."""
    policy = load_policy(run_dir)
    residual_part = None
    if policy.rl_config is not None:
        frozen = policy.params[1]
        residual_part = ResidualPart(config_io.to_dict(policy.rl_config), jax.device_get(policy.actor_params),
                                     np.asarray(frozen.offset_scale))
    return export_policy(out_dir, policy.bc_config, policy.bc_params, jax.device_get(policy.normaliser),
                         action_spec(policy.dataset), policy.task, residual_part,
                         source={"run": str(policy.run_dir), "checkpoint_step": policy.checkpoint_step}, onnx=onnx,
                         wrist_crop=policy.env.get("wrist_crop", WHOLE_FRAME))
