"""Composes a task's MuJoCo model from the MJCF pieces in `assets/`.

The scene (green mat, backdrop, lights), the hand, the held tool, the target and any loose objects are
separate MJCF files; `build_model` attaches them with `mujoco.MjSpec` and adds the task's contact pairs.
Collisions are opt-in (every geom has contype = conaffinity = 0): listing the pairs keeps the contact count,
and so the cost of a physics step, as small as the task allows.

Hooks for the settings of later issues live here as data: the target's position (`WorldSpec.target_pos`),
extra distractor bodies (`WorldSpec.distractors`), the table texture (`WorldSpec.table_texture`, an image
file) and the lights (`WorldSpec.light_diffuse`).
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path

import mujoco
import numpy as np

ASSETS = Path(__file__).resolve().parents[2] / "assets"


class Semantic(enum.IntEnum):
    """Classes of the `wrist_seg` observation."""

    BACKGROUND = 0
    TARGET = 1
    HELD = 2
    GRIPPER = 3
    DISTRACTOR = 4


@dataclasses.dataclass(frozen=True)
class Distractor:
    """A static distractor object on the table (a hook for the `scene` settings)."""

    name: str
    shape: str  # a MuJoCo geom type: "box", "sphere", "cylinder", "capsule", "ellipsoid"
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class WorldSpec:
    """What goes into one task's world. Paths are relative to `assets/`.

    Attributes:
      target_file: MJCF whose first body is the target (port, socket, block); attached at `target_pos`.
      target_pos: world position of the target's frame, metres.
      tool_file: MJCF whose first body is the held tool, attached to the skin pad's `tool_mount`; or None.
      pairs: contact pairs as (geom name, geom name), names after prefixing ("tool/metal", "target/wall_xp",
        "hand/skin_pad", "table" ...).
      distractors: static objects added to the world (class DISTRACTOR in `wrist_seg`).
      table_texture: an image file (PNG) laid on the table and mat instead of the green colour; or None.
      light_diffuse: diffuse intensity of the key light.
    """

    target_file: str
    target_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tool_file: str | None = None
    pairs: tuple[tuple[str, str], ...] = ()
    distractors: tuple[Distractor, ...] = ()
    table_texture: str | None = None
    light_diffuse: float = 0.6


def build_model(world: WorldSpec) -> mujoco.MjModel:
    """Returns the compiled MjModel of `world` (hand bodies prefixed "hand/", tool "tool/", target "target/")."""
    spec = mujoco.MjSpec.from_file(str(ASSETS / "scene.xml"))
    hand = mujoco.MjSpec.from_file(str(ASSETS / "hand.xml"))
    spec.worldbody.add_frame().attach_body(hand.body("hand"), "hand/", "")
    target = mujoco.MjSpec.from_file(str(ASSETS / world.target_file))
    spec.worldbody.add_frame(pos=list(world.target_pos)).attach_body(target.worldbody.first_body(), "target/", "")
    if world.tool_file is not None:
        tool = mujoco.MjSpec.from_file(str(ASSETS / world.tool_file))
        spec.site("hand/tool_mount").attach_body(tool.worldbody.first_body(), "tool/", "")
    for item in world.distractors:
        body = spec.worldbody.add_body(name=f"distractor/{item.name}", pos=list(item.pos))
        body.add_geom(name=f"distractor/{item.name}", type=getattr(mujoco.mjtGeom, f"mjGEOM_{item.shape.upper()}"),
                      size=list(item.size) + [0.0] * (3 - len(item.size)), rgba=list(item.rgba))
    if world.table_texture is not None:
        path = Path(world.table_texture).expanduser().resolve()
        if not path.is_file():
            raise FileNotFoundError(f"table_texture: no image file at {path}")
        spec.add_texture(name="table_image", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(path))
        spec.material("green_mat").textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "table_image"
        spec.material("green_mat").rgba = [1, 1, 1, 1]
    spec.light("key_light").diffuse = [world.light_diffuse] * 3
    for geom1, geom2 in world.pairs:
        spec.add_pair(geomname1=geom1, geomname2=geom2)
    return spec.compile()


def semantic_table(model: mujoco.MjModel) -> np.ndarray:
    """Returns an int32 array of length ngeom + 1 mapping a geom id (index ngeom: no geom) to its Semantic class."""
    table = np.full(model.ngeom + 1, Semantic.BACKGROUND, np.int32)
    prefixes = {"target/": Semantic.TARGET, "tool/": Semantic.HELD, "hand/": Semantic.GRIPPER,
                "distractor/": Semantic.DISTRACTOR}
    for geom_id in range(model.ngeom):
        name = model.geom(geom_id).name
        for prefix, cls in prefixes.items():
            if name.startswith(prefix):
                table[geom_id] = cls
    return table
