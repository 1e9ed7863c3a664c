"""Real demonstrations in the original ViTaL / Open-Teach pickle layout -> the dataset format (format.py).

The layout, as the original code writes and reads it (read for this module: `convert_to_pkl.py` and
`process_xarm_data.py` of github.com/raunaqbhirangi/visuoskin, which write it; `read_data/xarm_env.py` and
`xarm-env/.../robot_env.py` of github.com/siddhanthaldar/BAKU, and the JAX `XarmDataset` / `XarmRLDataset` of
ViTaL's RL code (data_handling/), which read it and add bitwise_masks; `openteach/constants.py`,
`components/operators/xarm_stick.py` and `robot/xarm_stick.py` of Open-Teach, which record it):

  {"observations": [episode, ...],                  one dict per demonstration, every array (T, ...)
   "max_cartesian", "min_cartesian": (6,)            per-dimension extremes of cartesian_states (unused here)
   "max_gripper", "min_gripper", "max_sensor", "min_sensor": ...                                 (unused here)
   "task_emb": ...}                                  a sentence embedding, in BAKU's multi-task pickles (unused)

  episode["pixels<k>"]       uint8 (T, H, W, 3)  one per camera, k the Open-Teach camera index (1, 2 RealSense;
                                                 51, 52 fish-eye; ViTaL's wrist camera is pixels52). The frames
                                                 come from cv2.VideoCapture, so their channels are BGR; they are
                                                 already resized to 128 x 128 (the gripper camera cropped first)
  episode["cartesian_states"] float32 (T, 6)     xArm `get_position_aa`: x, y, z in mm, then an axis-angle
                                                 rotation vector in rad, in the robot base frame. (The loaders
                                                 turn it into xyz + quaternion (T, 7) in memory; a pickle
                                                 holding (T, 7), quaternion x, y, z, w, is read too)
  episode["gripper_states"]  float32 (T,)        the gripper command the teleoperator last sent: Open-Teach's
                                                 GRIPPER_OPEN = 1, GRIPPER_CLOSE = 0
  episode["sensor_states"]   float32 (T, 15 k)   raw AnySkin readings in µT, [Bx, By, Bz] x 5 chips for each of
                                                 k skins (ViTaL's loader splits 30 columns into sensor0 and
                                                 sensor1); absent when no skin was recorded
  episode["bitwise_masks"]   uint8 (T, H, W)     optional, ViTaL: 1 = task-relevant pixel (target, held object,
                                                 gripper, from SAM2 + XMem), 0 = background
  episode["digit<k>"]        optional DIGIT tactile images (unused)

All of an episode's streams are aligned to one clock at the recording rate (30 Hz, Open-Teach's camera rate);
the pickle holds no timestamps (an episode key "timestamps", seconds, is used when present).

What this module makes of it (the conventions of format.py and rate.py):

  * actions: the move from frame t to frame t+1, relative, in the heading frame of frame t (the tool's yaw
    about the base z axis, yaw = atan2(R[1, 0], R[0, 0]) of the tool rotation R):
    [dx, dy] = R(-yaw_t) (p_{t+1} - p_t)[:2], dz = z_{t+1} - z_t, dyaw = wrap(yaw_{t+1} - yaw_t), positions
    converted to m (xArm mm / 1000). Replaying them with rate.py's rule (p <- p + R(yaw) [dx, dy]) retraces the
    recorded positions and yaw exactly. Roll and pitch changes are not representable and are dropped; their
    largest deviation from the first frame is recorded in metadata source.max_roll_pitch_change_rad. (BAKU and
    ViTaL's own loaders instead use base-frame position deltas and a relative axis-angle rotation.)
  * gripper: absolute, 0 open .. 1 closed, mapped linearly from the pickle's open / closed values; action t is
    the command of frame t+1 (as BAKU's `get_relative_action`); the last action is "stay still": zero deltas,
    the gripper command unchanged.
  * tactile: raw readings minus the per-episode baseline, the per-axis median of the first 5 readings (as
    ViTaL's loader and `vital_jax.spaces.tactile_baseline` do), stored as tactile_baseline.
  * images: BGR -> RGB (unless the pickle is RGB), centre-cropped to a square, resized with cv2.INTER_AREA.
  * masks: the binary kind (masks.py), from bitwise_masks, per-episode PNG folders or .npz files, or a green
    screen.
  * rate: the recording rate (`recorded_hz`) is subsampled to `control_hz` (30 -> 6 Hz), composing the
    relative actions exactly (`rate.subsample_episode`).
  * every demonstration counts as a success (the original pipeline drops failed demonstrations before
    writing the pickle); empty episodes are skipped and listed in metadata source.skipped_empty_episodes.

Unpickling can run arbitrary code. The recordings hold only builtins (dicts, lists, numbers, strings) and
numpy arrays, so `read_vital_pickle` unpickles with `SafeUnpickler`, which reconstructs exactly those and
refuses any other class, naming it; only `trust_pickle=True` (`--trust-pickle`) unpickles a file whole.
"""

from __future__ import annotations

import dataclasses
import pickle
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import cv2
import numpy as np

from vital_jax.data.errors import DatasetError
from vital_jax.data.format import DatasetWriter
from vital_jax.data.masks import binary_masks, chroma_key_mask, masks_from_npz, masks_from_png_folder, sort_numbered
from vital_jax.data.rate import subsample_episode
from vital_jax.images import square_resize
from vital_jax.spaces import (ACTION_NAMES, BASELINE_READINGS, GRIPPER_RANGE, TACTILE_DIM, action_spec,
                              tactile_baseline, world_to_heading)

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation  # imported where used: 0.5 s of start-up

UNSAFE_PICKLE = ("unpickling anything else can execute arbitrary code; pass --trust-pickle (trust_pickle=True) "
                 "only for files you trust, such as recordings you made yourself")
# What a recording's pickle may construct: builtin containers and numpy arrays, dtypes and scalars (numpy
# pickles arrays through these module functions; "numpy._core" is numpy 2's name of "numpy.core").
SAFE_GLOBALS = frozenset(
    [(module, name) for module in ("builtins", "__builtin__")  # __builtin__: protocols 0-2 (Python 2's name)
     for name in ("dict", "list", "tuple", "set", "frozenset", "bytearray", "complex", "slice", "range")]
    + [("collections", "OrderedDict"), ("numpy", "ndarray"), ("numpy", "dtype")]
    + [("_codecs", "encode")]  # protocol 2's bytes (an array's raw data): encode(text, "latin1")
    + [(module, name) for module in ("numpy.core.multiarray", "numpy._core.multiarray")
       for name in ("_reconstruct", "scalar")]
    + [(module, "_frombuffer") for module in ("numpy.core.numeric", "numpy._core.numeric")])


class SafeUnpickler(pickle.Unpickler):
    """Reconstructs only `SAFE_GLOBALS`; any other class or function raises pickle.UnpicklingError naming it."""

    def find_class(self, module: str, name: str):
        if (module, name) not in SAFE_GLOBALS:
            raise pickle.UnpicklingError(f"refusing to construct {module}.{name}: a recording holds only "
                                         f"builtins and numpy arrays; {UNSAFE_PICKLE}")
        return super().find_class(module, name)
POSITION_SCALE = {"mm": 1e-3, "m": 1.0}  # pickle position units -> m
RELATIVE = np.array(action_spec(len(ACTION_NAMES))["action_relative"])  # dx, dy, dz, dyaw, then the gripper


@dataclasses.dataclass(frozen=True)
class ImportOptions:
    """How to read a pickle. Defaults follow the original recordings (xArm in mm, BGR frames, Open-Teach).

    camera: the pixels<k> key of the wrist camera; None takes the only pixels key (ViTaL's wrist is pixels52).
    masks: "pickle" (bitwise_masks), "chroma" (green screen), or a directory: one subfolder of mask PNGs per
      episode, or one .npz per episode (`mask_key` names the array), matched to episodes by the number in
      their names.
    sensor: which 15-column AnySkin block of sensor_states to keep; None keeps every column.
    """

    camera: str | None = None
    image_size: int = 128
    recorded_hz: float = 30.0
    control_hz: float = 6.0
    position_units: str = "mm"
    channel_order: str = "bgr"
    gripper_open: float = 1.0
    gripper_closed: float = 0.0
    sensor: int | None = None
    masks: str = "pickle"
    mask_key: str | None = None
    task: str | None = None

    def __post_init__(self):
        if self.position_units not in POSITION_SCALE:
            raise ValueError(f"position_units must be one of {sorted(POSITION_SCALE)}, got {self.position_units!r}")
        if self.channel_order not in ("bgr", "rgb"):
            raise ValueError(f"channel_order must be 'bgr' or 'rgb', got {self.channel_order!r}")
        if self.gripper_open == self.gripper_closed:
            raise ValueError("gripper_open and gripper_closed must differ")
        if not (self.recorded_hz > 0 and self.control_hz > 0 and self.image_size > 0):
            raise ValueError("recorded_hz, control_hz and image_size must be positive")
        ratio = self.recorded_hz / self.control_hz
        if round(ratio) < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(f"recorded_hz {self.recorded_hz} is not an integer multiple of control_hz "
                             f"{self.control_hz}")

    @property
    def factor(self) -> int:
        """Recorded frames per control step."""
        return int(round(self.recorded_hz / self.control_hz))


def read_vital_pickle(path: Path, trust_pickle: bool = False) -> dict:
    """Unpickles `path` (with `SafeUnpickler` unless `trust_pickle`) and checks it holds a list of episode
    dicts."""
    path = Path(path)
    try:
        with open(path, "rb") as file:
            data = pickle.load(file) if trust_pickle else SafeUnpickler(file).load()
    except FileNotFoundError:
        raise DatasetError(f"{path}: not found") from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError, IndexError, ValueError) as error:
        raise DatasetError(f"{path}: unreadable or truncated pickle ({type(error).__name__}: {error})") from None
    if not isinstance(data, dict) or "observations" not in data:
        found = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise DatasetError(f"{path}: expected a dict with key 'observations', got {found}")
    episodes = data["observations"]
    if not isinstance(episodes, (list, tuple)) or not episodes:
        raise DatasetError(f"{path}: 'observations' must be a non-empty list of episode dicts")
    for index, episode in enumerate(episodes):
        if not isinstance(episode, dict):
            raise DatasetError(f"{path}: episode {index} is a {type(episode).__name__}, expected a dict")
    return data


def _field(episode: dict, key: str, where: str, length: int | None = None, ndim: int | None = None) -> np.ndarray:
    """episode[key] as an array, checked for presence, frame count, rank and finiteness."""
    if key not in episode:
        raise DatasetError(f"{where}: missing key {key!r} (it has {sorted(episode)})")
    value = np.asarray(episode[key])
    if ndim is not None and value.ndim != ndim:
        raise DatasetError(f"{where}: key {key!r} has shape {value.shape}, expected {ndim} dimensions")
    if length is not None and (value.ndim == 0 or value.shape[0] != length):
        frames = value.shape[0] if value.ndim else "no"
        raise DatasetError(f"{where}: key {key!r} has {frames} frames, the camera has {length}")
    if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
        raise DatasetError(f"{where}: key {key!r} holds NaN or Inf")
    return value


def tool_rotations(cartesian: np.ndarray, where: str) -> Rotation:
    """Tool rotations in the base frame from cartesian_states (T, 6) axis-angle (rad) or (T, 7) quaternion xyzw."""
    from scipy.spatial.transform import Rotation

    orientation = np.asarray(cartesian[:, 3:], np.float64)
    try:
        if orientation.shape[1] == 3:
            return Rotation.from_rotvec(orientation)
        if orientation.shape[1] == 4:
            return Rotation.from_quat(orientation)
    except ValueError as error:
        raise DatasetError(f"{where}: key 'cartesian_states' holds an invalid rotation ({error})") from None
    raise DatasetError(f"{where}: key 'cartesian_states' has {cartesian.shape[1]} columns, expected 6 "
                       "(xyz + axis-angle) or 7 (xyz + quaternion)")


def heading_yaw(rotations: Rotation) -> np.ndarray:
    """(T,) rad: the yaw of each tool rotation about the base z axis, atan2(R[1, 0], R[0, 0])."""
    matrices = rotations.as_matrix()
    return np.arctan2(matrices[:, 1, 0], matrices[:, 0, 0])


def roll_pitch_change(rotations: Rotation, yaw: np.ndarray) -> float:
    """rad: the largest rotation, over an episode, of the tool's yaw-free attitude away from its first frame."""
    from scipy.spatial.transform import Rotation

    attitude = Rotation.from_euler("z", -yaw[:, None]) * rotations
    return float((attitude[0].inv() * attitude).magnitude().max())


def relative_actions(positions: np.ndarray, yaw: np.ndarray, gripper: np.ndarray) -> np.ndarray:
    """float64 (T, 5): (dx, dy, dz m, dyaw rad) from frame t to t+1 in frame t's heading frame, then gripper.

    positions (T, 3) m and yaw (T,) rad in the base frame; gripper (T,) 0 open .. 1 closed. Action t carries
    gripper[t + 1]; the last action stays still with the gripper unchanged.
    """
    step = np.diff(positions, axis=0)
    turn = np.diff(yaw)
    actions = np.zeros((len(positions), len(ACTION_NAMES)))
    actions[:-1, 0], actions[:-1, 1] = world_to_heading(step[:, 0], step[:, 1], yaw[:-1])
    actions[:-1, 2] = step[:, 2]
    actions[:-1, 3] = np.arctan2(np.sin(turn), np.cos(turn))  # wrapped to (-pi, pi]
    actions[:-1, 4] = gripper[1:]
    actions[-1, 4] = gripper[-1]
    return actions


def _camera_key(episode: dict, camera: str | None, where: str) -> str:
    cameras = sorted(k for k in episode if k.startswith("pixels"))
    if camera is None and len(cameras) == 1:
        return cameras[0]
    if camera is None or camera not in episode:
        raise DatasetError(f"{where}: camera {camera!r} not found; it has {cameras} (choose one with --camera; "
                           "ViTaL's wrist camera is pixels52)")
    return camera


def _signals(episode: dict, camera: str, where: str, options: ImportOptions) -> tuple[dict, float]:
    """(everything of one episode but the images, at the recording rate, validated; its roll_pitch_change)."""
    frames = _field(episode, camera, where, ndim=4)
    if frames.dtype != np.uint8 or frames.shape[-1] != 3:
        raise DatasetError(f"{where}: key {camera!r} is {frames.dtype} {frames.shape}, expected uint8 (T, H, W, 3)")
    length = frames.shape[0]
    cartesian = _field(episode, "cartesian_states", where, length, ndim=2)
    gripper = _field(episode, "gripper_states", where, length, ndim=1).astype(np.float64)
    raw = _field(episode, "sensor_states", where, length, ndim=2).astype(np.float64)
    if options.masks == "pickle":
        if "bitwise_masks" not in episode:
            raise DatasetError(f"{where}: missing key 'bitwise_masks', the masks asked for (masks 'pickle'); use "
                               "--masks chroma or a mask directory instead")
        _field(episode, "bitwise_masks", where, length)
    if options.sensor is not None:
        skins = raw.shape[1] // TACTILE_DIM
        if raw.shape[1] % TACTILE_DIM or not 0 <= options.sensor < skins:
            raise DatasetError(f"{where}: key 'sensor_states' has {raw.shape[1]} columns, no {TACTILE_DIM}-column "
                               f"skin {options.sensor}")
        raw = raw[:, options.sensor * TACTILE_DIM: (options.sensor + 1) * TACTILE_DIM]
    closed = (gripper - options.gripper_open) / (options.gripper_closed - options.gripper_open)
    if np.any((closed < -1e-6) | (closed > 1 + 1e-6)):
        raise DatasetError(f"{where}: key 'gripper_states' spans [{gripper.min()}, {gripper.max()}], outside "
                           f"open {options.gripper_open} .. closed {options.gripper_closed} (set --gripper-open / "
                           "--gripper-closed)")
    if "timestamps" in episode:
        timestamps = _field(episode, "timestamps", where, length, ndim=1).astype(np.float64)
        if np.any(np.diff(timestamps) <= 0):
            raise DatasetError(f"{where}: key 'timestamps' is not strictly increasing")
        timestamps = timestamps - timestamps[0]
    else:
        timestamps = np.arange(length) / options.recorded_hz
    rotations = tool_rotations(cartesian, where)
    yaw = heading_yaw(rotations)
    positions = np.asarray(cartesian[:, :3], np.float64) * POSITION_SCALE[options.position_units]
    baseline = tactile_baseline(raw[:BASELINE_READINGS])
    signals = {"actions": relative_actions(positions, yaw, np.clip(closed, 0.0, 1.0)).astype(np.float32),
               "tactile": (raw - baseline).astype(np.float32), "tactile_baseline": baseline.astype(np.float32),
               "timestamps": timestamps, "success": np.array(True)}
    return signals, roll_pitch_change(rotations, yaw)


def _wrist_rgb(frames: np.ndarray, options: ImportOptions) -> np.ndarray:
    """uint8 (T, size, size, 3) RGB from the pickle's frames (T, H, W, 3)."""
    frames = np.asarray(frames)
    if options.channel_order == "bgr":
        frames = frames[..., ::-1]
    return np.ascontiguousarray(square_resize(frames, options.image_size, cv2.INTER_AREA))


MaskReader = Callable[[int, dict, np.ndarray, str], np.ndarray]


def _mask_reader(options: ImportOptions, num_episodes: int) -> tuple[MaskReader, str]:
    """(reader(index, episode, wrist_rgb, where) -> uint8 (T, size, size), a description for metadata)."""
    size = options.image_size
    if options.masks == "pickle":
        def from_pickle(index, episode, rgb, where):
            return binary_masks(episode["bitwise_masks"], len(rgb), size, f"{where}: key 'bitwise_masks'")
        return from_pickle, "pickle bitwise_masks"
    if options.masks == "chroma":
        return (lambda index, episode, rgb, where: chroma_key_mask(rgb)), "green screen (chroma_key_mask defaults)"
    root = Path(options.masks)
    if not root.is_dir():
        raise DatasetError(f"{root}: masks must be 'pickle', 'chroma' or a directory of mask folders or .npz files")
    folders = [p for p in root.iterdir() if p.is_dir()]
    archives = [p for p in root.iterdir() if p.suffix == ".npz"]
    if bool(folders) == bool(archives):
        raise DatasetError(f"{root}: expected either one subfolder of PNGs or one .npz per episode, found "
                           f"{len(folders)} folders and {len(archives)} .npz files")
    entries = sort_numbered(folders or archives, str(root))
    if len(entries) != num_episodes:
        raise DatasetError(f"{root}: {len(entries)} mask {'folders' if folders else 'files'} for {num_episodes} "
                           "episodes")
    if folders:
        def from_folder(index, episode, rgb, where):
            return masks_from_png_folder(entries[index], len(rgb), size)
        return from_folder, f"PNG folders in {root}"

    def from_npz(index, episode, rgb, where):
        return masks_from_npz(entries[index], options.mask_key, num_frames=len(rgb), size=size)
    return from_npz, f".npz files in {root}"


def import_vital_pickle(pickle_path: Path, out: Path, options: ImportOptions | None = None,
                        trust_pickle: bool = False) -> dict:
    """Converts the pickle at `pickle_path` into a dataset at `out` (options: ImportOptions()); returns its metadata.

    Every episode's signals are validated before anything is written; errors are DatasetError naming the
    pickle, the episode and the key.
    """
    options = options or ImportOptions()
    pickle_path = Path(pickle_path)
    episodes = read_vital_pickle(pickle_path, trust_pickle)["observations"]
    camera, converted, skipped, tilts = options.camera, [], [], []
    for index, episode in enumerate(episodes):
        where = f"{pickle_path}: episode {index}"
        camera = _camera_key(episode, camera, where)
        if len(episode[camera]) == 0:
            skipped.append(index)
            continue
        signals, tilt = _signals(episode, camera, where, options)
        if converted and signals["tactile"].shape[1] != converted[0][1]["tactile"].shape[1]:
            raise DatasetError(f"{where}: key 'sensor_states' has {signals['tactile'].shape[1]} columns, episode "
                               f"{converted[0][0]} has {converted[0][1]['tactile'].shape[1]}")
        converted.append((index, signals))
        tilts.append(tilt)
    if not converted:
        raise DatasetError(f"{pickle_path}: every episode is empty")
    read_masks, mask_source = _mask_reader(options, len(episodes))
    steps = np.concatenate([subsample_episode({"actions": s["actions"]}, options.factor, RELATIVE)["actions"]
                            for _, s in converted])
    tactile_dim = converted[0][1]["tactile"].shape[1]
    metadata = {
        "task": options.task or pickle_path.stem, "setting": "in_domain",
        "source": {"kind": "real", "format": "ViTaL / Open-Teach pickle", "pickle": str(pickle_path),
                   "camera": camera, "channel_order": options.channel_order,
                   "position_units": options.position_units, "recorded_hz": options.recorded_hz,
                   "gripper_open": options.gripper_open, "gripper_closed": options.gripper_closed,
                   "sensor": options.sensor, "skipped_empty_episodes": skipped,
                   "max_roll_pitch_change_rad": max(tilts)},
        "control_hz": options.control_hz, "image_size": options.image_size,
        "wrist_intrinsics": None,  # a fisheye wrist camera whose calibration the pickle does not hold
        **action_spec(len(ACTION_NAMES)),
        # The robot's limits are not in the pickle: the extremes the demonstrations reach.
        "action_low": steps[:, :4].min(0).tolist() + [GRIPPER_RANGE[0]],
        "action_high": steps[:, :4].max(0).tolist() + [GRIPPER_RANGE[1]],
        "tactile_dim": tactile_dim,
        "tactile_units": "uT, baseline-subtracted, AnySkin [Bx, By, Bz] x 5 chips per skin",
        "mask": {"kind": "binary", "source": mask_source}}
    writer = DatasetWriter(out, metadata)
    for index, signals in converted:
        where = f"{pickle_path}: episode {index}"
        rgb = _wrist_rgb(episodes[index][camera], options)
        episode = {**signals, "wrist_rgb": rgb, "wrist_mask": read_masks(index, episodes[index], rgb, where)}
        writer.add(subsample_episode(episode, options.factor, RELATIVE))
    return writer.close()
