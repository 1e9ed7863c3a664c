"""The robot's conventions (vital_jax/spaces.py) against closed forms and hand-computed values."""

from __future__ import annotations

import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vital_jax import spaces

YAWS = np.random.default_rng(0).uniform(-2 * np.pi, 2 * np.pi, 64)
DELTAS = np.random.default_rng(1).normal(scale=0.01, size=(64, 2))


def about_z(yaw: np.ndarray) -> np.ndarray:
    """(N, 3, 3): rotations about the base z axis by `yaw`, from scipy."""
    return Rotation.from_euler("z", yaw[:, None]).as_matrix()


def test_heading_to_world_is_the_rotation_about_z():
    """A heading-frame delta turned into the base frame is R_z(yaw) @ [dx, dy, 0]."""
    expected = np.einsum("nij,nj->ni", about_z(YAWS), np.pad(DELTAS, ((0, 0), (0, 1))))[:, :2]
    x, y = spaces.heading_to_world(DELTAS[:, 0], DELTAS[:, 1], YAWS)
    assert isinstance(x, np.ndarray) and x.dtype == np.float64
    np.testing.assert_allclose(np.stack([x, y], 1), expected, rtol=0, atol=1e-15)


def test_world_to_heading_is_the_inverse_rotation():
    expected = np.einsum("nji,nj->ni", about_z(YAWS), np.pad(DELTAS, ((0, 0), (0, 1))))[:, :2]  # R^T v
    dx, dy = spaces.world_to_heading(DELTAS[:, 0], DELTAS[:, 1], YAWS)
    np.testing.assert_allclose(np.stack([dx, dy], 1), expected, rtol=0, atol=1e-15)


def test_the_two_rotations_are_inverses():
    x, y = spaces.heading_to_world(DELTAS[:, 0], DELTAS[:, 1], YAWS)
    dx, dy = spaces.world_to_heading(x, y, YAWS)
    np.testing.assert_allclose(np.stack([dx, dy], 1), DELTAS, rtol=0, atol=1e-15)
    x, y = spaces.world_to_heading(DELTAS[:, 0], DELTAS[:, 1], YAWS)
    np.testing.assert_allclose(np.stack(spaces.heading_to_world(x, y, YAWS), 1), DELTAS, rtol=0, atol=1e-15)


def test_a_quarter_turn_by_hand():
    """A hand at yaw pi/2: its forward axis is the base +y, its left axis the base -x."""
    np.testing.assert_allclose(spaces.heading_to_world(1.0, 0.0, np.pi / 2), (0.0, 1.0), atol=1e-15)
    np.testing.assert_allclose(spaces.heading_to_world(0.0, 1.0, np.pi / 2), (-1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(spaces.world_to_heading(0.0, 1.0, np.pi / 2), (1.0, 0.0), atol=1e-15)


@pytest.mark.parametrize("rotate", [spaces.heading_to_world, spaces.world_to_heading])
def test_rotations_under_jit_give_the_numpy_numbers(rotate):
    """JAX arrays in, JAX arrays out, under jit and vmap, with numpy's numbers up to float32 rounding."""
    dx, dy, yaw = (jnp.asarray(v, jnp.float32) for v in (DELTAS[:, 0], DELTAS[:, 1], YAWS))
    jitted = jax.jit(rotate)(dx, dy, yaw)
    mapped = jax.jit(jax.vmap(rotate))(dx, dy, yaw)
    reference = rotate(*(np.asarray(v, np.float64) for v in (dx, dy, yaw)))
    for out in (jitted, mapped):
        assert all(isinstance(v, jax.Array) and v.dtype == jnp.float32 for v in out)
        np.testing.assert_allclose(np.stack(out, 1), np.stack(reference, 1), rtol=0, atol=1e-8)


def test_step_limits_by_hand():
    np.testing.assert_allclose(spaces.step_limits(0.06, 0.5, 6.0), [0.01, 0.01, 0.01, 0.5 / 6.0], rtol=1e-15)
    np.testing.assert_allclose(spaces.step_limits(0.06, 0.5, 30.0), [0.002, 0.002, 0.002, 0.5 / 30.0], rtol=1e-15)
    with pytest.raises(ValueError, match="control_hz"):
        spaces.step_limits(0.06, 0.5, 0.0)


def test_action_bounds_by_hand():
    low, high = spaces.action_bounds(0.06, 0.5, 6.0, 5)
    np.testing.assert_allclose(low, [-0.01, -0.01, -0.01, -0.5 / 6.0, 0.0], rtol=1e-15)
    np.testing.assert_allclose(high, [0.01, 0.01, 0.01, 0.5 / 6.0, 1.0], rtol=1e-15)
    low, high = spaces.action_bounds(0.06, 0.5, 30.0, 4)
    np.testing.assert_allclose(high, [0.002, 0.002, 0.002, 0.5 / 30.0], rtol=1e-15)
    np.testing.assert_array_equal(low, -high)
    with pytest.raises(ValueError, match="action_dim"):
        spaces.action_bounds(0.06, 0.5, 6.0, 3)


def test_action_spec():
    assert spaces.action_spec(5) == {
        "action_names": ["dx", "dy", "dz", "dyaw", "gripper"],
        "action_units": ["m", "m", "m", "rad", "0 open .. 1 closed"],
        "action_relative": [True, True, True, True, False]}
    assert spaces.action_spec(4)["action_relative"] == [True] * 4
    with pytest.raises(ValueError, match="action_dim"):
        spaces.action_spec(6)


def test_tactile_baseline_is_the_per_axis_median():
    readings = np.random.default_rng(2).normal(100.0, 30.0, (spaces.BASELINE_READINGS, spaces.TACTILE_DIM))
    np.testing.assert_array_equal(spaces.tactile_baseline(readings), np.median(readings, axis=0))
    on_device = jax.jit(spaces.tactile_baseline)(jnp.asarray(readings, jnp.float32))
    np.testing.assert_allclose(on_device, np.median(readings.astype(np.float32), axis=0), rtol=1e-6)
    assert spaces.TACTILE_DIM == 15 and spaces.TACTILE_CHIPS * spaces.TACTILE_AXES == spaces.TACTILE_DIM


def _touch_memory_by_hand(tactile, actions):
    """The touch memory's definition, written out: touched from the first step over the threshold; the moves
    are the sum of the actions taken from that step up to the one before."""
    over = np.flatnonzero(np.abs(tactile).max(axis=1) > spaces.TOUCH_UT)
    first = over[0] if len(over) else len(tactile)
    memory = np.zeros((len(tactile), 4))
    for t in range(first, len(tactile)):
        memory[t] = [1.0, *actions[first:t, :3].sum(axis=0)]
    return memory


def test_touch_memory_is_its_definition():
    rng = np.random.default_rng(4)
    tactile = rng.normal(0.0, 2.0, (12, spaces.TACTILE_DIM)).astype(np.float32)
    tactile[5, 7] = -spaces.TOUCH_UT - 1.0  # the first touch, on a negative channel
    tactile[6:, 2] = 40.0 * rng.random(6)  # in and out of contact after it: still touched
    actions = rng.uniform(-0.003, 0.003, (12, 5)).astype(np.float32)
    memory = spaces.episode_touch_memory(tactile, actions)
    np.testing.assert_allclose(memory, _touch_memory_by_hand(tactile, actions), atol=1e-7)
    assert memory[4, 0] == 0 and memory[5, 0] == 1 and np.all(memory[5, 1:] == 0) and np.all(memory[:5] == 0)
    never = spaces.episode_touch_memory(np.zeros_like(tactile), actions)
    np.testing.assert_array_equal(never, 0.0)
    # The same update, traced (the env's path), gives the numpy numbers.
    def scan(tactile, actions):
        def body(carry, xs):
            memory = spaces.touch_memory_update(carry[0], xs[0], carry[1])
            return (memory, xs[1]), memory
        zeros = (jnp.zeros(4), jnp.zeros(actions.shape[1]))
        return jax.lax.scan(body, zeros, (tactile, actions))[1]
    np.testing.assert_allclose(jax.jit(scan)(tactile, actions), memory, atol=1e-7)
    with pytest.raises(ValueError, match="share T"):
        spaces.episode_touch_memory(tactile, actions[:-1])


def test_reward_terms_by_hand():
    tool, goal = np.array([0.01, -0.02, 0.03]), np.array([0.0, 0.0, 0.0])
    terms = spaces.reward_terms(tool, goal, np.array(True), success_bonus=10.0, dense_scale=10.0)
    assert set(terms) == {"reward_success", "reward_distance"}
    assert terms["reward_success"] == pytest.approx(10.0)
    assert terms["reward_distance"] == pytest.approx(-10.0 * 0.06)
    batched = jax.jit(lambda t, g, s: spaces.reward_terms(t, g, s, 2.0, 5.0))(
        jnp.asarray([tool, goal]), jnp.zeros((2, 3)), jnp.asarray([False, True]))
    np.testing.assert_allclose(batched["reward_success"], [0.0, 2.0])
    np.testing.assert_allclose(batched["reward_distance"], [-5.0 * 0.06, 0.0], rtol=1e-6)


def test_the_robot_side_imports_without_the_simulator():
    """The deploy bridge, the conventions, the image helpers and the datasets never load MuJoCo or Warp."""
    code = ("import sys\n"
            "import vital_jax.deploy, vital_jax.spaces, vital_jax.images, vital_jax.data, vital_jax.data.vital_pickle\n"
            "print(sorted(m for m in sys.modules if m.startswith('mujoco') or m == 'warp' or m.startswith('warp.')))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
