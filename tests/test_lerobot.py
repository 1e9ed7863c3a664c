"""LeRobot v3.0 interchange (vital_jax/data/lerobot.py): export -> import round trip, the layout LeRobot reads
(checked against plain pyarrow and PyAV reads, not our reader), and foreign recordings mapped by flags."""

from __future__ import annotations

import dataclasses
import json
import runpy
import shutil
import sys
from pathlib import Path

import av
import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from test_data import SIZE, synthetic_episode, synthetic_metadata
from vital_jax.data import DatasetError, DatasetWriter, iter_episodes, read_metadata
from vital_jax.data.lerobot import ImportOptions, export_lerobot, import_lerobot
from vital_jax.spaces import BASELINE_READINGS, episode_touch_memory

ROOT = Path(__file__).resolve().parents[1]
LENGTHS, FPS = (7, 3, 12), 30
# h264 4:4:4 at crf 0 is lossless but for the RGB -> YUV -> RGB rounding; measured on uniformly random colours
# (the worst case; rendered frames come back within 1): at most 2 levels of 255, 0.40 on average.
CODEC_MAX_ERROR, CODEC_MEAN_ERROR = 2, 0.5


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(our dataset, its LeRobot export): 3 synthetic episodes at 30 Hz with irregular timestamps and simulator
    state of shapes (T, 3), (T,) and (T, 1)."""
    base = tmp_path_factory.mktemp("lerobot")
    rng = np.random.default_rng(0)
    writer = DatasetWriter(base / "ours", synthetic_metadata())
    for length in LENGTHS:
        episode = synthetic_episode(rng, length)
        episode["timestamps"] = np.concatenate([[0.0], np.cumsum(rng.uniform(0.02, 0.05, length - 1))])
        episode["privileged"].update(yaw=rng.normal(size=length), error=rng.normal(size=(length, 1)))
        writer.add(episode)
    writer.close()
    export_lerobot(base / "ours", base / "lerobot")
    return base / "ours", base / "lerobot"


def test_round_trip_gives_the_same_arrays(exported, tmp_path):
    ours, lerobot = exported
    import_lerobot(lerobot, tmp_path / "back")
    assert read_metadata(tmp_path / "back") == read_metadata(ours)
    count = 0
    for original, back in zip(iter_episodes(ours), iter_episodes(tmp_path / "back"), strict=True):
        assert sorted(back) == sorted(original)
        for key, value in original.items():
            if key == "wrist_rgb":
                continue
            assert back[key].dtype == value.dtype and back[key].shape == value.shape, key
            np.testing.assert_array_equal(back[key], value, err_msg=key)
        error = np.abs(back["wrist_rgb"].astype(int) - original["wrist_rgb"].astype(int))
        assert back["wrist_rgb"].shape == original["wrist_rgb"].shape
        assert error.max() <= CODEC_MAX_ERROR and error.mean() < CODEC_MEAN_ERROR, (error.max(), error.mean())
        count += 1
    assert count == len(LENGTHS)


def test_export_has_the_lerobot_v3_layout(exported):
    ours, lerobot = exported
    info = json.loads((lerobot / "meta/info.json").read_text())
    total = sum(LENGTHS)
    assert {k: info[k] for k in ("codebase_version", "fps", "total_episodes", "total_frames", "total_tasks")} == {
        "codebase_version": "v3.0", "fps": FPS, "total_episodes": 3, "total_frames": total, "total_tasks": 1}
    assert info["splits"] == {"train": "0:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    features = info["features"]
    assert features["action"] == {"dtype": "float32", "shape": [5], "names": ["dx", "dy", "dz", "dyaw", "gripper"]}
    assert features["observation.tactile"]["shape"] == [15] and features["observation.state"]["shape"] == [4]
    assert features["vital.wrist_seg"] == {"dtype": "uint8", "shape": [SIZE, SIZE], "names": ["height", "width"]}
    camera = features["observation.images.wrist"]
    assert camera["dtype"] == "video" and camera["shape"] == [SIZE, SIZE, 3]
    assert camera["info"]["video.codec"] == "h264" and camera["info"]["video.pix_fmt"] == "yuv444p"
    for key, dtype in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                       ("index", "int64"), ("task_index", "int64")):
        assert features[key] == {"dtype": dtype, "shape": [1], "names": None}

    data = pq.ParquetFile(lerobot / "data/chunk-000/file-000.parquet")
    assert data.metadata.num_row_groups == 3  # one per episode, as LeRobot writes them
    table = data.read()
    assert set(table.column_names) == {k for k, v in features.items() if v["dtype"] != "video"}
    assert table.schema.field("action").type == pa.list_(pa.float32(), 5)
    assert table.schema.field("vital.wrist_seg").type == pa.list_(pa.list_(pa.uint8(), SIZE), SIZE)
    assert table.schema.field("vital.privileged.yaw").type == pa.float32()
    frame_index = table.column("frame_index").to_numpy()
    np.testing.assert_array_equal(frame_index, np.concatenate([np.arange(n) for n in LENGTHS]))
    np.testing.assert_array_equal(table.column("index").to_numpy(), np.arange(total))
    np.testing.assert_array_equal(table.column("episode_index").to_numpy(), np.repeat(np.arange(3), LENGTHS))
    np.testing.assert_array_equal(table.column("timestamp").to_numpy(), (frame_index / FPS).astype(np.float32))
    episodes = list(iter_episodes(ours))
    state = np.stack(table.column("observation.state").to_numpy(zero_copy_only=False))
    np.testing.assert_array_equal(state, np.concatenate([episode_touch_memory(e["tactile"], e["actions"])
                                                         for e in episodes]))

    rows = pq.read_table(lerobot / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    starts = np.concatenate([[0], np.cumsum(LENGTHS)])
    for index, row in enumerate(rows):
        assert row["episode_index"] == index and row["length"] == LENGTHS[index] and row["tasks"] == ["pick"]
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (starts[index], starts[index + 1])
        assert row["data/chunk_index"] == row["data/file_index"] == 0
        assert row["videos/observation.images.wrist/from_timestamp"] == pytest.approx(starts[index] / FPS)
        assert row["videos/observation.images.wrist/to_timestamp"] == pytest.approx(starts[index + 1] / FPS)
    tasks = pq.read_table(lerobot / "meta/tasks.parquet")
    assert tasks.column("task").to_pylist() == ["pick"] and tasks.column("task_index").to_pylist() == [0]
    assert json.loads(tasks.schema.metadata[b"pandas"])["index_columns"] == ["task"]  # pandas indexes by task

    with av.open(str(lerobot / "videos/observation.images.wrist/chunk-000/file-000.mp4")) as container:
        times = [frame.time for frame in container.decode(video=0)]
    np.testing.assert_allclose(times, np.arange(total) / FPS, atol=1e-4)  # LeRobot's tolerance_s
    stats = json.loads((lerobot / "meta/stats.json").read_text())
    actions = np.concatenate([e["actions"] for e in episodes]).astype(np.float64)
    np.testing.assert_allclose(stats["action"]["mean"], actions.mean(0), rtol=1e-9)
    np.testing.assert_allclose(stats["action"]["std"], actions.std(0), rtol=1e-6)
    assert stats["action"]["count"] == [total]
    assert np.asarray(stats["observation.images.wrist"]["mean"]).shape == (3, 1, 1)


def foreign_recording(exported: Path, out: Path) -> Path:
    """Someone else's LeRobot recording made from the export: no meta/vital_metadata.json, the camera an image
    feature of PNGs (lossless) under another name, the skin renamed, no video."""
    shutil.copytree(exported, out)
    (out / "meta/vital_metadata.json").unlink()
    shutil.rmtree(out / "videos")
    info = json.loads((out / "meta/info.json").read_text())
    features = info["features"]
    features["observation.skin"] = features.pop("observation.tactile")
    features["observation.images.cam"] = {"dtype": "image", "shape": [SIZE, SIZE, 3],
                                          "names": ["height", "width", "channels"]}
    del features["observation.images.wrist"], info["video_path"]
    (out / "meta/info.json").write_text(json.dumps(info))
    path = out / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path).rename_columns(
        ["observation.skin" if n == "observation.tactile" else n for n in pq.read_schema(path).names])
    frames = np.concatenate([e["wrist_rgb"] for e in iter_episodes(exported.parent / "ours")])
    pngs = [{"bytes": cv2.imencode(".png", f[..., ::-1])[1].tobytes(), "path": None} for f in frames]
    pq.write_table(table.append_column("observation.images.cam", pa.array(pngs)), path)
    return out


def test_foreign_recording_is_mapped_by_flags_and_refused_when_unclear(exported, tmp_path):
    ours, lerobot = exported
    foreign = foreign_recording(lerobot, tmp_path / "foreign")
    options = ImportOptions(image_key="observation.images.cam", tactile_key="observation.skin",
                            action_convention="vital", mask="vital.wrist_seg", tactile_baseline="none")
    metadata = import_lerobot(foreign, tmp_path / "back", options)
    assert metadata["source"]["success"] == "assumed (demonstrations)" and metadata["mask"]["kind"] == "binary"
    assert metadata["source"]["features_not_imported"] == ["observation.state", "vital.privileged.error",
                                                         "vital.privileged.tool_pos", "vital.privileged.yaw",
                                                         "vital.timestamp"]
    for original, back in zip(iter_episodes(ours), iter_episodes(tmp_path / "back"), strict=True):
        np.testing.assert_array_equal(back["wrist_rgb"], original["wrist_rgb"])  # PNG is lossless
        np.testing.assert_array_equal(back["actions"], original["actions"])
        np.testing.assert_array_equal(back["tactile"], original["tactile"])
        np.testing.assert_array_equal(back["wrist_mask"], (original["wrist_seg"] != 0).astype(np.uint8))
        frames = np.arange(len(original["actions"]))
        np.testing.assert_allclose(back["timestamps"], frames / FPS, atol=1e-6)  # LeRobot's clock, not ours
    subtracted = import_lerobot(foreign, tmp_path / "subtracted", dataclasses.replace(
        options, tactile_baseline="first", mask="all"))
    assert subtracted["mask"]["source"] == "all"
    for original, back in zip(iter_episodes(ours), iter_episodes(tmp_path / "subtracted"), strict=True):
        np.testing.assert_allclose(back["tactile_baseline"], np.median(original["tactile"][:BASELINE_READINGS], 0))
        np.testing.assert_allclose(back["tactile"] + back["tactile_baseline"], original["tactile"], atol=1e-6)
        assert back["wrist_mask"].min() == 1

    refusals = [({"action_convention": None}, r"--action-convention"),
                ({"tactile_key": "observation.force"}, r"info\.json: no feature 'observation\.force' for the tactile"),
                ({"image_key": "observation.images.top"}, r"no feature 'observation\.images\.top' for the wrist"),
                ({"mask": None}, r"--mask"),
                ({"action_key": "observation.skin"}, r"'observation\.skin' has shape \[15\]")]
    for index, (change, match) in enumerate(refusals):
        with pytest.raises(DatasetError, match=match):
            import_lerobot(foreign, tmp_path / f"refused{index}", dataclasses.replace(options, **change))
    with pytest.raises(ValueError, match="not one this importer converts"):
        ImportOptions(action_convention="joint_positions")
    info = json.loads((foreign / "meta/info.json").read_text())
    (foreign / "meta/info.json").write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(DatasetError, match=r"info\.json: codebase_version 'v2\.1'"):
        import_lerobot(foreign, tmp_path / "old", options)


def test_scripts_convert_and_exit_naming_bad_input(exported, tmp_path, monkeypatch, caplog):
    ours, _ = exported

    def script(name, *args):
        monkeypatch.setattr(sys, "argv", [name, *map(str, args)])
        runpy.run_path(str(ROOT / "experiments" / name), run_name="__main__")

    script("lerobot_export.py", ours, "--out", tmp_path / "lerobot")
    script("lerobot_import.py", tmp_path / "lerobot", "--out", tmp_path / "back")
    assert [e["length"] for e in read_metadata(tmp_path / "back")["episodes"]] == list(LENGTHS)
    odd = tmp_path / "odd"
    shutil.copytree(ours, odd)
    metadata = json.loads((odd / "metadata.json").read_text())
    (odd / "metadata.json").write_text(json.dumps({**metadata, "control_hz": 7.5}))
    with pytest.raises(SystemExit) as exit_info:
        script("lerobot_export.py", odd, "--out", tmp_path / "odd_lerobot")
    assert exit_info.value.code == 1
    assert "metadata.json: control_hz 7.5 is not a whole number" in caplog.text


def test_episode_videos_are_mp4_with_pyav_and_gif_without(tmp_path, monkeypatch):
    from PIL import Image

    from vital_jax.policy import video

    rng = np.random.default_rng(3)
    episode = {"wrist_rgb": np.repeat(rng.integers(0, 256, (7, 1, 1, 3), dtype=np.uint8), 16, 1).repeat(16, 2),
               "tactile": rng.normal(0, 50, (7, 15)).astype(np.float32)}
    frames = video.episode_frames(episode)
    assert frames.shape == (7, video.PANEL, 2 * video.PANEL, 3)
    path = video.write_episode_video(tmp_path / "clip", episode, 6.0)
    assert path.suffix == ".mp4"
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        decoded = np.stack([f.to_ndarray(format="rgb24") for f in container.decode(stream)])
        assert float(stream.average_rate) == 6.0
    # Flat colour tiles survive H.264 4:2:0 at crf 18 to a few levels; the traces' thin lines less so.
    assert decoded.shape == frames.shape and np.abs(decoded[:, :, :video.PANEL].astype(int)
                                                    - frames[:, :, :video.PANEL]).mean() < 3
    monkeypatch.setattr(video.importlib.util, "find_spec", lambda name: None)  # as without PyAV
    path = video.write_episode_video(tmp_path / "clip", episode, 6.0)
    assert path.suffix == ".gif" and Image.open(path).n_frames == 7
