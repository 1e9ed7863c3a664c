"""Reach then execute: the zero-noise oracle puts the hand in the task's start region above the true target
and hands over to the local policy; the learned localiser's network, decoding, training and run directory."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import TEST_IMAGE, TEST_WORLDS
from vital_jax.envs import Batched, env_preset, experts, registry
from vital_jax.reach import TARGET_PROMPTS, Detection, NotFound, depth_at
from vital_jax.reach import execute, learned

THIRD_PERSON = 64
# A faster hand than the default 6 cm/s keeps the reach from the far start short: what is tested is where it
# ends, and the reach reads its speed limit from the config.
MAX_SPEED = 0.2
REACH_SECONDS = 2.5  # the farthest start site is 0.35 m away: 1.7 s at the hand's pace, then it settles
LOCAL_STEPS = 10
REACH_TOLERANCE_MM = 3.0


@pytest.fixture(scope="module")
def reached():
    """Two USB worlds of the far setting at the expert rate: the oracle at zero noise, the scripted expert."""
    # The servo lags its setpoint by about 11.5 ms of motion (2 / omega, critically damped at 30 kN/m), so the
    # 1.2 mm lead of the cpu preset caps the hand near 10 cm/s; this quick reach at 20 cm/s needs a 3 mm lead.
    config = dataclasses.replace(env_preset("cpu"), image_size=TEST_IMAGE, third_person_size=THIRD_PERSON,
                                 control_hz=30.0, max_speed=MAX_SPEED, max_lead=0.003)
    env = Batched(registry.load("usb", config, TEST_WORLDS, "far"))
    localiser_for, _ = execute.localiser_factory("oracle", "usb")
    result = execute.reach_then_execute(env, localiser_for, experts.make_expert(env), experts.init,
                                        jax.random.PRNGKey(3), local_steps=LOCAL_STEPS, reach_seconds=REACH_SECONDS)
    return env, result


def test_aim_point_is_the_housing_over_the_port(reached):
    """The aim point (the target's top centre, from its geoms) is the housing's centre at the entrance's
    height: what a localiser sees of the target. The port itself sits within the task's jitter of it (the
    local policy finds it), and not on it."""
    env, _ = reached
    assert execute.target_top_height(env) == pytest.approx(0.025)
    state = execute.jit_reset(env, jax.random.split(jax.random.PRNGKey(5), TEST_WORLDS))
    entrance = np.asarray(state.data.site_xpos[:, env.mj_model.site("target/port_entrance").id])
    aim = execute.aim_points(env, np.asarray(state.obs["privileged"]["target_pos"]))
    housing = np.asarray(state.data.xpos[:, env.mj_model.body("target/hub").id])
    np.testing.assert_allclose(aim[:, :2], housing[:, :2], atol=1e-6)
    np.testing.assert_allclose(aim[:, 2], entrance[:, 2], atol=1e-6)
    offset = np.abs(entrance[:, :2] - aim[:, :2])
    assert np.all(offset <= env.task.target_jitter[0] + 1e-6) and np.all(np.linalg.norm(offset, axis=1) > 1e-5)


def test_oracle_localisation_is_exact_up_to_the_depth_pixel(reached):
    env, result = reached
    np.testing.assert_array_equal(result["pixel"], result["true_pixel"])
    assert result["found"].all() and (result["reason"] == "").all()
    fx = env.third_person_calibration()["intrinsics"]["fx"]
    for world in range(TEST_WORLDS):
        # Metres a pixel spans at the target's depth: the point is read at the pixel's centre.
        footprint_mm = 1000.0 * depth_at(result["third_depth"][world], result["true_pixel"][world], window=1) / fx
        assert result["error_mm"][world] < 0.5 * footprint_mm, (world, result["error_mm"][world], footprint_mm)


def test_hand_reaches_the_sampled_start_in_the_region_above_the_target(reached):
    env, result = reached
    half = np.asarray(env.task.start_half_extent)
    # The hand really came from far away, and ended where the start pose was sampled.
    assert np.all(np.linalg.norm(result["path"][0] - result["site_goal"], axis=1) > 0.2)
    assert np.all(result["reach_error_mm"] < REACH_TOLERANCE_MM), result["reach_error_mm"]
    assert np.all(np.abs(result["site_goal"] - result["region_centre"]) <= half + 1e-9)
    assert np.all(np.abs(result["yaw"]) <= env.task.start_yaw)
    np.testing.assert_allclose(result["reached_pose"][:, 3], result["yaw"], atol=0.005)
    # The paper's region, about the true entrance: the plug tip 10 cm above it, within 6 cm x 6 cm — up to
    # the localisation error and the reach's tolerance.
    slack = (result["error_mm"] + REACH_TOLERANCE_MM)[:, None] / 1000.0
    offset = result["reached"] - result["true_point"]
    assert np.all(np.abs(offset[:, :2]) <= 0.03 + slack)
    assert np.all(np.abs(offset[:, 2] - 0.10) <= slack[:, 0])
    assert np.ptp(offset[:, 0]) > 1e-3  # sampled, not the same point in every world


def test_local_policy_starts_from_the_reached_state(reached):
    """The handover keeps the reached state: the local phase's first record is the hand at the start pose
    (a fresh reset would put it back in the far start), and the expert then moves it towards the port."""
    _, result = reached
    tips = result["trajectory"]["privileged"]["tool_pos"]
    assert tips.shape == (LOCAL_STEPS + 1, TEST_WORLDS, 3)
    np.testing.assert_allclose(tips[0], result["reached"], atol=1e-4)
    assert np.all(tips[-1, :, 2] < tips[0, :, 2] - 0.01)
    assert not result["success"].any()  # ten steps do not insert a plug; success needs the local policy's


class _Answers:
    """A localiser giving fixed answers per world: a Detection, or NotFound."""

    def __init__(self, answer):
        self.answer = answer

    def locate(self, rgb, prompt):
        assert prompt == TARGET_PROMPTS["usb"]
        if self.answer is None:
            raise NotFound("nothing there")
        return self.answer


def test_not_found_and_no_depth_keep_the_hand_where_it_is(reached):
    env, result = reached
    answers = iter([_Answers(None), _Answers(Detection(0.5 * THIRD_PERSON, 0.5))])  # the top row: no geometry
    located = execute.localise(env, result["third_rgb"], result["third_depth"], result["true_point"],
                               lambda _: next(answers))
    assert not located["found"].any()
    assert located["reason"][0].startswith("not found") and located["reason"][1].startswith("no depth")
    assert np.isnan(located["error_mm"]).all()
    state = execute.jit_reset(env, jax.random.split(jax.random.PRNGKey(0), TEST_WORLDS))
    goals = execute.reach_goals(env, jax.device_get(state), located["point"], located["found"],
                                np.random.default_rng(0))
    np.testing.assert_allclose(goals["ee_goal"], np.asarray(state.info["ee_target"]), atol=1e-6)
    assert np.isnan(goals["region_centre"]).all()


# ---- the learned localiser -----------------------------------------------------------------------------------

TINY = learned.LocaliserConfig(task="usb", image_size=32, patch=4, width=8, layers=2)


def test_heatmap_network_shapes():
    params = learned.init_params(jax.random.PRNGKey(0), TINY)
    logits, offsets = jax.eval_shape(learned.make_net(TINY).apply, params, jnp.zeros((3, 32, 32, 3)))
    assert logits.shape == (3, 8, 8) and offsets.shape == (3, 8, 8, 2)
    pixels, confidence = jax.eval_shape(learned.predict, TINY, params, jnp.zeros((3, 32, 32, 3), jnp.uint8))
    assert pixels.shape == (3, 2) and confidence.shape == (3,)
    images = np.random.default_rng(0).integers(0, 256, (1, 32, 32, 3), dtype=np.uint8)
    pixels, confidence = jax.device_get(learned.predict(TINY, params, images))
    assert np.all((pixels >= 0) & (pixels <= 32)) and 0 < confidence[0] <= 1


def test_decode_reads_the_best_cell_and_its_offset():
    logits = np.full((1, 8, 8), -10.0, np.float32)
    logits[0, 2, 5], logits[0, 2, 6], logits[0, 7, 0] = 3.0, 2.0, 2.5  # best cell (row 2, column 5)
    offsets = np.zeros((1, 8, 8, 2), np.float32)
    offsets[0, 2, 5] = (0.25, -0.5)
    pixels, confidence = jax.jit(learned.decode, static_argnums=0)(TINY, jnp.asarray(logits), jnp.asarray(offsets))
    np.testing.assert_allclose(np.asarray(pixels[0]), [(5 + 0.5 + 0.25) * 4, (2 + 0.5 - 0.5) * 4], atol=1e-5)
    e = np.exp(logits[0].astype(np.float64))
    np.testing.assert_allclose(float(confidence[0]), (e[1:4, 4:7].sum()) / e.sum(), rtol=1e-5)  # not the far peak


def _dots(rng, count, size=32):
    """Noisy images with a bright 3 x 3 square at random places, and the squares' centres (u, v)."""
    images = rng.integers(0, 90, (count, size, size, 3)).astype(np.uint8)
    corners = rng.integers(1, size - 4, (count, 2))
    for image, (u, v) in zip(images, corners):
        image[v: v + 3, u: u + 3] = 255
    return images, corners + 1.5


def test_training_finds_a_dot():
    """A few hundred updates on images with one bright square learn to point at it to about a pixel."""
    rng = np.random.default_rng(0)
    images, pixels = _dots(rng, 512)
    config = learned.TrainConfig(localiser=TINY, steps=300, batch_size=32, learning_rate=5e-3)
    state = learned.init(jax.random.PRNGKey(0), config)
    state, rgb, targets = learned.place_training(config, state, images, pixels.astype(np.float32))
    for _ in range(config.steps):
        state, metrics = learned.train_step(config, state, rgb, targets)
    test_images, test_pixels = _dots(rng, 64)
    predicted, confidence = learned.predict_batched(TINY, state.params, test_images, batch_size=32)
    errors = np.linalg.norm(predicted - test_pixels, axis=1)
    assert np.median(errors) < 1.0 and np.percentile(errors, 90) < 2.0, errors
    assert np.median(confidence) > 0.5


def test_load_round_trip_and_locate(tmp_path):
    params = learned.init_params(jax.random.PRNGKey(1), TINY)
    learned.save(tmp_path, params, TINY, {"task": "usb"})
    loaded = learned.LearnedLocaliser.load(tmp_path, min_confidence=0.0)
    assert loaded.config == dataclasses.replace(TINY, min_confidence=0.0)
    jax.tree.map(np.testing.assert_array_equal, loaded.params, params)
    rgb = np.random.default_rng(0).integers(0, 256, (32, 32, 3), dtype=np.uint8)
    detection = loaded.locate(rgb, TARGET_PROMPTS["usb"])
    pixels, confidence = learned.predict(TINY, params, rgb[None])
    assert (detection.u, detection.v) == pytest.approx(tuple(np.asarray(pixels[0])))
    assert detection.confidence == pytest.approx(float(confidence[0]))
    with pytest.raises(NotFound, match="confidence"):
        learned.LearnedLocaliser.load(tmp_path, min_confidence=1.0).locate(rgb, TARGET_PROMPTS["usb"])
    with pytest.raises(ValueError, match="USB port"):
        loaded.locate(rgb, TARGET_PROMPTS["plug"])
    with pytest.raises(ValueError, match="32x32"):
        loaded.locate(np.zeros((64, 64, 3), np.uint8), TARGET_PROMPTS["usb"])
    with pytest.raises(FileNotFoundError):
        learned.LearnedLocaliser.load(tmp_path / "missing")
