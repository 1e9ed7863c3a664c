"""Scripted experts succeed in the canonical scene, and their demonstrations round-trip through disk."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from vital_jax.data.episodes import read_episode, write_episode
from vital_jax.envs import Batched, env_preset, experts, make_env
from vital_jax.envs.rollout import jit_rollout, split_episodes

WORLDS = 4
SECONDS = {"usb": 8.0, "pick": 6.0}
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module", params=["usb", "pick"])
def episodes(request):
    config = dataclasses.replace(env_preset("cpu"), image_size=32, control_hz=30.0)
    env = make_env(request.param, config, WORLDS)
    out = jit_rollout(Batched(env), experts.make_expert(env), experts.init, jax.random.PRNGKey(7),
                      int(SECONDS[request.param] * 30))
    return request.param, env, split_episodes(out)


def test_expert_succeeds(episodes):
    task, _, eps = episodes
    assert sum(e["success"] for e in eps) >= WORLDS - 1, f"{task}: {[e['success'] for e in eps]}"


def test_expert_acts_like_a_teleoperator(episodes):
    """Hesitations (runs of zero translation) and varied speeds, within the per-step limit."""
    _, env, eps = episodes
    limit = env.config.max_speed / env.config.control_hz
    actions = np.concatenate([e["actions"][:-1, :3] for e in eps])
    assert np.all(np.abs(actions) <= limit + 1e-7)
    assert np.mean(np.all(actions == 0, axis=1)) > 0.01  # some hesitation steps
    assert len(np.unique(np.round(np.linalg.norm(actions, axis=1), 5))) > 20


def test_episode_round_trip(episodes, tmp_path):
    _, env, eps = episodes
    write_episode(tmp_path / "e.npz", eps[0], env.config.control_hz)
    back = read_episode(tmp_path / "e.npz")
    np.testing.assert_array_equal(back["wrist_rgb"], eps[0]["wrist_rgb"])
    np.testing.assert_array_equal(back["actions"], eps[0]["actions"].astype(np.float32))
    assert back["timestamps"][1] == pytest.approx(1 / 30)
    assert bool(back["success"]) == eps[0]["success"]


def test_read_episode_names_missing_field(tmp_path):
    path = tmp_path / "broken.npz"
    np.savez(path, wrist_rgb=np.zeros((1, 2, 2, 3), np.uint8))
    with pytest.raises(ValueError, match=r"broken\.npz.*tactile"):
        read_episode(path)


def test_collect_cli_writes_summary(tmp_path):
    out = tmp_path / "demos"
    subprocess.run([sys.executable, str(ROOT / "experiments" / "collect.py"), "--task", "pick", "--episodes", "2",
                    "--worlds", "2", "--out", str(out)], check=True, cwd=ROOT)
    summary = json.loads((out / "summary.json").read_text())
    assert {"task", "episodes", "successes", "success_rate"} <= set(summary)
    assert summary["task"] == "pick" and summary["episodes"] == 2
    assert len(list(out.glob("episode_*.npz"))) == 2
