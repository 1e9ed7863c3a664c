"""MJX against native MuJoCo C on the same MJCF: a scripted USB insertion that lands on the rim first.

The script is open loop in joint space (the hand's position-actuator targets), so both simulators receive
exactly the same inputs; only the physics differs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from vital_jax.envs import make_task
from vital_jax.envs.core import HAND_JOINTS, VisuotactileEnv, env_preset

SECONDS = 2.5
RIM_OFFSET = 0.0009  # m: more than the 0.4 mm clearance, so the plug lands on the rim


@pytest.fixture(scope="module")
def script():
    env = VisuotactileEnv(make_task("usb"), env_preset("cpu"), num_worlds=1)
    m = env.mj_model
    qpos0 = np.asarray(env._init_qpos).copy()
    hand = [m.joint(j).qposadr[0] for j in HAND_JOINTS]
    origin = m.body("hand/hand").pos
    tip_below_ee = 0.099
    entrance_z, bottom_z = 0.025, 0.013
    n = int(SECONDS / m.opt.timestep)
    t = np.arange(n) * m.opt.timestep
    ctrl = np.zeros((n, m.nu))
    ctrl[:, m.actuator("hand/gripper").id] = env.config.gripper_closed
    # Descend over the rim for 1 s, then slide to the centre and press 3 mm past the bottom.
    ctrl[:, 0] = np.where(t < 1.0, RIM_OFFSET, 0.0)
    z_tip = np.where(t < 1.0, entrance_z + 0.02 - 0.021 * t, bottom_z - 0.003)
    ctrl[:, 2] = z_tip + tip_below_ee - origin[2]
    qpos0[hand] = [RIM_OFFSET, 0.0, ctrl[0, 2], 0.0]
    tip = m.site("tool/tip").id
    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    d.ctrl[:] = ctrl[0]
    native = []
    for row in ctrl:
        d.ctrl[:] = row
        mujoco.mj_step(m, d)
        native.append(d.site_xpos[tip].copy())
    return {"env": env, "qpos0": qpos0, "ctrl": ctrl, "native": np.array(native), "tip": tip,
            "bottom": np.array([0.0, 0.0, bottom_z])}


def _mjx_tip_trajectory(script, impl: str) -> np.ndarray:
    m = script["env"].mj_model
    mx = mjx.put_model(m, impl=impl)
    kwargs = {"naconmax": 64, "njmax": 256} if impl == "warp" else {}

    def run(qpos0, ctrl):
        d = mjx.make_data(m, impl=impl, **kwargs).replace(qpos=qpos0, ctrl=ctrl[0])

        def body(d, row):
            d = mjx.step(mx, d.replace(ctrl=row))
            return d, d.site_xpos[script["tip"]]

        return jax.lax.scan(body, d, ctrl)[1]

    batch = jax.jit(jax.vmap(run))(jnp.asarray(script["qpos0"])[None], jnp.asarray(script["ctrl"])[None])
    return np.asarray(batch[0])


def test_native_script_inserts(script):
    """The script itself works in MuJoCo C: the tip touches the rim, then ends at the port bottom."""
    native = script["native"]
    rim_phase = native[: int(0.9 / script["env"].mj_model.opt.timestep)]
    assert rim_phase[:, 2].min() > 0.025 - 0.001  # held up by the rim while offset
    assert np.linalg.norm(native[-1] - script["bottom"]) < 0.001


# Only the Warp backend (the default): with the stiff, near-timestep contact time constants of scene.xml the
# pure-JAX backend strays up to 2.5 mm from C during the slide (0.4 mm at the end), see the README.
@pytest.mark.parametrize("impl", ["warp"])
def test_mjx_matches_native(script, impl):
    """Three parts of the insertion, each against C: on the rim (until the script slides the hand over the
    hole at 1 s) the tip tracks C's; the plug drops off the rim into the port within a few physics steps of
    C's drop — the drop is abrupt (the tip falls millimetres in a few steps), so comparing positions step by
    step across it would measure its timing, not the physics; and from 0.5 s after the slide to the end
    (pressing home) the tip tracks C's again."""
    trajectory = _mjx_tip_trajectory(script, impl)
    native = script["native"]
    dt = script["env"].mj_model.opt.timestep
    error = np.linalg.norm(trajectory - native, axis=1)
    rim, settled = slice(0, int(1.0 / dt)), slice(int(1.5 / dt), None)
    assert error[rim].max() < 0.0005, f"{impl}: on the rim the tip strays {error[rim].max():.5f} m from C's"

    def drop_step(tip):  # the first step with the tip 2 mm below the port's entrance
        return int(np.argmax(tip[:, 2] < 0.025 - 0.002))

    assert abs(drop_step(trajectory) - drop_step(native)) <= 4, \
        f"{impl}: drops at step {drop_step(trajectory)}, C at {drop_step(native)}"
    assert error[settled].max() < 0.001, f"{impl}: pressing home the tip strays {error[settled].max():.5f} m"
    assert error[-1] < 0.001, f"{impl}: final tip {trajectory[-1]} vs native {native[-1]}"
