"""The task registry, in mujoco_playground's style: `names()`, `default_config(name)`, `load(name, ...)`.

    from vital_jax.envs import registry
    env = registry.load("usb", setting="scene", num_worlds=16)           # one-world env, vmapped by Batched
    batched = registry.load_batched("usb", num_worlds=16, episode_length=90)

`load` returns the single-world `VisuotactileEnv` (`reset(rng)` / `step(state, action)`, pure and jit-able);
batching, episode length and auto-reset are the wrappers of `wrappers.py`, which `load_batched` composes.
"""

from __future__ import annotations

import dataclasses

from vital_jax.envs.core import EnvConfig, VisuotactileEnv, env_preset, resolve_impl
from vital_jax.envs.settings import get_setting
from vital_jax.envs.tasks import TASKS, make_task
from vital_jax.envs.wrappers import AutoReset, Batched, EpisodeLimit


def names() -> tuple[str, ...]:
    """The registered tasks."""
    return TASKS


def default_config(name: str, preset: str = "cpu") -> EnvConfig:
    """The `preset` EnvConfig ("cpu" or "paper") for task `name`, its physics backend resolved for the task
    (`resolve_impl`: the cpu preset's "auto" is MuJoCo C)."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; known tasks: {', '.join(TASKS)}")
    config = env_preset(preset)
    return dataclasses.replace(config, impl=resolve_impl(config.impl))


def load(name: str, config: EnvConfig | None = None, num_worlds: int = 1, setting: str = "in_domain",
         background: str | None = None) -> VisuotactileEnv:
    """The single-world env of task `name` in `setting` (one of `SETTINGS`); `config` defaults to
    `default_config(name)`. `num_worlds` is how many worlds the `Batched` wrapper will step together (the
    native backend sizes its thread pool and buffers by it). `background`: an image file laid on the mat and
    backdrop instead of the green screen."""
    world_overrides = {"background_image": background} if background is not None else None
    return VisuotactileEnv(make_task(name, world_overrides), config or default_config(name), num_worlds,
                           get_setting(setting))


def load_batched(name: str, config: EnvConfig | None = None, num_worlds: int = 1, episode_length: int = 60,
                 setting: str = "in_domain", background: str | None = None) -> AutoReset:
    """`AutoReset(Batched(EpisodeLimit(load(...), episode_length)))` over `num_worlds` worlds."""
    env = load(name, config, num_worlds, setting, background)
    return AutoReset(Batched(EpisodeLimit(env, episode_length)))
