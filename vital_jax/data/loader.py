"""Training batches from a dataset: (observation history ending at t, action chunk t .. t+chunk-1).

`load_dataset` reads and validates a dataset directory once into flat arrays (every step of every
episode), with the action chunks precomputed; `sample_batch` is a pure, jit-able gather from those arrays,
so a training step can sample inside its own jit with the dataset on device (no host round-trip).

Padding past the episode end: a chunk that runs past the last step repeats "stay still" — zero for the
relative dims, the last command for absolute ones (the gripper) — and `chunk_valid` marks the real steps.
A history that reaches before the first step repeats the first observation.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from vital_jax.data.errors import DatasetError
from vital_jax.data.format import iter_episodes, read_metadata, relevance_mask
from vital_jax.data.normaliser import Normaliser
from vital_jax.data.stats import read_stats
from vital_jax.images import resize
from vital_jax.spaces import episode_touch_memory


@struct.dataclass
class DatasetArrays:
    """Every step of a dataset, flat over episodes (N steps). A pytree: move it to the device once."""

    wrist_rgb: jnp.ndarray      # uint8 (N, H, W, 3)
    relevance: jnp.ndarray      # bool (N, H, W): pixels kept by semantic augmentation
    tactile: jnp.ndarray        # float32 (N, D), µT, baseline subtracted
    touch: jnp.ndarray          # float32 (N, 4): the touch memory at each step (spaces.episode_touch_memory)
    action_chunks: jnp.ndarray  # float32 (N, chunk, A): actions t .. t+chunk-1, padded past the end
    chunk_valid: jnp.ndarray    # bool (N, chunk): False where padded
    history_index: jnp.ndarray  # int32 (N, history): rows of the observations t-history+1 .. t
    episode: jnp.ndarray        # int32 (N,): episode index of each step


@dataclasses.dataclass
class Dataset:
    """A loaded dataset: its arrays (numpy until moved), metadata.json and stats.json."""

    arrays: DatasetArrays
    metadata: dict
    stats: dict
    path: Path

    @property
    def wrist_rgb(self) -> np.ndarray:
        return self.arrays.wrist_rgb

    @property
    def relevance(self) -> np.ndarray:
        return self.arrays.relevance

    @property
    def num_steps(self) -> int:
        return int(self.arrays.episode.shape[0])

    def normaliser(self) -> Normaliser:
        return Normaliser.from_stats(self.stats)


def load_dataset(path: Path, chunk: int = 10, history: int = 1, image_size: int | None = None) -> Dataset:
    """Reads every episode of the dataset at `path` (validated) into a `Dataset` of numpy arrays.

    image_size: resize the frames (area filter; nearest for masks) when it differs from the recording.
    """
    path = Path(path)
    if chunk < 1 or history < 1:
        raise ValueError(f"chunk and history must be at least 1, got chunk={chunk}, history={history}")
    metadata = read_metadata(path)
    stats = read_stats(path / "stats.json", {"actions": len(metadata["action_names"]),
                                              "tactile": metadata["tactile_dim"]})
    relative = np.asarray(metadata["action_relative"], bool)
    parts = {k: [] for k in ("wrist_rgb", "relevance", "tactile", "touch", "action_chunks", "chunk_valid",
                             "history_index", "episode")}
    start = 0
    for index, episode in enumerate(iter_episodes(path, metadata)):
        length = episode["actions"].shape[0]
        steps = np.arange(length)
        rows = np.minimum(steps[:, None] + np.arange(chunk)[None], length - 1)
        valid = steps[:, None] + np.arange(chunk)[None] < length
        chunks = episode["actions"][rows]
        chunks[..., relative] = np.where(valid[..., None], chunks[..., relative], 0.0)
        rgb, mask = episode["wrist_rgb"], relevance_mask(episode, metadata)
        if image_size is not None and image_size != rgb.shape[1]:
            rgb = resize(rgb, image_size, cv2.INTER_AREA)
            mask = resize(mask.astype(np.uint8), image_size, cv2.INTER_NEAREST) > 0
        parts["wrist_rgb"].append(rgb)
        parts["relevance"].append(mask)
        parts["tactile"].append(episode["tactile"])
        parts["touch"].append(episode_touch_memory(episode["tactile"], episode["actions"]))
        parts["action_chunks"].append(chunks.astype(np.float32))
        parts["chunk_valid"].append(valid)
        past = np.maximum(steps[:, None] - np.arange(history - 1, -1, -1)[None], 0)
        parts["history_index"].append((start + past).astype(np.int32))
        parts["episode"].append(np.full(length, index, np.int32))
        start += length
    if start == 0:
        raise DatasetError(f"{path}: metadata.json lists no episodes")
    arrays = DatasetArrays(**{k: np.concatenate(v) for k, v in parts.items()})
    return Dataset(arrays, metadata, stats, path)


def sample_batch(key: jax.Array, arrays: DatasetArrays, batch_size: int) -> dict[str, jax.Array]:
    """Samples `batch_size` steps uniformly (jit-able; batch_size static).

    Returns wrist_rgb uint8 (B, history, H, W, 3), relevance bool (B, history, H, W), tactile float32
    (B, history, D) (µT, not normalised), touch float32 (B, history, 4) (the touch memory), actions float32
    (B, chunk, A) (raw units), chunk_valid (B, chunk).
    """
    rows = jax.random.randint(key, (batch_size,), 0, arrays.episode.shape[0])
    past = arrays.history_index[rows]
    return {"wrist_rgb": arrays.wrist_rgb[past], "relevance": arrays.relevance[past],
            "tactile": arrays.tactile[past], "touch": arrays.touch[past], "actions": arrays.action_chunks[rows],
            "chunk_valid": arrays.chunk_valid[rows]}
