"""Simulated visuotactile worlds (MuJoCo C through a callback, or MJX): tasks, the hand, the AnySkin model,
the wrist camera, experts. The names below import their modules on first use (`vital_jax.lazy`)."""

from __future__ import annotations

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "core": ("EnvConfig", "State", "VisuotactileEnv", "env_preset"),
    "names": ("TASKS", "SETTING_NAMES"),
    "settings": ("SETTINGS", "get_setting"),
    "tasks": ("make_task",),
    "wrappers": ("ActionNoise", "AutoReset", "Batched", "EpisodeLimit"),
    "registry": (),
    "experts": (),
})


def episode_steps(env) -> int:
    """Control steps in one episode of env's task and setting at env's control rate: the task's
    `episode_seconds` plus the setting's `reach_seconds`."""
    return int(round((env.task.episode_seconds + env.setting.reach_seconds) * env.config.control_hz))
