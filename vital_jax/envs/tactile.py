"""A physical model of the AnySkin magnetic tactile pad on the left finger (assets/hand.xml).

AnySkin is an elastomer loaded with magnetised particles over a board of magnetometers. Here the
elastomer is the rigid body ``skin_pad`` on six compliant joints; its magnetisation is a grid of point
dipoles that moves with the pad, and the magnetometer chips are fixed to the finger. Pressing the pad
brings the dipoles towards the chips and changes the field they read.

Frames and units (SI unless stated; fields in microtesla, µT):
  * finger frame: the ``left_finger`` body frame. +y points away from the grasped object (the pad's
    inner face looks along -y), x runs across the finger, z along it.
  * pad frame: the ``skin_pad`` body frame, at ``SkinGeometry.pad_rest_pos`` in the finger frame when all
    skin joints are zero; it moves with the elastomer.
  * skin_qpos, shape (6,): the skin joints `SKIN_JOINTS` in hand.xml's qpos order
    ``[skin_normal, skin_shear_x, skin_shear_z, skin_tilt_x, skin_tilt_z, skin_twist]`` (m, m, m, rad, rad,
    rad); skin_normal > 0 is compression (pad pushed along +y, towards the chips); skin_twist turns the pad
    about its normal (y), the softest rotation of a pinch grasp, which tells a touch at +x from one at -x.
  * readings, shape (15,): ``[Bx, By, Bz]`` of chip 0, then chip 1, ... (the order the anyskin library
    reports), chips ordered ``[centre, +x, -x, +z, -z]`` (see ``SkinGeometry.chip_positions``). Each
    chip's sensing axes are the finger frame's x, y, z.

Everything is pure jax.numpy: jit-, vmap- and grad-able, with no Python-side state.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from vital_jax import spaces
from vital_jax.spaces import TACTILE_CHIPS, TACTILE_DIM

MU0_OVER_4PI = 1e-7  # vacuum permeability / 4 pi, T m / A
TESLA_TO_MICROTESLA = 1e6
CHIP_NAMES = ("centre", "+x", "-x", "+z", "-z")
SKIN_JOINTS = ("skin_normal", "skin_shear_x", "skin_shear_z", "skin_tilt_x", "skin_tilt_z", "skin_twist")


@dataclasses.dataclass(frozen=True)
class SkinGeometry:
    """Where the dipoles and the magnetometer chips are. Lengths in m, moment in A m^2.

    pad_rest_pos: the skin_pad body origin in the finger frame (hand.xml: ``pos="0 -0.0015 -0.022"``);
        the elastomer is an 18 x 3 x 22 mm box centred there, its back face at finger y = 0.
    dipole_counts: (columns along x, rows along z) of the dipole grid, centred on the pad origin.
    dipole_pitch: (x, z) spacing of the grid.
    dipole_depth: pad-frame y of the dipole plane (0 = mid-thickness of the elastomer).
    dipole_moment: moment of each dipole, along the pad frame's +y (the pad normal, towards the chips).
    chip_plane_y: finger-frame y of the magnetometer plane, behind the elastomer (inside the finger).
    chip_spacing: (x, z) distance of the outer chips from the centre chip, which sits behind the pad
        centre. Chip order: centre, +x, -x, +z, -z.

    Defaults: a 5 x 5 grid over 14.4 x 16.8 mm of the 18 x 22 mm face; every chip sits right behind a
    dipole (outer chips two pitches out), so each chip mostly sees its nearest dipoles. At rest the
    chips are 4.5 mm behind the dipole plane (2 mm at the 2.5 mm skin_normal limit). The moment gives
    about 300 µT of baseline-subtracted |B| (all 15 axes) for a 3 N centre press, i.e. 1 mm of
    compression at hand.xml's 3000 N/m, and about 30 µT for 0.5 N. The layout is symmetric under
    x -> -x and z -> -z (the +x and -x chips, and the +z and -z chips, swap).
    """

    pad_rest_pos: tuple[float, float, float] = (0.0, -0.0015, -0.022)
    dipole_counts: tuple[int, int] = (5, 5)
    dipole_pitch: tuple[float, float] = (0.0036, 0.0042)
    dipole_depth: float = 0.0
    dipole_moment: float = 8.5e-5
    chip_plane_y: float = 0.003
    chip_spacing: tuple[float, float] = (0.0072, 0.0084)

    def dipole_positions(self) -> np.ndarray:
        """(N, 3) dipole positions in the pad frame, x-major (N = product of dipole_counts)."""
        nx, nz = self.dipole_counts
        px, pz = self.dipole_pitch
        xs = (np.arange(nx) - (nx - 1) / 2) * px
        zs = (np.arange(nz) - (nz - 1) / 2) * pz
        gx, gz = np.meshgrid(xs, zs, indexing="ij")
        return np.stack([gx.ravel(), np.full(gx.size, self.dipole_depth), gz.ravel()], axis=-1)

    def chip_positions(self) -> np.ndarray:
        """(5, 3) chip positions in the finger frame, ordered [centre, +x, -x, +z, -z]."""
        cx, _, cz = self.pad_rest_pos
        sx, sz = self.chip_spacing
        offsets = np.array([[0, 0], [sx, 0], [-sx, 0], [0, sz], [0, -sz]])
        return np.stack(
            [cx + offsets[:, 0], np.full(TACTILE_CHIPS, self.chip_plane_y), cz + offsets[:, 1]], axis=-1
        )


@dataclasses.dataclass(frozen=True)
class TactileConfig:
    """Sensor imperfections, in µT.

    noise_std: white Gaussian noise per axis and reading, µT.
    drift_std: per-axis random-walk drift intensity, µT / sqrt(s) (after t seconds its std is
        drift_std * sqrt(t)).
    num_baseline_readings: readings after a reset whose median is the baseline (as on the robot).
    """

    noise_std: float = 2.0
    drift_std: float = 0.3
    num_baseline_readings: int = spaces.BASELINE_READINGS


# Both pass through jit/vmap as pytrees: the geometry is all static, the noise levels are data.
jax.tree_util.register_dataclass(
    SkinGeometry, data_fields=[], meta_fields=[f.name for f in dataclasses.fields(SkinGeometry)]
)
jax.tree_util.register_dataclass(
    TactileConfig, data_fields=["noise_std", "drift_std"], meta_fields=["num_baseline_readings"]
)

SKIN_GEOMETRY = SkinGeometry()
TACTILE_CONFIG = TactileConfig()


def _rot_x(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    one, zero = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[one, zero, zero], [zero, c, -s], [zero, s, c]])


def _rot_y(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    one, zero = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[c, zero, s], [zero, one, zero], [-s, zero, c]])


def _rot_z(a: jax.Array) -> jax.Array:
    c, s = jnp.cos(a), jnp.sin(a)
    one, zero = jnp.ones_like(a), jnp.zeros_like(a)
    return jnp.array([[c, -s, zero], [s, c, zero], [zero, zero, one]])


def _skin_displacement(skin_qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Translation (3,) and rotation (3, 3) of the pad frame relative to its rest pose."""
    normal, shear_x, shear_z, tilt_x, tilt_z, twist = jnp.asarray(skin_qpos, jnp.float32)
    # MuJoCo applies a body's joints in order: the slides translate along the (still unrotated) axes,
    # then each hinge post-multiplies the orientation; the hinges are anchored at the body origin.
    return jnp.stack([shear_x, normal, shear_z]), _rot_x(tilt_x) @ _rot_z(tilt_z) @ _rot_y(twist)


def skin_pose(
    skin_qpos: jax.Array, geometry: SkinGeometry = SKIN_GEOMETRY
) -> tuple[jax.Array, jax.Array]:
    """Pose of the elastomer (the skin_pad body) in the finger frame.

    Args:
      skin_qpos: (6,) skin joints ``[normal, shear_x, shear_z, tilt_x, tilt_z, twist]`` (m, m, m, rad, rad, rad).
    Returns:
      position (3,) of the pad origin in the finger frame (m), and rotation (3, 3) taking pad-frame
      vectors to the finger frame; equal to MuJoCo's xpos/xmat of skin_pad relative to left_finger.
    """
    translation, rotation = _skin_displacement(skin_qpos)
    return jnp.asarray(geometry.pad_rest_pos, jnp.float32) + translation, rotation


def magnetic_field(skin_qpos: jax.Array, geometry: SkinGeometry = SKIN_GEOMETRY) -> jax.Array:
    """Noise-free raw field at the chips, (15,) float32 in µT, ``[Bx, By, Bz] x [centre, +x, -x, +z, -z]``.

    Sum of point-dipole fields B = mu0/(4 pi) [3 (m.r^) r^ - m] / |r|^3 of the grid dipoles, displaced
    and rotated with the pad; includes the rest field (subtract a baseline to get the contact signal).
    """
    translation, rotation = _skin_displacement(skin_qpos)
    # Work relative to the pad's rest origin: short vectors keep float32 rounding small.
    dipoles = jnp.asarray(geometry.dipole_positions(), jnp.float32) @ rotation.T + translation
    chips = jnp.asarray(geometry.chip_positions() - np.asarray(geometry.pad_rest_pos), jnp.float32)
    moment = rotation[:, 1] * geometry.dipole_moment  # pad +y in the finger frame, A m^2
    r = chips[:, None, :] - dipoles[None, :, :]  # (chips, dipoles, 3), m
    dist = jnp.linalg.norm(r, axis=-1, keepdims=True)
    r_hat = r / dist
    field = MU0_OVER_4PI * (3.0 * (r_hat @ moment)[..., None] * r_hat - moment) / dist**3
    return (TESLA_TO_MICROTESLA * field.sum(axis=1)).reshape(TACTILE_DIM)


def read(
    rng: jax.Array,
    skin_qpos: jax.Array,
    drift: jax.Array,
    config: TactileConfig = TACTILE_CONFIG,
    geometry: SkinGeometry = SKIN_GEOMETRY,
) -> jax.Array:
    """One raw sensor reading (15,) in µT: field + drift (15,) µT + Gaussian noise of std noise_std."""
    noise = config.noise_std * jax.random.normal(rng, (TACTILE_DIM,), jnp.float32)
    return magnetic_field(skin_qpos, geometry) + drift + noise


def drift_step(
    rng: jax.Array, drift: jax.Array, dt: float, config: TactileConfig = TACTILE_CONFIG
) -> jax.Array:
    """Advance the (15,) µT drift by dt seconds of a random walk: += drift_std * sqrt(dt) * N(0, 1)."""
    step = config.drift_std * jnp.sqrt(dt) * jax.random.normal(rng, (TACTILE_DIM,), jnp.float32)
    return drift + step


def baseline(readings: jax.Array) -> jax.Array:
    """Per-axis median over the first axis of (num_baseline_readings, 15) readings, µT, as on the robot
    (`vital_jax.spaces.tactile_baseline`); a JAX array."""
    return spaces.tactile_baseline(jnp.asarray(readings))
