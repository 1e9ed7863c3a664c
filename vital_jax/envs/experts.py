"""Scripted demonstrators that act like a teleoperator: by eye to within a millimetre or two, then by feel.

Each expert is a pure function `act(obs, expert_state) -> (action, expert_state)` on one world (vmap it),
producing the same relative EE actions a policy produces. Teleoperation is imitated with three habits:
per-step Gaussian jitter, an episode-wide gain above or below 1 (small overshoots and undershoots), and
brief hesitations (a few steps of no motion, started at random). Experts are meant to run at 30 Hz.

What an expert knows. Its own tool and hand (the tool point and the hand's pose, as an operator sees and
feels them) and the skin's readings. Of the target, only a visual estimate: the true hole (or slot) plus an
error drawn once per episode, `ExpertConfig.estimate_std` per axis (about what the wrist camera resolves
before the tool covers the hole, docs/images/occlusion.png). The last millimetre is found by touch: the
insertion expert lands on the rim, presses gently by regulating what the skin reads, and searches in a
spiral until the tool drops in — the industrial peg-in-hole strategy; the card expert finds the slot and
its guiding wall by feel.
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
    estimate_std: per-axis std (m) of the visual estimate of the hole's (slot's) position, one draw an
      episode; estimate_yaw_std: the same for its yaw (rad).
    press_uT: the strongest tactile channel the operator holds while pressing on a rim or wall (µT; about
      3 N on the skin's calibration, tests/test_tactile.py); seat_uT: while pushing a tool home.
    spiral_pitch: distance between the turns of the search spiral, in units of the task's clearance: 2, so
      that the spiral passes within the clearance of every point it covers; spiral_speed: its speed, m/s.
    """

    jitter_std: float = 0.0002
    gain_range: tuple[float, float] = (0.8, 1.3)
    hesitation_prob: float = 0.015
    hesitation_steps: int = 8
    align_range: tuple[float, float] = (0.0003, 0.0015)
    estimate_std: float = 0.00125
    estimate_yaw_std: float = 0.01
    press_uT: float = 80.0
    seat_uT: float = 250.0
    spiral_pitch: float = 2.0
    spiral_speed: float = 0.02


@struct.dataclass
class ExpertState:
    rng: jax.Array
    gain: jax.Array
    align: jax.Array  # lateral error judged as aligned, m
    pause: jax.Array  # steps of hesitation left
    phase: jax.Array  # task-specific progress (pick: approach, descend, close, lift)
    timer: jax.Array  # steps spent in the phase
    estimate_error: jax.Array  # (4,): the visual estimate's error (x, y, z in m, yaw in rad) this episode
    anchor: jax.Array  # (3,): the hand's position where the search started (m, world frame)


def init(rng: jax.Array, config: ExpertConfig = ExpertConfig()) -> ExpertState:
    rng, k_gain, k_align, k_estimate = jax.random.split(rng, 4)
    gain = jax.random.uniform(k_gain, (), minval=config.gain_range[0], maxval=config.gain_range[1])
    align = jax.random.uniform(k_align, (), minval=config.align_range[0], maxval=config.align_range[1])
    std = jnp.array([config.estimate_std] * 3 + [config.estimate_yaw_std])
    zero = jnp.array(0, jnp.int32)
    return ExpertState(rng=rng, gain=gain, align=align, pause=zero, phase=zero, timer=zero,
                       estimate_error=std * jax.random.normal(k_estimate, (4,)), anchor=jnp.zeros(3))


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


def _feel(env: VisuotactileEnv) -> float:
    """µT: a touch the operator notices. The largest of 15 noisy channels passes 5 noise stds in about one
    reading of 2000 (a false touch every minute at 30 Hz); 8 stds, never."""
    return 8.0 * env.config.tactile.noise_std


def _press(step: float, reading: jax.Array, target: float) -> jax.Array:
    """dz (m) that holds the strongest tactile channel at `target` µT (down at up to half the top speed while
    the skin feels nothing: a tool sliding into its hole)."""
    return jnp.clip(0.5 * step * (reading - target) / target, -0.5 * step, 0.25 * step)


def spiral_point(elapsed: jax.Array, pitch: float, speed: float) -> jax.Array:
    """(2,): the point (m, from the spiral's centre) an Archimedean spiral r = pitch * theta / (2 pi), run at
    `speed` m/s from its centre, reaches after `elapsed` s (its arc length pitch theta^2 / (4 pi) = speed t)."""
    theta = jnp.sqrt(4.0 * jnp.pi * speed * elapsed / pitch)
    return pitch * theta / (2.0 * jnp.pi) * jnp.array([jnp.cos(theta), jnp.sin(theta)])


def _steady(xyz: jax.Array, dyaw: jax.Array, yaw: jax.Array, limit: float) -> jax.Array:
    """The heading-frame action (4,) of a world-frame translation without teleoperation habits (a steady
    stroke or press), each translation clipped to `limit` (m)."""
    return jnp.concatenate([jnp.clip(_to_heading(xyz, yaw), -limit, limit), dyaw[None]])


def insertion_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Finds the hole by eye to a millimetre or two, and the rest of the way by feel (USB, plug, key).

    Phases: 0, above the estimated hole, 6 mm over its entrance, turning the hand to its estimated yaw; once
    judged aligned, 1, descend slowly until the skin feels something; touching high (near the estimated
    entrance) means the rim: 2, press by touch (hold the strongest channel at `press_uT`: move down when it
    reads less, up when more) and search on a spiral about where it landed, until the hand has sunk
    past where it landed with the skin unloaded — the tool dropped into the hole — then 3, push it home by touch
    (`seat_uT`) through the task's hold. Touching low (the tool went straight in) also goes to 3; pushing
    home but stopped high, pressing as on a rim, goes back to 2. The spiral restarts from the landing once it
    has covered 3 stds of the estimate's error.
    """
    step = _max_step(env)
    feel = _feel(env)
    depth, dt = env.task.depth, 1.0 / env.config.control_hz
    pitch = config.spiral_pitch * env.task.clearance
    # The spiral starts again from the landing once it has covered 3 stds of the estimate's radial error.
    radius = 3.0 * config.estimate_std * 2**0.5
    spiral_seconds = jnp.pi * radius**2 / (pitch * config.spiral_speed)
    # The tool fell in: the hand has sunk past where it landed by more than the skin yields at the press (about
    # 1.5 mm at press_uT) while the skin has unloaded (the rim no longer carries the tool).
    sunk, unloaded = 0.002, 0.5 * config.press_uT

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        tip, ee = p["tool_pos"], p["ee_pose"]
        seen = p["goal_pos"] + state.estimate_error[:3]  # the hole's bottom as the operator sees it
        seen_yaw = p["goal_yaw"] + state.estimate_error[3]
        entrance_z = seen[2] + depth
        reading = jnp.max(jnp.abs(obs["tactile"]))
        touching = reading > feel
        xy_err = seen[:2] - tip[:2]
        aligned = (jnp.linalg.norm(xy_err) < state.align) & (jnp.abs(seen_yaw - ee[3]) < 0.01)
        phase = state.phase
        # Approach and descend by eye: hover 6 mm over the entrance, then go down (slowly near it).
        hover = jnp.clip(entrance_z + 0.006 - tip[2], -step, step)
        near = tip[2] < entrance_z + 0.01
        descend = -jnp.where(near, 0.15, 1.0) * step
        approach_xyz = jnp.concatenate([jnp.clip(0.7 * xy_err, -step, step),
                                        jnp.where(phase == 0, hover, descend)[None]])
        # The search: the hand on a spiral about where it landed (the hand's own path: a tool caught in the hole
        # cannot drag it away), pressing by touch. Centred on the landing, the spiral's phase is where the hand
        # has gone since it first felt the rim: what a policy's touch memory holds (spaces.touch_memory_update).
        elapsed = jnp.mod(state.timer.astype(jnp.float32) * dt, spiral_seconds)
        goal_xy = state.anchor[:2] + spiral_point(elapsed, pitch, config.spiral_speed)
        search_xyz = jnp.concatenate([jnp.clip(goal_xy - ee[:2], -step, step), _press(step, reading, config.press_uT)[None]])
        seat_xyz = jnp.zeros(3).at[2].set(_press(step, reading, config.seat_uT))
        xyz = jnp.select([phase <= 1, phase == 2], [approach_xyz, search_xyz], seat_xyz)
        dyaw = jnp.clip(0.5 * (seen_yaw - ee[3]), -0.02, 0.02)
        action, new = _teleop(xyz, dyaw, ee[3], state, config, step)
        # The search and the push are steady: no gain or hesitation (a person pressing holds still).
        action = jnp.where(phase >= 2, _steady(xyz, dyaw, ee[3], step), action)
        rim = touching & (tip[2] > entrance_z - 0.5 * depth)
        # Pushing home but stopped high, pressing as on a rim: the drop was a false one; search again.
        on_rim = (reading > config.press_uT) & (ee[2] > state.anchor[2] - 2 * sunk)
        advance_to = jnp.select(
            [(phase == 0) & aligned, (phase == 1) & rim, (phase == 1) & touching,
             (phase == 2) & (ee[2] < state.anchor[2] - sunk) & (reading < unloaded), (phase == 3) & on_rim],
            [1, 2, 3, 3, 2], phase)
        changed = advance_to != phase
        anchor = jnp.where((advance_to == 2) & changed, ee[:3], state.anchor)
        return action, new.replace(phase=advance_to, timer=jnp.where(changed, 0, state.timer + 1), anchor=anchor)

    return act


def card_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Lines the card up by eye over the slot's start, lowers it into the slot and swipes it along at a steady
    pace inside the reader's window, pressed by feel against the head's wall (the guiding wall).

    Phases: 0, above the slot's start at the estimated slot; 1, lower until the stripe is mid read zone;
    touching first, high (the card's edge on a wall top, as an estimate off by more than the 0.37 mm
    clearance puts it), 3: press by touch and search across the slot (the y of the search spiral) until the
    card drops in, then back to 1; 2, the swipe: x at a steady pace, y pressing the card towards the head's
    wall until the skin reads `press_uT`.
    """
    step = _max_step(env)
    task = env.task
    feel = _feel(env)
    dt = 1.0 / env.config.control_hz
    pitch = config.spiral_pitch * 0.00037  # the card's clearance per side in the slot
    sunk, unloaded = 0.002, 0.5 * config.press_uT  # as the insertion expert's drop
    swipe_step = 0.6 * task.speed_window[0] / env.config.control_hz + 0.4 * task.speed_window[1] / env.config.control_hz

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        stripe, ee = p["tool_pos"], p["ee_pose"]
        seen = p["goal_pos"] + state.estimate_error[:3]  # the slot (head y, read zone z) as the operator sees it
        reading = jnp.max(jnp.abs(obs["tactile"]))
        touching = reading > feel
        target_z = seen[2]  # mid read zone
        start_x = seen[0] - 2 * task.half_length - 0.02  # the whole stripe before the head
        phase = state.phase
        y_err = seen[1] - stripe[1]
        lined_up = (jnp.abs(y_err) < 0.6 * state.align) & (jnp.abs(ee[3]) < 0.01)
        x_goal = jnp.where(phase == 2, seen[0] + 0.03, start_x)
        z_goal = jnp.where(phase == 0, target_z + 0.02, target_z)
        x_cmd = jnp.where(phase == 2, swipe_step, jnp.clip(0.7 * (x_goal - stripe[0]), -step, step))
        z_cmd = jnp.clip(z_goal - stripe[2], -0.5 * step, step)
        # Across the slot: by eye before it, along the search's y on a wall top, pressing the head's wall after.
        elapsed = state.timer.astype(jnp.float32) * dt
        search_y = state.anchor[1] + spiral_point(elapsed, pitch, 0.5 * config.spiral_speed)[1]
        y_cmd = jnp.select([phase <= 1, phase == 3, phase == 4],
                           [jnp.clip(0.7 * y_err, -step, step), jnp.clip(search_y - ee[1], -step, step), 0.0],
                           jnp.clip(0.05 * step * (config.press_uT - reading) / config.press_uT, -0.05 * step,
                                    0.05 * step))
        z_cmd = jnp.where(phase == 3, _press(step, reading, config.press_uT), z_cmd)
        xyz = jnp.stack([x_cmd, y_cmd, z_cmd])
        dyaw = jnp.clip(-0.5 * ee[3], -0.02, 0.02)
        action, new = _teleop(xyz, dyaw, ee[3], state, config, step)
        # The swipe and the search are steady: no hesitation or gain.
        action = jnp.where(phase >= 2, _steady(xyz, dyaw, ee[3], step), action)
        on_wall = touching & (stripe[2] > target_z + 0.002)
        advance_to = jnp.select(
            [(phase == 0) & lined_up & (jnp.abs(start_x - stripe[0]) < 0.003), (phase == 1) & on_wall,
             ((phase == 1) | (phase == 4)) & (jnp.abs(target_z - stripe[2]) < 0.0015),
             (phase == 3) & (ee[2] < state.anchor[2] - sunk) & (reading < unloaded)],
            [1, 3, 2, 4], phase)
        changed = advance_to != phase
        anchor = jnp.where((advance_to == 3) & changed, ee[:3], state.anchor)
        return action, new.replace(phase=advance_to, timer=jnp.where(changed, 0, state.timer + 1), anchor=anchor)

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
