"""Reach then execute in the simulator: localise the target in the third-person RGB-D view, deproject it,
move the hand to a start pose sampled in the task's start region around the localised point, then hand over
to the local policy — the paper's reaching phase, one vectorised rollout per episode group.

The aim point. A localiser names the target's top centre: directly above the target frame's origin, at the
height of the highest of the target's geoms (`target_top_height`) — the face of the USB hub, the socket and
the lock (the housing's centre: the hole itself sits within the task's jitter of it, a few millimetres, for
the local policy to find), the card reader's top, the block's top face. It is the part of the target the
third-person camera sees, and the tasks' start regions are given relative to the
target frame as that height plus the paper's offset (USB: the entrance at 2.5 cm, plus 10 cm). The oracle gets
this point's pixel; the learned localiser is trained on it (`render_scenes`).

The reach. From the localised point p, the target frame is estimated as p minus the top height; the start
site's goal is drawn uniformly in the task's box around frame + `Task.start_offset` (the box a reset of the
local setting draws from: USB 6 cm x 6 cm, 10 cm above the entrance), with a yaw drawn as a reset does. The
hand is driven there by relative actions at the env's speed limit (the Cartesian target moves straight at
the goal, one per-axis-clipped step per control step, as a robot's reach would), then holds until the reach's
time (`REACH_SECONDS`, the far setting's extra episode time) is up and the local policy takes over.

Frames and units: world frame (the robot frame of the third-person calibration), metres, radians; pixels
(u, v) as in `vital_jax.reach.camera`.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from vital_jax import spaces
from vital_jax.envs import Batched, EnvConfig, env_preset, get_setting, registry
from vital_jax.envs.core import VisuotactileEnv
from vital_jax.envs.rollout import rollout
from vital_jax.envs.settings import Setting
from vital_jax.reach.camera import deproject, project
from vital_jax.reach.config import LOCALISERS, TARGET_PROMPTS
from vital_jax.reach.learned import LearnedLocaliser, LocaliserConfig
from vital_jax.reach.localisers import (Localiser, MolmoHTTPLocaliser, MolmoLocaliser, NotFound,
                                        OracleLocaliser)

REACH_SECONDS = get_setting("far").reach_seconds  # the reach's share of a far episode; then Task.episode_seconds
DEPTH_WINDOW = 3  # px: the median over 3 x 3 pixels suits the simulator's 64-128 px images (camera.depth_at)
# Random training positions for the learned localiser: a square that covers every evaluation position
# (settings.SPATIAL_XY and FAR_XY lie within 0.32 m of the centre) and stays on the 0.8 m mat.
POSITION_HALF_RANGE = 0.34
LocaliserFor = Callable[[np.ndarray], Localiser]  # a world's true target pixel (u, v) -> that world's localiser


def target_top_height(env: VisuotactileEnv) -> float:
    """Height (m) of the aim point above the target frame: the top of the target body's geoms, at rest."""
    model = env.mj_model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body = model.body(env.task.target_body).id
    tops = []
    for geom in np.flatnonzero(model.geom_bodyid == body):
        rotation = data.geom_xmat[geom].reshape(3, 3)
        centre, half = model.geom_aabb[geom, :3], model.geom_aabb[geom, 3:]
        tops.append(data.geom_xpos[geom, 2] + rotation[2] @ centre + np.abs(rotation[2]) @ half)
    return float(max(tops) - env.task.world.target_pos[2])


def aim_points(env: VisuotactileEnv, target_pos: np.ndarray) -> np.ndarray:
    """The aim points (N, 3), world frame, m, of targets whose frames are at `target_pos` (N, 3)."""
    return np.asarray(target_pos, np.float64) + np.array([0.0, 0.0, target_top_height(env)])


def third_person_pixels(env: VisuotactileEnv, points: np.ndarray) -> np.ndarray:
    """The third-person camera's pixels (N, 2) (u, v) of world points (N, 3)."""
    calibration = env.third_person_calibration()
    return np.stack([project(p, calibration["intrinsics"], calibration["extrinsics"]) for p in points])


def random_position_setting(base: str, count: int, rng: np.random.Generator) -> Setting:
    """`base` (a setting's name) with `count` random target positions, uniform in the square of half side
    POSITION_HALF_RANGE: its scenes and hand start, at positions no evaluation uses exactly."""
    positions = rng.uniform(-POSITION_HALF_RANGE, POSITION_HALF_RANGE, (count, 2))
    return dataclasses.replace(get_setting(base), name=f"{base}_random_positions",
                               target_xy=tuple(map(tuple, positions.tolist())))


@functools.partial(jax.jit, static_argnums=0)
def jit_reset(env: Batched, keys: jax.Array):
    """`env.reset(keys)`, compiled once per env (num_worlds keys -> the batched State)."""
    return env.reset(keys)


def render_scenes(env: Batched, rng: jax.Array, rounds: int) -> dict[str, np.ndarray]:
    """Third-person views of `rounds` batched resets of `env` (num_worlds each) and their true aim points.

    Returns numpy: third_rgb uint8 (N, S, S, 3), third_depth float32 (N, S, S) metres along the optical
    axis, aim_point float64 (N, 3) world frame, m, and pixel float64 (N, 2) its (u, v), N = rounds * worlds."""
    parts = []
    for key in jax.random.split(rng, rounds):
        state = jax.device_get(jit_reset(env, jax.random.split(key, env.num_worlds)))
        points = aim_points(env, state.obs["privileged"]["target_pos"])
        parts.append({"third_rgb": state.obs["third_rgb"], "third_depth": state.obs["third_depth"],
                      "aim_point": points, "pixel": third_person_pixels(env, points)})
    return {name: np.concatenate([part[name] for part in parts]) for name in parts[0]}


def deproject_pixels(env: Batched, pixels: np.ndarray, third_depth: np.ndarray,
                     depth_window: int = DEPTH_WINDOW) -> tuple[np.ndarray, list[str]]:
    """World points (N, 3), m, seen at `pixels` (N, 2) (NaN rows: no pixel) in third-person depth images
    (N, S, S), metres along the optical axis; NaN where there is no valid depth (nothing behind the pixel, as
    off the table's far edge), with the reason in the list ("" where there is a point)."""
    calibration = env.third_person_calibration()
    points, reasons = np.full((len(pixels), 3), np.nan), [""] * len(pixels)
    for world, pixel in enumerate(pixels):
        if not np.all(np.isfinite(pixel)):
            continue
        try:
            points[world] = deproject(pixel, np.asarray(third_depth[world]), calibration["intrinsics"],
                                      calibration["extrinsics"], window=depth_window)
        except ValueError as error:
            reasons[world] = f"no depth: {error}"
    return points, reasons


def localise(env: Batched, third_rgb: np.ndarray, third_depth: np.ndarray, true_points: np.ndarray,
             localiser_for: LocaliserFor, depth_window: int = DEPTH_WINDOW) -> dict[str, np.ndarray]:
    """Asks each world's localiser for the target in its third-person view and deprojects the answer.

    Args:
      env: the batched env (for its task's prompt and its third-person calibration).
      third_rgb: uint8 (N, S, S, 3); third_depth: float32 (N, S, S), metres along the optical axis.
      true_points: (N, 3) the true aim points, world frame, m (their pixels go to `localiser_for`).
      localiser_for: a world's true pixel -> its localiser (the oracle needs it; others ignore it).

    Returns numpy per world: found bool (N,) (a pixel with valid depth under it), pixel (N, 2) the answer
    (NaN if none), true_pixel (N, 2), confidence (N,) (NaN if the localiser gives none), point (N, 3) the
    deprojected answer, world frame, m (NaN if not found), error_mm (N,) |point - true point| in mm (NaN if
    not found), and reason: why a world's target was not found ("" if it was).
    """
    prompt = TARGET_PROMPTS[env.task.name]
    true_pixels = third_person_pixels(env, true_points)
    count = len(true_points)
    pixel, confidence, not_found = np.full((count, 2), np.nan), np.full(count, np.nan), [""] * count
    for world in range(count):
        try:
            detection = localiser_for(true_pixels[world]).locate(np.asarray(third_rgb[world]), prompt)
        except NotFound as error:
            not_found[world] = f"not found: {error}"
            continue
        pixel[world] = detection.u, detection.v
        confidence[world] = np.nan if detection.confidence is None else detection.confidence
    point, no_depth = deproject_pixels(env, pixel, third_depth, depth_window)
    return {"found": np.all(np.isfinite(point), axis=1), "pixel": pixel, "true_pixel": true_pixels,
            "confidence": confidence, "point": point,
            "error_mm": 1000.0 * np.linalg.norm(point - true_points, axis=1),
            "reason": np.array([a or b for a, b in zip(not_found, no_depth)])}


def start_region(env: VisuotactileEnv, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centres (N, 3), half extent (3,)) of the start site's box for targets localised at `points` (N, 3)."""
    frames = points - np.array([0.0, 0.0, target_top_height(env)])
    return frames + np.asarray(env.task.start_offset), np.asarray(env.task.start_half_extent, np.float64)


def reach_goals(env: Batched, state, points: np.ndarray, found: np.ndarray,
                rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Samples each world's start pose around its localised point and the EE target that puts it there.

    Args:
      state: the batched state before the reach (host or device arrays).
      points: (N, 3) localised points, world frame, m; found: bool (N,). A world whose target was not found
        keeps its hand where it is.

    Returns numpy: site_goal (N, 3) where the start site should be (world, m), yaw (N,) rad, region_centre
    (N, 3) and region_half (3,) of the box it was drawn from, and ee_goal (N, 4): the EE target (x, y, z, yaw)
    that holds the start site there (the site's offset from the EE, measured in `state`, turned by the change
    of yaw)."""
    count = len(points)
    ee_target = np.asarray(state.info["ee_target"], np.float64)
    site = np.asarray(state.data.site_xpos[:, env.mj_model.site(env.task.start_site).id], np.float64)
    centres, half = start_region(env, np.where(found[:, None], points, 0.0))
    site_goal = centres + rng.uniform(-half, half, (count, 3))
    yaw = rng.uniform(-env.task.start_yaw, env.task.start_yaw, count)
    site_goal = np.where(found[:, None], site_goal, site)
    yaw = np.where(found, yaw, ee_target[:, 3])
    offset = ee_target[:, :3] - site
    turn = yaw - ee_target[:, 3]
    offset[:, :2] = np.stack(spaces.heading_to_world(offset[:, 0], offset[:, 1], turn), 1)
    ee_goal = np.concatenate([site_goal + offset, yaw[:, None]], axis=1)
    return {"site_goal": site_goal, "yaw": yaw, "region_centre": np.where(found[:, None], centres, np.nan),
            "region_half": half, "ee_goal": ee_goal}


def _reach(env: Batched, state, ee_goal: jax.Array, num_steps: int):
    """Drives every world's EE target straight at `ee_goal` (N, 4) for `num_steps` control steps, then
    renders the cameras once. Returns (state, the start site's path (num_steps, N, 3), world, m)."""
    config, task = env.config, env.task
    max_step = jnp.asarray(spaces.step_limits(config.max_speed, config.max_yaw_speed, config.control_hz), jnp.float32)
    site = env.mj_model.site(task.start_site).id
    gripper = jnp.full((env.num_worlds, 1), task.gripper_start) if task.gripper_action else None

    def body(state, _):
        target = state.info["ee_target"]
        # The env turns an action's translation by the EE target's yaw: undo that to move straight at the goal.
        delta = ee_goal - target
        heading = jnp.stack(spaces.world_to_heading(delta[:, 0], delta[:, 1], target[:, 3]), axis=1)
        action = jnp.clip(jnp.concatenate([heading, delta[:, 2:]], axis=1), -max_step, max_step)
        if gripper is not None:
            action = jnp.concatenate([action, gripper], axis=1)
        # The one-world step, without rendering: the reach reads only the hand's state.
        state = jax.vmap(env.env.step)(state, action)
        return state, state.data.site_xpos[:, site]

    state, path = jax.lax.scan(body, state, length=num_steps)
    return state.replace(obs={**state.obs, **env.render(state.data)}), path


class _Handover:
    """`env` whose reset answers the reached state, so that `rollout` runs the local policy from there."""

    def __init__(self, env: Batched, state):
        self.env, self.state = env, state

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, rngs: jax.Array):
        del rngs  # the worlds were reset before the reach
        return self.state


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4, 5))
def _reach_then_execute(env, act, init_policy, reach_steps, local_steps, keep, state, ee_goal, rng, params):
    """The reach, then `rollout` of the local policy from the reached state: one compiled function."""
    handover, path = _reach(env, state, ee_goal, reach_steps)
    return handover, path, rollout(_Handover(env, handover), act, init_policy, rng, local_steps, keep, params)


def reach_then_execute(env: Batched, localiser_for: LocaliserFor, act, init_policy, rng: jax.Array, params=None,
                       local_steps: int | None = None, reach_seconds: float = REACH_SECONDS,
                       keep: tuple[str, ...] = (), depth_window: int = DEPTH_WINDOW) -> dict:
    """One episode group: reset env.num_worlds worlds, localise, reach, run the local policy.

    Args:
      env: a `Batched` env whose config renders the third-person camera (third_person_size > 0).
      localiser_for: a world's true pixel -> its localiser (see `localiser_factory`).
      act, init_policy, params: the local policy, as for `vital_jax.envs.rollout.rollout` (one world).
      rng: seeds the resets, the sampled start poses and the policy.
      local_steps: control steps of the local policy (default: the task's episode, `Task.episode_seconds`).
      reach_seconds: time for the reach (the hand holds still once there).
      keep: observation keys of the local phase to return in `trajectory`.

    Returns a dict of numpy arrays over the N worlds: success bool (N,) (the local policy succeeded and the
    target was found), the `localise` entries (found, pixel, true_pixel, confidence, point, true_point,
    error_mm, reason), the `reach_goals` entries (site_goal, yaw, region_centre, region_half, ee_goal),
    reached (N, 3) the start site at handover, reached_pose (N, 4) the measured EE pose (x, y, z, yaw) at
    handover, reach_error_mm (N,) |reached - site_goal|, path (T, N, 3) the start site during the reach,
    third_rgb (N, S, S, 3) and third_depth (N, S, S) the views the localiser saw, handover_rgb the view at
    handover, calibration (the third-person camera's), and trajectory (the `rollout` record of the local
    phase).
    """
    if env.config.third_person_size <= 0:
        raise ValueError("reach_then_execute needs the third-person camera: set EnvConfig.third_person_size > 0")
    hz = env.config.control_hz
    local_steps = int(round(env.task.episode_seconds * hz)) if local_steps is None else local_steps
    k_reset, k_start, k_policy = jax.random.split(rng, 3)
    state = jit_reset(env, jax.random.split(k_reset, env.num_worlds))
    host = jax.device_get(state)
    true_points = aim_points(env, host.obs["privileged"]["target_pos"])
    located = localise(env, host.obs["third_rgb"], host.obs["third_depth"], true_points, localiser_for, depth_window)
    start_rng = np.random.default_rng(np.asarray(jax.random.key_data(k_start)))
    goals = reach_goals(env, host, located["point"], located["found"], start_rng)
    handover, path, trajectory = jax.device_get(_reach_then_execute(
        env, act, init_policy, int(round(reach_seconds * hz)), local_steps, tuple(keep), state,
        jnp.asarray(goals["ee_goal"], jnp.float32), k_policy, params))
    reached = np.asarray(handover.data.site_xpos[:, env.mj_model.site(env.task.start_site).id], np.float64)
    succeeded = np.asarray(trajectory["success"][1:] > 0).any(axis=0)
    return {"success": succeeded & located["found"], **located, "true_point": true_points, **goals,
            "reached": reached, "reached_pose": np.asarray(handover.obs["privileged"]["ee_pose"], np.float64),
            "reach_error_mm": 1000.0 * np.linalg.norm(reached - goals["site_goal"], axis=1),
            "path": np.asarray(path), "third_rgb": host.obs["third_rgb"], "third_depth": host.obs["third_depth"],
            "handover_rgb": np.asarray(handover.obs["third_rgb"]), "calibration": env.third_person_calibration(),
            "trajectory": trajectory}


def localiser_factory(kind: str, task: str, *, sigma_px: float = 0.0, outlier_prob: float = 0.0, seed: int = 0,
                      learned_dir=None, molmo_path=None, molmo_url: str | None = None,
                      molmo_trust_remote_code: bool = False) -> tuple[LocaliserFor, int | None]:
    """(localiser_for, the third-person image size it needs or None) for a kind of LOCALISERS.

    oracle: the true pixel with `sigma_px` Gaussian noise and `outlier_prob` outliers (one Generator seeded
    by `seed` across worlds and groups); learned: `LearnedLocaliser.load(learned_dir)` (its image size);
    molmo: Molmo from a local checkpoint `molmo_path` (which runs its own code: only with
    `molmo_trust_remote_code`), or a server at `molmo_url`."""
    if kind == "oracle":
        generator = np.random.default_rng(seed)
        return (lambda true_pixel: OracleLocaliser(true_pixel, sigma_px, outlier_prob, generator)), None
    if kind == "learned":
        if learned_dir is None:
            raise ValueError("the learned localiser needs learned_dir (a run of experiments/train_localiser.py)")
        learned = LearnedLocaliser.load(learned_dir)
        if learned.config.task != task:
            raise ValueError(f"{learned_dir}: a localiser for task {learned.config.task!r}, not {task!r}")
        return (lambda true_pixel: learned), learned.config.image_size
    if kind == "molmo":
        if (molmo_path is None) == (molmo_url is None):
            raise ValueError("the molmo localiser needs exactly one of molmo_path (a local checkpoint) and molmo_url")
        molmo = (MolmoLocaliser(molmo_path, trust_remote_code=molmo_trust_remote_code) if molmo_path is not None
                 else MolmoHTTPLocaliser(molmo_url))
        return (lambda true_pixel: molmo), None
    raise ValueError(f"unknown localiser {kind!r}; known: {', '.join(LOCALISERS)}")


def _error_summary(values_mm: np.ndarray) -> dict:
    """Median, 90th percentile and mean (mm) of the finite values, and every value (NaN: not found)."""
    finite = values_mm[np.isfinite(values_mm)]
    stats = {name: float(f(finite)) if finite.size else None
             for name, f in (("median", np.median), ("p90", lambda x: np.percentile(x, 90)), ("mean", np.mean))}
    return {**stats, "values": [None if not np.isfinite(v) else float(v) for v in values_mm]}


def evaluate_reach(task: str, act, init_policy, params=None, *, setting: str = "far", localiser: str = "oracle",
                   episodes: int = 20, num_worlds: int = 10, seed: int = 0, config: EnvConfig | None = None,
                   **localiser_options) -> dict:
    """Reach-then-execute episodes of a local policy with one kind of localiser, for eval.py's table.

    Args:
      task, setting: the env (default "far": five novel positions with distractors, the hand far away).
      act, init_policy, params: the local policy, one world (`vital_jax.envs.rollout.rollout`'s contract),
        at `config.control_hz`.
      localiser: one of LOCALISERS; `localiser_options` go to `localiser_factory` (sigma_px, outlier_prob,
        learned_dir, molmo_path, molmo_url, molmo_trust_remote_code).
      episodes, num_worlds: episodes in all, in groups of num_worlds worlds (the last group is cut).
      config: the env config the policy runs in (default: the "cpu" preset, 6 Hz); its third-person size is
        the learned localiser's, else its own, else LocaliserConfig's default.

    Returns {task, setting, localiser, episodes, successes, success_rate, found (targets found),
    localisation_error_mm and reach_error_mm ({median, p90, mean, values}, NaN-free statistics over the
    found targets), groups (each group's `reach_then_execute` result, without its trajectory)}.
    """
    localiser_for, image_size = localiser_factory(localiser, task, seed=seed, **localiser_options)
    config = config or env_preset("cpu")
    size = image_size or config.third_person_size or LocaliserConfig().image_size
    env = Batched(registry.load(task, dataclasses.replace(config, third_person_size=size), num_worlds, setting))
    rng = jax.random.PRNGKey(seed)
    groups = []
    while sum(len(g["success"]) for g in groups) < episodes:
        rng, key = jax.random.split(rng)
        result = reach_then_execute(env, localiser_for, act, init_policy, key, params)
        result.pop("trajectory")
        groups.append(result)
    success, found, error_mm, reach_error_mm = (np.concatenate([g[name] for g in groups])[:episodes] for name in
                                                ("success", "found", "error_mm", "reach_error_mm"))
    return {"task": task, "setting": setting, "localiser": localiser, "episodes": episodes,
            "successes": int(success.sum()), "success_rate": float(success.mean()), "found": int(found.sum()),
            "localisation_error_mm": _error_summary(error_mm),
            "reach_error_mm": _error_summary(np.where(found, reach_error_mm, np.nan)), "groups": groups}
