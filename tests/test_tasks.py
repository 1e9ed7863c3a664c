"""Every task: reset/step under jit and vmap, and success detection on scripted successes and failures.

Success conditions (`Task.holds`) are checked on native MuJoCo kinematics (the task functions are jax.numpy
and accept MjData arrays), with the hand placed so that the tool is exactly where the script says —
independent of the experts; the hold timer through the env's own scoring of such states, one per step.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from vital_jax.envs import TASKS, Batched, env_preset, registry
from vital_jax.envs.core import HAND_JOINTS, State
from vital_jax.envs.tasks import make_task
from vital_jax.envs.world import build_model, fixture_bodies

WORLDS = 2
CONFIG = dataclasses.replace(env_preset("cpu"), image_size=32)


@pytest.mark.parametrize("task", TASKS)
def test_reset_and_step_under_jit_and_vmap(task):
    env = registry.load(task, CONFIG, WORLDS)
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
    *shift, turn = env.task.target_jitter
    if max(shift) > 0:  # the target's pose within its fixtures: inside the jitter's box, not the same twice
        m = env.mj_model
        plate = np.asarray(state.data.xpos[:, m.body(env.task.target_body).id])
        housing = np.asarray(state.data.xpos[:, m.body(fixture_bodies(m, env.task.target_body)[0]).id])
        assert np.all(np.abs(plate - housing)[:, :2] <= np.array(shift) + 1e-6)
        assert np.linalg.norm(plate[0] - plate[1]) > 1e-5
        if turn > 0:
            yaw = np.asarray(state.obs["privileged"]["goal_yaw"])
            assert np.all(np.abs(yaw) <= turn + 1e-6) and abs(yaw[0] - yaw[1]) > 1e-5


def _rectangles(model, body: str, top: float) -> np.ndarray:
    """(n, 4) x-y extents (x0, x1, y0, y1), body frame, of the body's boxes whose top face is at `top` (m)."""
    out = [[*(model.geom_pos[g][:2, None] + np.outer(model.geom_size[g][:2], [-1, 1])).ravel()]
           for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(body).id
           and abs(model.geom_pos[g][2] + model.geom_size[g][2] - top) < 1e-9]
    return np.array(out)


@pytest.mark.parametrize("task", ["usb", "plug", "key"])
def test_faceplate_edges_hidden_at_every_jitter(task):
    """The faceplate (the target body) and its housing's frame are level, so the camera sees one surface;
    at every corner of the jitter the faceplate still covers the frame's window (no gap shows where it is)
    and stays inside the housing's outline (its edges never show). Checked on the boxes of the MJCF."""
    spec = make_task(task)
    model = build_model(spec.world)
    (housing,) = fixture_bodies(model, spec.target_body)
    plate_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(spec.target_body).id]
    top = max(model.geom_pos[g][2] + model.geom_size[g][2] for g in plate_geoms)
    plate, frame = _rectangles(model, spec.target_body, top), _rectangles(model, housing, top)
    assert len(plate) == len(plate_geoms) and len(frame) == 4  # every faceplate box is level with the frame
    plate_box = [plate[:, 0].min(), plate[:, 1].max(), plate[:, 2].min(), plate[:, 3].max()]
    outline = [frame[:, 0].min(), frame[:, 1].max(), frame[:, 2].min(), frame[:, 3].max()]
    # The window: between the x frames' inner edges and the y frames' inner edges.
    xs = frame[np.argsort(frame[:, 1] - frame[:, 0])[:2]]  # the two narrow (x) frame boxes
    ys = frame[np.argsort(frame[:, 3] - frame[:, 2])[:2]]
    window = [xs[:, 1].min(), xs[:, 0].max(), ys[:, 3].min(), ys[:, 2].max()]
    assert window[0] < 0 < window[1] and window[2] < 0 < window[3]

    def corners(box):
        return np.array([[x, y] for x in box[:2] for y in box[2:]])

    sx, sy, turn = spec.target_jitter
    assert min(sx, sy) >= 7 * spec.clearance
    for dx in (-sx, sx):
        for dy in (-sy, sy):
            for yaw in (-turn, turn):
                rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
                placed = corners(plate_box) @ rot.T + [dx, dy]  # faceplate corners, housing frame
                assert np.all(np.abs(placed[:, 0]) < outline[1]) and np.all(np.abs(placed[:, 1]) < outline[3])
                window_in_plate = (corners(window) - [dx, dy]) @ rot  # window corners, faceplate frame
                assert np.all(np.abs(window_in_plate[:, 0]) < plate_box[1])
                assert np.all(np.abs(window_in_plate[:, 1]) < plate_box[3])


def test_card_slot_module_edges_hidden_at_every_jitter():
    """The reader's slot module (the target body) and its case's frames are level; at either end of the
    jitter across the slot the module's walls still run under the frames (no gap shows where the module
    is), stay inside the case's outline, and the slot itself stays in the frames' window; along the slot
    the module is flush with the case (no jitter there). Checked on the boxes of the MJCF."""
    spec = make_task("card")
    model = build_model(spec.world)
    (case,) = fixture_bodies(model, spec.target_body)
    walls = [g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body(spec.target_body).id
             and model.geom_contype[g]]
    top = max(model.geom_pos[g][2] + model.geom_size[g][2] for g in walls)
    module, frame = _rectangles(model, spec.target_body, top), _rectangles(model, case, top)
    assert len(module) == len(walls) == 2 and len(frame) == 2
    sx, sy, turn = spec.target_jitter
    assert sx == 0 and turn == 0 and sy >= 7 * (spec.slot_half_width - spec.half_thickness)
    np.testing.assert_allclose(module[:, :2], frame[:, :2])  # flush along the slot, both ends open
    window = frame[:, 2:].min(axis=1)[frame[:, 2] > 0].min()  # the +y frame's inner edge
    assert window == pytest.approx(-frame[:, 3][frame[:, 3] < 0].max())  # symmetric
    outline = frame[:, 3].max()
    slot_edge = module[:, 2][module[:, 2] > 0].min()
    assert slot_edge == pytest.approx(spec.slot_half_width)
    for dy in (-sy, sy):
        assert module[:, 3].max() + dy < outline and module[:, 2].min() + dy > -outline
        assert module[:, 3].max() + dy > window and module[:, 2].min() + dy < -window  # under the frames
        assert slot_edge + abs(dy) < window  # the slot never under a frame


def test_card_entrance_height_is_the_mjcf_slot_mouth(envs):
    """The stripe's height above its goal with the card's edge at the walls' top, from the MJCF's boxes and
    sites (independent of CardSwipe's constants)."""
    env = envs["card"]
    m, d = env.mj_model, _placed(env, (0.0, 0.0, 0.0))
    wall = m.geom("target/wall_yp").id
    mouth = d.geom_xpos[wall][2] + m.geom_size[wall][2]
    edge_below_stripe = d.site_xpos[m.site("tool/stripe").id][2] - d.site_xpos[m.site("tool/edge").id][2]
    goal = float(env.task.privileged(m, d, np.asarray(env.task.world.target_pos))["goal_pos"][2])
    assert env.task.entrance_height() == pytest.approx(mouth + edge_below_stripe - goal, abs=1e-9)
    assert make_task("usb").entrance_height() == make_task("usb").depth and make_task("pick").entrance_height() is None


def _placed(env, tool_point_offset, yaw=0.0, skin=None):
    """MjData with the hand at `yaw` and placed so that the task's tool point sits at its goal + offset (m)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(env._init_qpos)
    if skin is not None:
        d.qpos[[m.joint(j).qposadr[0] for j in ("hand/skin_tilt_x",)]] = skin
    hand = [m.joint(j).qposadr[0] for j in HAND_JOINTS]
    d.qpos[hand[3]] = yaw
    mujoco.mj_kinematics(m, d)
    target = np.asarray(env.task.world.target_pos)
    tool = np.asarray(env.task.privileged(m, d, target)["tool_pos"])
    goal = np.asarray(env.task.privileged(m, d, target)["goal_pos"])
    d.qpos[hand[:3]] += goal + np.asarray(tool_point_offset) - tool
    mujoco.mj_kinematics(m, d)
    return d


def _holds(env, d, tool_vel=np.zeros(3)):
    """The task's success condition in one state (success also needs it held for hold_seconds)."""
    privileged = env.task.privileged(env.mj_model, d, np.asarray(env.task.world.target_pos))
    return bool(env.task.holds(env.mj_model, d, {**privileged, "tool_vel": jnp.asarray(tool_vel)}, env.ctrl_dt))


@pytest.fixture(scope="module")
def envs():
    return {task: registry.load(task, CONFIG, 1) for task in TASKS}


@pytest.mark.parametrize("task", ["usb", "plug", "key"])
def test_insertion_seated_and_not(envs, task):
    env = envs[task]
    assert env.task.seat_tolerance < 0.0009
    assert _holds(env, _placed(env, (0.0, 0.0, 0.0)))  # home: every tip on its hole's floor
    assert _holds(env, _placed(env, (0.0, 0.0, 0.0001)))  # the stiff contact's penetration, either way
    assert _holds(env, _placed(env, (0.0, 0.0, -0.0001)))
    assert _holds(env, _placed(env, (env.task.clearance, env.task.clearance, 0.0)))  # in a corner of the play
    assert not _holds(env, _placed(env, (0.0, 0.0, 0.0009)))  # 0.9 mm short: where the old 1 mm check fired
    assert not _holds(env, _placed(env, (0.0, 0.0, 0.0005)))  # half a millimetre short
    assert not _holds(env, _placed(env, (0.0, 0.0, 0.003)))  # 3 mm short of the bottom
    assert not _holds(env, _placed(env, (0.0015, 0.0, 0.0)))  # beside the hole
    assert not _holds(env, _placed(env, (0.0, 0.0, 0.0), skin=0.15))  # tilted past 0.1 rad in the fingers


def test_plug_needs_both_prongs(envs):
    """Yawed about its centre, the plug's mean tip is at the goal but each prong is 1.3 mm off its slot."""
    env = envs["plug"]
    assert _holds(env, _placed(env, (0.0, 0.0, 0.0)))
    assert not _holds(env, _placed(env, (0.0, 0.0, 0.0), yaw=0.2))


def _score_info(env, d):
    """The info entries `_score` reads, for a state built in MuJoCo C (no drift, zero baseline, still hand)."""
    tool = env.task.privileged(env.mj_model, d, np.asarray(env.task.world.target_pos))["tool_pos"]
    return {"target_pos": jnp.asarray(env.task.world.target_pos), "tool_pos": jnp.asarray(tool),
            "tactile_drift": jnp.zeros(15), "tactile_baseline": jnp.zeros(15), "failed": jnp.array(False),
            "held_steps": jnp.array(0, jnp.int32), "executed": jnp.zeros(4)}


def _scored(env, states):
    """Runs the env's `_score` over a sequence of MjData (one per control step); returns success per step."""
    state = State(data=states[0], obs={"touch": jnp.zeros(4)}, reward=jnp.array(0.0), done=jnp.array(False), metrics={},
                  info=_score_info(env, states[0]))
    out = []
    for d in states:
        state = env._score(state.replace(data=d), jax.random.PRNGKey(0))
        out.append(bool(state.metrics["success"]))
        assert bool(state.done) == out[-1]  # success terminates the episode
    return out


def test_seated_must_be_held_for_hold_seconds(envs):
    """Through the env's scoring: success once the tool has stayed seated for hold_seconds, not before; a
    lift of 1 mm in between restarts the count."""
    env = envs["usb"]
    seated, short = _placed(env, (0.0, 0.0, 0.0)), _placed(env, (0.0, 0.0, 0.001))
    n = env.task.hold_steps(env.ctrl_dt)
    assert env.task.hold_seconds > 0 and (n - 1) * env.ctrl_dt >= env.task.hold_seconds > (n - 2) * env.ctrl_dt
    assert _scored(env, [short] + [seated] * n) == [False] * n + [True]
    assert _scored(env, [seated] * (n - 1) + [short] + [seated] * n) == [False] * (2 * n - 1) + [True]


def test_pick_must_be_held_lifted(envs):
    env = envs["pick"]
    m = env.mj_model
    d = {}
    for lift in (0.051, 0.03):
        d[lift] = mujoco.MjData(m)
        d[lift].qpos[:] = np.asarray(env._init_qpos)
        d[lift].qpos[m.joint("target/block").qposadr[0] + 2] += lift
        mujoco.mj_kinematics(m, d[lift])
    assert _holds(env, d[0.051]) and not _holds(env, d[0.03])
    n = env.task.hold_steps(env.ctrl_dt)
    assert n > 1 and (n - 1) * env.ctrl_dt >= env.task.hold_seconds
    assert _scored(env, [d[0.03]] + [d[0.051]] * n) == [False] * n + [True]  # lifted and held, not flicked up


def test_card_reads_only_pressed_on_the_head(envs):
    """One state of the read: the stripe over the head, in the read zone, facing it, moving at a speed the
    reader accepts — and against the head's wall (a gap of at most read_gap), which a card in the middle
    of the slot (0.37 mm off the wall) or against the other wall is not."""
    env = envs["card"]
    task = env.task
    speed = np.array([0.04, 0.0, 0.0])
    on_wall = task.slot_half_width - task.half_thickness  # the card's mid-plane off the centre line, touching

    def at(offset, vel=speed, yaw=0.0):
        return _holds(env, _placed(env, offset, yaw), vel)

    over = -0.03  # the stripe's centre 3 cm short of the goal: the head under the stripe's trailing half
    assert task.read_gap < on_wall
    assert at((over, on_wall, 0.0))
    assert at((over, on_wall - 0.9 * task.read_gap, 0.0))  # a gap just inside read_gap
    assert not at((over, on_wall - 1.1 * task.read_gap, 0.0))
    assert not at((over, 0.0, 0.0))  # centred in the slot: 0.37 mm from the head
    assert not at((over, -on_wall, 0.0))  # on the other wall
    assert float(task.head_gap(env.mj_model, _placed(env, (over, on_wall, 0.0)))) == pytest.approx(0.0, abs=1e-7)
    assert not at((over, on_wall, 0.0), np.array([0.005, 0.0, 0.0]))  # too slow for the reader
    assert not at((over, on_wall, 0.0), np.array([0.1, 0.0, 0.0]))  # too fast
    assert not at((over, on_wall, 0.0075))  # 7.5 mm higher: above the read zone
    assert not at((-0.005 - 2 * task.half_length - 0.001, on_wall, 0.0))  # the stripe not yet at the head
    assert not at((over, on_wall, 0.0), yaw=np.pi)  # turned round: the stripe away from the head
    assert at((over, on_wall, 0.0), yaw=0.003)  # a yaw the slot's play allows
    # Yawed 5 mrad about the stripe's centre, 17.8 mm from the head: 0.09 mm off (or into) the wall there.
    lever = task.half_length + 0.005 + over
    for yaw in (-0.005, 0.005):
        gap = float(task.head_gap(env.mj_model, _placed(env, (over, on_wall, 0.0), yaw=yaw)))
        assert abs(gap) == pytest.approx(0.005 * lever, rel=0.02)


def test_card_swipe_succeeds_when_the_read_lasts_to_the_stripes_end(envs):
    """Through the env's scoring, one state a control step at 4 cm/s: success in the step the card's
    trailing end passes the head after a read of at least hold_seconds, pressed throughout; not for a
    card centred in the slot, nor when it leaves the wall for one step near the end, nor before its end passes."""
    env = envs["card"]
    task = env.task
    on_wall = task.slot_half_width - task.half_thickness
    n = task.hold_steps(env.ctrl_dt)
    assert (n - 1) * env.ctrl_dt >= task.hold_seconds == pytest.approx(2 * task.half_length / task.speed_window[1])
    step = 0.04 * env.ctrl_dt
    passing = -0.0045  # 0.5 mm past head + half the card
    xs = passing - step * np.arange(n + 2)[::-1]

    def swipe(ys):
        return _scored(env, [_placed(env, (x, y, 0.0)) for x, y in zip(xs, ys)])

    pressed = [on_wall] * len(xs)
    assert swipe(pressed) == [False] * (len(xs) - 1) + [True]
    assert not any(swipe([0.0] * len(xs)))  # centred: never reads
    assert not any(swipe(pressed[:-3] + [0.0] + pressed[-2:]))  # off the wall for a step in the last 1.3 s
    assert not any(_scored(env, [_placed(env, (x - 0.01, on_wall, 0.0)) for x in xs]))  # the end not yet past


def test_card_stripe_faces_the_head_at_yaw_zero(envs):
    """The assets agree with the facing check: at yaw 0 the stripe's geom is on the head's side of the card."""
    env = envs["card"]
    m = env.mj_model
    d = _placed(env, (0.0, 0.0, 0.0))
    stripe_side = d.geom_xpos[m.geom("tool/stripe").id] - d.xpos[m.body("tool/card").id]
    head_side = d.geom_xpos[m.geom("target/head").id] - d.site_xpos[m.site("target/head").id]
    assert stripe_side[1] * head_side[1] > 0 and abs(head_side[1]) > abs(head_side[0])
    assert float(env.task.stripe_facing(m, d)) > 0.99
    assert float(env.task.stripe_facing(m, _placed(env, (0.0, 0.0, 0.0), yaw=np.pi))) < -0.99


def test_the_registry_names_every_task_and_refuses_an_unknown_one():
    assert registry.names() == TASKS == ("usb", "plug", "key", "card", "pick")
    backends = {name: registry.default_config(name).impl for name in registry.names()}
    assert backends == {"usb": "native", "plug": "native", "key": "native", "card": "native", "pick": "native"}
    assert registry.default_config("usb", "paper") == dataclasses.replace(env_preset("paper"), impl="warp")
    with pytest.raises(ValueError, match="unknown task 'peg'.*usb, plug"):
        registry.default_config("peg")
    with pytest.raises(ValueError, match="unknown task 'peg'"):
        registry.load("peg")
