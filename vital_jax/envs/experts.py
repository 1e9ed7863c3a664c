"""Scripted demonstrators that read the privileged state and act like a teleoperator.

Each expert is a pure function `act(obs, expert_state) -> (action, expert_state)` on one world (vmap it),
producing the same relative EE actions a policy produces. Teleoperation is imitated with three habits:
per-step Gaussian jitter, an episode-wide gain above or below 1 (small overshoots and undershoots), and
brief hesitations (a few steps of no motion, started at random). Experts are meant to run at 30 Hz.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from vital_jax import spaces
from vital_jax.envs.core import VisuotactileEnv


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    """Teleoperation habits. Lengths in metres.

    jitter_std: per-step Gaussian noise on the translation command.
    gain_range: the episode's gain on the corrective motion is uniform in this range (>1: overshoots).
    align_range: the lateral error (m) at which the operator judges the tool aligned and starts to descend,
      uniform per episode; above the task's clearance the tool lands on the rim first and is slid in by
      feel (this is where the tactile signal comes from).
    hesitation_prob: probability per step of starting a hesitation of 3 to `hesitation_steps` steps.
    """

    jitter_std: float = 0.0002
    gain_range: tuple[float, float] = (0.8, 1.3)
    hesitation_prob: float = 0.015
    hesitation_steps: int = 8
    align_range: tuple[float, float] = (0.0003, 0.0015)


@struct.dataclass
class ExpertState:
    rng: jax.Array
    gain: jax.Array
    align: jax.Array  # lateral error judged as aligned, m
    pause: jax.Array  # steps of hesitation left
    phase: jax.Array  # task-specific progress (pick: approach, descend, close, lift)
    timer: jax.Array  # steps spent in the phase


def init(rng: jax.Array, config: ExpertConfig = ExpertConfig()) -> ExpertState:
    rng, k_gain, k_align = jax.random.split(rng, 3)
    gain = jax.random.uniform(k_gain, (), minval=config.gain_range[0], maxval=config.gain_range[1])
    align = jax.random.uniform(k_align, (), minval=config.align_range[0], maxval=config.align_range[1])
    zero = jnp.array(0, jnp.int32)
    return ExpertState(rng=rng, gain=gain, align=align, pause=zero, phase=zero, timer=zero)


def _max_step(env: VisuotactileEnv) -> float:
    """The largest translation (m) one action of env may ask for, per axis."""
    c = env.config
    return float(spaces.step_limits(c.max_speed, c.max_yaw_speed, c.control_hz)[0])


def _to_heading(xyz: jax.Array, yaw: jax.Array) -> jax.Array:
    """(3,): a world-frame translation (x, y, z) in the heading frame of a hand at `yaw` (z is unchanged)."""
    return jnp.array([*spaces.world_to_heading(xyz[0], xyz[1], yaw), xyz[2]])


def _teleop(action_xyz: jax.Array, dyaw: jax.Array, yaw: jax.Array, state: ExpertState, config: ExpertConfig,
            limit: float):
    """Applies gain, jitter and hesitation to a world-frame translation; returns the heading-frame action (4,),
    each translation clipped to `limit` (m) so that the recorded action is the executed one."""
    rng, k_noise, k_start, k_len = jax.random.split(state.rng, 4)
    start = (state.pause == 0) & (jax.random.uniform(k_start) < config.hesitation_prob)
    pause = jnp.where(start, jax.random.randint(k_len, (), 3, config.hesitation_steps + 1), state.pause)
    moving = pause == 0
    xyz = state.gain * action_xyz + config.jitter_std * jax.random.normal(k_noise, (3,))
    action = jnp.concatenate([jnp.clip(_to_heading(xyz, yaw), -limit, limit), dyaw[None]]) * moving
    return action, state.replace(rng=rng, pause=jnp.maximum(pause - 1, 0))


def insertion_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Aligns the tool over the hole by eye, descends, and, when the skin feels the rim, stops pushing and
    slides the tool sideways until it drops in; then pushes it home and keeps pressing (3 mm past the floor,
    hesitations included: the target stays ahead of the blocked hand) through the task's hold (USB, plug,
    key)."""
    step = _max_step(env)
    feel = 5.0 * env.config.tactile.noise_std  # µT: a touch the operator notices
    depth = env.task.depth

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        tip, bottom, ee = p["tool_pos"], p["goal_pos"], p["ee_pose"]
        entrance_z = bottom[2] + depth
        xy_err = bottom[:2] - tip[:2]
        aligned = jnp.linalg.norm(xy_err) < state.align
        touching = jnp.max(jnp.abs(obs["tactile"])) > feel
        # Hover 6 mm above the entrance until aligned, then go down to (and press 3 mm past) the bottom.
        z_goal = jnp.where(aligned | (tip[2] < entrance_z), bottom[2] - 0.003, entrance_z + 0.006)
        near = tip[2] < entrance_z + 0.01
        z_cmd = jnp.clip(z_goal - tip[2], -jnp.where(near, 0.4 * step, step), step)
        # Descending, the operator holds x-y still; feeling the rim, they stop pushing and slide.
        rim = touching & (tip[2] > entrance_z - 0.002)
        xy_gain = jnp.where(aligned & ~rim, 0.0, 0.7)
        z_cmd = jnp.where(rim, 0.0, z_cmd)
        xyz = jnp.concatenate([jnp.clip(xy_gain * xy_err, -step, step), z_cmd[None]])
        dyaw = jnp.clip(-0.5 * ee[3], -0.02, 0.02)
        return _teleop(xyz, dyaw, ee[3], state, config, step)

    return act


def card_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Lines the card up over the slot's start, lowers it until its edge is 2 mm above the floor (by feel
    when it touches first), then swipes it along the slot at a steady pace inside the reader's window."""
    step = _max_step(env)
    task = env.task
    swipe_step = 0.6 * task.speed_window[0] / env.config.control_hz + 0.4 * task.speed_window[1] / env.config.control_hz

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        stripe, goal, ee = p["tool_pos"], p["goal_pos"], p["ee_pose"]
        target_z = goal[2]  # mid read zone
        start_x = goal[0] - 2 * task.half_length - 0.02  # the whole stripe before the head
        y_err = goal[1] - stripe[1]
        lined_up = (jnp.abs(y_err) < 0.6 * state.align) & (jnp.abs(ee[3]) < 0.01)
        # Phase 0: above the slot start; 1: lower into the slot; 2: swipe.
        x_goal = jnp.where(state.phase < 2, start_x, goal[0] + 0.03)
        z_goal = jnp.where(state.phase == 0, target_z + 0.02, target_z)
        x_cmd = jnp.where(state.phase < 2, jnp.clip(0.7 * (x_goal - stripe[0]), -step, step), swipe_step)
        z_cmd = jnp.clip(z_goal - stripe[2], -0.5 * step, step)
        y_cmd = jnp.clip(0.7 * y_err, -step, step) * (state.phase < 2)
        xyz = jnp.stack([x_cmd, y_cmd, z_cmd])
        advance = jnp.select([state.phase == 0, state.phase == 1],
                             [lined_up & (jnp.abs(start_x - stripe[0]) < 0.003),
                              jnp.abs(target_z - stripe[2]) < 0.0015], False)
        dyaw = jnp.clip(-0.5 * ee[3], -0.02, 0.02)
        action, state = _teleop(xyz, dyaw, ee[3], state, config, step)
        # The swipe is one smooth stroke: no hesitation or gain once it has started.
        action = jnp.where(state.phase == 2, jnp.concatenate([_to_heading(xyz, ee[3]), dyaw[None]]), action)
        state = state.replace(phase=state.phase + advance, timer=jnp.where(advance, 0, state.timer + 1))
        return action, state

    return act


def pick_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Opens, aligns over the block, descends to grasp height, closes, waits, lifts."""
    step = _max_step(env)
    pad_below_ee = env.offset_below_ee("hand/skin_pad")  # the pads' centres, 6.9 cm below the ee site
    close_steps = int(0.5 * env.config.control_hz)

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        block, goal, ee = p["tool_pos"], p["goal_pos"], p["ee_pose"]
        pads = ee[:3] - jnp.array([0.0, 0.0, pad_below_ee])
        xy_err = block[:2] - pads[:2]
        hover_z = block[2] + 0.04
        z_goal = jnp.select([state.phase == 0, state.phase <= 2], [hover_z, block[2]], goal[2] + 0.01)
        xy_gain = jnp.where(state.phase <= 1, 0.7, 0.0)
        xyz = jnp.concatenate([jnp.clip(xy_gain * xy_err, -step, step),
                               jnp.clip(z_goal - pads[2], -step, step)[None]])
        xyz = jnp.where(state.phase == 2, jnp.zeros(3), xyz)
        advance = jnp.select(
            [state.phase == 0, state.phase == 1, state.phase == 2],
            [(jnp.linalg.norm(xy_err) < 0.002) & (jnp.abs(hover_z - pads[2]) < 0.01),
             jnp.abs(block[2] - pads[2]) < 0.002, state.timer >= close_steps], False)
        dyaw = jnp.clip(-0.5 * ee[3], -0.02, 0.02)
        action, state = _teleop(xyz, dyaw, ee[3], state, config, step)
        gripper = (state.phase >= 2).astype(jnp.float32)
        state = state.replace(phase=state.phase + advance, timer=jnp.where(advance, 0, state.timer + 1))
        return jnp.concatenate([action, gripper[None]]), state

    return act


EXPERTS = {"usb": insertion_expert, "plug": insertion_expert, "key": insertion_expert, "card": card_expert,
           "pick": pick_expert}


def make_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Returns the one-world expert policy of env's task."""
    return EXPERTS[env.task.name](env, config)
