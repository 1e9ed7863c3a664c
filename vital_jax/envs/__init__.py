"""Simulated visuotactile worlds (MuJoCo C through a callback, or MJX): tasks, the hand, the AnySkin model,
the wrist camera, experts."""

from vital_jax.envs.core import EnvConfig, State, VisuotactileEnv, env_preset
from vital_jax.envs.settings import SETTINGS, get_setting
from vital_jax.envs.tasks import TASKS, make_task
from vital_jax.envs.wrappers import AutoReset, Batched, EpisodeLimit
from vital_jax.envs import registry  # noqa: E402  (after the modules it composes)


def episode_steps(env: VisuotactileEnv) -> int:
    """Control steps in one episode of env's task and setting at env's control rate: the task's
    `episode_seconds` plus the setting's `reach_seconds`."""
    return int(round((env.task.episode_seconds + env.setting.reach_seconds) * env.config.control_hz))
