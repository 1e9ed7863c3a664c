"""Scripted experts succeed in the canonical scene and act like a teleoperator; collect -> subsample ->
inspect works from the command line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import EXPERT_WORLDS
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", params=["usb", "pick"])
def episodes(request, expert_runs):
    run = expert_runs(request.param)
    return request.param, run.env, run.episodes


def test_expert_succeeds(episodes):
    task, _, eps = episodes
    assert sum(e["success"] for e in eps) >= EXPERT_WORLDS - 1, f"{task}: {[e['success'] for e in eps]}"


def test_expert_acts_like_a_teleoperator(episodes):
    """Hesitations (runs of zero translation) and varied speeds, within the per-step limit."""
    _, env, eps = episodes
    limit = env.config.max_speed / env.config.control_hz
    actions = np.concatenate([e["actions"][:-1, :3] for e in eps])
    assert np.all(np.abs(actions) <= limit + 1e-7)
    assert np.mean(np.all(actions == 0, axis=1)) > 0.01  # some hesitation steps
    assert len(np.unique(np.round(np.linalg.norm(actions, axis=1), 5))) > 20


def test_the_env_keeps_the_touch_memory_a_dataset_recomputes(episodes):
    """obs["touch"] over an expert episode is `spaces.episode_touch_memory` of its recorded tactile and actions
    (what the loader computes), and the insertion expert's search shows in it."""
    from vital_jax import spaces

    task, _, eps = episodes
    for e in eps:
        np.testing.assert_allclose(e["touch"], spaces.episode_touch_memory(e["tactile"], e["actions"]), atol=2e-6)
    if task == "usb":
        assert all(e["touch"][-1, 0] == 1 for e in eps)
        assert max(np.abs(e["touch"][:, 1:3]).max() for e in eps) > 0.001  # a search of more than a millimetre


def test_collect_subsample_inspect_cli(tmp_path):
    def script(name, *args):
        return subprocess.run([sys.executable, str(ROOT / "experiments" / name), *map(str, args)], cwd=ROOT,
                              capture_output=True, text=True)

    raw, demos = tmp_path / "demos_30hz", tmp_path / "demos"
    done = script("collect.py", "--task", "pick", "--episodes", "2", "--worlds", "2", "--out", raw)
    assert done.returncode == 0, done.stderr
    summary = json.loads((raw / "summary.json").read_text())
    assert {"task", "episodes", "successes", "success_rate"} <= set(summary)
    assert summary["task"] == "pick" and summary["episodes"] == 2
    assert len(list(raw.glob("episode_*.npz"))) == 2
    assert script("subsample.py", "--data", raw, "--hz", 6, "--out", demos).returncode == 0
    done = script("inspect_data.py", "--data", demos, "--json", tmp_path / "report.json")
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "report.json").read_text())
    raw_lengths = [e["length"] for e in json.loads((raw / "metadata.json").read_text())["episodes"]]
    assert report["valid"] and report["control_hz"] == 6.0
    assert report["lengths"] == [-(-n // 5) for n in raw_lengths]  # every 5th observation, the first kept
    assert report["fields"]["actions"] == {"shape": ["T", 5], "dtype": "float32"}
    (demos / "episode_00001.npz").write_bytes((demos / "episode_00001.npz").read_bytes()[:200])
    done = script("inspect_data.py", "--data", demos)
    assert done.returncode != 0 and "episode_00001.npz" in done.stderr and "truncated" in done.stderr


def test_expert_sees_the_target_only_through_its_estimate(expert_runs):
    """Move the true hole by a few millimetres and the expert's estimate error the other way: the seen hole
    is unchanged, and so is every action, in every phase. The insertion expert has no other route to the
    privileged hole pose than its noisy estimate. (The card expert reads the target the same way, through
    `seen`; it is not compiled here to keep the suite's time.)"""
    import jax
    import jax.numpy as jnp

    from vital_jax.envs import experts

    env = expert_runs("usb").env
    act = jax.jit(experts.make_expert(env))
    rng = np.random.default_rng(0)
    shift = np.array([0.002, -0.0015, 0.001, 0.02])  # m and rad
    for phase in range(4):
        obs = {"tactile": jnp.asarray(rng.normal(0, 30, 15), jnp.float32),
               "touch": jnp.asarray([1.0, 0.0012, -0.0007, -0.001], jnp.float32),
               "privileged": {"tool_pos": jnp.asarray([0.001, -0.002, 0.04 + 0.005 * phase], jnp.float32),
                              "goal_pos": jnp.asarray([0.0005, 0.0003, 0.013], jnp.float32),
                              "goal_yaw": jnp.float32(0.01), "ee_pose": jnp.asarray([0.0, 0.0, 0.14, 0.02])}}
        state = experts.init(jax.random.PRNGKey(phase)).replace(phase=jnp.int32(phase), timer=jnp.int32(7),
                                                                  anchor=jnp.asarray([0.001, 0.0, 0.141]))
        moved = {**obs, "privileged": {**obs["privileged"],
                                        "goal_pos": obs["privileged"]["goal_pos"] + jnp.asarray(shift[:3]),
                                        "goal_yaw": obs["privileged"]["goal_yaw"] + shift[3]}}
        stds = np.array([experts.ExpertConfig().estimate_std] * 3 + [experts.ExpertConfig().estimate_yaw_std])
        compensated = state.replace(estimate_error=state.estimate_error - jnp.asarray(shift / stds, jnp.float32))
        action, after = act(obs, state)
        action_moved, after_moved = act(moved, compensated)
        np.testing.assert_allclose(np.asarray(action), np.asarray(action_moved), atol=1e-6)
        assert int(after.phase) == int(after_moved.phase)
        if phase == 0:  # and the estimate matters: aiming by eye, the uncompensated state acts differently
            assert not np.allclose(np.asarray(act(moved, state)[0]), np.asarray(action), atol=1e-6)


def test_the_search_spiral_matches_the_archimedean_closed_form():
    """Steps of `spiral_step` from a point of the spiral r = pitch theta / (2 pi) stay on it (to a micrometre
    after 400 steps, 7 turns) and each advances it by ds (to 2 %) of its exact arc length s(theta) =
    pitch / (4 pi) (theta sqrt(1 + theta^2) + asinh theta): the hand moves at the search's speed.
    `spiral_at` (the large-theta form, used by the card) is on the same spiral, at about its arc length."""
    import jax
    import jax.numpy as jnp
    from scipy.optimize import brentq

    from vital_jax.envs import experts

    pitch, ds, n = 0.0008, 0.0005, 400  # usb's pitch, 15 mm/s at 30 Hz

    def arc(theta):
        return pitch / (4 * np.pi) * (theta * np.sqrt(1 + theta**2) + np.arcsinh(theta))

    def point(s):
        theta = brentq(lambda t: arc(t) - s, 0.0, 1e4)
        return pitch * theta / (2 * np.pi) * np.array([np.cos(theta), np.sin(theta)])

    def walk(offset, _):
        offset = offset + experts.spiral_step(offset, pitch, ds)
        return offset, offset

    theta0 = 4 * np.pi  # two turns out, 0.8 mm from the centre
    _, path = jax.jit(lambda o: jax.lax.scan(walk, o, None, length=n))(jnp.asarray(point(arc(theta0)), jnp.float32))
    path = np.asarray(path, np.float64)
    angles = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    theta = theta0 + np.concatenate([[0.0], angles - angles[0] + np.angle(path[0, 0] + 1j * path[0, 1])])
    np.testing.assert_allclose(np.linalg.norm(path, axis=1), pitch * theta[1:] / (2 * np.pi), atol=1e-6)
    np.testing.assert_allclose(np.diff(arc(theta)), ds, rtol=0.02)  # + the radial drift, 1.6 % at 0.8 mm
    assert theta[-1] - theta0 > 7 * 2 * np.pi
    for s in (0.02, 0.1):  # on the spiral, at an arc length within 2 % of s
        at = np.asarray(experts.spiral_at(jnp.float32(s), pitch), np.float64)
        theta_at = 2 * np.pi * np.linalg.norm(at) / pitch
        np.testing.assert_allclose(at, pitch * theta_at / (2 * np.pi) * np.array([np.cos(theta_at), np.sin(theta_at)]),
                                   atol=1e-6)
        np.testing.assert_allclose(arc(theta_at), s, rtol=0.02)


def test_expert_deciding_at_6_hz_executes_each_decision_in_parts(expert_runs):
    """With decision_hz 6 in a 30 Hz env the expert decides on steps 0, 5, 10, ... (the frames a 6 Hz
    subsampling keeps) and executes each decision in five equal parts, whatever it senses in between: five
    parts are the decision the 6 Hz rules take from that frame. At the default 30 Hz each step is a decision."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from vital_jax.envs import experts

    env = expert_runs("usb").env
    config = dataclasses.replace(experts.ExpertConfig(), decision_hz=6.0)
    act = jax.jit(experts.make_expert(env, config))
    decide = jax.jit(experts.insertion_expert(env, config, 6.0))
    rng = np.random.default_rng(1)

    def obs(height):
        return {"tactile": jnp.asarray(rng.normal(0, 30, 15), jnp.float32),
                "touch": jnp.asarray([1.0, 0.0004, -0.0002, -0.0005], jnp.float32),
                "privileged": {"tool_pos": jnp.asarray([0.001, -0.002, height], jnp.float32),
                               "goal_pos": jnp.asarray([0.0005, 0.0003, 0.013], jnp.float32),
                               "goal_yaw": jnp.float32(0.01), "ee_pose": jnp.asarray([0.0, 0.0, 0.14, 0.02])}}

    state = experts.init(jax.random.PRNGKey(3)).replace(phase=jnp.int32(2), anchor=jnp.asarray([0.001, 0.0, 0.03]))
    first = obs(0.03)
    piece, after = act(first, state)
    decision, decided = decide(first, state)
    np.testing.assert_allclose(5 * np.asarray(piece), np.asarray(decision), atol=1e-9)
    assert np.abs(np.asarray(decision[:3])).max() > 1e-4  # a decision that moves
    for _ in range(4):  # the next four steps execute the same part, and the expert's state stands still
        again, after = act(obs(0.02), after)
        np.testing.assert_array_equal(np.asarray(again), np.asarray(piece))
        assert int(after.phase) == int(decided.phase) and int(after.timer) == int(decided.timer)
    later = {**obs(0.045), "touch": jnp.asarray([1.0, 0.002, 0.001, -0.001], jnp.float32)}  # further along the spiral
    fresh, _ = act(later, after)  # step 5: a new decision, from this frame
    np.testing.assert_allclose(5 * np.asarray(fresh), np.asarray(decide(later, after)[0]), atol=1e-9)
    assert not np.allclose(np.asarray(fresh), np.asarray(piece))

    every_step = jax.jit(experts.make_expert(env))  # the default: a decision a step, executed whole
    rules_30_hz = jax.jit(experts.insertion_expert(env, experts.ExpertConfig(), 30.0))
    np.testing.assert_allclose(np.asarray(every_step(first, state)[0]), np.asarray(rules_30_hz(first, state)[0]),
                               atol=1e-9)
    with pytest.raises(ValueError, match="decision_hz"):
        experts.make_expert(env, dataclasses.replace(config, decision_hz=7.0))


def test_the_insertion_operator_acts_on_a_touch_its_reaction_time_after_it(expert_runs):
    """Descending, the operator goes on descending for round(reaction * hz) decisions after the skin first feels
    the rim (an operator who sees, not feels, the contact), then presses by touch and searches; with no
    reaction time it does at the first touching decision, as the experts before the habit did."""
    import dataclasses

    import jax
    import jax.numpy as jnp

    from vital_jax.envs import experts

    env = expert_runs("usb").env
    tactile = jnp.zeros(15).at[3].set(200.0)  # the rim pressed hard: far above the touch threshold and press_uT
    obs = {"tactile": tactile, "touch": jnp.asarray([1.0, 0.0, 0.0, 0.0]),
           "privileged": {"tool_pos": jnp.asarray([0.0005, 0.0, 0.013 + env.task.depth]),  # on the rim
                          "goal_pos": jnp.asarray([0.0, 0.0, 0.013]), "goal_yaw": jnp.float32(0.0),
                          "ee_pose": jnp.asarray([0.0, 0.0, 0.1, 0.0])}}
    step = env.config.max_speed / 30.0
    config = dataclasses.replace(experts.ExpertConfig(), jitter_std=0.0, hesitation_prob=0.0)
    decide = jax.jit(experts.insertion_expert(env, config, 30.0))  # the reaction is the episode's, in its state
    drawn = [float(experts.init(jax.random.PRNGKey(k), dataclasses.replace(config, reaction_range=(0.15, 0.35))
                                ).reaction) for k in range(20)]
    assert 0.15 <= min(drawn) < max(drawn) <= 0.35
    assert float(experts.init(jax.random.PRNGKey(0), config).reaction) == 0.0  # the default: none
    for reaction, waits in [(0.2, 6), (0.25, 8), (0.0, 0)]:  # round(0.2 * 30), round(7.5), none
        state = experts.init(jax.random.PRNGKey(0), config).replace(
            phase=jnp.int32(1), gain=jnp.float32(1.0), reaction=jnp.float32(reaction))
        dz, phases = [], []
        for _ in range(waits + 2):
            action, state = decide(obs, state)
            dz.append(float(action[2]))
            phases.append(int(state.phase))
        # The first touching decision and `waits` more descend slowly (the approach near the entrance; without a
        # reaction time the first touching one alone, as before), then it is on the rim, lifting off the press.
        assert phases == [1] * waits + [2, 2] and int(state.felt) == 0
        np.testing.assert_allclose(dz[:-1], [-0.15 * step] * (waits + 1), rtol=1e-5)
        assert dz[-1] > 0
