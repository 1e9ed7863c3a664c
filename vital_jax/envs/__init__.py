"""Simulated visuotactile worlds on MJX: tasks, the hand, the AnySkin model, the wrist camera, experts."""

from vital_jax.envs.core import EnvConfig, State, VisuotactileEnv, env_preset
from vital_jax.envs.tasks import TASKS, make_task
from vital_jax.envs.wrappers import AutoReset, Batched, EpisodeLimit


def make_env(task: str, config: EnvConfig | None = None, num_worlds: int = 1) -> VisuotactileEnv:
    """Returns the single-world env of `task` (config defaults to the "cpu" preset)."""
    return VisuotactileEnv(make_task(task), config or env_preset("cpu"), num_worlds)


def make_batched_env(task: str, config: EnvConfig | None = None, num_worlds: int = 1, episode_length: int = 60):
    """Returns AutoReset(Batched(EpisodeLimit(env))) over `num_worlds` worlds."""
    return AutoReset(Batched(EpisodeLimit(make_env(task, config, num_worlds), episode_length)))
