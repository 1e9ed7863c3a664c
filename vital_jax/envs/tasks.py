"""The tasks: what is in each world, where the hand starts, what success is.

A task is a small frozen object: its `WorldSpec`, its start region, and two pure functions of the MJX data —
`privileged` (object and goal poses, for experts, rewards and critics) and `success`. Everything else
(control, cameras, tactile, reward shape) is shared by all tasks in `core.VisuotactileEnv`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco

from vital_jax.envs.world import WorldSpec


def _tilt(xmat: jax.Array) -> jax.Array:
    """Angle (rad) between a body's z axis and the world's z axis, from its rotation matrix ((3, 3) or (9,))."""
    return jnp.arccos(jnp.clip(jnp.reshape(xmat, (3, 3))[2, 2], -1.0, 1.0))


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

    def privileged(self, model: mujoco.MjModel, data, target_pos: jax.Array) -> dict[str, jax.Array]:
        """Returns tool_pos (3,), tool_quat (4,), goal_pos (3,), target_pos (3,): world frame, metres.

        `target_pos` is where the reset put the target's frame."""
        raise NotImplementedError

    def success(self, model: mujoco.MjModel, data, privileged: dict[str, jax.Array], dt: float) -> jax.Array:
        """Returns a bool scalar: the task is solved in this state. privileged also holds `tool_vel`, the tool
        point's velocity (m/s) over the last control step of `dt` seconds."""
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class Insertion(Task):
    """Insert a held tool whose tips must all reach the bottoms of their holes (USB, plug, key).

    Success: every tip within `depth_tolerance` of its hole's bottom and the tool's tilt under `max_tilt`.
    The tool point is the mean of the tips; its goal the mean of the bottoms.

    Attributes:
      tips: (tool site, bottom site) per tip.
      tool_body: the held tool's body.
      depth: depth of the holes, m (the experts hover above the entrance at bottom + depth).
      clearance: lateral clearance per side, m.
    """

    tips: tuple[tuple[str, str], ...] = ()
    tool_body: str = ""
    depth: float = 0.0
    clearance: float = 0.0
    depth_tolerance: float = 0.001
    max_tilt: float = 0.1

    def privileged(self, model, data, target_pos):
        tips = jnp.stack([data.site_xpos[model.site(tip).id] for tip, _ in self.tips])
        bottoms = jnp.stack([data.site_xpos[model.site(bottom).id] for _, bottom in self.tips])
        return {
            "tool_pos": tips.mean(axis=0),
            "tool_quat": data.xquat[model.body(self.tool_body).id],
            "goal_pos": bottoms.mean(axis=0),
            "target_pos": target_pos,
            "tip_errors": jnp.linalg.norm(tips - bottoms, axis=1),
        }

    def success(self, model, data, privileged, dt):
        deep = jnp.all(privileged["tip_errors"] < self.depth_tolerance)
        return deep & (_tilt(data.xmat[model.body(self.tool_body).id]) < self.max_tilt)


@dataclasses.dataclass(frozen=True)
class CardSwipe(Task):
    """Swipe a held card through a reader's slot.

    Success: during one control step the card's trailing end passes the read head (the card centre crosses
    head x + half the card length, so the whole stripe has passed), with the stripe inside the read zone
    (`read_zone` above the slot floor, and within the slot's width) and the card moving along the slot at a
    speed inside `speed_window` (m/s): too slow or too fast and the reader misses the stripe. The tool point
    is the stripe's centre; its goal is that point just past the head at mid read zone.
    """

    half_length: float = 0.0428
    read_zone: tuple[float, float] = (0.004, 0.011)
    speed_window: tuple[float, float] = (0.015, 0.065)
    slot_half_width: float = 0.00075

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

    def success(self, model, data, privileged, dt):
        stripe, vel = privileged["tool_pos"], privileged["tool_vel"]
        head = data.site_xpos[model.site("target/head").id]
        floor_z = data.site_xpos[model.site("target/slot_floor").id][2]
        passed_now = (stripe[0] - head[0] >= self.half_length) & (stripe[0] - vel[0] * dt
                                                                  - head[0] < self.half_length)
        in_zone = ((stripe[2] - floor_z >= self.read_zone[0]) & (stripe[2] - floor_z <= self.read_zone[1])
                   & (jnp.abs(stripe[1] - head[1]) < self.slot_half_width))
        speed_ok = (vel[0] >= self.speed_window[0]) & (vel[0] <= self.speed_window[1])
        return passed_now & in_zone & speed_ok


@dataclasses.dataclass(frozen=True)
class PickBlock(Task):
    """Grasp a 4 cm block and lift it `lift_height` off the table (the easy control task).

    The tool point is the block's centre; its goal is `lift_height` above the block's start.
    """

    lift_height: float = 0.05

    def privileged(self, model, data, target_pos):
        block = model.body("target/block").id
        rest = target_pos + jnp.asarray(model.body("target/block").pos) - jnp.asarray(self.world.target_pos)
        return {
            "tool_pos": data.xpos[block],
            "tool_quat": data.xquat[block],
            "goal_pos": rest + jnp.array([0.0, 0.0, self.lift_height]),
            "target_pos": target_pos,
        }

    def success(self, model, data, privileged, dt):
        return privileged["tool_pos"][2] >= privileged["goal_pos"][2]


def _pairs(tool_geoms, target_geoms):
    return tuple((f"tool/{a}", f"target/{b}") for a in tool_geoms for b in target_geoms)


PICK_PAIRS = (("hand/skin_pad", "target/block"), ("hand/right_pad", "target/block"), ("target/block", "green_mat"),
              ("hand/left_finger", "target/block"), ("hand/right_finger", "target/block"))
# Looking across the fingers (from the hand's -y side) so that the held card hides the reader behind it.
CARD_CAMERA = ((0.0, -0.06, -0.005), (1.0, 0.0, 0.0, 0.0, 0.857, 0.514))


def _build(name: str) -> Task:
    local = {"start_half_extent": (0.03, 0.03, 0.0)}  # the paper's 6 cm x 6 cm region, 10 cm above
    if name == "usb":
        walls = ("wall_xp", "wall_xn", "wall_yp", "wall_yn", "hub_base")
        world = WorldSpec(target_file="usb_port.xml", tool_file="usb_plug.xml", pairs=_pairs(("metal",), walls))
        return Insertion(name=name, world=world, target_body="target/port", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.025 + 0.10), grip_width=0.008, tips=(("tool/tip", "target/port_bottom"),),
                         tool_body="tool/plug", depth=0.012, clearance=0.0004, episode_seconds=10.0, **local)
    if name == "plug":
        around = ("base", "centre", "side_{0}_yp", "side_{0}_yn", "outer_{0}")
        pairs = tuple(p for prong in "ab" for p in _pairs((f"prong_{prong}",), (g.format(prong) for g in around)))
        world = WorldSpec(target_file="power_socket.xml", tool_file="power_plug.xml", pairs=pairs)
        return Insertion(name=name, world=world, target_body="target/socket", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.03 + 0.10), grip_width=0.012,
                         tips=(("tool/tip_a", "target/bottom_a"), ("tool/tip_b", "target/bottom_b")),
                         tool_body="tool/plug", depth=0.015, clearance=0.0004, episode_seconds=10.0, **local)
    if name == "key":
        walls = ("wall_xp", "wall_xn", "wall_yp", "wall_yn", "base")
        world = WorldSpec(target_file="lock.xml", tool_file="key.xml", pairs=_pairs(("blade",), walls))
        return Insertion(name=name, world=world, target_body="target/lock", start_site="tool/tip",
                         start_offset=(0.0, 0.0, 0.03 + 0.10), grip_width=0.004, tips=(("tool/tip", "target/bottom"),),
                         tool_body="tool/key", depth=0.02, clearance=0.0003, episode_seconds=10.0, **local)
    if name == "card":
        world = WorldSpec(target_file="card_reader.xml", tool_file="card.xml",
                          pairs=_pairs(("card",), ("base", "wall_yp", "wall_yn")), wrist_camera=CARD_CAMERA)
        # The paper's card region: a 4 x 4 x 2 cm box in front of the reader (here: before the slot's start).
        return CardSwipe(name=name, world=world, target_body="target/reader", start_site="tool/edge",
                         start_offset=(-0.045, 0.0, 0.027 + 0.03), start_half_extent=(0.02, 0.02, 0.01),
                         grip_width=0.00076, episode_seconds=10.0)
    if name == "pick":
        world = WorldSpec(target_file="block.xml", pairs=PICK_PAIRS, target_mocap=False)
        return PickBlock(name=name, world=world, target_body="target/block", start_site="hand/tool_mount",
                         start_offset=(0.0, 0.0, 0.04 + 0.10), gripper_action=True, gripper_start=0.0,
                         episode_seconds=8.0, **local)
    raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")


TASKS = ("usb", "plug", "key", "card", "pick")


def make_task(name: str, world_overrides: dict | None = None) -> Task:
    """Returns the task `name` (one of TASKS); `world_overrides` replaces WorldSpec fields (scene hooks)."""
    task = _build(name)
    return dataclasses.replace(task, world=dataclasses.replace(task.world, **(world_overrides or {})))
