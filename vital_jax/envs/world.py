"""Composes a task's MuJoCo model from the MJCF pieces in `assets/`.

The scene (green mat, backdrop, lights), the hand, the held tool, the target and any loose objects are
separate MJCF files; `build_model` attaches them with `mujoco.MjSpec` and adds the task's contact pairs.
Collisions are opt-in (every geom has contype = conaffinity = 0): listing the pairs keeps the contact count,
and so the cost of a physics step, as small as the task allows.

What the evaluation settings vary is data here: the target is a mocap body (`WorldSpec.target_mocap`) whose
position a reset sets per world; each cluttered configuration (`SceneVariant`) is a pair of mocap bodies —
a textured cover over the mat and backdrop, and the distractors around the target — parked under the
table until a reset shows them; the key light hangs from the mocap body `light_rig`; a user's image can
replace the green of the mat and backdrop (`WorldSpec.background_image`).
"""

from __future__ import annotations

import dataclasses
import enum
from pathlib import Path

import mujoco
import numpy as np

# `vital_jax/assets` is the checkout's top-level `assets/` (a link), so an installed package carries its MJCF.
ASSETS = Path(__file__).resolve().parents[1] / "assets"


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
class SceneVariant:
    """One cluttered configuration: distractors (positions relative to the training target), a procedural
    texture for the table and backdrop (MuJoCo builtin: checker / gradient, two colours), and the key
    light's rotation about the world z then x axes (rad)."""

    distractors: tuple[Distractor, ...]
    texture: str
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    light_yaw: float
    light_pitch: float

    def light_quat(self) -> np.ndarray:
        """The light rig's orientation (w, x, y, z)."""
        cz, sz = np.cos(self.light_yaw / 2), np.sin(self.light_yaw / 2)
        cx, sx = np.cos(self.light_pitch / 2), np.sin(self.light_pitch / 2)
        return np.array([cz * cx, cz * sx, sz * sx, sz * cx])  # q_z(yaw) * q_x(pitch)


HIDDEN = (0.0, 0.0, -2.0)  # where unused scene bodies wait: under the table, out of every camera's view


@dataclasses.dataclass(frozen=True)
class WorldSpec:
    """What goes into one task's world. Paths are relative to `assets/`.

    Attributes:
      target_file: MJCF whose first body is the target (port, socket, block); attached at `target_pos`. Any
        further top-level bodies are the target's fixtures (the housing a faceplate sits in): static mocap
        bodies a reset places at the target's frame, while the target itself may be offset within them
        (`Task.target_jitter`).
      target_pos: world position of the target's frame at the training position, metres.
      target_mocap: the target is a static mocap body (moved per world by a reset); False for loose
        targets such as the pick block, whose free joint a reset sets instead.
      tool_file: MJCF whose first body is the held tool, attached to the skin pad's `tool_mount`; or None.
      pairs: contact pairs as (geom name, geom name), names after prefixing ("tool/metal", "target/wall_xp",
        "hand/skin_pad", "table" ...).
      pair_friction: sliding friction of every pair (MuJoCo's explicit pairs ignore the geoms' friction and
        would silently use 1.0): 0.3 for plastic and metal parts, lower for a smooth card.
      pair_solref: (time constant s, damping ratio) of every pair: 5 ms, near the 4.2 ms timestep, so a part
        pressed by the controller's largest force sinks about 0.1 mm into another (scene.xml turns off
        MuJoCo's refsafe clamp of the time constant to twice the timestep); soft parts may ask for more.
      solver_iterations: the constraint solver's iteration cap for this world, or None for scene.xml's 4. A world
        whose contacts need more to converge asks for more (the card: `tasks.make_task`); a cap the solver
        hits leaves each step's contact forces unconverged, and the error can grow from step to step.
      scenes: cluttered configurations built into the world (hidden until a reset shows one).
      background_image: an image file laid on the mat and the backdrop instead of the green; or None.
      light_diffuse: diffuse intensity of the key light.
      wrist_camera: (pos, xyaxes) of the wrist camera in the hand frame, or None for hand.xml's mount.
    """

    target_file: str
    target_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    target_mocap: bool = True
    tool_file: str | None = None
    pairs: tuple[tuple[str, str], ...] = ()
    pair_friction: float = 0.3
    pair_solref: tuple[float, float] = (0.005, 1.0)
    solver_iterations: int | None = None
    scenes: tuple[SceneVariant, ...] = ()
    background_image: str | None = None
    light_diffuse: float = 0.6
    wrist_camera: tuple[tuple[float, ...], tuple[float, ...]] | None = None


def build_model(world: WorldSpec) -> mujoco.MjModel:
    """Returns the compiled MjModel of `world` (hand bodies prefixed "hand/", tool "tool/", target "target/")."""
    spec = mujoco.MjSpec.from_file(str(ASSETS / "scene.xml"))
    hand = mujoco.MjSpec.from_file(str(ASSETS / "hand.xml"))
    if world.wrist_camera is not None:
        camera = hand.camera("wrist")
        camera.pos, camera.alt.xyaxes = list(world.wrist_camera[0]), list(world.wrist_camera[1])
    spec.worldbody.add_frame().attach_body(hand.body("hand"), "hand/", "")
    target = mujoco.MjSpec.from_file(str(ASSETS / world.target_file))
    target_body = spec.worldbody.add_frame(pos=list(world.target_pos)).attach_body(
        target.worldbody.first_body(), "target/", "")
    target_body.mocap = world.target_mocap
    for fixture in _top_level_bodies(target)[1:]:
        spec.worldbody.add_frame(pos=list(world.target_pos)).attach_body(fixture, "target/", "").mocap = True
    if world.tool_file is not None:
        tool = mujoco.MjSpec.from_file(str(ASSETS / world.tool_file))
        spec.site("hand/tool_mount").attach_body(tool.worldbody.first_body(), "tool/", "")
    for index, variant in enumerate(world.scenes):
        _add_scene(spec, index, variant)
    if world.background_image is not None:
        path = Path(world.background_image).expanduser().resolve()
        if not path.is_file():
            raise FileNotFoundError(f"background_image: no image file at {path}")
        spec.add_texture(name="background_image", type=mujoco.mjtTexture.mjTEXTURE_2D, file=str(path))
        for material in ("green_mat", "green_backdrop"):
            spec.material(material).textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "background_image"
            spec.material(material).rgba = [1, 1, 1, 1]
    spec.light("key_light").diffuse = [world.light_diffuse] * 3
    if world.solver_iterations is not None:
        spec.option.iterations = world.solver_iterations
    for geom1, geom2 in world.pairs:
        spec.add_pair(geomname1=geom1, geomname2=geom2, condim=3, solref=list(world.pair_solref),
                      friction=[world.pair_friction, world.pair_friction, 0.005, 0.0001, 0.0001])
    return spec.compile()


def _top_level_bodies(spec: mujoco.MjSpec) -> list:
    """The bodies directly under an MJCF's worldbody, in file order."""
    bodies, body = [], spec.worldbody.first_body()
    while body is not None:
        bodies.append(body)
        body = spec.worldbody.next_body(body)
    return bodies


def fixture_bodies(model: mujoco.MjModel, target_body: str) -> tuple[str, ...]:
    """Names of the target's fixtures in a built model: the mocap bodies from the target file (prefix
    "target/", children of the world) other than the target body itself."""
    return tuple(model.body(b).name for b in range(1, model.nbody)
                 if model.body(b).name.startswith("target/") and model.body_parentid[b] == 0
                 and model.body_mocapid[b] >= 0 and model.body(b).name != target_body)


def _add_scene(spec: mujoco.MjSpec, index: int, variant: SceneVariant) -> None:
    """Adds the cover (mocap body `scene{index}/cover`) and the clutter (`scene{index}/clutter`), hidden."""
    name = f"scene{index}"
    spec.add_texture(name=f"{name}/texture", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=getattr(mujoco.mjtBuiltin, f"mjBUILTIN_{variant.texture.upper()}"),
                     rgb1=list(variant.rgb1), rgb2=list(variant.rgb2), width=256, height=256)
    material = spec.add_material(name=f"{name}/material", texrepeat=[6, 6])
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"{name}/texture"
    cover = spec.worldbody.add_body(name=f"{name}/cover", pos=list(HIDDEN), mocap=True)
    cover.add_geom(name=f"{name}/table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.42, 0.42, 0.0004],
                   pos=[0, 0, 0.0004], material=f"{name}/material")
    cover.add_geom(name=f"{name}/backdrop", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.0005, 0.6, 0.5],
                   pos=[0.394, 0, 0.5], material=f"{name}/material")
    clutter = spec.worldbody.add_body(name=f"{name}/clutter", pos=list(HIDDEN), mocap=True)
    for item in variant.distractors:
        size = list(item.size) + [0.0] * (3 - len(item.size))
        clutter.add_geom(name=f"distractor/{index}/{item.name}", pos=list(item.pos), size=size,
                         type=getattr(mujoco.mjtGeom, f"mjGEOM_{item.shape.upper()}"), rgba=list(item.rgba))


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
