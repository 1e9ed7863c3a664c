"""Control-rate conversion: 30 Hz recordings to 6 Hz training data, composing relative actions exactly.

The simulator (and the xArm's relative Cartesian moves) apply an action (dx, dy, dz, dyaw) in the frame of
the current target yaw: p <- p + R(yaw) [dx, dy], z <- z + dz, yaw <- yaw + dyaw. Composing K such moves
taken from yaw 0 gives one move in the first move's frame:

  [dx, dy] = sum_k R(c_k) [dx_k, dy_k],  c_k = dyaw_0 + ... + dyaw_{k-1};   dz = sum dz_k;   dyaw = sum dyaw_k

Absolute dimensions (the gripper command) take the last value of the group: that is the command in force
when the group ends.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from vital_jax.data.errors import DatasetError
from vital_jax.data.format import DatasetWriter, iter_episodes, read_metadata
from vital_jax.spaces import heading_to_world


def compose_actions(actions: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """Composes (K, A) consecutive actions into one (A,) action; `relative` bool (A,) marks delta dims."""
    actions = np.asarray(actions, np.float64)
    yaw_before = np.concatenate([[0.0], np.cumsum(actions[:-1, 3])])
    composed = actions[-1].copy()
    composed[:2] = [np.sum(v) for v in heading_to_world(actions[:, 0], actions[:, 1], yaw_before)]
    composed[2:4] = actions[:, 2:4].sum(0)
    extra = np.asarray(relative[4:], bool)
    composed[4:][extra] = actions[:, 4:][:, extra].sum(0)
    return composed


def subsample_episode(episode: dict[str, np.ndarray], factor: int, relative: np.ndarray) -> dict:
    """Keeps every `factor`-th observation; action k composes the recorded actions k*factor .. k*factor+factor-1.

    The last group may be shorter (the episode ends inside it); its composed action still ends where the
    recording ended. Per-step arrays (the time axis first) are subsampled; the rest is copied.
    """
    length = episode["actions"].shape[0]
    kept = np.arange(0, length, factor)
    out = {}
    for name, value in episode.items():
        per_step = value.ndim > 0 and value.shape[0] == length and name != "tactile_baseline"
        out[name] = value[kept] if per_step else value
    out["actions"] = np.stack([compose_actions(episode["actions"][k: k + factor], relative)
                               for k in kept]).astype(np.float32)
    return out


def subsample_dataset(source: Path, out: Path, control_hz: float) -> dict:
    """Writes the dataset at `source`, resampled to `control_hz` (an integer divisor of its rate), to `out`."""
    metadata = read_metadata(source)
    ratio = metadata["control_hz"] / control_hz
    factor = int(round(ratio))
    if factor < 1 or abs(ratio - factor) > 1e-9:
        raise DatasetError(f"{source}: control_hz {metadata['control_hz']} is not an integer multiple of "
                           f"{control_hz}")
    relative = np.asarray(metadata["action_relative"], bool)
    scale = np.where(relative, factor, 1.0)
    new = {k: v for k, v in metadata.items() if k not in ("episodes", "format_version")}
    new.update(control_hz=control_hz, source={"subsampled_from": str(source), "factor": factor,
                                              "original": metadata["source"]},
               action_low=(np.asarray(metadata["action_low"]) * scale).tolist(),
               action_high=(np.asarray(metadata["action_high"]) * scale).tolist())
    if "env" in new:  # the recording's EnvConfig, at the new rate
        new["env"] = {**new["env"], "control_hz": control_hz}
    writer = DatasetWriter(out, new)
    for episode in iter_episodes(source, metadata):
        resampled = subsample_episode(episode, factor, relative)
        writer.add({**{k: v for k, v in resampled.items() if not k.startswith("privileged_")},
                    "privileged": {k[len("privileged_"):]: v for k, v in resampled.items()
                                   if k.startswith("privileged_")}})
    return writer.close()
