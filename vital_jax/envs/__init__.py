"""Simulated visuotactile worlds (MuJoCo C through a callback, or MJX): tasks, the hand, the AnySkin model,
the wrist camera, experts."""

from vital_jax.envs.core import EnvConfig, State, VisuotactileEnv, env_preset
from vital_jax.envs.settings import SETTINGS, get_setting
from vital_jax.envs.tasks import TASKS, make_task
from vital_jax.envs.wrappers import AutoReset, Batched, EpisodeLimit


def episode_steps(env: VisuotactileEnv) -> int:
    """Control steps in one episode of env's task and setting at env's control rate: the task's
    `episode_seconds` plus the setting's `reach_seconds`."""
    return int(round((env.task.episode_seconds + env.setting.reach_seconds) * env.config.control_hz))


def make_env(task: str, config: EnvConfig | None = None, num_worlds: int = 1, setting: str = "in_domain",
             background: str | None = None) -> VisuotactileEnv:
    """Returns the single-world env of `task` in `setting` (config defaults to the "cpu" preset).

    `background`: an image file laid on the mat and backdrop instead of the green screen."""
    world_overrides = {"background_image": background} if background is not None else None
    return VisuotactileEnv(make_task(task, world_overrides), config or env_preset("cpu"), num_worlds,
                           get_setting(setting))


def make_batched_env(task: str, config: EnvConfig | None = None, num_worlds: int = 1, episode_length: int = 60,
                     setting: str = "in_domain", background: str | None = None):
    """Returns AutoReset(Batched(EpisodeLimit(env))) over `num_worlds` worlds."""
    env = make_env(task, config, num_worlds, setting, background)
    return AutoReset(Batched(EpisodeLimit(env, episode_length)))
