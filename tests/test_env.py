"""The environment contract on jit-compiled, batched step functions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import TEST_IMAGE, TEST_WORLDS
from vital_jax.envs import make_task
from vital_jax.envs.world import Semantic, build_model, semantic_table

KEYS = jax.random.split(jax.random.PRNGKey(0), TEST_WORLDS)


@pytest.fixture(scope="module")
def first(usb):
    return usb.reset(KEYS)


def test_observation_spec(usb, first):
    obs = first.obs
    assert obs["wrist_rgb"].shape == (TEST_WORLDS, TEST_IMAGE, TEST_IMAGE, 3) and obs["wrist_rgb"].dtype == jnp.uint8
    assert obs["wrist_seg"].shape == (TEST_WORLDS, TEST_IMAGE, TEST_IMAGE) and obs["wrist_seg"].dtype == jnp.int32
    assert "wrist_depth" not in obs  # rendered only when asked (EnvConfig.render_depth): no policy reads it
    assert obs["tactile"].shape == (TEST_WORLDS, 15) and obs["tactile"].dtype == jnp.float32
    assert set(obs["privileged"]) == {"tool_pos", "tool_quat", "goal_pos", "target_pos", "ee_pose", "tool_vel",
                                      "tip_errors", "goal_yaw"}
    assert usb.env.action_size == 4


def test_wrist_camera_sees_tool_and_target(first):
    """At the start the held plug and, below it, the port are both in the wrist view."""
    seg = np.asarray(first.obs["wrist_seg"])
    for world in range(TEST_WORLDS):
        classes = set(np.unique(seg[world]))
        assert {Semantic.HELD, Semantic.TARGET, Semantic.GRIPPER, Semantic.BACKGROUND} <= classes
        rows_held = np.nonzero((seg[world] == Semantic.HELD).any(axis=1))[0]
        rows_target = np.nonzero((seg[world] == Semantic.TARGET).any(axis=1))[0]
        assert rows_target.mean() > rows_held.mean()  # the port appears below the plug in the image
    assert np.asarray(first.obs["wrist_rgb"]).std() > 10  # not a blank image


def test_start_region(usb, first):
    """The plug tip starts in the 6 cm x 6 cm square 10 cm above the port entrance."""
    tip = np.asarray(first.obs["privileged"]["tool_pos"])
    entrance = np.asarray(first.obs["privileged"]["goal_pos"]) + np.array([0, 0, 0.012])
    assert np.all(np.abs(tip[:, :2] - entrance[:, :2]) <= 0.0305)
    np.testing.assert_allclose(tip[:, 2] - entrance[:, 2], 0.10, atol=0.002)


def test_reset_is_deterministic(usb, first):
    again = usb.reset(KEYS)
    np.testing.assert_array_equal(np.asarray(again.obs["wrist_rgb"]), np.asarray(first.obs["wrist_rgb"]))
    np.testing.assert_array_equal(np.asarray(again.obs["tactile"]), np.asarray(first.obs["tactile"]))


def test_step_moves_in_ee_frame_and_clips(usb, first):
    """A huge +x action moves the hand by at most max_speed / control_hz along its yawed x axis."""
    c = usb.env.config
    action = jnp.zeros((TEST_WORLDS, 4)).at[:, 0].set(1.0)
    state = usb.step(first, action)
    before, after = np.asarray(first.info["ee_target"]), np.asarray(state.info["ee_target"])
    step = c.max_speed / c.control_hz
    yaw = before[:, 3]
    np.testing.assert_allclose(after[:, 0] - before[:, 0], step * np.cos(yaw), atol=1e-6)
    np.testing.assert_allclose(after[:, 1] - before[:, 1], step * np.sin(yaw), atol=1e-6)
    moved = np.asarray(state.obs["privileged"]["ee_pose"])[:, :2] - np.asarray(first.obs["privileged"]["ee_pose"])[:, :2]
    assert np.all(np.linalg.norm(moved, axis=1) < step * 1.05)
    assert np.all(np.linalg.norm(moved, axis=1) > step * 0.5)  # the position controller tracks it


def test_step_compiles_once(usb, first):
    state = usb.step(first, jnp.zeros((TEST_WORLDS, 4)))
    usb.step(state, jnp.ones((TEST_WORLDS, 4)) * 1e-3)
    assert usb.step._cache_size() == 1


def test_nan_action_is_zeroed_counted_and_isolated(usb, first):
    zero = jnp.zeros((TEST_WORLDS, 4))
    bad = zero.at[0, 1].set(jnp.nan).at[1, 2].set(-0.005)
    good = zero.at[1, 2].set(-0.005)
    s_bad, s_good = usb.step(first, bad), usb.step(first, good)
    assert np.asarray(s_bad.metrics["bad_actions"]).tolist() == [1.0, 0.0]
    for leaf_bad, leaf_good in zip(jax.tree.leaves(s_bad.obs), jax.tree.leaves(s_good.obs)):
        np.testing.assert_array_equal(np.asarray(leaf_bad), np.asarray(leaf_good))
    assert np.all(np.isfinite(np.asarray(s_bad.data.qpos)))
    s_inf = usb.step(first, zero.at[0].set(jnp.inf))
    assert np.asarray(s_inf.metrics["bad_actions"])[0] == 1.0


def test_diverged_world_is_failed_and_reset_alone(usb, first):
    """A world whose velocities blow up is marked failed, done, and auto-reset; the other world goes on."""
    qvel = first.data.qvel.at[0].set(1e4)
    state = usb.step(first.replace(data=first.data.replace(qvel=qvel)), jnp.zeros((TEST_WORLDS, 4)))
    assert np.asarray(state.done).tolist() == [True, False]
    assert np.asarray(state.info["failed"]).tolist() == [True, False]
    assert np.asarray(state.metrics["diverged"]).tolist() == [1.0, 0.0]
    assert np.asarray(state.info["steps"]).tolist() == [0, 1]  # world 0 restarted
    assert np.all(np.isfinite(np.asarray(state.data.qpos)))
    normal = usb.step(first, jnp.zeros((TEST_WORLDS, 4)))
    np.testing.assert_array_equal(np.asarray(state.obs["tactile"])[1], np.asarray(normal.obs["tactile"])[1])


def test_episode_limit_truncates_and_keeps_final_obs(usb, first):
    state = first
    for _ in range(4):
        previous, state = state, usb.step(state, jnp.zeros((TEST_WORLDS, 4)).at[:, 2].set(-0.002))
    assert np.all(np.asarray(state.info["truncated"])) and np.all(np.asarray(state.done))
    assert not np.any(np.asarray(state.info["terminated"]))
    assert np.asarray(state.info["steps"]).tolist() == [0, 0]
    final_tip = np.asarray(state.info["final_obs"]["privileged"]["tool_pos"])
    restarted_tip = np.asarray(state.obs["privileged"]["tool_pos"])
    assert np.all(final_tip[:, 2] < np.asarray(previous.obs["privileged"]["tool_pos"])[:, 2])  # it kept descending
    assert np.all(np.abs(restarted_tip[:, 2] - np.asarray(first.obs["privileged"]["tool_pos"])[:, 2]) < 1e-3)


def test_bad_action_shape_raises(usb, first):
    with pytest.raises(ValueError, match="actions must have shape"):
        usb.batched.step(first, jnp.zeros((TEST_WORLDS, 5)))


def test_semantic_table_covers_pick():
    model = build_model(make_task("pick").world)
    table = semantic_table(model)
    assert table[model.geom("target/block").id] == Semantic.TARGET
    assert table[model.geom("hand/skin_pad").id] == Semantic.GRIPPER
    assert table[model.geom("green_mat").id] == Semantic.BACKGROUND
    assert table[model.ngeom] == Semantic.BACKGROUND


def test_unknown_task_and_impl_raise():
    from vital_jax.envs import EnvConfig, VisuotactileEnv

    with pytest.raises(ValueError, match="unknown task"):
        make_task("screwdriver")
    with pytest.raises(ValueError, match="impl"):
        VisuotactileEnv(make_task("usb"), EnvConfig(impl="cuda"))


def test_no_contact_tactile_is_noise(first, usb):
    """Free in the air, the baseline-subtracted skin reads only noise (a few sigma at most)."""
    assert np.abs(np.asarray(first.obs["tactile"])).max() < 6 * usb.env.config.tactile.noise_std


def test_scene_hooks_build(tmp_path):
    """Scene variants and a user's background image are data, read by build_model."""
    import cv2
    import dataclasses

    from vital_jax.envs.settings import SCENES

    image = tmp_path / "table.png"
    cv2.imwrite(str(image), np.random.default_rng(0).integers(0, 255, (16, 16, 3), dtype=np.uint8))
    task = make_task("usb", {"scenes": SCENES, "background_image": str(image), "light_diffuse": 0.3})
    model = build_model(task.world)
    assert semantic_table(model)[model.geom("distractor/0/mug").id] == Semantic.DISTRACTOR
    assert model.body("scene2/cover").mocapid[0] >= 0 and model.body("target/port").mocapid[0] >= 0
    assert model.ntex == 1 + len(SCENES) and model.light("key_light").diffuse[0] == pytest.approx(0.3)
    with pytest.raises(FileNotFoundError, match="background_image"):
        build_model(dataclasses.replace(task.world, background_image=str(tmp_path / "missing.png")))


def test_action_noise_executes_noisy_actions_on_the_translation_only():
    """ActionNoise (collect.py --dart-mm) hands the wrapped env the action plus Gaussian noise of its std on
    the first `dims` values, drawn from the world's rng (the same state gives the same noise), and the others
    untouched; std 0 is the identity and a negative std is refused."""
    import types

    from vital_jax.envs import ActionNoise

    class Executed:  # stands in for an env: its step returns the action it was given
        def step(self, state, action):
            return action

    env = ActionNoise(Executed(), std=0.001, dims=3)
    action = jnp.asarray([0.002, -0.001, 0.0, 0.05])
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)  # 4000 worlds' rngs
    executed = np.asarray(jax.vmap(lambda rng: env.step(types.SimpleNamespace(info={"rng": rng}), action))(keys))
    noise = executed - np.asarray(action)
    assert np.all(noise[:, 3] == 0.0)
    assert np.all(np.abs(noise[:, :3].mean(0)) < 4 * 0.001 / np.sqrt(4000))
    np.testing.assert_allclose(noise[:, :3].std(0), 0.001, rtol=0.05)
    assert abs(np.corrcoef(noise[:, 0], noise[:, 1])[0, 1]) < 0.05  # independent per axis
    one = types.SimpleNamespace(info={"rng": jax.random.PRNGKey(5)})
    np.testing.assert_array_equal(env.step(one, action), env.step(one, action))
    np.testing.assert_array_equal(ActionNoise(Executed(), std=0.0).step(one, action), action)
    with pytest.raises(ValueError, match="std must be >= 0"):
        ActionNoise(Executed(), std=-1.0)
