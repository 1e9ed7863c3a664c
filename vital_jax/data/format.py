"""The demonstration dataset format (version 2): one directory, one compressed `.npz` chunk per episode, JSON.

  DIR/metadata.json      what the data is (see `REQUIRED_METADATA`): task, setting, source, control_hz,
                         image_size, wrist_intrinsics, the action spec (names, units, which dimensions are
                         relative deltas, per-step limits), the tactile spec, the mask spec, the episode
                         list [{file, length, success}], and for simulator data `env`: the EnvConfig it was
                         recorded in (optional; a policy trained on the data is evaluated in it)
  DIR/stats.json         normalisation statistics over all steps (`vital_jax.data.stats`)
  DIR/episode_00000.npz  one episode, written with np.savez_compressed and read with allow_pickle=False:
      wrist_rgb          uint8   (T, H, W, 3)  wrist camera
      wrist_seg          uint8   (T, H, W)     semantic classes, mask.classes (mask.kind == "seg"), or
      wrist_mask         uint8   (T, H, W)     1 = task-relevant pixel, 0 = background (mask.kind == "binary")
      tactile            float32 (T, D)        µT, the per-episode baseline already subtracted
      tactile_baseline   float32 (D,)          µT, that baseline (median of the first readings)
      actions            float32 (T, A)        action t was taken at observation t; relative EE-frame deltas
                                               (dx, dy, dz in m, dyaw in rad) then absolute dims (gripper,
                                               0 open .. 1 closed); the last action of an episode is
                                               "stay still": zero deltas, the gripper command unchanged
      timestamps         float64 (T,)          s since the first observation
      success            bool    ()
      privileged_<name>  float32 (T, ...)      optional simulator state (tool/goal/target poses)

An episode file is the unit of chunking: episodes are read, validated and written independently. Nothing
in the format is pickled. Every read is validated and fails with `DatasetError` naming the file and the field.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Iterable

import numpy as np

from vital_jax.data.errors import DatasetError
from vital_jax.data.stats import RunningStats
from vital_jax.npz import npz_headers
from vital_jax.spaces import RELATIVE_ACTIONS

FORMAT_VERSION = 2
REQUIRED_METADATA = ("format_version", "task", "setting", "source", "control_hz", "image_size",
                     "wrist_intrinsics", "action_names", "action_units", "action_relative", "action_low",
                     "action_high", "tactile_dim", "tactile_units", "mask", "episodes")
MASK_FIELDS = {"seg": "wrist_seg", "binary": "wrist_mask"}


def _episode_spec(metadata: dict) -> dict[str, tuple[tuple, np.dtype]]:
    """Field -> (shape with None for the time axis, dtype) of one episode, as metadata describes it."""
    size, actions, tactile = metadata["image_size"], len(metadata["action_names"]), metadata["tactile_dim"]
    return {
        "wrist_rgb": ((None, size, size, 3), np.dtype(np.uint8)),
        MASK_FIELDS[metadata["mask"]["kind"]]: ((None, size, size), np.dtype(np.uint8)),
        "tactile": ((None, tactile), np.dtype(np.float32)),
        "tactile_baseline": ((tactile,), np.dtype(np.float32)),
        "actions": ((None, actions), np.dtype(np.float32)),
        "timestamps": ((None,), np.dtype(np.float64)),
        "success": ((), np.dtype(bool)),
    }


def validate_metadata(metadata: dict, where: str) -> None:
    """Raises DatasetError naming `where` and the key when metadata is incomplete or inconsistent."""
    missing = [k for k in REQUIRED_METADATA if k not in metadata]
    if missing:
        raise DatasetError(f"{where}: missing key(s) {missing}")
    if metadata["format_version"] != FORMAT_VERSION:
        raise DatasetError(f"{where}: format_version {metadata['format_version']}, this code reads "
                           f"{FORMAT_VERSION}")
    _check_types(metadata, where)
    names = list(metadata["action_names"])
    if names[:len(RELATIVE_ACTIONS)] != list(RELATIVE_ACTIONS):
        raise DatasetError(f"{where}: action_names must start with {list(RELATIVE_ACTIONS)}, got {names}")
    for key in ("action_units", "action_relative", "action_low", "action_high"):
        if len(metadata[key]) != len(names):
            raise DatasetError(f"{where}: {key} has {len(metadata[key])} entries for {len(names)} actions")
    if not isinstance(metadata["mask"].get("kind"), str) or metadata["mask"]["kind"] not in MASK_FIELDS:
        raise DatasetError(f"{where}: mask.kind must be one of {sorted(MASK_FIELDS)}, got {metadata['mask']}")
    if metadata["mask"]["kind"] == "seg" and not metadata["mask"].get("relevant"):
        raise DatasetError(f"{where}: mask.relevant (the kept seg classes) is missing or empty")
    if metadata["mask"]["kind"] == "seg" and not metadata["mask"].get("classes"):
        raise DatasetError(f"{where}: mask.classes (the names of the seg classes) is missing or empty")
    if not (isinstance(metadata["control_hz"], (int, float)) and metadata["control_hz"] > 0):
        raise DatasetError(f"{where}: control_hz must be a positive number, got {metadata['control_hz']!r}")
    low, high = (np.asarray(metadata[k], np.float64) for k in ("action_low", "action_high"))
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low <= high)):
        raise DatasetError(f"{where}: action_low / action_high must be finite with low <= high")
    if not isinstance(metadata["episodes"], list):
        raise DatasetError(f"{where}: episodes must be a list of {{file, length, success}} entries")
    for index, entry in enumerate(metadata["episodes"]):
        _validate_entry(entry, f"{where}: episodes[{index}]")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


# metadata key -> (what it must be, the test): checked before any value is used.
METADATA_TYPES = {
    "task": ("a string", lambda v: isinstance(v, str)),
    "setting": ("a string", lambda v: isinstance(v, str)),
    "source": ("an object", lambda v: isinstance(v, dict)),
    "image_size": ("a positive integer", _is_count),
    "wrist_intrinsics": ("an object, or null when unknown (an imported recording)",
                         lambda v: v is None or isinstance(v, dict)),
    "action_names": ("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
    "action_units": ("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
    "action_relative": ("a list of booleans", lambda v: isinstance(v, list) and all(isinstance(x, bool) for x in v)),
    "action_low": ("a list of numbers", lambda v: isinstance(v, list) and all(_is_number(x) for x in v)),
    "action_high": ("a list of numbers", lambda v: isinstance(v, list) and all(_is_number(x) for x in v)),
    "tactile_dim": ("a positive integer", _is_count),
    "tactile_units": ("a string", lambda v: isinstance(v, str)),
    "mask": ("an object", lambda v: isinstance(v, dict)),
}
MASK_TYPES = {
    "relevant": ("a list of class indices", lambda v: isinstance(v, list) and all(
        isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 256 for x in v)),
    "classes": ("a list of class names", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
}


def _check_types(metadata: dict, where: str) -> None:
    for key, (what, test) in METADATA_TYPES.items():
        if not test(metadata[key]):
            raise DatasetError(f"{where}: {key} must be {what}, got {metadata[key]!r:.80}")
    for key, (what, test) in MASK_TYPES.items():
        if key in metadata["mask"] and not test(metadata["mask"][key]):
            raise DatasetError(f"{where}: mask.{key} must be {what}, got {metadata['mask'][key]!r:.80}")


def _validate_entry(entry, where: str) -> None:
    """An episode entry names a plain .npz file inside the dataset directory and a positive length."""
    if not isinstance(entry, dict):
        raise DatasetError(f"{where} must be an object {{file, length, success}}, got {type(entry).__name__}")
    missing = [k for k in ("file", "length") if k not in entry]
    if missing:
        raise DatasetError(f"{where}: missing key(s) {missing}")
    name = entry["file"]
    if not isinstance(name, str) or Path(name).name != name or not name.endswith(".npz") or name.startswith("."):
        raise DatasetError(f"{where}: file must be an .npz file name inside the dataset directory, got {name!r}")
    length = entry["length"]
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise DatasetError(f"{where}: length must be a positive integer, got {length!r}")


def validate_episode(arrays: dict[str, np.ndarray], metadata: dict, where: str) -> None:
    """Raises DatasetError naming `where` and the field on a missing key, wrong shape or dtype, or NaN/Inf."""
    spec = _episode_spec(metadata)
    missing = [k for k in spec if k not in arrays]
    if missing:
        raise DatasetError(f"{where}: missing field(s) {missing}")
    length = arrays["actions"].shape[0] if arrays["actions"].ndim else None
    for name, (shape, dtype) in spec.items():
        value = arrays[name]
        if value.dtype != dtype:
            raise DatasetError(f"{where}: field {name!r} has dtype {value.dtype}, expected {dtype}")
        expected = tuple(length if s is None else s for s in shape)
        if value.shape != expected:
            raise DatasetError(f"{where}: field {name!r} has shape {value.shape}, expected {expected} "
                               f"(T = {length} from 'actions')")
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise DatasetError(f"{where}: field {name!r} holds NaN or Inf")
    if length is None or length < 1:
        raise DatasetError(f"{where}: field 'actions' has no steps")
    if np.any(np.diff(arrays["timestamps"]) <= 0) or arrays["timestamps"][0] < 0:
        raise DatasetError(f"{where}: field 'timestamps' is not non-negative and strictly increasing")
    _check_contents(arrays, metadata, where)


# Beyond what any skin reads: twice the 50 mT full scale of the MLX90393 chips under an AnySkin, in µT.
TACTILE_LIMIT_UT = 1.0e5
# Actions may exceed the declared per-step limits by this share of the limit (rounding where rates were
# composed, rate.py); further out they are not what the spec says the data is.
ACTION_LIMIT_SLACK = 0.1


def _check_contents(arrays: dict[str, np.ndarray], metadata: dict, where: str) -> None:
    """The values inside their declared ranges: actions within action_low / action_high (plus the slack),
    mask pixels among the declared classes (seg) or 0/1 (binary), tactile readings physically possible."""
    low, high = (np.asarray(metadata[k], np.float64) for k in ("action_low", "action_high"))
    slack = ACTION_LIMIT_SLACK * np.maximum(np.abs(low), np.abs(high))
    actions = arrays["actions"].astype(np.float64)
    outside = (actions < low - slack) | (actions > high + slack)
    if np.any(outside):
        step, dim = np.argwhere(outside)[0]
        raise DatasetError(f"{where}: field 'actions' step {step} {metadata['action_names'][dim]} = "
                           f"{actions[step, dim]:.6g} is outside the declared [{low[dim]:.6g}, {high[dim]:.6g}]")
    kind = metadata["mask"]["kind"]
    field = MASK_FIELDS[kind]
    classes = len(metadata["mask"]["classes"]) if kind == "seg" else 2
    if arrays[field].size and int(arrays[field].max()) >= classes:
        raise DatasetError(f"{where}: field {field!r} holds class {int(arrays[field].max())}; the mask declares "
                           f"{classes} (0 .. {classes - 1})")
    for name in ("tactile", "tactile_baseline"):
        if arrays[name].size and np.abs(arrays[name]).max() > TACTILE_LIMIT_UT:
            raise DatasetError(f"{where}: field {name!r} reads {np.abs(arrays[name]).max():.3g} µT, beyond any "
                               f"skin ({TACTILE_LIMIT_UT:.0e} µT)")


# An episode field that is not in the spec (privileged_<name>) may hold at most this many bytes a step.
EXTRA_FIELD_BYTES_PER_STEP = 4096


def check_npz_sizes(path: Path, metadata: dict, length: int) -> None:
    """Reads only the .npy headers inside the episode file at `path` (`vital_jax.npz.npz_headers`) and raises
    DatasetError when a field's declared shape or dtype differs from the spec with T = `length`, an extra field
    is not (T, ...) or holds more than EXTRA_FIELD_BYTES_PER_STEP a step, or a member would decompress to more
    than its header says: a file that would inflate past what the dataset declares is refused before it is
    decompressed."""
    spec = _episode_spec(metadata)
    try:
        headers = npz_headers(path)
    except ValueError as error:
        raise DatasetError(f"{path}: {error}") from None
    for name, (shape, dtype) in headers.items():
        if name in spec:
            expected_shape, expected_dtype = spec[name]
            expected = tuple(length if d is None else d for d in expected_shape)
            if dtype != expected_dtype:
                raise DatasetError(f"{path}: field {name!r} has dtype {dtype} in its header, expected "
                                   f"{expected_dtype}")
            if shape != expected:
                raise DatasetError(f"{path}: field {name!r} has shape {shape} in its header, expected "
                                   f"{expected} (T = {length} from metadata.json)")
        elif (not shape or shape[0] != length
              or int(np.prod(shape, dtype=np.int64)) * dtype.itemsize > EXTRA_FIELD_BYTES_PER_STEP * length):
            raise DatasetError(f"{path}: extra field {name!r} is {dtype} {shape}; extra fields must be "
                               f"(T = {length}, ...) and at most {EXTRA_FIELD_BYTES_PER_STEP} bytes a step")


def read_metadata(directory: Path) -> dict:
    """Reads and validates DIR/metadata.json."""
    path = Path(directory) / "metadata.json"
    if not path.is_file():
        raise DatasetError(f"{path}: not found (is {directory} a dataset directory?)")
    try:
        metadata = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not valid JSON ({error})") from None
    validate_metadata(metadata, str(path))
    return metadata


def read_episode(directory: Path, entry: dict, metadata: dict) -> dict[str, np.ndarray]:
    """Reads and validates the episode `entry` ({file, length, ...}) of a dataset."""
    path = Path(directory) / entry["file"]
    try:
        check_npz_sizes(path, metadata, entry["length"])
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except DatasetError:
        raise
    except FileNotFoundError:
        raise DatasetError(f"{path}: listed in metadata.json but not found") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise DatasetError(f"{path}: unreadable or truncated ({type(error).__name__}: {error})") from None
    validate_episode(arrays, metadata, str(path))
    if arrays["actions"].shape[0] != entry["length"]:
        raise DatasetError(f"{path}: field 'actions' has {arrays['actions'].shape[0]} steps, metadata.json says "
                           f"{entry['length']}")
    return arrays


def iter_episodes(directory: Path, metadata: dict | None = None) -> Iterable[dict[str, np.ndarray]]:
    """Yields every episode of a dataset, validated, in order."""
    metadata = metadata or read_metadata(directory)
    for entry in metadata["episodes"]:
        yield read_episode(directory, entry, metadata)


def relevance_mask(arrays: dict[str, np.ndarray], metadata: dict) -> np.ndarray:
    """bool (T, H, W): the task-relevant pixels (kept by semantic augmentation)."""
    mask = metadata["mask"]
    if mask["kind"] == "seg":
        return np.isin(arrays["wrist_seg"], np.asarray(mask["relevant"], np.uint8))
    return arrays["wrist_mask"] > 0


class DatasetWriter:
    """Writes a dataset episode by episode; `close()` writes metadata.json and stats.json.

    `metadata` holds every REQUIRED_METADATA key but `episodes` and `format_version`.
    """

    def __init__(self, directory: Path, metadata: dict):
        self.directory = Path(directory)
        self.metadata = {**metadata, "format_version": FORMAT_VERSION, "episodes": []}
        validate_metadata(self.metadata, f"metadata for {self.directory}")
        self.directory.mkdir(parents=True, exist_ok=True)
        if (self.directory / "metadata.json").exists():
            raise DatasetError(f"{self.directory}: already holds a dataset; choose an empty directory")
        self.action_stats = RunningStats(len(metadata["action_names"]))
        self.tactile_stats = RunningStats(metadata["tactile_dim"])

    def add(self, episode: dict) -> None:
        """Validates and writes one episode (the fields of the module docstring; `privileged` a dict)."""
        index = len(self.metadata["episodes"])
        name = f"episode_{index:05d}.npz"
        arrays = {k: np.asarray(v) for k, v in episode.items() if k != "privileged"}
        arrays["success"] = np.asarray(bool(arrays["success"]))
        arrays.update({f"privileged_{k}": np.asarray(v, np.float32)
                       for k, v in episode.get("privileged", {}).items()})
        validate_episode(arrays, self.metadata, f"episode {index} for {self.directory / name}")
        np.savez_compressed(self.directory / name, **arrays)
        self.metadata["episodes"].append({"file": name, "length": int(arrays["actions"].shape[0]),
                                          "success": bool(arrays["success"])})
        self.action_stats.update(arrays["actions"])
        self.tactile_stats.update(arrays["tactile"])

    def close(self) -> dict:
        """Writes metadata.json and stats.json; returns the metadata."""
        if not self.metadata["episodes"]:
            raise DatasetError(f"{self.directory}: no episodes were added")
        write_json(self.directory / "stats.json", {"actions": self.action_stats.result(),
                                                   "tactile": self.tactile_stats.result()})
        write_json(self.directory / "metadata.json", self.metadata)
        return self.metadata


def write_json(path: Path, payload: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2) + "\n")
