"""The native backend (MuJoCo C through a callback, vital_jax/envs/native.py) against MJX-Warp through the same
env contract: a scripted insertion that lands on the rim, slides over the hole and pushes home."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from vital_jax import spaces
from vital_jax.envs import Batched, env_preset, registry

HZ, SIZE = 30.0, 16
RIM = 0.0009  # m off the hole's axis: more than usb's 0.4 mm clearance, so the plug lands on the rim
# (seconds, lateral offset in the hole's frame (m), height of the tool point above the entrance (m))
SCRIPT = ((2.0, RIM, 0.003), (0.7, RIM, -0.004), (0.5, 0.0, -0.004), (1.0, 0.0, -0.02))


def _run(impl: str):
    """Tool-point trajectory (steps, worlds, 3) and per-step success of the script on `impl`; world 0 is off
    along the hole's x, world 1 along its y."""
    config = dataclasses.replace(env_preset("cpu"), impl=impl, image_size=SIZE, control_hz=HZ)
    env = Batched(registry.load("usb", config, 2))
    limit = jnp.asarray(spaces.step_limits(config.max_speed, config.max_yaw_speed, HZ), jnp.float32)
    directions = jnp.array([[1.0, 0.0], [0.0, 1.0]])

    def act(p, direction, offset, height):
        off = spaces.heading_to_world(*(offset * direction), p["goal_yaw"])
        goal = p["goal_pos"] + jnp.array([off[0], off[1], env.task.depth + height])
        error = goal - p["tool_pos"]
        dx, dy = spaces.world_to_heading(error[0], error[1], p["ee_pose"][3])
        return jnp.clip(jnp.stack([0.5 * dx, 0.5 * dy, 0.5 * error[2], p["goal_yaw"] - p["ee_pose"][3]]), -limit,
                        limit)

    @jax.jit
    def step(state, offset, height):
        actions = jax.vmap(act, in_axes=(0, 0, None, None))(state.obs["privileged"], directions, offset, height)
        state = env.step(state, actions)
        return state, (state.obs["privileged"]["tool_pos"], state.metrics["success"])

    state = jax.jit(env.reset)(jnp.tile(jax.random.PRNGKey(3), (2, 1)))
    path, success = [], []
    for seconds, offset, height in SCRIPT:
        for _ in range(int(seconds * HZ)):
            state, (tool, done) = step(state, offset, height)
            path.append(np.asarray(tool))
            success.append(np.asarray(done))
    return np.array(path), np.array(success), env


@pytest.fixture(scope="module")
def runs():
    return {impl: _run(impl) for impl in ("native", "warp")}


def test_native_matches_warp_on_a_rim_landing_insertion(runs):
    """Both backends hold the plug on the rim while it is off the axis, drop it into the port at the same
    control step once the script slides it over the axis, and seat it at the same step; away from the drop
    the tool point's paths agree within 1 mm at every control step. The drop is abrupt (6 mm in one 33 ms step),
    so positions at it measure its timing within the step, which is checked on its own (as in test_physics)."""
    (native, native_ok, env), (warp, warp_ok, _) = runs["native"], runs["warp"]
    entrance = env.task.depth  # the tool point's height above the goal (the hole's bottom) at the entrance
    on_rim = slice(int(2.4 * HZ), int(2.7 * HZ))  # pressing down while off the axis
    drops = []
    for path in (native, warp):
        goal_z = path[-1, :, 2]  # seated at the end: the bottom
        # Held at the entrance (the tool point within 1.5 mm of it: the plug tips about the rim's edge into the
        # 12 mm deep port, but does not drop in) until the script slides it over the axis.
        assert np.all(path[on_rim, :, 2] > goal_z + entrance - 0.0015), "fell in while off the axis"
        drops.append(np.argmax(path[:, :, 2] < goal_z + entrance - 0.002, axis=0))
    assert np.all(np.abs(drops[0] - drops[1]) <= 1), f"drop steps native {drops[0]}, MJX-Warp {drops[1]}"
    assert native_ok[-1].all() and warp_ok[-1].all(), "the script seats on both backends"
    assert np.all(np.abs(native_ok.argmax(0) - warp_ok.argmax(0)) <= 1), "success at the same step"
    error = np.linalg.norm(native - warp, axis=-1)
    steps = np.arange(len(error))[:, None]
    at_drop = np.abs(steps - np.minimum(*drops)) <= 1
    away = np.where(at_drop, 0.0, error)
    print(f"native vs MJX-Warp: drops at {drops[0]} / {drops[1]}, worst {1e3 * away.max():.3f} mm away from the "
          f"drop, final {1e3 * error[-1].max():.3f} mm")
    assert away.max() < 0.001, f"native strays {1e3 * away.max():.2f} mm from MJX-Warp"
    assert error[-1].max() < 0.001


def test_native_step_is_pure(runs):
    """A state stepped twice gives the same result bit for bit, whatever the scratch MjData held in between
    (another state's step), and the frames that come back are the state's: the ee site is where the hand's
    slides put it."""
    _, _, env = runs["native"]
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    a, b = reset(jnp.tile(jax.random.PRNGKey(0), (2, 1))), reset(jnp.tile(jax.random.PRNGKey(1), (2, 1)))
    hand = np.asarray(a.data.qpos[:, env._hand_qadr[:3]]) + env._hand_origin
    np.testing.assert_allclose(np.asarray(a.data.site_xpos[:, env._ee_site]), hand, atol=1e-6)
    down = jnp.zeros((2, 4)).at[:, 2].set(-0.002)
    first = jax.device_get(step(a, down))
    step(b, -down)
    again = jax.device_get(step(a, down))
    for x, y in zip(jax.tree.leaves(first), jax.tree.leaves(again)):
        np.testing.assert_array_equal(x, y)


def test_auto_backend_is_native():
    """The cpu preset's "auto" is MuJoCo C for every task; an unknown backend is refused by name."""
    from vital_jax.envs.core import resolve_impl
    assert env_preset("cpu").impl == "auto" and env_preset("paper").impl == "warp"
    assert {registry.default_config(t).impl for t in registry.names()} == {"native"}
    assert [resolve_impl(i) for i in ("auto", "native", "warp", "jax")] == ["native", "native", "warp", "jax"]
    with pytest.raises(ValueError, match="'mujoco'"):
        resolve_impl("mujoco")


def test_card_expert_swipes_on_native(expert_runs):
    """The card on MuJoCo C: the expert's swipes read. With scene.xml's 4 solver iterations they did not (0/8 from
    the same kind of starts: the unconverged contacts between the slot's walls shook the card out of the slot);
    the card's world asks for 8 (tasks.make_task)."""
    run = expert_runs("card")
    assert run.env.impl == "native" and run.env.mj_model.opt.iterations == 8
    assert sum(e["success"] for e in run.episodes) >= len(run.episodes) - 1, [e["success"] for e in run.episodes]


def test_native_renderer_gives_the_mjx_warp_images():
    """The native backend renders from the host, each thread its slice of the worlds (NativeRenderer); its images
    must be those of the MJX-Warp renderer as the other backends run it (refit_bvh + render_with_segmentation through
    JAX) on the same poses, bit for bit: three worlds split unevenly over two threads, a scene setting (a textured
    cover, distractors, the key light turned per world), the wrist and the third-person camera, depth on."""
    worlds = 3
    config = dataclasses.replace(env_preset("cpu"), impl="native", image_size=SIZE, third_person_size=SIZE,
                                 render_depth=True)
    env = registry.load("usb", config, worlds, setting="scene")
    data = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(5), worlds)).data
    assert not np.allclose(np.asarray(data.light_xdir), env._rest.light_xdir, atol=1e-3), "the light is turned"
    got = jax.device_get(jax.jit(env._renderer.render)(data))
    context = mjx.create_render_context(mjm=env.mj_model, nworld=worlds, **env.render_options)

    @jax.jit
    def reference(data):
        warp = env._to_render_data(data).tree_replace({"_impl.light_xpos": data.light_xpos,
                                                         "_impl.light_xdir": data.light_xdir})
        warp = mjx.refit_bvh(env.mjx_model, warp, context.pytree())
        rgb, depth, seg, _ = mjx.render_with_segmentation(env.mjx_model, warp, context.pytree())
        return rgb, depth, seg[..., 0]

    want = jax.device_get(reference(data))
    for name, a, b in zip(("rgb", "depth", "geom id"), got, want):
        assert a.shape == b.shape and a.dtype == b.dtype, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert len(np.unique(got[2])) > 5  # the images show the scene, not a blank


def test_supersampled_pixels_are_the_mean_of_their_rays():
    """EnvConfig.supersample = 3: each RGB pixel is the rounded mean of the 3 x 3 pixels of the same camera
    rendered at three times the side with one ray a pixel (the box filter, computed here in numpy), and the
    segmentation and depth are that render's centre pixel of each block; the intrinsics stay the image's."""
    k, worlds = 3, 2
    base = dataclasses.replace(env_preset("cpu"), impl="native", render_depth=True)
    envs = {supersample: registry.load("usb", dataclasses.replace(base, image_size=size, third_person_size=size,
                                                                    supersample=supersample), worlds, setting="scene")
            for size, supersample in ((SIZE, k), (SIZE * k, 1))}
    data = jax.jit(jax.vmap(envs[1].reset))(jax.random.split(jax.random.PRNGKey(3), worlds)).data
    images = {supersample: jax.device_get(env.render(data)) for supersample, env in envs.items()}
    assert envs[k].intrinsics()["width"] == SIZE
    for camera in ("wrist", "third"):
        fine, got = images[1], images[k]
        want = np.round(fine[f"{camera}_rgb"].astype(np.float64).reshape(worlds, SIZE, k, SIZE, k, 3).mean((2, 4)))
        np.testing.assert_array_equal(got[f"{camera}_rgb"], want.astype(np.uint8), err_msg=camera)
        for kind in ("seg", "depth"):
            np.testing.assert_array_equal(got[f"{camera}_{kind}"], fine[f"{camera}_{kind}"][:, 1::k, 1::k])
    assert not np.array_equal(images[k]["wrist_rgb"], images[1]["wrist_rgb"][:, 1::k, 1::k])  # not point sampled
    with pytest.raises(ValueError, match="supersample"):
        registry.load("usb", dataclasses.replace(base, supersample=0), 1)


def test_wrist_crop_sees_the_square_of_the_frame_it_names():
    """EnvConfig.wrist_crop = (0.5, 0.125) at 16 px: the same pixels as rows 12-27 and columns 8-23 of the whole
    frame rendered at 32 px (half the side, centred an eighth of it below the frame's centre): RGB and
    segmentation equal, depth to float32 rounding (the crop's rays come from the focal length and principal
    point, the frame's from the field of view); its intrinsics are the whole frame's shifted by that corner. The third-person camera is not cropped; a square outside the frame is refused."""
    worlds, crop = 2, (0.5, 0.125)
    base = dataclasses.replace(env_preset("cpu"), impl="native", render_depth=True, third_person_size=SIZE)
    cropped = registry.load("usb", dataclasses.replace(base, image_size=SIZE, wrist_crop=crop), worlds,
                            setting="scene")
    whole = registry.load("usb", dataclasses.replace(base, image_size=2 * SIZE), worlds, setting="scene")
    data = jax.jit(jax.vmap(whole.reset))(jax.random.split(jax.random.PRNGKey(5), worlds)).data
    got, want = jax.device_get(cropped.render(data)), jax.device_get(whole.render(data))
    rows, cols = slice(12, 28), slice(8, 24)
    for kind in ("rgb", "seg", "depth"):
        np.testing.assert_array_equal(got[f"third_{kind}"], want[f"third_{kind}"], err_msg=kind)
    for kind in ("rgb", "seg"):
        np.testing.assert_array_equal(got[f"wrist_{kind}"], want[f"wrist_{kind}"][:, rows, cols], err_msg=kind)
    np.testing.assert_allclose(got["wrist_depth"], want["wrist_depth"][:, rows, cols], rtol=1e-5)
    assert len(np.unique(got["wrist_seg"])) >= 3  # the tool and the target are in the square
    full = whole.intrinsics()
    np.testing.assert_allclose([cropped.intrinsics()[k] for k in ("fx", "fy", "cx", "cy", "width")],
                               [full["fx"], full["fy"], full["cx"] - cols.start, full["cy"] - rows.start, SIZE])
    for bad in ((0.0, 0.0), (0.5, 0.3), (1.2, 0.0)):
        with pytest.raises(ValueError, match="wrist_crop"):
            registry.load("usb", dataclasses.replace(base, wrist_crop=bad), 1)


def _press_on_rim(max_force_z: float):
    """One usb world on MuJoCo C at 30 Hz: the plug held 2 mm off the hole's axis over the rim, then pushed
    down at full speed for 1.5 s. Returns the summed world-z contact force on the plug at the end (N, from
    MuJoCo's own contact solution, mj_contactForce, on the final state), the plug's weight (N) and the env."""
    config = dataclasses.replace(env_preset("cpu"), impl="native", image_size=SIZE, control_hz=HZ,
                                 max_force_z=max_force_z)
    env = Batched(registry.load("usb", config, 1))
    limit = jnp.asarray(spaces.step_limits(config.max_speed, config.max_yaw_speed, HZ), jnp.float32)

    @jax.jit
    def step(state, push):
        p = jax.tree.map(lambda a: a[0], state.obs["privileged"])
        off = spaces.heading_to_world(0.002, 0.0, p["goal_yaw"])
        error = p["goal_pos"] + jnp.array([off[0], off[1], env.task.depth + 0.003]) - p["tool_pos"]
        dx, dy = spaces.world_to_heading(error[0], error[1], p["ee_pose"][3])
        dz = jnp.where(push, -limit[2], 0.5 * error[2])
        action = jnp.clip(jnp.stack([0.5 * dx, 0.5 * dy, dz, p["goal_yaw"] - p["ee_pose"][3]]), -limit, limit)
        return env.step(state, action[None])

    state = jax.jit(env.reset)(jax.random.PRNGKey(3)[None])
    for i in range(int(3.5 * HZ)):
        state = step(state, i >= 2.0 * HZ)
    m = env.env.mj_model
    d = mujoco.MjData(m)
    for name in ("qpos", "qvel", "act", "ctrl", "mocap_pos", "mocap_quat", "qacc_warmstart"):
        getattr(d, name)[:] = np.asarray(getattr(state.data, name))[0]
    mujoco.mj_forward(m, d)
    tool = m.body(env.env.task.tool_body).id
    force, wrench = 0.0, np.zeros(6)
    for i in range(d.ncon):
        c = d.contact[i]
        if tool not in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]):
            continue
        sign = 1.0 if m.geom_bodyid[c.geom2] == tool else -1.0  # the contact's force acts on geom2's body
        mujoco.mj_contactForce(m, d, i, wrench)
        force += sign * (c.frame.reshape(3, 3).T @ wrench[:3])[2]
    return force, m.body_subtreemass[tool] * -m.opt.gravity[2], env


def test_z_force_limit_caps_the_press_on_a_rim():
    """EnvConfig.max_force_z: a tool pushed onto the rim at full speed and held there presses with the limit
    plus its own weight (the hand is gravity-compensated: at rest the rim's vertical force balances the z
    servo's and the plug's 8 g), where without it the servo presses through the skin's stop with kp x
    max_lead = 30 kN/m x 1.2 mm = 36 N (hand.xml, EnvConfig.max_lead)."""
    limited, weight, env = _press_on_rim(3.0)
    assert abs(limited - (3.0 + weight)) < 0.1, (limited, weight)
    unlimited, weight, _ = _press_on_rim(0.0)
    m = env.env.mj_model
    kp = m.actuator_gainprm[m.actuator("hand/hand_z").id, 0]
    assert kp == 30000.0
    assert abs(unlimited - (kp * env.env.config.max_lead + weight)) < 0.5, (unlimited, weight)
    with pytest.raises(ValueError, match="max_force_z"):
        registry.load("usb", dataclasses.replace(env.env.config, max_force_z=-1.0), 1)
