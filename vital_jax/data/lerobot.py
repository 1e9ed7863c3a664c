"""LeRobot v3.0 dataset interchange, both ways, without torch: pyarrow for the parquet files, PyAV for the mp4s.

The v3.0 layout, as lerobot's datasets/utils.py, feature_utils.py, dataset_metadata.py, io_utils.py,
dataset_reader.py and video_utils.py write and read it:

  LRDIR/meta/info.json       codebase_version "v3.0", robot_type, total_episodes, total_frames, total_tasks,
                             chunks_size, data_files_size_in_mb, video_files_size_in_mb, fps (an integer),
                             splits, data_path and video_path (templates), features {key: {dtype, shape, names}}
                             (a video feature adds info {video.height, video.codec, video.pix_fmt, ...})
  LRDIR/meta/stats.json      per feature min, max, mean, std, count; images per channel in 0..1, shape (3, 1, 1)
  LRDIR/meta/tasks.parquet   one row per task: the task string (the pandas index, "task") and task_index
  LRDIR/meta/episodes/chunk-000/file-000.parquet
                             one row per episode: episode_index, tasks, length, data/chunk_index,
                             data/file_index, dataset_from_index, dataset_to_index (its rows' `index` range),
                             videos/<key>/chunk_index, .../file_index, .../from_timestamp, .../to_timestamp
                             (s into that mp4), meta/episodes/chunk_index, meta/episodes/file_index
  LRDIR/data/chunk-000/file-000.parquet
                             one row per frame: the features, timestamp (float32 s since the episode's first
                             frame, frame_index / fps), frame_index, episode_index, index, task_index
  LRDIR/videos/<key>/chunk-000/file-000.mp4
                             the episodes' frames one after another; LeRobot decodes frame i of episode e at
                             from_timestamp(e) + timestamp(i), to within 1e-4 s

What `export_lerobot` writes for a dataset of ours (format.py), in our units and frames (`EXPORT_FEATURES`):

  action                   float32 (A,)     actions: dx, dy, dz (m), dyaw (rad) relative, in the heading frame,
                                            then the gripper (0 open .. 1 closed); action t taken at frame t
  observation.state        float32 (4,)     the touch memory [touched, dx, dy, dz] (spaces.episode_touch_memory,
                                            what our policies read besides image and skin), derived
  observation.tactile      float32 (D,)     tactile: µT, the episode's baseline subtracted
  observation.images.wrist video (H, W, 3)  wrist_rgb, h264 in the mp4 (`VideoOptions`: lossless 4:4:4 by
                                            default, so a frame comes back within 1 level of 255)
  vital.wrist_seg          uint8 (H, W)     wrist_seg (or vital.wrist_mask: wrist_mask), in the parquet:
                                            class indices must come back exactly, which no lossy codec and no
                                            image feature (LeRobot scales those to 0..1) would keep
  vital.timestamp          float64 (1,)     timestamps as recorded (LeRobot's own `timestamp` is
                                            frame_index / fps, the clock its video decoding relies on)
  vital.privileged.<name>  float32 (...)    privileged_<name> (simulator state; info.vital_shape its shape)
  episodes parquet         vital/success (bool), vital/tactile_baseline (float32 (D,), µT)
  meta/vital_metadata.json our metadata.json: task, setting, source, action spec and limits, tactile and mask
                           specs, intrinsics, env (LeRobot ignores the file; `import_lerobot` restores from it)

`import_lerobot` reads an export of ours back exactly (the images within the codec's error), or a LeRobot
recording of someone else's, mapping its features by name (`ImportOptions`): a wrist camera (a video or an
image feature), a tactile or force feature, and actions that are already in our convention
(`action_convention="vital"`); any other convention is refused rather than guessed.
"""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from vital_jax.data.errors import DatasetError
from vital_jax.data.format import (MASK_FIELDS, DatasetWriter, iter_episodes, read_metadata, validate_metadata,
                                   write_json)
from vital_jax.data.masks import binary_masks, chroma_key_mask
from vital_jax.data.stats import RunningStats
from vital_jax.images import square_resize
from vital_jax.spaces import (BASELINE_READINGS, GRIPPER_RANGE, RELATIVE_ACTIONS, TACTILE_CHIPS, TACTILE_DIM,
                              TOUCH_MEMORY_NAMES, action_spec, episode_touch_memory, tactile_baseline)

CODEBASE_VERSION = "v3.0"
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
VITAL_METADATA_PATH = "meta/vital_metadata.json"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
# LeRobot's defaults (datasets/utils.py): an export writes one file of each, whatever its size.
CHUNKS_SIZE, DATA_FILES_SIZE_IN_MB, VIDEO_FILES_SIZE_IN_MB = 1000, 100, 200
# LeRobotDataset's default tolerance_s: how far a decoded frame's time may be from the one asked for.
TIMESTAMP_TOLERANCE_S = 1e-4

IMAGE_KEY = "observation.images.wrist"
EXPORT_FEATURES = {"actions": "action", "touch_memory": "observation.state", "tactile": "observation.tactile",
                   "wrist_rgb": IMAGE_KEY, "wrist_seg": "vital.wrist_seg", "wrist_mask": "vital.wrist_mask",
                   "timestamps": "vital.timestamp"}
PRIVILEGED_PREFIX = "vital.privileged."
LEROBOT_INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")
ACTION_CONVENTIONS = {
    "vital": "the feature already holds our actions: dx, dy, dz (m), dyaw (rad) relative in the heading frame "
             "(the base frame turned by the hand's yaw), then optionally the gripper, 0 open .. 1 closed",
}


def _pyarrow():
    """pyarrow and pyarrow.parquet, imported on first use: the `lerobot` extra, not a core dependency."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise DatasetError("LeRobot interchange needs pyarrow: pip install 'vital_jax[lerobot]'") from None
    return pyarrow, pyarrow.parquet


def _av():
    try:
        import av
    except ImportError:
        raise DatasetError("LeRobot interchange needs PyAV: pip install 'vital_jax[lerobot]'") from None
    return av


# ----------------------------------------------------------------------------------------------------------- video

@dataclasses.dataclass(frozen=True)
class VideoOptions:
    """How the wrist camera is encoded (codec: a PyAV encoder name). The default, h264 4:4:4 at crf 0 (x264's
    lossless mode), leaves only the RGB <-> YUV rounding: at most 1 level of 255 on rendered frames, 2 on random
    colours (tests/test_lerobot.py). yuv420p halves the colour resolution, which at 64 px smears every colour
    edge (120 levels off on usb frames, README "LeRobot interchange") but is what browsers play; crf > 0 trades
    fidelity for size. gop: frames between keyframes (LeRobot's 2: a frame decodes after at most one other)."""

    codec: str = "libx264"
    pix_fmt: str = "yuv444p"
    crf: int = 0
    gop: int = 2

    def __post_init__(self):
        if self.pix_fmt not in ("yuv444p", "yuv420p"):
            raise ValueError(f"pix_fmt must be yuv444p or yuv420p, got {self.pix_fmt!r}")
        if not 0 <= self.crf <= 51 or self.gop < 1:
            raise ValueError(f"crf must be in 0..51 and gop positive, got crf {self.crf}, gop {self.gop}")
        av = _av()
        try:
            av.codec.Codec(self.codec, "w")
        except (ValueError, av.FFmpegError):
            raise ValueError(f"codec {self.codec!r} is not a video encoder of this PyAV") from None


class VideoWriter:
    """Appends uint8 (T, H, W, 3) RGB frames to one mp4 at `fps`; frame k is at k / fps s."""

    def __init__(self, path: Path, size: tuple[int, int], fps: int, options: VideoOptions):
        av = _av()
        height, width = size
        if options.pix_fmt == "yuv420p" and (height % 2 or width % 2):
            raise DatasetError(f"{path}: yuv420p needs even image sides, got {height} x {width}")
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self.path, self.fps, self.frames = Path(path), fps, 0
        self.container = av.open(str(path), "w")
        self.stream = self.container.add_stream(options.codec, rate=fps)
        self.stream.width, self.stream.height, self.stream.pix_fmt = width, height, options.pix_fmt
        self.stream.options = {"crf": str(options.crf), "g": str(options.gop)}
        self.stream.codec_context.time_base = Fraction(1, fps)

    def add(self, frames: np.ndarray) -> tuple[float, float]:
        """Encodes the frames; returns (from_timestamp, to_timestamp) in s, the episode's span in the file."""
        av = _av()
        start = self.frames
        for frame in frames:
            video_frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
            video_frame.pts, video_frame.time_base = self.frames, Fraction(1, self.fps)
            self.container.mux(self.stream.encode(video_frame))
            self.frames += 1
        return start / self.fps, self.frames / self.fps

    def close(self) -> None:
        self.container.mux(self.stream.encode())
        self.container.close()


def video_info(path: Path) -> dict:
    """The `info` of a video feature, as LeRobot's get_video_info probes it from the file."""
    with _av().open(str(path)) as container:
        stream = container.streams.video[0]
        return {"video.height": stream.height, "video.width": stream.width,
                "video.codec": stream.codec_context.codec.canonical_name, "video.pix_fmt": stream.pix_fmt,
                "video.is_depth_map": False, "video.fps": int(stream.base_rate), "video.channels": 3,
                "has_audio": False}


def read_video(path: Path, from_timestamp: float, length: int, fps: int, where: str) -> np.ndarray:
    """uint8 (length, H, W, 3) RGB: the frames of `path` at from_timestamp + k / fps s, k = 0 .. length - 1, each
    within TIMESTAMP_TOLERANCE_S of its time (as LeRobot decodes them). DatasetError naming `where` otherwise."""
    av = _av()
    if not Path(path).is_file():
        raise DatasetError(f"{path}: not found ({where})")
    frames = []
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            if from_timestamp > 0:  # to the keyframe at or before the episode's first frame
                container.seek(int(from_timestamp / stream.time_base), stream=stream, backward=True)
            for frame in container.decode(stream):
                wanted = from_timestamp + len(frames) / fps
                if frame.time is None:
                    raise DatasetError(f"{path}: {where}: a frame without a timestamp")
                if frame.time < wanted - TIMESTAMP_TOLERANCE_S:
                    continue
                if frame.time > wanted + TIMESTAMP_TOLERANCE_S:
                    raise DatasetError(f"{path}: {where}: no frame at {wanted:.6f} s (the next is at "
                                       f"{frame.time:.6f} s); its frames are not at frame_index / fps")
                frames.append(frame.to_ndarray(format="rgb24"))
                if len(frames) == length:
                    break
    except av.FFmpegError as error:
        raise DatasetError(f"{path}: unreadable video ({where}: {error})") from None
    if len(frames) < length:
        raise DatasetError(f"{path}: {where}: {len(frames)} frames from {from_timestamp:.6f} s, the episode has "
                           f"{length}")
    return np.stack(frames)


# ---------------------------------------------------------------------------------------------------- parquet

def arrow_column(values: np.ndarray):
    """A pyarrow array of one row per leading index of `values` (T, ...): scalars for (T,) and (T, 1) (LeRobot
    reads a feature of shape (1,) as a scalar column), fixed-size lists (nested for (T, H, W)) otherwise: the
    layout `datasets` reads as Value / List / Array2D."""
    pa = _pyarrow()[0]
    values = np.ascontiguousarray(values)
    if values.shape[1:] == (1,):
        values = values[:, 0]
    array = pa.array(values.reshape(-1))
    for size in reversed(values.shape[1:]):
        array = pa.FixedSizeListArray.from_arrays(array, size)
    return array


def numpy_column(table, name: str, where: str) -> np.ndarray:
    """(T, ...) numpy values of column `name` of a pyarrow table: scalars, (nested) lists of one length, or an
    image feature's {bytes, path} structs (decoded with OpenCV; colour comes back RGB). DatasetError naming
    `where` and the column when it is missing, ragged or holds nulls."""
    pa = _pyarrow()[0]
    if name not in table.column_names:
        raise DatasetError(f"{where}: no column {name!r} (columns: {table.column_names})")
    array = table.column(name).combine_chunks()
    if isinstance(array, pa.ExtensionArray):
        array = array.storage
    if pa.types.is_struct(array.type) and array.type.get_field_index("bytes") >= 0:
        return _decode_images(array.field("bytes").to_pylist(), f"{where}: column {name!r}")
    if array.null_count:
        raise DatasetError(f"{where}: column {name!r} holds {array.null_count} nulls")
    shape = [len(array)]
    while pa.types.is_list(array.type) or pa.types.is_large_list(array.type) or pa.types.is_fixed_size_list(array.type):
        lengths = array.value_lengths().to_numpy(zero_copy_only=False) if len(array) else np.zeros(0)
        if len(lengths) and (lengths.min() != lengths.max() or array.flatten().null_count):
            raise DatasetError(f"{where}: column {name!r} holds lists of different lengths or nulls")
        shape.append(int(lengths[0]) if len(lengths) else 0)
        array = array.flatten()
    return array.to_numpy(zero_copy_only=False).reshape(shape)


def _decode_images(encoded: list, where: str) -> np.ndarray:
    """(T, H, W[, 3]) uint8 from PNG / JPEG bytes (an image feature of `datasets`); colour as RGB."""
    frames = []
    for index, data in enumerate(encoded):
        image = None if data is None else cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise DatasetError(f"{where}: row {index} holds no decodable image bytes")
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
        if frames and image.shape != frames[0].shape:
            raise DatasetError(f"{where}: row {index} is {image.shape}, row 0 {frames[0].shape}")
        frames.append(image)
    return np.stack(frames)


def _task_table(tasks: list[str]):
    """meta/tasks.parquet: LeRobot reads it with pandas as a frame indexed by the task string."""
    pa = _pyarrow()[0]
    pandas_metadata = {
        "index_columns": ["task"], "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode",
                                                       "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_metadata).encode()})


# ----------------------------------------------------------------------------------------------------- export

def _feature(key: str, values: np.ndarray, metadata: dict) -> dict:
    """A LeRobot feature spec for per-frame values (T, ...): dtype, shape (scalars are (1,)), names; simulator
    state also keeps its own per-frame shape (info.vital_shape), since (T,) and (T, 1) both become (1,)."""
    feature = {"dtype": str(values.dtype), "shape": list(values.shape[1:]) or [1],
               "names": _names(key, values, metadata)}
    if key.startswith(PRIVILEGED_PREFIX):
        feature["info"] = {"vital_shape": list(values.shape[1:])}
    return feature


def _stats(running: RunningStats, shape: list[int] | None = None) -> dict:
    """A feature's entry of meta/stats.json (images: per channel, `shape` (3, 1, 1), in 0..1)."""
    result = running.result()
    shaped = {k: np.reshape(result[k], shape).tolist() if shape else result[k] for k in ("min", "max", "mean", "std")}
    return {**shaped, "count": [result["count"]]}


def export_frames(episode: dict, metadata: dict) -> dict[str, np.ndarray]:
    """The per-frame LeRobot columns of one validated episode of ours (all but the video and the index
    columns): key -> (T, ...) array, as EXPORT_FEATURES maps them."""
    mask = MASK_FIELDS[metadata["mask"]["kind"]]
    columns = {EXPORT_FEATURES[k]: episode[k] for k in ("actions", "tactile", mask)}
    columns[EXPORT_FEATURES["touch_memory"]] = episode_touch_memory(episode["tactile"], episode["actions"])
    columns[EXPORT_FEATURES["timestamps"]] = episode["timestamps"].astype(np.float64)
    columns.update({PRIVILEGED_PREFIX + k[len("privileged_"):]: v for k, v in episode.items()
                    if k.startswith("privileged_")})
    return columns


def _fps(metadata: dict, where: str) -> int:
    fps = metadata["control_hz"]
    if abs(fps - round(fps)) > 1e-9:
        raise DatasetError(f"{where}: control_hz {fps} is not a whole number; LeRobot's fps is an integer")
    return int(round(fps))


def _index_columns(index: int, start: int, length: int, fps: int) -> dict[str, np.ndarray]:
    """LeRobot's per-frame bookkeeping of episode `index`, whose first row is row `start` of the dataset."""
    frame_index = np.arange(length, dtype=np.int64)
    return {"timestamp": (frame_index / fps).astype(np.float32), "frame_index": frame_index,
            "episode_index": np.full(length, index, np.int64),
            "index": np.arange(start, start + length, dtype=np.int64), "task_index": np.zeros(length, np.int64)}


def _episode_row(index: int, start: int, episode: dict, task: str, span: tuple[float, float]) -> dict:
    """One row of meta/episodes: where episode `index` lies in the data file (rows) and the mp4 (s)."""
    length = len(episode["actions"])
    return {"episode_index": index, "tasks": [task], "length": length, "data/chunk_index": 0, "data/file_index": 0,
            "dataset_from_index": start, "dataset_to_index": start + length,
            f"videos/{IMAGE_KEY}/chunk_index": 0, f"videos/{IMAGE_KEY}/file_index": 0,
            f"videos/{IMAGE_KEY}/from_timestamp": span[0], f"videos/{IMAGE_KEY}/to_timestamp": span[1],
            "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
            "vital/success": bool(episode["success"]), "vital/tactile_baseline": episode["tactile_baseline"].tolist()}


def export_lerobot(directory: Path, out: Path, video: VideoOptions | None = None) -> dict:
    """Writes the dataset at `directory` (format.py, read and validated episode by episode) as a LeRobot v3.0
    dataset at `out` (a new or empty directory): one data parquet (a row group per episode, as LeRobot writes
    them), one mp4, the meta files (module docstring). Returns the info.json contents. DatasetError naming the
    file and field on bad input."""
    pa, pq = _pyarrow()
    directory, out = Path(directory), Path(out)
    metadata = read_metadata(directory)
    fps = _fps(metadata, str(directory / "metadata.json"))
    if out.exists() and any(out.iterdir()):
        raise DatasetError(f"{out}: not empty; choose a new directory for the LeRobot dataset")
    size = metadata["image_size"]
    writer = VideoWriter(out / VIDEO_PATH.format(video_key=IMAGE_KEY, chunk_index=0, file_index=0), (size, size),
                         fps, video or VideoOptions())
    data_path = out / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    parquet, rows, features, stats, total = None, [], {}, {IMAGE_KEY: RunningStats(3)}, 0
    try:
        for index, (entry, episode) in enumerate(zip(metadata["episodes"], iter_episodes(directory, metadata))):
            length = len(episode["actions"])
            columns = {**export_frames(episode, metadata), **_index_columns(index, total, length, fps)}
            table = pa.table({k: arrow_column(v) for k, v in columns.items()})
            if parquet is None:
                parquet = pq.ParquetWriter(str(data_path), table.schema, compression="snappy")
                features = {k: _feature(k, v, metadata) for k, v in columns.items()}
            elif set(columns) != set(features):
                raise DatasetError(f"{directory / entry['file']}: fields {sorted(columns)} differ from the first "
                                   f"episode's {sorted(features)}")
            parquet.write_table(table)
            for key, values in columns.items():
                if not key.startswith("vital."):
                    stats.setdefault(key, RunningStats(values[0].size)).update(values.reshape(length, -1))
            stats[IMAGE_KEY].update(episode["wrist_rgb"].reshape(-1, 3) / 255.0)
            rows.append(_episode_row(index, total, episode, metadata["task"], writer.add(episode["wrist_rgb"])))
            total += length
    finally:
        writer.close()
        if parquet is not None:
            parquet.close()
    features[IMAGE_KEY] = {"dtype": "video", "shape": [size, size, 3], "names": ["height", "width", "channels"],
                           "info": video_info(writer.path)}
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": "vital_jax", "total_episodes": len(rows),
            "total_frames": total, "total_tasks": 1, "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB, "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": fps, "splits": {"train": f"0:{len(rows)}"}, "data_path": DATA_PATH, "video_path": VIDEO_PATH,
            "features": features}
    episodes_path = out / EPISODES_PATH.format(chunk_index=0, file_index=0)
    episodes_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(rows), str(episodes_path))
    pq.write_table(_task_table([metadata["task"]]), str(out / TASKS_PATH))
    write_json(out / STATS_PATH, {k: _stats(v, [3, 1, 1] if k == IMAGE_KEY else None) for k, v in stats.items()})
    write_json(out / VITAL_METADATA_PATH, metadata)
    write_json(out / INFO_PATH, info)
    return info


def _names(key: str, values: np.ndarray, metadata: dict):
    """The `names` of a feature: per dimension for vectors, the axes for images, None for the rest."""
    if key == EXPORT_FEATURES["actions"]:
        return list(metadata["action_names"])
    if key == EXPORT_FEATURES["touch_memory"]:
        return list(TOUCH_MEMORY_NAMES)
    if key == EXPORT_FEATURES["tactile"] and values.shape[1] == TACTILE_DIM:
        return [f"chip{c}.b{axis}" for c in range(TACTILE_CHIPS) for axis in "xyz"]
    if values.ndim == 3:
        return ["height", "width"]
    return None


# ----------------------------------------------------------------------------------------------------- import

@dataclasses.dataclass(frozen=True)
class ImportOptions:
    """How to read a LeRobot v3.0 dataset. An export of ours (it holds meta/vital_metadata.json) needs none of
    these; for anyone else's recording they name its features:

    image_key: the wrist camera, a video or image feature (H, W, 3); centre-cropped to a square and resized to
      `image_size` px (None: the shorter side, no resize).
    tactile_key: a float feature (D,) of the skin (or a force sensor); `tactile_baseline` "first" subtracts the
      per-axis median of each episode's first BASELINE_READINGS readings (our convention), "none" keeps the
      values as they are (already baseline-subtracted); `tactile_units` says what they are.
    action_key, action_convention: the action feature and what it holds; only "vital" (ACTION_CONVENTIONS) is
      accepted: anything else (joint targets, absolute poses) is refused, not guessed. The action limits are the
      extremes the recording reaches (plus the gripper's 0..1).
    mask: a uint8 or bool feature (H, W) marking the task-relevant pixels (nonzero = keep), "chroma" (a green
      screen, masks.chroma_key_mask), or "all" (every pixel relevant: semantic augmentation replaces nothing).
    success_key: a per-frame bool feature (e.g. next.success); an episode succeeded when any frame says so.
      None: every episode is a successful demonstration (recorded in metadata source).
    task: the task name (None: the one task the episodes name; episodes of several tasks need it).
    """

    image_key: str = IMAGE_KEY
    tactile_key: str = EXPORT_FEATURES["tactile"]
    action_key: str = EXPORT_FEATURES["actions"]
    action_convention: str | None = None
    mask: str | None = None
    image_size: int | None = None
    tactile_baseline: str = "first"
    tactile_units: str | None = None
    success_key: str | None = None
    task: str | None = None

    def __post_init__(self):
        if self.action_convention is not None and self.action_convention not in ACTION_CONVENTIONS:
            raise ValueError(f"action_convention {self.action_convention!r} is not one this importer converts "
                             f"(only {sorted(ACTION_CONVENTIONS)}: {ACTION_CONVENTIONS['vital']}); convert the "
                             "actions into it first rather than have them guessed")
        if self.tactile_baseline not in ("first", "none"):
            raise ValueError(f"tactile_baseline must be 'first' or 'none', got {self.tactile_baseline!r}")
        if self.image_size is not None and self.image_size < 1:
            raise ValueError(f"image_size must be positive, got {self.image_size}")


def read_info(root: Path) -> dict:
    """Reads and checks meta/info.json of a LeRobot dataset: codebase_version v3.0, an integer fps, the path
    templates and a features object. DatasetError naming the file and the key."""
    path = Path(root) / INFO_PATH
    if not path.is_file():
        raise DatasetError(f"{path}: not found (is {root} a LeRobot v3.0 dataset?)")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise DatasetError(f"{path}: not valid JSON ({error})") from None
    missing = [k for k in ("codebase_version", "fps", "features", "data_path", "total_episodes") if k not in info]
    if missing:
        raise DatasetError(f"{path}: missing key(s) {missing}")
    if info["codebase_version"] != CODEBASE_VERSION:
        raise DatasetError(f"{path}: codebase_version {info['codebase_version']!r}, this reads {CODEBASE_VERSION} "
                           "(lerobot's convert_dataset_v21_to_v30 converts older ones)")
    if isinstance(info["fps"], bool) or not isinstance(info["fps"], (int, float)) or info["fps"] <= 0 \
            or info["fps"] != round(info["fps"]):
        raise DatasetError(f"{path}: fps must be a positive integer, got {info['fps']!r}")
    if not isinstance(info["features"], dict):
        raise DatasetError(f"{path}: features must be an object")
    return info


def _feature_of(info: dict, key: str, root: Path, role: str) -> dict:
    if key not in info["features"]:
        raise DatasetError(f"{Path(root) / INFO_PATH}: no feature {key!r} for the {role} (features: "
                           f"{sorted(info['features'])}); name it with the matching --*-key flag")
    return info["features"][key]


def _read_parquets(root: Path, paths: list[str], columns: list[str], where: str, filters=None):
    """The `columns` (all when empty) of the parquet files at `paths` under `root`, one table; `filters` as
    pyarrow.parquet.read_table takes them (row groups whose statistics rule them out are not read)."""
    pa, pq = _pyarrow()
    tables = []
    for relative in paths:
        path = Path(root) / relative
        if not path.is_file():
            raise DatasetError(f"{path}: not found ({where})")
        try:
            schema = pq.read_schema(str(path))
            missing = [c for c in columns if c not in schema.names]
            if missing:
                raise DatasetError(f"{path}: no column(s) {missing} (columns: {schema.names})")
            tables.append(pq.read_table(str(path), columns=columns or None, filters=filters))
        except DatasetError:
            raise
        except (pa.ArrowException, OSError) as error:
            raise DatasetError(f"{path}: unreadable parquet ({error})") from None
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]


def read_episode_rows(root: Path) -> list[dict]:
    """The rows of meta/episodes/*/*.parquet (stats/* columns left out), in episode order, each with
    episode_index, length, data/chunk_index, data/file_index. DatasetError naming the file and column."""
    pq = _pyarrow()[1]
    paths = sorted(p.relative_to(root).as_posix() for p in (Path(root) / "meta/episodes").glob("*/*.parquet"))
    if not paths:
        raise DatasetError(f"{Path(root) / 'meta/episodes'}: no episode parquet files")
    names = pq.read_schema(str(Path(root) / paths[0])).names
    table = _read_parquets(root, paths, [n for n in names if not n.startswith("stats/")], "episode metadata")
    rows = sorted(table.to_pylist(), key=lambda r: r.get("episode_index", -1))
    for row in rows:
        missing = [k for k in ("episode_index", "length", "data/chunk_index", "data/file_index") if row.get(k) is None]
        if missing:
            raise DatasetError(f"{Path(root) / paths[0]}: episode row {row.get('episode_index')} lacks {missing}")
    return rows


def _episode_frames(root: Path, info: dict, row: dict, columns: list[str]) -> dict[str, np.ndarray]:
    """The per-frame `columns` of one episode (rows of its data file with its episode_index, in frame order)."""
    pa = _pyarrow()[0]
    relative = info["data_path"].format(chunk_index=row["data/chunk_index"], file_index=row["data/file_index"])
    table = _read_parquets(root, [relative], [*columns, "episode_index", "frame_index"], "the data files",
                           filters=[("episode_index", "==", row["episode_index"])])
    where = f"{Path(root) / relative}: episode {row['episode_index']}"
    frame_index = numpy_column(table, "frame_index", where)
    if len(frame_index) != row["length"] or not np.array_equal(np.sort(frame_index), np.arange(row["length"])):
        raise DatasetError(f"{where}: {len(frame_index)} rows with frame_index {frame_index[:5]}..., the episode "
                           f"metadata says length {row['length']}")
    table = table.take(pa.array(np.argsort(frame_index, kind="stable")))
    return {c: numpy_column(table, c, where) for c in columns}


def _camera_frames(root: Path, info: dict, row: dict, key: str, frames: dict) -> np.ndarray:
    if info["features"][key]["dtype"] != "video":
        return frames[key]
    prefix = f"videos/{key}/"
    missing = [prefix + k for k in ("chunk_index", "file_index", "from_timestamp") if row.get(prefix + k) is None]
    if missing or "video_path" not in info:
        raise DatasetError(f"{Path(root) / 'meta/episodes'}: episode {row['episode_index']} lacks "
                           f"{missing or ['video_path in info.json']}")
    path = Path(root) / info["video_path"].format(video_key=key, chunk_index=row[prefix + "chunk_index"],
                                                  file_index=row[prefix + "file_index"])
    return read_video(path, float(row[prefix + "from_timestamp"]), row["length"], int(info["fps"]),
                      f"episode {row['episode_index']}, feature {key!r}")


def _task(rows: list[dict], options: ImportOptions, root: Path) -> str:
    """The one task of the imported dataset: --task, or the one every episode row names."""
    tasks = sorted({task for row in rows for task in (row.get("tasks") or [])})
    if options.task:
        return options.task
    if len(tasks) != 1:
        raise DatasetError(f"{root / 'meta/episodes'}: the episodes name {len(tasks)} tasks {tasks[:5]}; a dataset "
                           "of ours holds one: pass --task NAME to import them under one name")
    return tasks[0]


def import_lerobot(root: Path, out: Path, options: ImportOptions | None = None) -> dict:
    """Converts the LeRobot v3.0 dataset at `root` into a dataset of ours at `out` (DatasetWriter: every
    episode validated); returns its metadata. An export of ours comes back as it was; anyone else's is read
    through `options`. DatasetError naming the file and the feature on anything missing or malformed."""
    root, options = Path(root), options or ImportOptions()
    info = read_info(root)
    rows = read_episode_rows(root)
    ours = root / VITAL_METADATA_PATH
    if ours.is_file():
        try:
            metadata = json.loads(ours.read_text())
        except json.JSONDecodeError as error:
            raise DatasetError(f"{ours}: not valid JSON ({error})") from None
        return _import_ours(root, out, info, rows, metadata)
    return _import_foreign(root, out, info, rows, options)


def _import_ours(root: Path, out: Path, info: dict, rows: list[dict], metadata: dict) -> dict:
    """An export of ours: the spec from meta/vital_metadata.json, the arrays from the parquet and the mp4."""
    validate_metadata(metadata, str(root / VITAL_METADATA_PATH))
    mask = MASK_FIELDS[metadata["mask"]["kind"]]
    privileged = [k for k in info["features"] if k.startswith(PRIVILEGED_PREFIX)]
    columns = [EXPORT_FEATURES[k] for k in ("actions", "tactile", "timestamps", mask)] + privileged
    for key in columns + [IMAGE_KEY]:
        _feature_of(info, key, root, "export of ours")
    writer = DatasetWriter(out, {k: v for k, v in metadata.items() if k not in ("episodes", "format_version")})
    for row in rows:
        missing = [k for k in ("vital/success", "vital/tactile_baseline") if row.get(k) is None]
        if missing:
            raise DatasetError(f"{root / 'meta/episodes'}: episode {row['episode_index']} lacks {missing}")
        frames = _episode_frames(root, info, row, columns)
        episode = {name: frames[EXPORT_FEATURES[name]] for name in ("actions", "tactile", "timestamps", mask)}
        episode.update(wrist_rgb=_camera_frames(root, info, row, IMAGE_KEY, frames), success=row["vital/success"],
                       tactile_baseline=np.asarray(row["vital/tactile_baseline"], np.float32),
                       privileged={k[len(PRIVILEGED_PREFIX):]: _privileged(frames[k], info, k, root)
                                   for k in privileged})
        writer.add(episode)
    return writer.close()


def _privileged(values: np.ndarray, info: dict, key: str, root: Path) -> np.ndarray:
    """Simulator state back in its own per-frame shape (the feature's info.vital_shape)."""
    shape = (info["features"][key].get("info") or {}).get("vital_shape")
    if not isinstance(shape, list) or int(np.prod(shape)) != int(np.prod(values.shape[1:])):
        raise DatasetError(f"{root / INFO_PATH}: feature {key!r} has info.vital_shape {shape!r}, its values are "
                           f"{values.shape[1:]} a frame")
    return values.reshape(len(values), *shape)


def _image_size(feature: dict, key: str, where: str) -> tuple[int, int]:
    """(height, width) of an image or video feature, whose shape is (H, W, 3) or, in older recordings, (3, H, W)."""
    shape, names = list(feature.get("shape") or []), list(feature.get("names") or [])
    if len(shape) != 3 or 3 not in (shape[0], shape[2]):
        raise DatasetError(f"{where}: feature {key!r} has shape {shape}, expected (H, W, 3) or (3, H, W)")
    return tuple(shape[1:]) if names[:1] == ["channels"] or (shape[2] != 3) else tuple(shape[:2])


def _foreign_columns(info: dict, root: Path, options: ImportOptions) -> tuple[list[str], str | None]:
    """(the per-frame parquet columns a foreign import reads, the mask feature or None), after checking that
    every named feature exists and the actions' convention and shape are ones we convert."""
    info_path = root / INFO_PATH
    if options.action_convention is None:
        raise DatasetError(f"{root}: not an export of ours (no {VITAL_METADATA_PATH}): say what the action "
                           f"feature {options.action_key!r} holds with --action-convention (accepted: "
                           f"{sorted(ACTION_CONVENTIONS)}: {ACTION_CONVENTIONS['vital']})")
    if options.mask is None:
        raise DatasetError(f"{root}: say where the task-relevant pixels come from with --mask: a uint8 feature "
                           "(H, W), 'chroma' (a green screen) or 'all' (no augmentation)")
    action = _feature_of(info, options.action_key, root, "actions")
    if list(action.get("shape", [])) not in ([len(RELATIVE_ACTIONS)], [len(RELATIVE_ACTIONS) + 1]):
        raise DatasetError(f"{info_path}: feature {options.action_key!r} has shape {action.get('shape')}; the "
                           f"'vital' convention is {list(RELATIVE_ACTIONS)} (+ gripper): (4,) or (5,)")
    _feature_of(info, options.tactile_key, root, "tactile readings")
    camera = _feature_of(info, options.image_key, root, "wrist camera")
    if camera.get("dtype") not in ("video", "image"):
        raise DatasetError(f"{info_path}: feature {options.image_key!r} is {camera.get('dtype')}, not a video or "
                           "image feature")
    mask_key = None if options.mask in ("chroma", "all") else options.mask
    for key, role in ((mask_key, "mask"), (options.success_key, "success flags")):
        if key is not None:
            _feature_of(info, key, root, role)
    columns = [options.action_key, options.tactile_key, "timestamp"] + [k for k in (mask_key, options.success_key) if k]
    return columns + ([options.image_key] if camera["dtype"] == "image" else []), mask_key


def _foreign_signals(frames: dict[str, np.ndarray], length: int, options: ImportOptions) -> dict:
    """Actions, tactile (baseline subtracted as `options` says), timestamps (s from the first frame) and success
    of one foreign episode, from its parquet columns."""
    readings = frames[options.tactile_key].astype(np.float32).reshape(length, -1)
    baseline = (tactile_baseline(readings[:BASELINE_READINGS]) if options.tactile_baseline == "first"
                else np.zeros(readings.shape[1])).astype(np.float32)
    timestamps = frames["timestamp"].astype(np.float64).reshape(-1)
    return {"actions": frames[options.action_key].astype(np.float32), "tactile": readings - baseline,
            "tactile_baseline": baseline, "timestamps": timestamps - timestamps[0],
            "success": bool(np.any(frames[options.success_key])) if options.success_key else True}


def _foreign_metadata(root: Path, info: dict, rows: list[dict], options: ImportOptions, columns: list[str],
                      actions: np.ndarray, tactile_dim: int) -> dict:
    """Our metadata for a foreign recording: what it was read from and how, the action spec with the limits the
    recording reaches (`actions`, every step), the tactile and mask specs."""
    dims, relative = actions.shape[1], len(RELATIVE_ACTIONS)
    camera = info["features"][options.image_key]
    size = options.image_size or int(min(_image_size(camera, options.image_key, str(root / INFO_PATH))))
    baseline = "subtracted" if options.tactile_baseline == "first" else "as is"
    return {
        "task": _task(rows, options, root), "setting": "in_domain",
        "source": {"kind": "real", "format": "LeRobot v3.0", "root": str(root), "robot_type": info.get("robot_type"),
                   "fps": info["fps"], "features": {"image": options.image_key, "tactile": options.tactile_key,
                                                    "action": options.action_key, "mask": options.mask,
                                                    "success": options.success_key},
                   "action_convention": options.action_convention, "tactile_baseline": options.tactile_baseline,
                   "success": "from " + options.success_key if options.success_key else "assumed (demonstrations)",
                   "features_not_imported": sorted(set(info["features"]) - set(columns) - {options.image_key}
                                                   - set(LEROBOT_INDEX_FEATURES))},
        "control_hz": float(info["fps"]), "image_size": size, "wrist_intrinsics": None, **action_spec(dims),
        # The robot's limits are not in the recording: the extremes the demonstrations reach.
        "action_low": actions.min(0).tolist()[:relative] + [GRIPPER_RANGE[0]] * (dims - relative),
        "action_high": actions.max(0).tolist()[:relative] + [GRIPPER_RANGE[1]] * (dims - relative),
        "tactile_dim": tactile_dim,
        "tactile_units": options.tactile_units or f"{options.tactile_key} as recorded, baseline {baseline}",
        "mask": {"kind": "binary", "source": options.mask}}


def _import_foreign(root: Path, out: Path, info: dict, rows: list[dict], options: ImportOptions) -> dict:
    """Someone else's recording, read through `options`: the low-dimensional signals of every episode first
    (the action limits span them all), then the frames episode by episode."""
    columns, mask_key = _foreign_columns(info, root, options)
    episodes = []
    for row in rows:
        frames = _episode_frames(root, info, row, columns)
        episodes.append((row, frames, _foreign_signals(frames, row["length"], options)))
    actions = np.concatenate([signals["actions"] for _, _, signals in episodes])
    metadata = _foreign_metadata(root, info, rows, options, columns, actions, episodes[0][2]["tactile"].shape[1])
    size = metadata["image_size"]
    writer = DatasetWriter(out, metadata)
    for row, frames, signals in episodes:
        where = f"{root}: episode {row['episode_index']}"
        rgb = _camera_frames(root, info, row, options.image_key, frames)
        if rgb.ndim != 4 or rgb.shape[-1] != 3:
            raise DatasetError(f"{where}: feature {options.image_key!r} decodes to {rgb.shape}, not (T, H, W, 3)")
        rgb = np.ascontiguousarray(square_resize(rgb, size, cv2.INTER_AREA))
        if mask_key:
            masks = binary_masks(frames[mask_key], row["length"], size, f"{where}: feature {mask_key!r}")
        else:
            masks = chroma_key_mask(rgb) if options.mask == "chroma" else np.ones(rgb.shape[:3], np.uint8)
        writer.add({**signals, "wrist_rgb": rgb, "wrist_mask": masks})
    return writer.close()
