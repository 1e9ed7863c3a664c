"""`Normaliser`: a dataset's statistics (`vital_jax.data.stats`) as the pytree that training, the RL phase,
evaluation and export apply."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from flax import struct

from vital_jax.data.stats import STD_FLOOR


@struct.dataclass
class Normaliser:
    """Affine normalisation of actions (per dimension) and tactile readings (one scale), and the actions'
    largest absolute values (the RL phase's action scale): the one form of a dataset's statistics that
    training, the RL phase, evaluation and export use (a pytree, jit-friendly; a BC checkpoint carries it)."""

    action_mean: jnp.ndarray
    action_std: jnp.ndarray
    action_max_abs: jnp.ndarray
    tactile_mean: jnp.ndarray
    tactile_std: jnp.ndarray

    @classmethod
    def from_stats(cls, stats: dict) -> "Normaliser":
        """From stats.json contents (`RunningStats.result` per group); std floored at STD_FLOOR.

        Actions are scaled per dimension. The 15 tactile axes share one scale, the root mean square of their
        stds: they are one physical quantity (µT) with the same sensor noise on every axis (2 µT), and what
        tells where a touch is lies in their ratios. Scaled per axis, the quietest axes (std 3-4 µT in the
        USB demonstrations, against 35 on the busiest) turned the noise into half a standard deviation of
        input, and a ViSk policy landed 0.7 mm further off the hole than with a noiseless skin (README,
        "What touch is worth")."""
        def values(group, key):
            return np.asarray(stats[group][key], np.float32)

        tactile_std = values("tactile", "std")
        tactile_scale = np.full_like(tactile_std, np.sqrt(np.mean(np.square(tactile_std))))
        return cls(values("actions", "mean"), np.maximum(values("actions", "std"), STD_FLOOR),
                   values("actions", "max_abs"), values("tactile", "mean"), np.maximum(tactile_scale, STD_FLOOR))

    def to_stats(self) -> dict:
        """The statistics as stats.json spells them (the fields this object holds), e.g. for an export."""
        def listed(x):
            return np.asarray(x, np.float64).tolist()

        return {"actions": {"mean": listed(self.action_mean), "std": listed(self.action_std),
                            "max_abs": listed(self.action_max_abs)},
                "tactile": {"mean": listed(self.tactile_mean), "std": listed(self.tactile_std)}}

    def actions(self, actions):
        return (actions - self.action_mean) / self.action_std

    def unnormalise_actions(self, normalised):
        return normalised * self.action_std + self.action_mean

    def tactile(self, tactile):
        return (tactile - self.tactile_mean) / self.tactile_std
