"""From simulator rollouts (`vital_jax.envs.rollout.split_episodes`) to the dataset format."""

from __future__ import annotations

import numpy as np

from vital_jax import config as config_io
from vital_jax.envs import VisuotactileEnv
from vital_jax.envs.world import Semantic
from vital_jax.spaces import TACTILE_DIM, TACTILE_UNITS, action_bounds, action_spec

RELEVANT_CLASSES = (Semantic.TARGET, Semantic.HELD, Semantic.GRIPPER)


def sim_metadata(env: VisuotactileEnv, setting: str, background: str | None = None) -> dict:
    """Dataset metadata (all but the episode list) for demonstrations recorded in `env`; its `env` entry is
    env's EnvConfig (what a policy trained on them is evaluated in, at the data's rate)."""
    c = env.config
    low, high = action_bounds(c.max_speed, c.max_yaw_speed, c.control_hz, env.action_size)
    return {"task": env.task.name, "setting": setting, "background": background,
            "source": {"kind": "simulator", "impl": env.impl}, "env": config_io.to_dict(c),
            "control_hz": c.control_hz, "image_size": c.image_size, "wrist_intrinsics": env.intrinsics(),
            **action_spec(env.action_size), "action_low": low.tolist(), "action_high": high.tolist(),
            "tactile_dim": TACTILE_DIM, "tactile_units": TACTILE_UNITS,
            "mask": {"kind": "seg", "classes": [s.name.lower() for s in Semantic],
                     "relevant": [int(s) for s in RELEVANT_CLASSES]}}


def episode_from_rollout(episode: dict, control_hz: float) -> dict:
    """One `split_episodes` episode as a dataset episode (the last action made "stay still")."""
    actions = episode["actions"].astype(np.float32)
    if actions.shape[0] > 1:
        actions[-1, 4:] = actions[-2, 4:]
    return {"wrist_rgb": episode["wrist_rgb"].astype(np.uint8), "wrist_seg": episode["wrist_seg"].astype(np.uint8),
            "tactile": episode["tactile"].astype(np.float32),
            "tactile_baseline": episode["tactile_baseline"][0].astype(np.float32), "actions": actions,
            "timestamps": np.arange(episode["length"], dtype=np.float64) / control_hz,
            "success": bool(episode["success"]), "privileged": episode["privileged"]}
