"""Scripted demonstrators that act like a teleoperator: by eye to within a millimetre or two, then by feel.

Each expert is a pure function `act(obs, expert_state) -> (action, expert_state)` on one world (vmap it),
producing the same relative EE actions a policy produces. Teleoperation is imitated with three habits:
per-step Gaussian jitter, an episode-wide gain above or below 1 (small overshoots and undershoots), and
brief hesitations (a few decisions of no motion, started at random); a fourth, a reaction time between an
insertion's first touch and the operator acting on it, is measured and off by default. Experts
record at 30 Hz and decide at `ExpertConfig.decision_hz` (30 Hz by default; each decision is executed in
equal parts over the control steps until the next, `make_expert`).

What an expert knows. Its own tool and hand (the tool point and the hand's pose, as an operator sees and
feels them) and the skin's readings. Of the target, only a visual estimate: the true hole (or slot) plus an
error drawn once per episode, `ExpertConfig.estimate_std` per axis (what the wrist camera tells of a hole
in a faceplate that varies in its housing, before the tool covers it, or across a card reader's case of a
slot module that varies in it). The last millimetres are found by touch: the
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
    hesitation_prob: probability per decision of starting a hesitation; hesitation_range: its length, the
      first to the last number of decisions (3-8 at 30 Hz: 0.1-0.27 s).
    estimate_std: per-axis std (m) of the visual estimate of the hole's position, one draw an episode;
      estimate_yaw_std: the same for its yaw (rad). The card expert uses estimate_std across the reader's
      slot, whose module sits anywhere within +-3 mm across its case (card_reader.xml), and no error in the
      slot's height or along it (both are fixed in the case the eye sees).
    press_uT: the strongest tactile channel the operator holds while searching on a rim (µT; 25 µT is about
      1 N at the tool's tip on the skin's calibration, 70 µT 3 N, tests/test_tactile.py). Light because
      the rim's friction twists the tool in the grasp, about the pad normal (assets/hand.xml): at 3 N the
      tool stuck and trailed the hand by 2-4 mm and the spiral search found a hole 1.5 mm away in 12 s or
      not at all; at 1 N it trails by about 0.5 mm in y and up to 1.6 mm in x.
    seat_uT: held while pushing a tool home, 150 µT (about 6 N): below the reading at which the skin's
      shear joint reaches its stop (about 150-240 µT), so that the push is regulated by feel and not by the
      controller's 36 N cap, which a tool slightly off the axis could be wedged into the hole's wall with.
    wall_uT: the card's press on its guiding wall (and on a wall top while searching), µT.
    spiral_pitch: distance between the turns of the search spiral, in units of the task's clearance: 2, so
      that the spiral passes within the clearance of every point it covers; spiral_speed: the hand's speed on
      it, m/s (15 mm/s: 2.5 mm a 6 Hz policy step; a 3.5 mm landing error is covered in about 3 s on usb).
    decision_hz: how often the operator decides (Hz), 30 (every control step of the recording). At 6 Hz, the
      policies' rate, a 30 Hz recording subsampled to 6 Hz holds at each kept frame exactly the decision
      taken from it, so every correction it shows is one a 6 Hz policy can make. Measured
      (docs/results/expert_decision_rate.json, README "Demonstrations"): the 30 Hz rules executed at 6 Hz
      succeed in 13-16 of 50 on the insertions, against 44-49 at 30 Hz; deciding at 6 Hz (with spiral_speed
      0.008, hesitation_prob 0.07, hesitation_range (1, 2)) the experts succeed in 27-42 of 50, but
      ViTaL-BC cloned from such usb demonstrations succeeded in 2, 3 and 5 of 50 (seeds 0-2; seed 0's first
      touch 10 mm off, median) where the 30 Hz demonstrations' gave 10, 5 and 4. So the default stays 30 Hz.
    reaction_range: how long (s) the insertion operator goes on descending after the skin first feels the
      target, uniform per episode: the time to notice a touch and act on it. The paper's operators teleoperate
      in VR (OpenTeach) with no haptic feedback, so they notice a contact by eye — the hand stops, the tool
      deflects — about a visual reaction time (0.2-0.25 s) after it, plus the teleoperation loop's latency;
      an operator who reacts within one 30 Hz decision is one no person is. Why it matters to what is
      learned: a 6 Hz policy cannot stop within its step either (a 1.5 mm descent step that meets the rim
      early becomes lead, up to the controller's 36 N), and demonstrations that never land hard never show
      what to do on a rim pressed at the skin's stop — where they press that hard only pushing a tool home,
      and hold still. Measured, not kept (docs/results/expert_reaction_usb.json, README "Demonstrations"):
      at (0.15, 0.35) s the usb demonstrations show 42 steps on a rim above 100 µT, lifting (none before),
      the expert succeeds in 32 of 38 attempts (32 of 33), and ViTaL-BC cloned from them in 5, 3 and 0 of 50
      (seeds 0-2) against 10, 5 and 4. The default (0, 0): the operator reacts at the next decision, and
      the demonstrations are those of the experts before this field, bit for bit.
    press_step: the largest move of the press by touch in one decision (m): down at half of it while the skin
      feels nothing, up at a quarter. 2 mm, the 30 Hz step; kept at 2 mm when deciding at 6 Hz: on a stiff
      contact, where 1 N is a few hundredths of a millimetre of the controller's lead, a step that grew
      with the decision's length would overshoot from lifting off to the controller's force cap.

    Why the estimate is 1.75 mm: it is what the policy's eye can know. At 64 px the USB hole covers 2-6
    pixels at 15-30 mm and the plug's and key's 0-2 (docs/results/occlusion.json); what the camera does see
    is the housing, in which the faceplate sits anywhere within +-3 mm (`Task.target_jitter`): a uniform
    error of std 3 / sqrt(3) = 1.73 mm per axis. Demonstrations that land better than their learner can
    (1.25 mm gave first touches 1.4 mm off, median, against the cloned policy's 4.6 mm,
    docs/results/landing_usb.json) never show the search from where the learner lands.
    """

    jitter_std: float = 0.0002
    gain_range: tuple[float, float] = (0.8, 1.3)
    hesitation_prob: float = 0.015
    hesitation_range: tuple[int, int] = (3, 8)
    align_range: tuple[float, float] = (0.0003, 0.0015)
    estimate_std: float = 0.00175
    estimate_yaw_std: float = 0.01
    press_uT: float = 25.0
    wall_uT: float = 80.0
    seat_uT: float = 150.0
    spiral_pitch: float = 2.0
    spiral_speed: float = 0.015
    decision_hz: float = 30.0
    press_step: float = 0.002
    reaction_range: tuple[float, float] = (0.0, 0.0)


@struct.dataclass
class ExpertState:
    rng: jax.Array
    gain: jax.Array
    align: jax.Array  # lateral error judged as aligned, m
    pause: jax.Array  # decisions of hesitation left
    phase: jax.Array  # task-specific progress (pick: approach, descend, close, lift)
    timer: jax.Array  # decisions spent in the phase
    estimate_error: jax.Array  # (4,): the visual estimate's error this episode (x, y, z, yaw) in units of its std
    anchor: jax.Array  # (3,): where the search started (m, world frame): the tool point (insertion), the hand (card)
    tick: jax.Array  # control steps since the episode began (a decision at every decision_hz period)
    held: jax.Array  # (5,): the part of the last decision each control step executes (the first A values)
    reaction: jax.Array  # s: this episode's delay between a first touch and acting on it (insertion)
    felt: jax.Array  # decisions since the skin first felt the target while descending (0: not yet)


def init(rng: jax.Array, config: ExpertConfig = ExpertConfig()) -> ExpertState:
    rng, k_gain, k_align, k_estimate = jax.random.split(rng, 4)
    gain = jax.random.uniform(k_gain, (), minval=config.gain_range[0], maxval=config.gain_range[1])
    align = jax.random.uniform(k_align, (), minval=config.align_range[0], maxval=config.align_range[1])
    # Drawn from the estimate's key folded, so that the draws above stay those of the experts before it.
    reaction = jax.random.uniform(jax.random.fold_in(k_estimate, 1), (), minval=config.reaction_range[0],
                                  maxval=config.reaction_range[1])
    zero = jnp.array(0, jnp.int32)
    return ExpertState(rng=rng, gain=gain, align=align, pause=zero, phase=zero, timer=zero,
                       estimate_error=jax.random.normal(k_estimate, (4,)), anchor=jnp.zeros(3), tick=zero,
                       held=jnp.zeros(5), reaction=reaction, felt=zero)


def _step_limits(env: VisuotactileEnv, hz: float):
    """The largest |dx|, |dy|, |dz| (m) and |dyaw| (rad) env executes in one decision at `hz`."""
    c = env.config
    return spaces.step_limits(c.max_speed, c.max_yaw_speed, hz)


def _max_step(env: VisuotactileEnv, hz: float) -> float:
    """The largest translation (m) one decision at `hz` may ask for, per axis."""
    return float(_step_limits(env, hz)[0])


def _turn(env: VisuotactileEnv, hz: float, yaw_error: jax.Array) -> jax.Array:
    """dyaw (rad) that turns the hand half of `yaw_error` a decision, within what env executes in one (so
    that the recorded action is the executed one)."""
    limit = float(_step_limits(env, hz)[3])
    return jnp.clip(0.5 * yaw_error, -limit, limit)


def _to_heading(xyz: jax.Array, yaw: jax.Array) -> jax.Array:
    """(3,): a world-frame translation (x, y, z) in the heading frame of a hand at `yaw` (z is unchanged)."""
    return jnp.array([*spaces.world_to_heading(xyz[0], xyz[1], yaw), xyz[2]])


def _teleop(action_xyz: jax.Array, dyaw: jax.Array, yaw: jax.Array, state: ExpertState, config: ExpertConfig,
            limit: float):
    """Applies gain, jitter and hesitation to a world-frame translation; returns the heading-frame action (4,),
    each translation clipped to `limit` (m) so that the recorded action is the executed one."""
    rng, k_noise, k_start, k_len = jax.random.split(state.rng, 4)
    start = (state.pause == 0) & (jax.random.uniform(k_start) < config.hesitation_prob)
    first, last = config.hesitation_range
    pause = jnp.where(start, jax.random.randint(k_len, (), first, last + 1), state.pause)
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


def spiral_at(arc: jax.Array, pitch: float) -> jax.Array:
    """(2,): the point (m, from the centre) `arc` m along an Archimedean spiral r = pitch theta / (2 pi) run
    counter-clockwise from its centre (its arc length is pitch theta^2 / (4 pi))."""
    theta = jnp.sqrt(4.0 * jnp.pi * arc / pitch)
    return pitch * theta / (2.0 * jnp.pi) * jnp.array([jnp.cos(theta), jnp.sin(theta)])


def spiral_step(offset: jax.Array, pitch: float, ds: float) -> jax.Array:
    """(2,): the move (m) from `offset` (m, from the centre) to the point `ds` m further along the spiral of
    `spiral_at`: the angle advances by ds / r and the radius by pitch ds / (2 pi r). A move to a point on the
    spiral, not along its tangent, so that repeated steps do not drift outward; and a function of where the
    hand is, not of time, so that a policy remembering its moves since the touch
    (`spaces.touch_memory_update`) can reproduce it. Within half a pitch of the centre it heads out along +x."""
    r = jnp.linalg.norm(offset)
    safe = jnp.maximum(r, 0.5 * pitch)
    angle = jnp.arctan2(offset[1], offset[0]) + ds / safe
    on_spiral = (safe + pitch * ds / (2.0 * jnp.pi * safe)) * jnp.array([jnp.cos(angle), jnp.sin(angle)]) - offset
    return jnp.where(r > 0.5 * pitch, on_spiral, jnp.array([ds, 0.0]))


def _steady(xyz: jax.Array, dyaw: jax.Array, yaw: jax.Array, limit: float) -> jax.Array:
    """The heading-frame action (4,) of a world-frame translation without teleoperation habits (a steady
    stroke or press), each translation clipped to `limit` (m)."""
    return jnp.concatenate([jnp.clip(_to_heading(xyz, yaw), -limit, limit), dyaw[None]])


def insertion_expert(env: VisuotactileEnv, config: ExpertConfig, hz: float):
    """Finds the hole by eye to a millimetre or two, and the rest of the way by feel (USB, plug, key).

    Phases: 0, above the estimated hole, 6 mm over its entrance, turning the hand to its estimated yaw; once
    judged aligned, 1, descend slowly until the skin feels something and for the episode's reaction time
    after (`ExpertConfig.reaction_range`, none by default); touching high (near the estimated
    entrance) means the rim: 2, press by touch (hold the strongest channel at `press_uT`: move down when it
    reads less, up when more) and search on a spiral about where it landed, until the tool has sunk
    below the rim it landed on — it dropped into the hole — then 3, push it home by touch
    (`seat_uT`) through the task's hold. Touching low (the tool went straight in) also goes to 3; pushing
    home but stopped high, pressing as on a rim, goes back to 2. The spiral (`spiral_step`) is steered by
    the touch memory, the hand's commanded moves since the first touch; past 3 stds of the estimate's
    radial error it heads back to where it landed and starts again.
    """
    step = _max_step(env, hz)
    feel = _feel(env)
    depth, dt = env.task.depth, 1.0 / hz
    pitch = config.spiral_pitch * env.task.clearance
    # The spiral starts again from the landing once it has covered 3 stds of the estimate's radial error.
    radius = 3.0 * config.estimate_std * 2**0.5
    # The tool fell in: its point is 1 mm below the rim it landed on (stiff contacts let it sink under 0.1 mm
    # into a rim); it is back on a rim when it is within half of that of the rim's height and pressing.
    sunk = 0.001

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        tip, ee = p["tool_pos"], p["ee_pose"]
        seen = p["goal_pos"] + config.estimate_std * state.estimate_error[:3]  # the hole's bottom, as seen
        seen_yaw = p["goal_yaw"] + config.estimate_yaw_std * state.estimate_error[3]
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
        # The search: a spiral about where the skin first felt the rim, pressing by touch. Steered by the touch
        # memory (the heading-frame moves commanded since that touch, spaces.touch_memory_update): what a policy
        # has, and the hand's commanded path, which a tool dragging on the rim cannot bend. Past `radius`, back.
        offset = obs["touch"][1:3]
        lateral = jnp.where(jnp.linalg.norm(offset) < radius, spiral_step(offset, pitch, config.spiral_speed * dt),
                            -offset)
        # Slide only while the skin feels the rim: when it unloads the tool is dropping in (or lifted off), and
        # dragging it sideways then would wedge it against the hole's wall.
        search = jnp.concatenate([jnp.clip(lateral, -step, step) * touching,
                                  _press(config.press_step, reading, config.press_uT)[None]])
        seat_xyz = jnp.zeros(3).at[2].set(_press(config.press_step, reading, config.seat_uT))
        xyz = jnp.where(phase <= 1, approach_xyz, seat_xyz)
        dyaw = _turn(env, hz, seen_yaw - ee[3])
        action, new = _teleop(xyz, dyaw, ee[3], state, config, step)
        # The search and the push are steady: no gain or hesitation (a person pressing holds still).
        action = jnp.select([phase == 2, phase == 3], [jnp.concatenate([search, dyaw[None]]),
                                                        _steady(xyz, dyaw, ee[3], step)], action)
        rim = touching & (tip[2] > entrance_z - 0.5 * depth)
        # Pushing home but stopped high, pressing as on a rim: the drop was a false one; search again.
        on_rim = (reading > config.press_uT) & (tip[2] > state.anchor[2] - 0.5 * sunk)
        # Descending, the operator acts on a touch only its reaction time after the skin first felt it.
        reacted = state.felt >= jnp.round(state.reaction * hz)
        advance_to = jnp.select(
            [(phase == 0) & aligned, (phase == 1) & rim & reacted, (phase == 1) & touching & reacted,
             (phase == 2) & (tip[2] < state.anchor[2] - sunk), (phase == 3) & on_rim],
            [1, 2, 3, 3, 2], phase)
        changed = advance_to != phase
        anchor = jnp.where((advance_to == 2) & changed, tip, state.anchor)
        felt = jnp.where((advance_to == 1) & (touching | (state.felt > 0)), state.felt + 1, 0)
        return action, new.replace(phase=advance_to, timer=jnp.where(changed, 0, state.timer + 1), anchor=anchor,
                                   felt=felt)

    return act


CARD_SEARCH_SPEED = 0.02  # m/s: the card's search across its slot


def card_expert(env: VisuotactileEnv, config: ExpertConfig, hz: float):
    """Lines the card up by eye over the slot's start, lowers it into the slot and swipes it along at a steady
    pace inside the reader's window, pressed by feel against the head's wall (the guiding wall).

    Phases: 0, above the slot's start at the estimated slot; 1, lower until the stripe is mid read zone;
    touching first, high (the card's edge on a wall top, as an estimate off by more than the 0.37 mm
    clearance puts it), 3: press by touch and search across the slot (the y of the search spiral) until the
    card drops in, then back to 1; 2, the swipe: x at a steady pace, y pressing the card towards the head's
    wall until the skin reads `wall_uT`, which it also presses a wall top with while searching (a card
    slides freely on its edge: no twist to fear, unlike a tool dragged on a rim).
    """
    step = _max_step(env, hz)
    task = env.task
    feel = _feel(env)
    dt = 1.0 / hz
    pitch = config.spiral_pitch * 0.00037  # the card's clearance per side in the slot
    sunk, unloaded = 0.002, 0.5 * config.wall_uT  # dropped in: the hand 2 mm lower, the skin unloaded
    swipe_step = (0.6 * task.speed_window[0] + 0.4 * task.speed_window[1]) / hz

    def act(obs, state: ExpertState):
        p = obs["privileged"]
        stripe, ee = p["tool_pos"], p["ee_pose"]
        # The slot's place across the case (y) is known to the eye's estimate; its height and the head's place
        # along it are the case's, which the eye sees whole.
        seen = p["goal_pos"].at[1].add(config.estimate_std * state.estimate_error[1])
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
        search_y = state.anchor[1] + spiral_at(CARD_SEARCH_SPEED * elapsed, pitch)[1]
        y_cmd = jnp.select([phase <= 1, phase == 3, phase == 4],
                           [jnp.clip(0.7 * y_err, -step, step), jnp.clip(search_y - ee[1], -step, step), 0.0],
                           jnp.clip(0.05 * step * (config.wall_uT - reading) / config.wall_uT, 0.0, 0.05 * step))
        z_cmd = jnp.where(phase == 3, _press(config.press_step, reading, config.wall_uT), z_cmd)
        xyz = jnp.stack([x_cmd, y_cmd, z_cmd])
        dyaw = _turn(env, hz, -ee[3])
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


def pick_expert(env: VisuotactileEnv, config: ExpertConfig, hz: float):
    """Opens, aligns over the block, descends to grasp height, closes, waits, lifts."""
    step = _max_step(env, hz)
    pad_below_ee = env.offset_below_ee("hand/skin_pad")  # the pads' centres, 6.9 cm below the ee site
    close_steps = int(0.5 * hz)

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
        dyaw = _turn(env, hz, -ee[3])
        action, state = _teleop(xyz, dyaw, ee[3], state, config, step)
        gripper = (state.phase >= 2).astype(jnp.float32)
        state = state.replace(phase=state.phase + advance, timer=jnp.where(advance, 0, state.timer + 1))
        return jnp.concatenate([action, gripper[None]]), state

    return act


EXPERTS = {"usb": insertion_expert, "plug": insertion_expert, "key": insertion_expert, "card": card_expert,
           "pick": pick_expert}


def make_expert(env: VisuotactileEnv, config: ExpertConfig = ExpertConfig()):
    """Returns the one-world expert policy of env's task, `(obs, ExpertState) -> (action, ExpertState)` at
    env's control rate. It decides at `config.decision_hz` (on the episode's first step and every
    control_hz / decision_hz steps after) and executes each decision in equal parts, the gripper's command
    held, over the steps until the next: the parts compose back into the decision (`data.rate`; exactly,
    but for the yaw turned within it), and an env at the decision rate executes each decision as it is."""
    ratio = env.config.control_hz / config.decision_hz
    if ratio < 1 or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(f"the expert decides at decision_hz={config.decision_hz}, which must divide env's "
                         f"control_hz={env.config.control_hz}")
    ratio = int(round(ratio))
    decide = EXPERTS[env.task.name](env, config, config.decision_hz)
    size = env.action_size
    # The translations and the yaw are relative and split into equal parts; the gripper is a command, held.
    scale = jnp.array([1.0 / ratio] * 4 + [1.0] * (size - 4))

    def act(obs, state: ExpertState):
        now = state.tick % ratio == 0
        # Decided at every step and kept on decision steps: under vmap a branch would run both sides anyway.
        action, decided = decide(obs, state)
        state = jax.tree.map(lambda new, old: jnp.where(now, new, old), decided, state)
        held = jnp.where(now, state.held.at[:size].set(action * scale), state.held)
        return held[:size], state.replace(tick=state.tick + 1, held=held)

    return act
