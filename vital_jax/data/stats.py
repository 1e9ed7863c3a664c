"""Normalisation statistics: computed once over a dataset, saved beside it and with every checkpoint.

`stats.json` holds, for `actions` and `tactile`, per-dimension `mean`, `std`, `min`, `max` and `max_abs`
over every step of every episode, in the data's units (m, rad, 0..1; µT). This module reads and computes
them with numpy; `vital_jax.data.normaliser.Normaliser` is their JAX form.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from vital_jax.data.errors import DatasetError

STD_FLOOR = 1e-6  # a dimension that never moves (e.g. dz in a planar swipe) is left unscaled, not divided by 0


class RunningStats:
    """Streaming per-dimension mean / std / min / max (float64 sums) over (N, D) blocks."""

    def __init__(self, dim: int):
        self.count, self.sum, self.sum_sq = 0, np.zeros(dim), np.zeros(dim)
        self.min, self.max = np.full(dim, np.inf), np.full(dim, -np.inf)

    def update(self, values: np.ndarray) -> None:
        values = np.asarray(values, np.float64)
        self.count += values.shape[0]
        self.sum += values.sum(0)
        self.sum_sq += (values ** 2).sum(0)
        self.min, self.max = np.minimum(self.min, values.min(0)), np.maximum(self.max, values.max(0))

    def result(self) -> dict[str, list[float]]:
        mean = self.sum / self.count
        std = np.sqrt(np.maximum(self.sum_sq / self.count - mean ** 2, 0.0))
        return {"mean": mean.tolist(), "std": std.tolist(), "min": self.min.tolist(), "max": self.max.tolist(),
                "max_abs": np.maximum(np.abs(self.min), np.abs(self.max)).tolist(), "count": self.count}


def read_stats(path: Path, dims: dict[str, int] | None = None) -> dict:
    """Reads and checks a stats.json (of a dataset or a checkpoint): every group's mean, std, min, max and
    max_abs are lists of finite numbers of one length (`dims[group]` when given, e.g. {"actions": 5,
    "tactile": 15}), std and max_abs non-negative, min <= max. DatasetError naming the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: normalisation statistics not found")
    try:
        stats = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(stats, dict):
        raise DatasetError(f"{path}: expected an object of groups, got {type(stats).__name__}")
    for group in ("actions", "tactile"):
        if not isinstance(stats.get(group), dict):
            raise DatasetError(f"{path}: missing group {group!r}")
        arrays = {}
        for key in ("mean", "std", "min", "max", "max_abs"):
            if key not in stats[group]:
                raise DatasetError(f"{path}: missing {group}.{key}")
            value = stats[group][key]
            if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                      for v in value):
                raise DatasetError(f"{path}: {group}.{key} must be a list of numbers")
            arrays[key] = np.asarray(value, np.float64)
            if not np.all(np.isfinite(arrays[key])):
                raise DatasetError(f"{path}: {group}.{key} holds NaN or Inf")
        want = (dims or {}).get(group, len(arrays["mean"]))
        wrong = [k for k, v in arrays.items() if v.shape != (want,)]
        if wrong:
            raise DatasetError(f"{path}: {group}.{wrong[0]} has {len(arrays[wrong[0]])} values, expected {want}")
        for key in ("std", "max_abs"):
            if np.any(arrays[key] < 0):
                raise DatasetError(f"{path}: {group}.{key} must be non-negative")
        if np.any(arrays["min"] > arrays["max"]):
            raise DatasetError(f"{path}: {group}.min exceeds {group}.max")
    return stats
