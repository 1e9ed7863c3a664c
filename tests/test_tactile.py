"""Tests of the AnySkin model (vital_jax/envs/tactile.py) against independent references: numpy
statistics, native MuJoCo kinematics and dynamics of assets/hand.xml, and the mirror symmetry of the
documented chip layout."""

import functools
from pathlib import Path

import jax
import mujoco
import numpy as np
import pytest

from vital_jax.envs import tactile
from vital_jax.spaces import TACTILE_DIM

HAND_XML = Path(__file__).parents[1] / "assets" / "hand.xml"
SKIN_JOINTS = tactile.SKIN_JOINTS
SETTLE_S = 1.5  # simulated seconds for a press to settle

# Jitted once here: eager jax compiles every primitive separately, which is slower on a small machine.
field_fn = jax.jit(tactile.magnetic_field)
pose_fn = jax.jit(tactile.skin_pose)
read_fn = jax.jit(tactile.read)
drift_fn = jax.jit(tactile.drift_step)
REST_QPOS = np.zeros(len(SKIN_JOINTS), np.float32)
NO_DRIFT = np.zeros(TACTILE_DIM, np.float32)


def _keys(seed: int, *shape: int) -> np.ndarray:
    """Raw uint32[..., 2] PRNG keys, made in numpy (no jax compile per batch shape)."""
    return np.random.default_rng(seed).integers(0, 2**32, size=(*shape, 2), dtype=np.uint32)


@functools.lru_cache(maxsize=None)
def _model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(HAND_XML))


def _skin_qpos_adr(model):
    adrs = [model.jnt_qposadr[model.joint(name).id] for name in SKIN_JOINTS]
    assert adrs == list(range(adrs[0], adrs[0] + len(SKIN_JOINTS))), "skin joints must be contiguous in qpos"
    return adrs[0]


@functools.lru_cache(maxsize=None)
def _press(force: float, x_offset: float = 0.0) -> np.ndarray:
    """Settled skin qpos when a force (N) presses the pad face along +y at pad-frame x = x_offset (m).

    The hand is held by its position actuators at ctrl = 0 (initial pose, fingers closed). The force is
    applied at the pad's centre of mass together with the torque (point - com) x force, i.e. as a force at
    that point of the face; it is re-applied every step along the pad's normal, following the pad.
    """
    model = _model()
    data = mujoco.MjData(model)
    pad = model.body("skin_pad").id
    face_y = -model.geom_size[model.geom("skin_pad").id][1]  # the inner face, pad frame
    local_point = np.array([x_offset, face_y, 0.0])
    mujoco.mj_forward(model, data)
    for _ in range(int(round(SETTLE_S / model.opt.timestep))):
        rot = data.xmat[pad].reshape(3, 3)
        point = data.xpos[pad] + rot @ local_point
        f = rot @ np.array([0.0, force, 0.0])
        data.xfrc_applied[pad, :3] = f
        data.xfrc_applied[pad, 3:] = np.cross(point - data.xipos[pad], f)
        mujoco.mj_step(model, data)
    adr = _skin_qpos_adr(model)
    dof = model.jnt_dofadr[model.joint(SKIN_JOINTS[0]).id]
    n = len(SKIN_JOINTS)
    assert np.abs(data.qvel[dof : dof + n]).max() < 1e-6, "press did not settle"
    return data.qpos[adr : adr + n].copy()


def _signal(skin_qpos) -> np.ndarray:
    """Noise-free baseline-subtracted reading (15,), µT."""
    rest = np.asarray(field_fn(REST_QPOS), np.float64)
    return np.asarray(field_fn(np.asarray(skin_qpos, np.float32)), np.float64) - rest


def _random_skin_qpos(rng: np.random.Generator, n: int) -> np.ndarray:
    model = _model()
    ranges = np.array([model.jnt_range[model.joint(name).id] for name in SKIN_JOINTS])
    return rng.uniform(ranges[:, 0], ranges[:, 1], size=(n, len(SKIN_JOINTS)))


# 1. No contact: baseline-subtracted readings are zero-mean noise.
def test_rest_readings_are_zero_mean_noise():
    config = tactile.TactileConfig()
    n_episodes, n_base = 2000, config.num_baseline_readings
    keys = _keys(0, n_episodes, n_base + 1)
    read_all = jax.jit(jax.vmap(jax.vmap(lambda k: tactile.read(k, REST_QPOS, NO_DRIFT, config))))
    readings = np.asarray(read_all(keys), np.float64)  # (episodes, n_base + 1, 15)
    assert readings.shape == (n_episodes, n_base + 1, TACTILE_DIM)

    base = np.asarray(jax.jit(jax.vmap(tactile.baseline))(readings[:, :n_base].astype(np.float32)))
    np.testing.assert_allclose(base, np.median(readings[:, :n_base], axis=1), rtol=0, atol=1e-4)

    sigma = config.noise_std
    raw_noise = readings - np.asarray(field_fn(REST_QPOS))
    assert abs(raw_noise.std() / sigma - 1) < 0.02

    signal = readings[:, n_base] - base  # one reading after the baseline, minus the baseline
    std_err = signal.std() / np.sqrt(signal.size)
    assert abs(signal.mean()) < 4 * std_err
    assert np.all(np.abs(signal.mean(axis=0)) < 4.5 * signal.std() / np.sqrt(n_episodes))
    # Reference: a fresh N(0, sigma) sample minus the median of n_base others, simulated in numpy.
    ref = np.random.default_rng(1).normal(0, sigma, size=(200_000, n_base + 1))
    ref_std = (ref[:, -1] - np.median(ref[:, :-1], axis=1)).std()
    assert abs(signal.std() / ref_std - 1) < 0.03


def test_drift_is_a_random_walk_in_microtesla_per_sqrt_second():
    config = tactile.TactileConfig()
    dt, n = 0.25, 4000
    keys = _keys(2, n)
    drift0 = np.full(TACTILE_DIM, 3.0, np.float32)
    steps = np.asarray(jax.vmap(drift_fn, in_axes=(0, None, None, None))(keys, drift0, dt, config))
    steps = steps - 3.0
    expected = config.drift_std * np.sqrt(dt)
    assert abs(steps.std() / expected - 1) < 0.03
    assert abs(steps.mean()) < 4 * expected / np.sqrt(steps.size)
    # Drift adds to the reading one for one.
    key = _keys(3)
    q = REST_QPOS.copy()
    q[0] = 5e-4
    np.testing.assert_allclose(
        read_fn(key, q, drift0, config) - read_fn(key, q, NO_DRIFT, config),
        np.full(TACTILE_DIM, 3.0),
        atol=1e-3,
    )


# 2. The response grows with the pressing force (native MuJoCo dynamics of hand.xml).
def test_response_grows_with_pressing_force():
    model = _model()
    k_normal = model.jnt_stiffness[model.joint("skin_normal").id]
    magnitudes = []
    for force in (0.5, 1.0, 2.0, 4.0):
        q = _press(force)
        np.testing.assert_allclose(q[0], force / k_normal, rtol=1e-3)  # the pad compressed, Hooke
        np.testing.assert_allclose(q[1:], 0.0, atol=1e-9)
        magnitudes.append(np.linalg.norm(_signal(q)))
    assert np.all(np.diff(magnitudes) > 0), magnitudes
    assert magnitudes[0] > 10 * tactile.TactileConfig().noise_std  # a light touch is well above noise
    assert 100 < magnitudes[-1] < 1000, magnitudes  # hundreds of µT for a firm press


# 3. Centre and edge presses give different patterns.
def test_centre_and_edge_presses_differ():
    force, offset = 3.0, 0.006
    q_centre, q_edge = _press(force), _press(force, offset)
    assert q_edge[4] > 1e-3  # the off-centre press tilts the pad about z
    centre, edge = _signal(q_centre), _signal(q_edge)
    sigma = tactile.TactileConfig().noise_std
    # Noise of the difference of two baseline-subtracted readings is ~sqrt(2 * 1.3) sigma per axis.
    diff_noise = np.sqrt(2 * 1.3 * TACTILE_DIM) * sigma
    assert np.linalg.norm(edge - centre) > 2 * diff_noise
    # The press is localised: the chip under the pressed side reads more than the one opposite.
    by = 1
    plus_x, minus_x = 3 * tactile.CHIP_NAMES.index("+x") + by, 3 * tactile.CHIP_NAMES.index("-x") + by
    assert edge[plus_x] - edge[minus_x] > 10 * sigma
    assert abs(centre[plus_x] - centre[minus_x]) < 1e-2


# 4. Mirrored presses give mirrored readings.
def _mirror_chip_permutation(geometry: tactile.SkinGeometry) -> list[int]:
    """Index of the chip at the x-mirrored position (x -> 2 * pad_x - x) of each chip."""
    chips = geometry.chip_positions()
    mirrored = chips * np.array([-1, 1, 1]) + np.array([2 * geometry.pad_rest_pos[0], 0, 0])
    perm = [int(np.argmin(np.linalg.norm(chips - p, axis=1))) for p in mirrored]
    np.testing.assert_allclose(chips[perm], mirrored, atol=1e-12)
    return perm


def test_mirrored_presses_give_mirrored_readings():
    perm = _mirror_chip_permutation(tactile.SKIN_GEOMETRY)
    assert [tactile.CHIP_NAMES[i] for i in perm] == ["centre", "-x", "+x", "+z", "-z"]
    force, offset = 2.0, 0.006
    q_plus, q_minus = _press(force, offset), _press(force, -offset)
    plus = _signal(q_plus).reshape(5, 3)
    minus = _signal(q_minus).reshape(5, 3)
    assert np.abs(plus - minus).max() > 5 * tactile.TactileConfig().noise_std  # not trivially equal
    # Field and moments are vectors: under the reflection x -> -x, Bx flips and the chips swap.
    flip = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(minus[perm], plus * flip, atol=2e-3)


# 5. skin_pose agrees with MuJoCo's kinematics.
def test_skin_pose_matches_mujoco_kinematics():
    model = _model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(4)
    adr = _skin_qpos_adr(model)
    finger, pad = model.body("left_finger").id, model.body("skin_pad").id
    for skin_q in _random_skin_qpos(rng, 10):
        data.qpos[:] = rng.uniform(-0.3, 0.3, model.nq)  # the hand anywhere, rotated
        data.qpos[model.jnt_qposadr[model.joint("left_finger").id]] = rng.uniform(0, 0.03)
        data.qpos[adr : adr + len(SKIN_JOINTS)] = skin_q
        mujoco.mj_kinematics(model, data)
        rot_f = data.xmat[finger].reshape(3, 3)
        want_pos = rot_f.T @ (data.xpos[pad] - data.xpos[finger])
        want_rot = rot_f.T @ data.xmat[pad].reshape(3, 3)
        pos, rot = pose_fn(skin_q.astype(np.float32))
        np.testing.assert_allclose(pos, want_pos, atol=1e-7)
        np.testing.assert_allclose(rot, want_rot, atol=1e-6)


# 6. Everything jits and vmaps.
def test_jit_and_vmap_match_loops():
    rng = np.random.default_rng(5)
    qs = _random_skin_qpos(rng, 6).astype(np.float32)
    drifts = rng.normal(size=(6, TACTILE_DIM)).astype(np.float32)
    keys = _keys(6, 6)
    config = tactile.TactileConfig(noise_std=1.5, drift_std=0.2)

    field = np.asarray(jax.jit(jax.vmap(tactile.magnetic_field))(qs))
    assert field.shape == (6, TACTILE_DIM) and field.dtype == np.float32
    pos, rot = map(np.asarray, jax.jit(jax.vmap(tactile.skin_pose))(qs))
    readings = np.asarray(
        jax.jit(jax.vmap(tactile.read, in_axes=(0, 0, 0, None)))(keys, qs, drifts, config)
    )
    new_drifts = np.asarray(
        jax.jit(jax.vmap(tactile.drift_step, in_axes=(0, 0, None, None)))(keys, drifts, 0.1, config)
    )
    for i in range(len(qs)):
        np.testing.assert_allclose(field[i], field_fn(qs[i]), rtol=1e-5, atol=1e-3)
        p, r = pose_fn(qs[i])
        np.testing.assert_allclose(pos[i], p, atol=1e-7)
        np.testing.assert_allclose(rot[i], r, atol=1e-6)
        want = read_fn(keys[i], qs[i], drifts[i], config)
        np.testing.assert_allclose(readings[i], want, rtol=1e-5, atol=1e-3)
        want = drift_fn(keys[i], drifts[i], 0.1, config)
        np.testing.assert_allclose(new_drifts[i], want, rtol=1e-6, atol=1e-6)
    base = jax.jit(tactile.baseline)(readings[:5])
    np.testing.assert_allclose(base, np.median(readings[:5], axis=0), atol=1e-4)

if __name__ == "__main__":
    raise SystemExit(pytest.main([__file__, "-q"]))


@functools.lru_cache(maxsize=None)
def _push_at(force: tuple[float, float, float], point: tuple[float, float, float]) -> np.ndarray:
    """Settled skin qpos under a force (N, pad frame) applied at a point (m, pad frame) rigidly attached to
    the pad, such as the corner of a held tool's tip touching a rim."""
    model = _model()
    data = mujoco.MjData(model)
    pad = model.body("skin_pad").id
    mujoco.mj_forward(model, data)
    for _ in range(int(round(SETTLE_S / model.opt.timestep))):
        rot = data.xmat[pad].reshape(3, 3)
        f = rot @ np.asarray(force)
        data.xfrc_applied[pad, :3] = f
        data.xfrc_applied[pad, 3:] = np.cross(data.xpos[pad] + rot @ np.asarray(point) - data.xipos[pad], f)
        mujoco.mj_step(model, data)
    adr, n = _skin_qpos_adr(model), len(SKIN_JOINTS)
    return data.qpos[adr: adr + n].copy()


def test_opposite_rim_contacts_are_told_apart():
    """A held USB plug whose tip corner meets the rim on its +x or its -x side (3 N up, the tip 30 mm below
    the pad centre) twists the pad one way or the other: the readings differ well above the noise, and
    mirror each other (Bx flips, the +x and -x chips swap), as the physics of a reflected press must."""
    perm = _mirror_chip_permutation(tactile.SKIN_GEOMETRY)
    plus = _signal(_push_at((0.0, 0.0, 3.0), (0.006, -0.0055, -0.030))).reshape(5, 3)
    minus = _signal(_push_at((0.0, 0.0, 3.0), (-0.006, -0.0055, -0.030))).reshape(5, 3)
    assert np.abs(plus - minus).max() > 10 * tactile.TactileConfig().noise_std
    flip = np.array([-1.0, 1.0, 1.0])
    np.testing.assert_allclose(minus[perm], plus * flip, atol=0.5)
