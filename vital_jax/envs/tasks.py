"""The tasks: what is in each world, where the hand starts, what success is.

A task is a small frozen object: its `WorldSpec`, its start region, two pure functions of the MJX data —
`privileged` (object and goal poses, for experts, rewards and critics) and `holds` (the success condition
holds in this state) — and `hold_seconds`, how long the condition must hold without a break to count as a
success. The env keeps that timer (`info["held_steps"]`); everything else (control, cameras, tactile, reward
shape) is shared by all tasks in `core.VisuotactileEnv`.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vital_jax.envs.names import TASKS
from vital_jax.envs.world import WorldSpec


def _tilt(xmat: jax.Array) -> jax.Array:
    """Angle (rad) between a body's z axis and the world's z axis, from its rotation matrix ((3, 3) or (9,))."""
    return jnp.arccos(jnp.clip(jnp.reshape(xmat, (3, 3))[2, 2], -1.0, 1.0))


def _yaw(xmat: jax.Array) -> jax.Array:
    """Yaw (rad) of a body about the world z axis, from its rotation matrix ((3, 3) or (9,))."""
    xmat = jnp.reshape(xmat, (3, 3))
    return jnp.arctan2(xmat[1, 0], xmat[0, 0])


@dataclasses.dataclass(frozen=True)
class Task:
    """Base of the tasks. Positions in metres, world frame; the table top is z = 0.

    Attributes:
      name: registry name.
      world: the MJCF composition (target, tool, contact pairs, scene hooks).
      target_body: the target's body, placed per world by a reset (a mocap body, or a free one).
      start_site: the hand point whose start region is given (a tool tip, or the pads for pick).
      start_offset: centre of that point's start region, relative to the target frame.
      start_half_extent: half sizes (x, y, z) of the start box around `start_offset`.
      episode_seconds: length of an episode from the local start region, s (a far start adds the reach's
        `Setting.reach_seconds`).
      start_yaw: half range (rad) of the random initial yaw.
      gripper_action: whether the action has a gripper command (5 values instead of 4).
      gripper_start: the initial gripper command, 0 = open, 1 = closed on the held tool.
      grip_width: thickness of the held tool between the pads, m (0: none held).
      hold_seconds: success needs `holds` true without a break for at least this long, s (0: in one state).
      target_jitter: (x half range m, y half range m, yaw half range rad) of the target's pose within its
        fixtures (a faceplate in its housing, a slot module in its case; world.py), uniform per reset;
        zeros: the target sits at its frame.
    """

    name: str
    world: WorldSpec
    target_body: str
    start_site: str
    start_offset: tuple[float, float, float]
    start_half_extent: tuple[float, float, float]
    episode_seconds: float
    start_yaw: float = 0.05
    gripper_action: bool = False
    gripper_start: float = 1.0
    grip_width: float = 0.0
    hold_seconds: float = 0.0
    target_jitter: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def privileged(self, model: mujoco.MjModel, data, target_pos: jax.Array) -> dict[str, jax.Array]:
        """Returns tool_pos (3,), tool_quat (4,), goal_pos (3,), target_pos (3,): world frame, metres (and
        task-specific extras: an insertion's goal_yaw, the hole's yaw in rad, and tip_errors).

        `target_pos` is where the reset put the target's frame (its housing; the hole may be offset in it)."""
        raise NotImplementedError

    def holds(self, model: mujoco.MjModel, data, privileged: dict[str, jax.Array], dt: float) -> jax.Array:
        """Returns a bool scalar: the success condition holds in this state (seated, swiped, lifted).
        privileged also holds `tool_vel`, the tool point's velocity (m/s) over the last control step of `dt`
        seconds. Success is this holding for `hold_steps(dt)` control steps in a row (the env counts), in a
        state where `completes` is true."""
        raise NotImplementedError

    def entrance_height(self) -> float | None:
        """The tool point's height above its goal (m) when the tool reaches the target's opening (a hole's
        entrance, a slot's mouth); None for a target without one."""
        return None

    def completes(self, model: mujoco.MjModel, data, privileged: dict[str, jax.Array], dt: float) -> jax.Array:
        """Returns a bool scalar: a run of `holds` ending in this state finishes the task (the card's trailing
        end passing the head ends its read); true for tasks whose condition only has to be held."""
        return jnp.array(True)

    def hold_steps(self, dt: float) -> int:
        """Returns how many consecutive control states (`dt` s apart) must hold for a success: enough that
        the first and the last are at least `hold_seconds` apart (1 when hold_seconds is 0)."""
        return 1 + math.ceil(self.hold_seconds / dt - 1e-6)


@dataclasses.dataclass(frozen=True)
class Insertion(Task):
    """Insert a held tool whose tips must all reach the bottoms of their holes (USB, plug, key).

    Holds (seated): every tip is home — no more than `seat_tolerance` above its hole's floor, along the
    hole's axis (the bottom site's z), and inside the hole's free play laterally (within sqrt(2) x clearance,
    the corner of the play, plus `seat_tolerance`) — and the tool's tilt is under `max_tilt`. Success: seated
    for `hold_seconds` without a break. The tool point is the mean of the tips; its goal the mean of the
    bottoms.

    Why 0.3 mm: each tip site is the centre of the tool's end face and each bottom site lies on the hole's
    floor, so a tool resting on the floor has a gap of minus the contact penetration (under 0.1 mm with stiff
    contacts) plus what a tilt inside the play lifts the face's centre (the key's 4 mm half blade at the
    0.03 rad its keyway allows: 0.12 mm). 0.3 mm accepts that and nothing resting on anything else: 1 mm
    short is a tool stopped on a corner or jammed on a wall, not home. Penetration past the floor is accepted
    (a contact pressed hard is still home).

    Why 0.4 s: a tool slammed in reaches the floor and rebounds, and the skin pad that carries it rings at
    about 15 Hz (67 ms a period); holding for several of those periods means the tool stayed home under the
    push, as a person holds a plug for a moment before letting go, while costing little of the 10 s episode.

    Why the jitter (3 mm, 0.05 rad): the hole's faceplate sits in a housing whose outline is all the wrist
    camera sees of the target at contact (the held tool covers the hole, docs/images/occlusion.png); varying
    the faceplate's pose by 7-8x the clearance means that outline does not locate the hole to better than a
    few millimetres, while the hole itself, seen before the tool covers it, does to about a pixel.

    Attributes:
      tips: (tool site, bottom site) per tip.
      tool_body: the held tool's body.
      depth: depth of the holes, m (the experts hover above the entrance at bottom + depth).
      clearance: lateral clearance per side, m.
      seat_tolerance: the largest gap (m) between a seated tip and its hole's floor.
      max_tilt: the largest tilt (rad) of a seated tool from the vertical.
    """

    tips: tuple[tuple[str, str], ...] = ()
    tool_body: str = ""
    depth: float = 0.0
    clearance: float = 0.0
    seat_tolerance: float = 0.0003
    max_tilt: float = 0.1
    hold_seconds: float = 0.4
    target_jitter: tuple[float, float, float] = (0.003, 0.003, 0.05)

    def entrance_height(self) -> float:
        return self.depth

    def _tips_and_bottoms(self, model, data) -> tuple[jax.Array, jax.Array]:
        """(n, 3) tip positions and (n, 3) bottom positions, world frame, m."""
        tips = jnp.stack([data.site_xpos[model.site(tip).id] for tip, _ in self.tips])
        bottoms = jnp.stack([data.site_xpos[model.site(bottom).id] for _, bottom in self.tips])
        return tips, bottoms

    def privileged(self, model, data, target_pos):
        tips, bottoms = self._tips_and_bottoms(model, data)
        return {
            "tool_pos": tips.mean(axis=0),
            "tool_quat": data.xquat[model.body(self.tool_body).id],
            "goal_pos": bottoms.mean(axis=0),
            "target_pos": target_pos,
            "goal_yaw": _yaw(data.xmat[model.body(self.target_body).id]),
            "tip_errors": jnp.linalg.norm(tips - bottoms, axis=1),
        }

    def holds(self, model, data, privileged, dt):
        tips, bottoms = self._tips_and_bottoms(model, data)
        axes = jnp.stack([jnp.reshape(data.site_xmat[model.site(b).id], (3, 3))[:, 2] for _, b in self.tips])
        offsets = tips - bottoms
        gaps = jnp.sum(offsets * axes, axis=1)  # above the floor, along the hole's axis
        lateral = jnp.linalg.norm(offsets - gaps[:, None] * axes, axis=1)
        in_play = lateral < math.sqrt(2) * self.clearance + self.seat_tolerance
        home = jnp.all((gaps < self.seat_tolerance) & in_play)
        return home & (_tilt(data.xmat[model.body(self.tool_body).id]) < self.max_tilt)


@dataclasses.dataclass(frozen=True)
class CardSwipe(Task):
    """Swipe a held card through a reader's slot, its stripe pressed against the read head.

    Holds (the head reading the stripe, in one control step): the head is within the stripe's length at the
    step's start or end, the stripe is inside the read zone (`read_zone` above the slot floor), it faces the
    head and touches it (the gap between the stripe's face and the head's face, across the slot, at most
    `read_gap`), and the card moves along the slot at a speed inside `speed_window` (m/s). Success: the read
    has held without a break for `hold_seconds` and completes (`completes`) as the card's trailing end passes
    the head (its centre crossing head x + half the card's length) in that step.

    Why pressed (0.2 mm): a magnetic head reads through a gap d with the spacing loss of Wallace's equation,
    54.6 d / wavelength dB; the shortest wavelength on track 2 (75 bits per inch, two flux reversals a bit)
    is 0.34 mm, so 0.2 mm costs 32 dB, about what a reader's gain still recovers, while a card centred in
    the slot (a 0.37 mm gap) loses 59 dB: no read. 0.2 mm is also above the +-0.18 mm the card's contact
    with the wall jitters by in the simulation under a light press (the thin box on the wall, at the 4.2 ms
    step), so that the press, not the solver's chatter, decides. This head is fixed, flush in the slot's
    +y wall (card_reader.xml), so the swipe must keep the card against that wall — what the skin feels and
    the camera cannot see (the gap is a tenth of a pixel at 64 px) — and not too hard: a card pushed on
    blindly wedges and stalls. Real readers often spring-load the head instead; a fixed head is the harder,
    touch-bound case.

    Why hold 1.32 s: the whole stripe (`2 * half_length`) passes the head in 85.6 mm / 65 mm/s at the
    fastest accepted speed, so a read that completes must have lasted at least that long: a card that
    loses the wall in the last 1.32 s before its end passes reads nothing. (At slower speeds the stripe
    takes longer; the check then covers its last 1.32 s, a lower bound on the real reader's demand.)

    Facing: the outward normal of the card's stripe face (card.xml: the card's thin axis, on the stripe's
    side) and the direction from the slot's centre line to the head have a cosine of at least
    `min_facing_cos`; a card turned the other way round passes with its plain face on the head and reads
    nothing. Why 0.9 (26 degrees): in the 1.5 mm slot the card lies within a degree of the walls, and the
    skin's tilt (at most 0.12 rad) and the yaw keep a card facing the head above 0.98; a card facing away
    is near -1. The threshold only has to tell the two apart.

    Why the jitter (3 mm across the slot): the slot module sits in a case whose outline is what the wrist
    camera sees (the 1.5 mm slot is a third of a pixel at 64 px); varying the module's place by 8x the
    clearance means the outline does not locate the slot, or the head's wall, to better than millimetres.
    The tool point is the stripe's centre; its goal is that point just past the head at mid read zone.
    `slot_depth` (the slot floor to the walls' top) and `stripe_height` (the stripe's centre line above the
    card's edge) are card_reader.xml's and card.xml's.
    """

    half_length: float = 0.0428
    half_thickness: float = 0.00038
    slot_depth: float = 0.019
    stripe_height: float = 0.006
    read_zone: tuple[float, float] = (0.004, 0.011)
    speed_window: tuple[float, float] = (0.015, 0.065)
    slot_half_width: float = 0.00075
    read_gap: float = 0.0002
    min_facing_cos: float = 0.9
    hold_seconds: float = 2 * 0.0428 / 0.065
    target_jitter: tuple[float, float, float] = (0.0, 0.003, 0.0)

    def privileged(self, model, data, target_pos):
        head = data.site_xpos[model.site("target/head").id]
        floor = data.site_xpos[model.site("target/slot_floor").id]
        goal = jnp.array([head[0] + self.half_length + 0.005, head[1], floor[2] + sum(self.read_zone) / 2])
        return {
            "tool_pos": data.site_xpos[model.site("tool/stripe").id],
            "tool_quat": data.xquat[model.body("tool/card").id],
            "goal_pos": goal,
            "target_pos": target_pos,
        }

    def entrance_height(self) -> float:
        """The stripe's height above its goal (mid read zone) with the card's edge at the slot's mouth."""
        return self.slot_depth + self.stripe_height - sum(self.read_zone) / 2

    def _stripe_face(self, model, data) -> jax.Array:
        """The outward unit normal of the card's stripe face (world frame)."""
        card, stripe = model.geom("tool/card"), model.geom("tool/stripe")
        axis = int(np.argmin(card.size))  # the card's thickness
        normal = np.sign(stripe.pos[axis] - card.pos[axis]) * np.eye(3)[axis]  # card body frame
        return jnp.reshape(data.xmat[model.body("tool/card").id], (3, 3)) @ normal

    def _head_side(self, model, data) -> jax.Array:
        """The unit vector across the slot from its centre line towards the head (world frame)."""
        side = data.geom_xpos[model.geom("target/head").id] - data.site_xpos[model.site("target/head").id]
        return side / jnp.linalg.norm(side)

    def stripe_facing(self, model, data) -> jax.Array:
        """Returns the cosine between the stripe face's outward normal and the direction to the head."""
        return self._stripe_face(model, data) @ self._head_side(model, data)

    def head_gap(self, model, data) -> jax.Array:
        """Returns the gap (m) between the head's face and the card's stripe face, at the head: the distance
        from the head face's centre (the slot's wall, `slot_half_width` from the centre line) to the plane
        of the stripe face, along that face's normal; negative while the contact is pressed in. Measured at
        the head, not at the stripe's centre, so that a card touching the wall at one end only reads as far
        off as it is where the head is."""
        face = self._stripe_face(model, data)
        head = data.site_xpos[model.site("target/head").id]
        head_face = head + self.slot_half_width * self._head_side(model, data)
        stripe = data.site_xpos[model.site("tool/stripe").id]  # on the card's mid-plane
        return (head_face - stripe) @ face - self.half_thickness

    def _passed(self, stripe_x, head_x):
        return stripe_x - head_x >= self.half_length

    def holds(self, model, data, privileged, dt):
        stripe, vel = privileged["tool_pos"], privileged["tool_vel"]
        head = data.site_xpos[model.site("target/head").id]
        floor_z = data.site_xpos[model.site("target/slot_floor").id][2]
        over_head = ~self._passed(stripe[0] - vel[0] * dt, head[0]) & (stripe[0] - head[0] > -self.half_length)
        in_zone = (stripe[2] - floor_z >= self.read_zone[0]) & (stripe[2] - floor_z <= self.read_zone[1])
        pressed = self.head_gap(model, data) <= self.read_gap
        speed_ok = (vel[0] >= self.speed_window[0]) & (vel[0] <= self.speed_window[1])
        facing = self.stripe_facing(model, data) >= self.min_facing_cos
        return over_head & in_zone & pressed & speed_ok & facing

    def completes(self, model, data, privileged, dt):
        stripe_x, vel_x = privileged["tool_pos"][0], privileged["tool_vel"][0]
        head_x = data.site_xpos[model.site("target/head").id][0]
        return self._passed(stripe_x, head_x) & ~self._passed(stripe_x - vel_x * dt, head_x)


@dataclasses.dataclass(frozen=True)
class PickBlock(Task):
    """Grasp a 4 cm block and lift it `lift_height` off the table (the easy control task).

    Holds: the block's centre is at least `lift_height` above its start. Success: held there for
    `hold_seconds` (0.3 s): a block knocked or flicked up past the height falls back below it in well under
    that (a block thrown 1 cm past it is back in 0.09 s), so only a carried block counts. The tool point is
    the block's centre; its goal is `lift_height` above the block's start.
    """

    lift_height: float = 0.05
    hold_seconds: float = 0.3

    def privileged(self, model, data, target_pos):
        block = model.body("target/block").id
        rest = target_pos + jnp.asarray(model.body("target/block").pos) - jnp.asarray(self.world.target_pos)
        return {
            "tool_pos": data.xpos[block],
            "tool_quat": data.xquat[block],
            "goal_pos": rest + jnp.array([0.0, 0.0, self.lift_height]),
            "target_pos": target_pos,
        }

    def holds(self, model, data, privileged, dt):
        return privileged["tool_pos"][2] >= privileged["goal_pos"][2]


def _pairs(tool_geoms, target_geoms):
    return tuple((f"tool/{a}", f"target/{b}") for a in tool_geoms for b in target_geoms)


FINGERS = ("hand/left_finger", "hand/right_finger")
# The housing's frame around an insertion's faceplate (usb_port.xml, power_socket.xml, lock.xml). Only the tool's
# inserted part can reach it: the tool's body and the fingers come within reach of the surface only when that
# part is in the hole, over the faceplate.
FRAME = ("frame_xp", "frame_xn", "frame_yp", "frame_yn")


def _housing_pairs(tool_geoms, housing_geoms):
    """Every body that can touch has a contact: the held tool's parts against the target's housing (its top
    faces) and the table, and the fingers against the housing."""
    return (_pairs(tool_geoms, housing_geoms) + tuple((f"tool/{a}", "green_mat") for a in tool_geoms)
            + tuple((finger, f"target/{b}") for finger in FINGERS for b in housing_geoms))


PICK_PAIRS = (("hand/skin_pad", "target/block"), ("hand/right_pad", "target/block"), ("target/block", "green_mat"),
              ("hand/left_finger", "target/block"), ("hand/right_finger", "target/block"))
# The card reader's slot walls (the module) and the case's frames beside them (card_reader.xml), all level.
CARD_WALLS = ("wall_yp", "wall_yn", "frame_yp", "frame_yn")
# Looking across the fingers (from the hand's -y side) so that the held card hides the reader behind it.
CARD_CAMERA = ((0.0, -0.06, -0.005), (1.0, 0.0, 0.0, 0.0, 0.857, 0.514))


# An insertion found by feel: about 3 s to reach the rim from the start region, up to 6 s of spiral search for
# a 3 mm error of the eye's estimate (2.4 sigma), and the push home and its hold.
INSERTION_SECONDS = 15.0


def _build(name: str) -> Task:
    local = {"start_half_extent": (0.03, 0.03, 0.0)}  # the paper's 6 cm x 6 cm region, 10 cm above
    if name == "usb":
        walls = ("wall_xp", "wall_xn", "wall_yp", "wall_yn", "hub_base")
        world = WorldSpec(target_file="usb_port.xml", tool_file="usb_plug.xml",
                          pairs=_pairs(("metal",), walls + FRAME) + _housing_pairs(("plastic",), walls[:4])
                          + (("tool/metal", "green_mat"),))
        return Insertion(name=name, world=world, target_body="target/port", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.025 + 0.10), grip_width=0.008, tips=(("tool/tip", "target/port_bottom"),),
                         tool_body="tool/plug", depth=0.012, clearance=0.0004, episode_seconds=INSERTION_SECONDS, **local)
    if name == "plug":
        around = ("base", "centre", "side_{0}_yp", "side_{0}_yn", "outer_{0}")
        pairs = tuple(p for prong in "ab" for p in _pairs((f"prong_{prong}",), (g.format(prong) for g in around)))
        housing = ("centre", "outer_a", "outer_b")
        pairs += _pairs(("prong_a", "prong_b"), FRAME) + _housing_pairs(("body",), housing) + (("tool/prong_a", "green_mat"), ("tool/prong_b", "green_mat"))
        world = WorldSpec(target_file="power_socket.xml", tool_file="power_plug.xml", pairs=pairs)
        return Insertion(name=name, world=world, target_body="target/socket", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.03 + 0.10), grip_width=0.012,
                         tips=(("tool/tip_a", "target/bottom_a"), ("tool/tip_b", "target/bottom_b")),
                         tool_body="tool/plug", depth=0.015, clearance=0.0004, episode_seconds=INSERTION_SECONDS, **local)
    if name == "key":
        walls = ("wall_xp", "wall_xn", "wall_yp", "wall_yn", "base")
        world = WorldSpec(target_file="lock.xml", tool_file="key.xml",
                          pairs=_pairs(("blade",), walls + FRAME) + _housing_pairs(("bow",), walls[:4])
                          + (("tool/blade", "green_mat"),))
        return Insertion(name=name, world=world, target_body="target/lock", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.03 + 0.10), grip_width=0.004, tips=(("tool/tip", "target/bottom"),),
                         tool_body="tool/key", depth=0.02, clearance=0.0003, episode_seconds=INSERTION_SECONDS, **local)
    if name == "card":
        # 8 solver iterations, not scene.xml's 4: the card lies between two walls 0.37 mm away with 6-17 contacts,
        # and at 4 MuJoCo C's Newton solver stops unconverged in 16 % of the steps with contacts; the error
        # grows into a chatter across the slot that throws the card out of it (the expert swiped 0/8). At 8 the
        # cap is hit in 0.7 % and the expert swipes 16/16 on C and 8/8 on MJX-Warp (README, "Physics").
        world = WorldSpec(target_file="card_reader.xml", tool_file="card.xml",
                          pairs=_pairs(("card",), ("base",) + CARD_WALLS) + (("tool/card", "green_mat"),)
                          + tuple((f, f"target/{w}") for f in FINGERS for w in CARD_WALLS),
                          pair_friction=0.2, wrist_camera=CARD_CAMERA, solver_iterations=8)
        # The paper's card region: a 4 x 4 x 2 cm box in front of the reader (here: before the slot's start).
        return CardSwipe(name=name, world=world, target_body="target/reader", start_site="tool/edge",
                         start_offset=(-0.045, 0.0, 0.027 + 0.03), start_half_extent=(0.02, 0.02, 0.01),
                         grip_width=0.00076, episode_seconds=10.0)
    if name == "pick":
        # The elastomer pads grip the block as rubber does: friction 1, and a soft contact (20 ms, MuJoCo's
        # default) — the pads yield by millimetres, and a squeeze at the stiff parts' 5 ms flings the block.
        world = WorldSpec(target_file="block.xml", pairs=PICK_PAIRS, target_mocap=False, pair_friction=1.0,
                          pair_solref=(0.02, 1.0))
        return PickBlock(name=name, world=world, target_body="target/block", start_site="hand/tool_mount",
                         start_offset=(0.0, 0.0, 0.04 + 0.10), gripper_action=True, gripper_start=0.0,
                         episode_seconds=8.0, **local)
    raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")



def make_task(name: str, world_overrides: dict | None = None) -> Task:
    """Returns the task `name` (one of TASKS); `world_overrides` replaces WorldSpec fields (scene hooks)."""
    task = _build(name)
    return dataclasses.replace(task, world=dataclasses.replace(task.world, **(world_overrides or {})))
