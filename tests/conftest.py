"""Shared, compiled-once fixtures: jit compile time dominates this suite, so every test reuses these."""

from __future__ import annotations

import dataclasses

import jax
import pytest

from vital_jax.envs import AutoReset, Batched, EpisodeLimit, env_preset, make_env

TEST_IMAGE = 32
TEST_WORLDS = 2


@dataclasses.dataclass
class CompiledEnv:
    env: object  # the one-world VisuotactileEnv
    batched: AutoReset
    reset: object
    step: object


def _compiled(task: str, episode_length: int) -> CompiledEnv:
    config = dataclasses.replace(env_preset("cpu"), image_size=TEST_IMAGE)
    env = make_env(task, config, TEST_WORLDS)
    batched = AutoReset(Batched(EpisodeLimit(env, episode_length)))
    return CompiledEnv(env, batched, jax.jit(batched.reset), jax.jit(batched.step))


@pytest.fixture(scope="session")
def usb():
    """USB task, 2 worlds, 32 px, 6 Hz, auto-reset after 4 steps."""
    return _compiled("usb", episode_length=4)
