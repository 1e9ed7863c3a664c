"""Every task: reset/step under jit and vmap, and success detection on scripted successes and failures.

Success is checked on native MuJoCo kinematics (the task functions are jax.numpy and accept MjData arrays),
with the hand placed so that the tool is exactly where the script says — independent of the experts.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vital_jax.envs import TASKS, Batched, env_preset, make_env
from vital_jax.envs.core import HAND_JOINTS

WORLDS = 2
CONFIG = dataclasses.replace(env_preset("cpu"), image_size=32)


@pytest.mark.parametrize("task", TASKS)
def test_reset_and_step_under_jit_and_vmap(task):
    env = make_env(task, CONFIG, WORLDS)
    batched = Batched(env)
    state = jax.jit(batched.reset)(jax.random.split(jax.random.PRNGKey(0), WORLDS))
    action = jnp.zeros((WORLDS, env.action_size)).at[:, 2].set(-0.005)
    step = jax.jit(batched.step)
    for _ in range(2):
        state = step(state, action)
    assert state.obs["wrist_rgb"].shape == (WORLDS, 32, 32, 3)
    assert state.obs["tactile"].shape == (WORLDS, 15)
    assert np.all(np.isfinite(np.asarray(state.data.qpos)))
    assert not np.any(np.asarray(state.done))
    ee = np.asarray(state.obs["privileged"]["ee_pose"])
    assert np.all(np.asarray(state.info["steps"]) == 2) and np.all(ee[:, 2] > 0.1)
    seg = np.asarray(state.obs["wrist_seg"])
    assert all(len(np.unique(seg[w])) >= 3 for w in range(WORLDS))  # the gripper, its tool or target, background


def _placed(env, tool_point_offset, yaw=0.0, skin=None):
    """MjData with the hand placed so that the task's tool point sits at target + offset (m)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(env._init_qpos)
    if skin is not None:
        d.qpos[[m.joint(j).qposadr[0] for j in ("hand/skin_tilt_x",)]] = skin
    mujoco.mj_kinematics(m, d)
    target = np.asarray(env.task.world.target_pos)
    tool = np.asarray(env.task.privileged(m, d, target)["tool_pos"])
    goal = np.asarray(env.task.privileged(m, d, target)["goal_pos"])
    hand = [m.joint(j).qposadr[0] for j in HAND_JOINTS]
    d.qpos[hand[:3]] += goal + np.asarray(tool_point_offset) - tool
    d.qpos[hand[3]] = yaw
    mujoco.mj_kinematics(m, d)
    return d


def _success(env, d, tool_vel=np.zeros(3)):
    privileged = env.task.privileged(env.mj_model, d, np.asarray(env.task.world.target_pos))
    return bool(env.task.success(env.mj_model, d, {**privileged, "tool_vel": jnp.asarray(tool_vel)}, env.ctrl_dt))


@pytest.fixture(scope="module")
def envs():
    return {task: make_env(task, CONFIG, 1) for task in TASKS}


@pytest.mark.parametrize("task", ["usb", "plug", "key"])
def test_insertion_success_and_failures(envs, task):
    env = envs[task]
    assert _success(env, _placed(env, (0.0, 0.0, 0.0004)))  # home: every tip at its hole's bottom
    assert not _success(env, _placed(env, (0.0, 0.0, 0.003)))  # 3 mm short of the bottom
    assert not _success(env, _placed(env, (0.0015, 0.0, 0.0)))  # beside the hole
    assert not _success(env, _placed(env, (0.0, 0.0, 0.0), skin=0.15))  # tilted past 0.1 rad in the fingers


def test_plug_needs_both_prongs(envs):
    """Yawed about its centre, the plug's mean tip is at the goal but each prong is 1.3 mm off its slot."""
    env = envs["plug"]
    assert not _success(env, _placed(env, (0.0, 0.0, 0.0), yaw=0.2))


def test_card_swipe_success_and_failures(envs):
    env = envs["card"]
    task = env.task
    # Offsets from the goal (head x + half the card + 5 mm, mid read zone): the stripe's centre 0.5 mm past
    # head + half the card, i.e. the card's trailing end has just passed the head.
    passing = (-0.0045, 0.0, 0.0)
    speed = np.array([0.04, 0.0, 0.0])

    def at(offset, vel):
        d = _placed(env, offset)
        return _success(env, d, vel)

    assert at(passing, speed)
    assert not at(passing, np.array([0.005, 0.0, 0.0]))  # too slow for the reader
    assert not at(passing, np.array([0.1, 0.0, 0.0]))  # too fast
    assert not at((passing[0], 0.0, 0.0075), speed)  # 7.5 mm higher: above the read zone
    assert not at((passing[0], 0.0012, 0.0), speed)  # outside the slot's width
    assert not at((passing[0] - 0.01, 0.0, 0.0), speed)  # the card's end has not passed the head yet
    assert not at((passing[0] + 0.03, 0.0, 0.0), speed)  # passed long ago (the crossing counts once)
    assert task.speed_window[0] < speed[0] < task.speed_window[1]


def test_pick_success_and_failure(envs):
    env = envs["pick"]
    m = env.mj_model
    for lift, expected in ((0.051, True), (0.03, False)):
        d = mujoco.MjData(m)
        d.qpos[:] = np.asarray(env._init_qpos)
        block = m.joint("target/block").qposadr[0]
        d.qpos[block + 2] += lift
        mujoco.mj_kinematics(m, d)
        assert _success(env, d) == expected
