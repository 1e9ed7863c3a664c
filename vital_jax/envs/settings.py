"""The paper's evaluation settings, as data: where the target goes, what clutters the scene, where the hand
starts. Each is deterministic given the reset rng.

- `in_domain`: green screen, the target at its training position.
- `spatial`: three fixed novel target positions; the hand starts in the task's region around the new target
  (the paper's manual initialisation). Two are near the green mat's edge, so wood enters the wrist view.
- `scene`: three fixed cluttered configurations (distractors of several shapes and colours, a textured table
  and backdrop, a turned key light), the target at its training position.
- `spatial_scene`: both at once (a position and a configuration drawn independently per reset).
- `far`: five novel positions with the cluttered configurations, the hand starting above the table's centre,
  outside the local region: what the reaching phase solves.

The worlds carry every configuration of a setting as hidden mocap bodies; a reset shows one of them.
"""

from __future__ import annotations

import dataclasses

from vital_jax.envs.names import SETTING_NAMES
from vital_jax.envs.world import Distractor, SceneVariant


@dataclasses.dataclass(frozen=True)
class Setting:
    """target_xy: candidate (x, y) target positions, metres, world frame (one drawn per reset).
    scenes: cluttered configurations (one drawn per reset; empty: the green screen).
    far_start: the hand starts in `FAR_START` instead of the task's local region.
    reach_seconds: time added to the task's `episode_seconds` for the reach from the far start, s (0: a local
      start)."""

    name: str
    target_xy: tuple[tuple[float, float], ...]
    scenes: tuple[SceneVariant, ...] = ()
    far_start: bool = False
    reach_seconds: float = 0.0


TRAINING_XY = ((0.0, 0.0),)
SPATIAL_XY = ((0.12, -0.1), (-0.22, 0.3), (0.3, -0.32))
FAR_XY = ((0.25, 0.2), (-0.25, 0.22), (0.24, -0.22), (-0.22, -0.25), (0.32, 0.02))
# Centre and half extent (m) of the ee start box for `far`: above the table's centre, 25 cm up.
FAR_START = ((0.0, 0.0, 0.25), (0.04, 0.04, 0.02))

SCENES = (
    SceneVariant(
        distractors=(
            Distractor("mug", "cylinder", (0.035, 0.045), (0.09, 0.07, 0.045), (0.85, 0.75, 0.15, 1)),
            Distractor("ball", "sphere", (0.03,), (-0.07, -0.09, 0.03), (0.2, 0.4, 0.9, 1)),
            Distractor("box", "box", (0.03, 0.05, 0.02), (0.12, -0.1, 0.02), (0.9, 0.5, 0.1, 1)),
        ),
        texture="checker", rgb1=(0.55, 0.42, 0.3), rgb2=(0.35, 0.25, 0.18), light_yaw=0.6, light_pitch=0.3),
    SceneVariant(
        distractors=(
            Distractor("bottle", "capsule", (0.025, 0.06), (-0.1, 0.06, 0.085), (0.1, 0.7, 0.7, 1)),
            Distractor("block", "box", (0.025, 0.025, 0.025), (0.07, -0.06, 0.025), (0.7, 0.1, 0.6, 1)),
            Distractor("egg", "ellipsoid", (0.04, 0.03, 0.025), (0.1, 0.1, 0.025), (0.95, 0.95, 0.9, 1)),
            Distractor("can", "cylinder", (0.03, 0.05), (-0.12, -0.08, 0.05), (0.8, 0.1, 0.1, 1)),
        ),
        texture="gradient", rgb1=(0.8, 0.8, 0.78), rgb2=(0.4, 0.42, 0.5), light_yaw=-0.8, light_pitch=-0.35),
    SceneVariant(
        distractors=(
            Distractor("brick", "box", (0.06, 0.02, 0.015), (0.0, 0.1, 0.015), (0.6, 0.3, 0.2, 1)),
            Distractor("pebble", "sphere", (0.02,), (0.08, -0.05, 0.02), (0.3, 0.3, 0.3, 1)),
            Distractor("tube", "capsule", (0.015, 0.05), (-0.09, -0.03, 0.065), (0.1, 0.5, 0.2, 1)),
        ),
        texture="checker", rgb1=(0.15, 0.15, 0.2), rgb2=(0.6, 0.6, 0.65), light_yaw=1.5, light_pitch=0.45),
)

SETTINGS = {
    "in_domain": Setting("in_domain", TRAINING_XY),
    "spatial": Setting("spatial", SPATIAL_XY),
    "scene": Setting("scene", TRAINING_XY, SCENES),
    "spatial_scene": Setting("spatial_scene", SPATIAL_XY, SCENES),
    "far": Setting("far", FAR_XY, SCENES, far_start=True, reach_seconds=8.0),
}
assert tuple(SETTINGS) == SETTING_NAMES, "vital_jax.envs.names.SETTING_NAMES must name SETTINGS in order"


def get_setting(name: str) -> Setting:
    if name not in SETTINGS:
        raise ValueError(f"unknown setting {name!r}; known: {', '.join(SETTINGS)}")
    return SETTINGS[name]
