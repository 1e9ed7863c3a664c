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
    """Angle (rad) between a body's z axis and the world's z axis, from its (3, 3) rotation matrix."""
    return jnp.arccos(jnp.clip(xmat[2, 2], -1.0, 1.0))


@dataclasses.dataclass(frozen=True)
class Task:
    """Base of the tasks. Positions in metres, world frame; the table top is z = 0.

    Attributes:
      name: registry name.
      world: the MJCF composition (target, tool, contact pairs, scene hooks).
      target_body: the target's body, placed per world by a reset (a mocap body, or a free one).
      start_offset: centre of the start region of the hand's end-effector point (the `hand/ee` site),
        relative to the target frame.
      start_half_extent: half sizes (x, y, z) of the start box around `start_offset`.
      start_yaw: half range (rad) of the random initial yaw.
      gripper_action: whether the action has a gripper command (5 values instead of 4).
      gripper_start: the initial gripper command, 0 = open, 1 = closed.
    """

    name: str
    world: WorldSpec
    target_body: str
    start_offset: tuple[float, float, float]
    start_half_extent: tuple[float, float, float]
    start_yaw: float
    gripper_action: bool
    gripper_start: float

    def privileged(self, model: mujoco.MjModel, data, target_pos: jax.Array) -> dict[str, jax.Array]:
        """Returns tool_pos (3,), tool_quat (4,), goal_pos (3,), target_pos (3,): world frame, metres.

        `target_pos` is where the reset put the target's frame."""
        raise NotImplementedError

    def success(self, model: mujoco.MjModel, data, privileged: dict[str, jax.Array]) -> jax.Array:
        """Returns a bool scalar: the task is solved in this state."""
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class UsbInsertion(Task):
    """Insert a USB-A plug, held in the compliant grasp, into a port 0.4 mm wider per side.

    Success: the plug's tip within `depth_tolerance` of the port bottom and its tilt under `max_tilt`.
    The tool point is the plug's tip; its goal is the port bottom.
    """

    depth_tolerance: float = 0.001
    max_tilt: float = 0.1

    def privileged(self, model, data, target_pos):
        tip = model.site("tool/tip").id
        bottom = model.site("target/port_bottom").id
        plug = model.body("tool/plug").id
        return {
            "tool_pos": data.site_xpos[tip],
            "tool_quat": data.xquat[plug],
            "goal_pos": data.site_xpos[bottom],
            "target_pos": target_pos,
        }

    def success(self, model, data, privileged):
        plug = model.body("tool/plug").id
        depth_ok = jnp.linalg.norm(privileged["tool_pos"] - privileged["goal_pos"]) < self.depth_tolerance
        return depth_ok & (_tilt(data.xmat[plug]) < self.max_tilt)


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

    def success(self, model, data, privileged):
        return privileged["tool_pos"][2] >= privileged["goal_pos"][2]


USB_PAIRS = tuple(("tool/metal", f"target/{wall}") for wall in ("wall_xp", "wall_xn", "wall_yp", "wall_yn", "hub_base"))
PICK_PAIRS = (("hand/skin_pad", "target/block"), ("hand/right_pad", "target/block"), ("target/block", "green_mat"),
              ("hand/left_finger", "target/block"), ("hand/right_finger", "target/block"))


def make_task(name: str, world_overrides: dict | None = None) -> Task:
    """Returns the task `name` ("usb" or "pick"); `world_overrides` replaces WorldSpec fields (scene hooks)."""
    overrides = world_overrides or {}
    if name == "usb":
        world = WorldSpec(target_file="usb_port.xml", tool_file="usb_plug.xml", pairs=USB_PAIRS)
        # The ee site is 0.099 m above the plug tip; the tip starts 10 cm above the port entrance (z = 0.025).
        return UsbInsertion(name="usb", world=dataclasses.replace(world, **overrides), target_body="target/port",
                            start_offset=(0.0, 0.0, 0.025 + 0.10 + 0.099), start_half_extent=(0.03, 0.03, 0.0),
                            start_yaw=0.05, gripper_action=False, gripper_start=1.0)
    if name == "pick":
        world = WorldSpec(target_file="block.xml", pairs=PICK_PAIRS, target_mocap=False)
        # The finger pads' centres are 0.069 m below the ee site; they start 10 cm above the block's top.
        return PickBlock(name="pick", world=dataclasses.replace(world, **overrides), target_body="target/block",
                         start_offset=(0.0, 0.0, 0.04 + 0.10 + 0.069), start_half_extent=(0.03, 0.03, 0.0),
                         start_yaw=0.05, gripper_action=True, gripper_start=0.0)
    raise ValueError(f"unknown task {name!r}; known tasks: usb, pick")


TASKS = ("usb", "pick")
