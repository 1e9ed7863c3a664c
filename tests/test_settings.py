"""Evaluation settings (deterministic, placed where they say) and the calibrated third-person RGB-D camera."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from vital_jax.envs import Batched, env_preset, get_setting
from vital_jax.envs.core import VisuotactileEnv
from vital_jax.envs.settings import FAR_START, Setting
from vital_jax.envs.tasks import make_task
from vital_jax.envs.world import Semantic

WORLDS = 4
THIRD = 128
CONFIG = dataclasses.replace(env_preset("cpu"), image_size=32, third_person_size=THIRD)
RNG = np.random.default_rng(3)
RANDOM_XY = tuple((float(x), float(y)) for x, y in RNG.uniform(-0.3, 0.3, (WORLDS, 2)))


@pytest.fixture(scope="module")
def calibration_env():
    """USB worlds whose targets sit at random positions (one per world, by the reset's draw)."""
    setting = Setting("random", RANDOM_XY, get_setting("scene").scenes)
    env = VisuotactileEnv(make_task("usb"), CONFIG, WORLDS, setting)
    return env, jax.jit(Batched(env).reset)


def _project(point, calibration):
    """World point -> continuous pixel (u, v) and depth along the optical axis (an independent pinhole model)."""
    extrinsics = np.asarray(calibration["extrinsics"])
    k = calibration["intrinsics"]
    cam = extrinsics[:3, :3].T @ (point - extrinsics[:3, 3])
    return np.array([k["fx"] * cam[0] / cam[2] + k["cx"], k["fy"] * cam[1] / cam[2] + k["cy"]]), cam[2]


def _deproject(uv, depth, calibration):
    extrinsics = np.asarray(calibration["extrinsics"])
    k = calibration["intrinsics"]
    cam = np.array([(uv[0] - k["cx"]) / k["fx"] * depth, (uv[1] - k["cy"]) / k["fy"] * depth, depth])
    return extrinsics[:3, :3] @ cam + extrinsics[:3, 3]


def test_deprojected_target_pixel_lands_on_the_target(calibration_env):
    env, reset = calibration_env
    calibration = env.third_person_calibration()
    errors = []
    for seed in range(3):
        state = reset(jax.random.split(jax.random.PRNGKey(seed), WORLDS))
        targets = np.asarray(state.info["target_pos"])
        depth = np.asarray(state.obs["third_depth"])
        seg = np.asarray(state.obs["third_seg"])
        for world in range(WORLDS):
            point = targets[world] + np.array([0.02, 0.0, 0.025])  # on the hub's top face, beside the port
            uv, _ = _project(point, calibration)
            row, col = int(uv[1]), int(uv[0])
            assert seg[world, row, col] == Semantic.TARGET  # the pixel does show the target
            errors.append(np.linalg.norm(_deproject(uv, depth[world, row, col], calibration) - point))
    assert max(errors) < 0.005, f"deprojection errors (m): {np.round(errors, 4)}"


def test_calibration_is_opencv_convention(calibration_env):
    """The camera looks at the table: the table centre is in front (z > 0) and below the image centre line."""
    env, _ = calibration_env
    calibration = env.third_person_calibration()
    uv, depth = _project(np.zeros(3), calibration)
    assert depth > 0 and 0 < uv[0] < THIRD and THIRD / 2 < uv[1] < THIRD
    extrinsics = np.asarray(calibration["extrinsics"])
    np.testing.assert_allclose(extrinsics[:3, :3] @ extrinsics[:3, :3].T, np.eye(3), atol=1e-6)


@pytest.mark.parametrize("name", ["in_domain", "spatial", "scene", "spatial_scene", "far"])
def test_settings_are_deterministic_and_place_what_they_say(name):
    setting = get_setting(name)
    task = make_task("usb")
    env = VisuotactileEnv(task, dataclasses.replace(CONFIG, third_person_size=0), WORLDS, setting)
    reset = jax.jit(jax.vmap(env.reset))
    keys = jax.random.split(jax.random.PRNGKey(11), WORLDS)
    first, again = reset(keys), reset(keys)
    np.testing.assert_array_equal(np.asarray(first.data.mocap_pos), np.asarray(again.data.mocap_pos))
    targets = np.asarray(first.info["target_pos"])
    allowed = np.asarray(setting.target_xy)
    assert all(np.min(np.linalg.norm(allowed - t[:2], axis=1)) < 1e-6 for t in targets)
    ee = np.asarray(first.obs["privileged"]["ee_pose"])[:, :3]
    if setting.far_start:
        centre, half = (np.asarray(v) for v in FAR_START)
        assert np.all(np.abs(ee - centre) <= half + 1e-3)
    else:
        assert np.all(np.abs(ee[:, :2] - targets[:, :2]) <= np.asarray(task.start_half_extent)[:2] + 1e-3)
    m = env.mj_model
    shown = [sum(np.asarray(first.data.mocap_pos)[w, m.body(f"scene{i}/cover").mocapid[0], 2] == 0.0
                 for i in range(len(setting.scenes))) for w in range(WORLDS)]
    assert shown == [1 if setting.scenes else 0] * WORLDS  # exactly one configuration visible, or none
