"""The robot's conventions, in one place and importable without the simulator.

Everything that the simulator, the datasets, the importer, reaching and the deploy bridge must agree on:

  * frames: actions are relative deltas in the end-effector *heading frame*, the base (world) frame turned
    by the hand's yaw about the base z axis; `heading_to_world` / `world_to_heading` rotate between them;
  * actions: names, units, which dims are relative, and the per-step limits at a control rate;
  * touch: one AnySkin reads [Bx, By, Bz] x 5 chips = 15 values in µT; each episode's baseline is the
    per-axis median of the first `BASELINE_READINGS` readings, taken with the skin free; the touch memory
    (`touch_memory_update`) is what a policy keeps of touch across steps: whether the skin has felt contact
    this episode, and how far the hand has been commanded since;
  * reward: a success bonus plus a dense term, minus the L1 distance of the task's tool point to its goal.

Functions take numpy or JAX arrays and answer in the same kind (jit- and vmap-able with JAX inputs).
Units: metres, radians, seconds, µT. The module imports numpy only (JAX when a JAX array comes in), so the
command lines that read its names start in a fraction of a second.
"""

from __future__ import annotations

import sys

import numpy as np

RELATIVE_ACTIONS = ("dx", "dy", "dz", "dyaw")  # the first four action dims, always relative, heading frame
ACTION_NAMES = (*RELATIVE_ACTIONS, "gripper")
ACTION_UNITS = ("m", "m", "m", "rad", "0 open .. 1 closed")
GRIPPER_RANGE = (0.0, 1.0)  # the absolute gripper command: 0 open .. 1 closed

TACTILE_CHIPS = 5
TACTILE_AXES = 3
TACTILE_DIM = TACTILE_AXES * TACTILE_CHIPS  # [Bx, By, Bz] of chip 0, then chip 1, ...
TACTILE_UNITS = "uT, baseline-subtracted, [Bx, By, Bz] x 5 chips"
BASELINE_READINGS = 5

TOUCH_MEMORY_NAMES = ("touched", "dx", "dy", "dz")
TOUCH_MEMORY_DIM = len(TOUCH_MEMORY_NAMES)
TOUCH_MEMORY_UNITS = "touched 0/1, then m in the heading frame"
# Contact: the strongest baseline-subtracted channel above 16 µT, 8 stds of the simulated skin's 2 µT noise
# (never a false touch in an episode; AnySkin's own noise is of that order) and about 0.2 N on the pad.
TOUCH_UT = 16.0
TOUCH_MEMORY_SCALE = 0.005  # m: policies read dx, dy, dz / TOUCH_MEMORY_SCALE (a search spans a few mm)


def _xp(*arrays):
    """jax.numpy when any input is a JAX array (or tracer), numpy otherwise. Without jax imported there is no
    JAX array, so nothing here imports it."""
    jax = sys.modules.get("jax")
    if jax is not None and any(isinstance(a, jax.Array) for a in arrays):
        return jax.numpy
    return np


def heading_to_world(dx, dy, yaw):
    """(x, y) in the base frame of a translation (dx, dy) given in the heading frame of a hand at `yaw` (rad)."""
    xp = _xp(dx, dy, yaw)
    cos, sin = xp.cos(yaw), xp.sin(yaw)
    return cos * dx - sin * dy, sin * dx + cos * dy


def world_to_heading(x, y, yaw):
    """(dx, dy) in the heading frame of a hand at `yaw` (rad) of a base-frame translation (x, y)."""
    xp = _xp(x, y, yaw)
    cos, sin = xp.cos(yaw), xp.sin(yaw)
    return cos * x + sin * y, -sin * x + cos * y


def step_limits(max_speed: float, max_yaw_speed: float, control_hz: float) -> np.ndarray:
    """float64 (4,): the largest |dx|, |dy|, |dz| (m) and |dyaw| (rad) one relative action may ask for at
    `control_hz`, from the largest speeds (m/s per axis, rad/s)."""
    if control_hz <= 0:
        raise ValueError(f"control_hz must be positive, got {control_hz}")
    return np.array([max_speed] * 3 + [max_yaw_speed], np.float64) / control_hz


def action_bounds(max_speed: float, max_yaw_speed: float, control_hz: float, action_dim: int):
    """(low, high) float64 (action_dim,): the per-step limits of the relative dims, then the gripper's range."""
    if action_dim not in (len(RELATIVE_ACTIONS), len(ACTION_NAMES)):
        raise ValueError(f"action_dim must be {len(RELATIVE_ACTIONS)} or {len(ACTION_NAMES)}, got {action_dim}")
    step = step_limits(max_speed, max_yaw_speed, control_hz)
    extra = action_dim - len(RELATIVE_ACTIONS)
    return (np.concatenate([-step, [GRIPPER_RANGE[0]] * extra]), np.concatenate([step, [GRIPPER_RANGE[1]] * extra]))


def action_spec(action_dim: int) -> dict:
    """Names, units and relative flags of an action of `action_dim` (4: no gripper, 5: with), as datasets and
    exports record them."""
    if action_dim not in (len(RELATIVE_ACTIONS), len(ACTION_NAMES)):
        raise ValueError(f"action_dim must be {len(RELATIVE_ACTIONS)} or {len(ACTION_NAMES)}, got {action_dim}")
    return {"action_names": list(ACTION_NAMES[:action_dim]), "action_units": list(ACTION_UNITS[:action_dim]),
            "action_relative": [True] * len(RELATIVE_ACTIONS) + [False] * (action_dim - len(RELATIVE_ACTIONS))}


def tactile_baseline(readings):
    """The per-axis median over the first axis of (BASELINE_READINGS, TACTILE_DIM) raw readings, µT."""
    return _xp(readings).median(readings, axis=0)


def touch_memory_update(memory, tactile, previous_action):
    """The touch memory (..., 4) at a new observation: `memory` at the previous one, `tactile` (..., 15) µT
    baseline-subtracted now, `previous_action` (..., A) the action executed in between (relative dims first).

    The memory is ``[touched, dx, dy, dz]``: touched is 1 from the first observation whose strongest channel
    exceeds `TOUCH_UT` to the episode's end; dx, dy, dz (m) sum the relative translations executed after that
    observation, as commanded (dead reckoning, so the simulator, the datasets and the robot bridge compute it
    from the same streams). They add heading-frame deltas without turning them by the yaw changes in between
    (a search barely turns the hand). An episode starts from ``touch_memory_update(zeros(4), tactile_0,
    zeros(A))``. This is the proprioception ViTaL's history-1 policy lacks and a search by feel needs: where
    the hand has gone since it first felt the target."""
    xp = _xp(memory, tactile, previous_action)
    touched = memory[..., :1]
    moved = memory[..., 1:] + touched * previous_action[..., :3]
    feels = (xp.max(xp.abs(tactile), axis=-1, keepdims=True) > TOUCH_UT).astype(moved.dtype)
    return xp.concatenate([xp.maximum(touched, feels), moved], axis=-1)


def episode_touch_memory(tactile: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """float32 (T, 4): the touch memory at every observation of an episode, from its tactile (T, 15) µT and
    actions (T, A) (action t taken at observation t), as a policy acting in it would have kept it."""
    tactile, actions = np.asarray(tactile, np.float32), np.asarray(actions, np.float32)
    if tactile.ndim != 2 or actions.ndim != 2 or len(tactile) != len(actions):
        raise ValueError(f"tactile (T, D) and actions (T, A) must share T, got {tactile.shape} and {actions.shape}")
    memory = np.zeros((len(tactile), TOUCH_MEMORY_DIM), np.float32)
    previous = (np.zeros(TOUCH_MEMORY_DIM, np.float32), np.zeros(actions.shape[1], np.float32))
    for t in range(len(tactile)):
        memory[t] = touch_memory_update(previous[0], tactile[t], previous[1])
        previous = (memory[t], actions[t])
    return memory


def reward_terms(tool_pos, goal_pos, success, success_bonus: float, dense_scale: float) -> dict:
    """{"reward_success", "reward_distance"}: success_bonus * success and -dense_scale * |tool - goal|_1 (m)
    over the last axis of tool_pos and goal_pos (..., 3). The reward is their sum."""
    xp = _xp(tool_pos, goal_pos, success)
    distance = xp.sum(xp.abs(tool_pos - goal_pos), axis=-1)
    return {"reward_success": success_bonus * success, "reward_distance": -dense_scale * distance}
