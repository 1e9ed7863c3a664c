"""A simple on-disk demonstration format: one compressed `.npz` per episode plus `metadata.json`.

Layout of a dataset directory:
  metadata.json        task, setting, control_hz, image_size, camera intrinsics, action spec, episode count
  episode_00000.npz    wrist_rgb uint8 (T, H, W, 3), wrist_seg uint8 (T, H, W), tactile float32 (T, 15),
                       actions float32 (T, A) (relative EE deltas: m, m, m, rad[, gripper 0..1]; the action at
                       index t was taken at observation t, the last one is zero), timestamps float64 (T,) in s,
                       privileged_<name> float32 (T, ...) (tool_pos, tool_quat, goal_pos, target_pos, ee_pose),
                       success bool ()
  summary.json         task, episodes, successes, success_rate, mean_length_s
No pickle: `np.load(..., allow_pickle=False)` reads everything.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

EPISODE_KEYS = ("wrist_rgb", "wrist_seg", "tactile", "actions", "timestamps", "success")


def write_episode(path: Path, episode: dict, control_hz: float) -> None:
    """Writes one episode (as returned by `vital_jax.envs.rollout.split_episodes`) to `path` (.npz)."""
    length = episode["length"]
    arrays = {
        "wrist_rgb": episode["wrist_rgb"].astype(np.uint8),
        "wrist_seg": episode["wrist_seg"].astype(np.uint8),
        "tactile": episode["tactile"].astype(np.float32),
        "actions": episode["actions"].astype(np.float32),
        "timestamps": np.arange(length, dtype=np.float64) / control_hz,
        "success": np.array(episode["success"]),
    }
    arrays.update({f"privileged_{k}": v.astype(np.float32) for k, v in episode["privileged"].items()})
    np.savez_compressed(path, **arrays)


def read_episode(path: Path) -> dict[str, np.ndarray]:
    """Reads one episode; raises ValueError naming the file and the field when one is missing."""
    with np.load(path, allow_pickle=False) as data:
        episode = {k: data[k] for k in data.files}
    missing = [k for k in EPISODE_KEYS if k not in episode]
    if missing:
        raise ValueError(f"{path}: missing field(s) {missing}")
    return episode


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2) + "\n")
