"""Real-data import: the ViTaL / Open-Teach pickle layout and relevance masks, against plain references."""

from __future__ import annotations

import io
import pickle
import subprocess
import sys
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from test_data import write_npz_bomb
from vital_jax.data import DatasetError, iter_episodes, load_dataset, read_metadata
from vital_jax.data.masks import chroma_key_mask, masks_from_npz, masks_from_png_folder
from vital_jax.data.vital_pickle import ImportOptions, import_vital_pickle
from vital_jax.envs import tactile
from vital_jax.spaces import BASELINE_READINGS

ROOT = Path(__file__).resolve().parents[1]
HEIGHT, WIDTH, SIZE = 20, 24, 16  # recorded frames are not square: centre-cropped to 20 x 20, then 16 px
LENGTHS = (8, 9)
BLUE_BGR, RED_BGR = (255, 0, 0), (0, 0, 255)


def synthetic_episode(rng: np.random.Generator, length: int, quaternion: bool, tilt: float) -> tuple[dict, dict]:
    """One episode in the pickle layout, and the truth it was made from (positions m, yaw rad, ...).

    The tool points down (a half turn about the base x axis) and turns about the base z axis, crossing
    yaw = +-pi; `tilt` rad about the base x axis is added over the episode (roll, which actions drop).
    """
    yaw = 2.9 + np.cumsum(rng.uniform(0.05, 0.3, length))
    roll = np.linspace(0.0, tilt, length)
    down = Rotation.from_euler("x", np.pi)
    rotations = Rotation.from_euler("z", yaw[:, None]) * Rotation.from_euler("x", roll[:, None]) * down
    positions_mm = np.array([400.0, -20.0, 250.0]) + np.cumsum(rng.uniform(-6, 6, (length, 3)), axis=0)
    orientation = rotations.as_quat() if quaternion else rotations.as_rotvec()
    cartesian = np.concatenate([positions_mm, orientation], axis=1).astype(np.float32)
    pixels = np.empty((length, HEIGHT, WIDTH, 3), np.uint8)
    pixels[:] = RED_BGR  # the two columns either side are cropped away
    pixels[:, :, 2:-2] = BLUE_BGR
    masks = np.zeros((length, HEIGHT, WIDTH), np.uint8)
    for t in range(length):
        masks[t, 3 + t % 4: 12, 5: 14 + t % 3] = 1 + t % 3  # object ids above 1 are relevant too
    gripper = (np.arange(length) < length // 2).astype(np.float32)  # Open-Teach: 1 open, then 0 closed
    sensor = rng.normal(300.0, 40.0, (length, 15)).astype(np.float32)
    episode = {"pixels0": pixels, "cartesian_states": cartesian, "gripper_states": gripper,
               "sensor_states": sensor, "bitwise_masks": masks}
    truth = {"positions": cartesian[:, :3].astype(np.float64) / 1000.0, "yaw": yaw, "closed": 1.0 - gripper,
             "sensor": sensor.astype(np.float64), "masks": masks}
    if quaternion:  # timestamps in the pickle: absolute seconds with jitter
        episode["timestamps"] = 1.7e9 + np.cumsum(rng.uniform(0.03, 0.04, length))
        truth["timestamps"] = episode["timestamps"] - episode["timestamps"][0]
    return episode, truth


def write_pickle(path: Path, episodes: list[dict]) -> Path:
    with open(path, "wb") as file:
        pickle.dump({"observations": episodes, "max_cartesian": np.zeros(6), "min_cartesian": np.zeros(6),
                     "max_gripper": 1.0, "min_gripper": 0.0}, file)
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """Two episodes: axis-angle poses without timestamps, then quaternion poses with timestamps and a tilt."""
    rng = np.random.default_rng(0)
    made = [synthetic_episode(rng, LENGTHS[0], quaternion=False, tilt=0.0),
            synthetic_episode(rng, LENGTHS[1], quaternion=True, tilt=0.05)]
    path = write_pickle(tmp_path_factory.mktemp("pickle") / "usb.pkl", [episode for episode, _ in made])
    return path, [episode for episode, _ in made], [truth for _, truth in made]


def options(**changes) -> ImportOptions:
    return ImportOptions(**{"image_size": SIZE, "recorded_hz": 30.0, "control_hz": 30.0, **changes})


def wrap(angle):
    return np.arctan2(np.sin(angle), np.cos(angle))


def replay(start_position: np.ndarray, start_yaw: float, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reference: positions (N + 1, 3) and yaw (N + 1,) after each relative heading-frame move, one at a time."""
    positions, yaws = [np.array(start_position, np.float64)], [float(start_yaw)]
    for dx, dy, dz, dyaw in np.asarray(actions, np.float64)[:, :4]:
        c, s = np.cos(yaws[-1]), np.sin(yaws[-1])
        positions.append(positions[-1] + [c * dx - s * dy, s * dx + c * dy, dz])
        yaws.append(yaws[-1] + dyaw)
    return np.array(positions), np.array(yaws)


def nearest_crop(masks: np.ndarray) -> np.ndarray:
    """Reference: the centre 20 x 20 crop, then nearest-neighbour sampling (source floor(i * 20 / 16))."""
    crop = masks[:, :, (WIDTH - HEIGHT) // 2: (WIDTH - HEIGHT) // 2 + HEIGHT]
    pick = np.arange(SIZE) * HEIGHT // SIZE
    return crop[:, pick][:, :, pick] != 0


def test_import_round_trip(recording, tmp_path):
    path, _, truths = recording
    metadata = import_vital_pickle(path, tmp_path / "data", options())  # the restricted unpickler
    data = load_dataset(tmp_path / "data", chunk=1)
    episodes = list(iter_episodes(tmp_path / "data"))
    assert metadata["task"] == "usb" and metadata["mask"]["kind"] == "binary"
    assert read_metadata(tmp_path / "data")["action_names"] == ["dx", "dy", "dz", "dyaw", "gripper"]
    start = 0
    for truth, episode in zip(truths, episodes):
        length = len(truth["yaw"])
        rows = slice(start, start + length)
        actions = data.arrays.action_chunks[rows, 0]
        np.testing.assert_array_equal(actions, episode["actions"])
        positions, yaws = replay(truth["positions"][0], truth["yaw"][0], actions[:-1])
        np.testing.assert_allclose(positions, truth["positions"], atol=1e-6, rtol=0)
        np.testing.assert_allclose(wrap(yaws - truth["yaw"]), 0.0, atol=1e-6)
        # The turn itself, not a turn off by a full circle where the yaw crosses +-pi.
        np.testing.assert_allclose(actions[:-1, 3], np.diff(truth["yaw"]), atol=1e-6)
        np.testing.assert_array_equal(actions[-1, :4], 0.0)  # stay still
        np.testing.assert_array_equal(actions[:, 4], np.append(truth["closed"][1:], truth["closed"][-1]))
        baseline = np.asarray(tactile.baseline(truth["sensor"][:tactile.TactileConfig().num_baseline_readings]))
        np.testing.assert_allclose(episode["tactile_baseline"], baseline, rtol=1e-6)
        np.testing.assert_allclose(data.arrays.tactile[rows], truth["sensor"] - baseline, atol=1e-4)
        np.testing.assert_array_equal(data.relevance[rows], nearest_crop(truth["masks"]))
        assert np.all(data.wrist_rgb[rows] == (0, 0, 255))  # blue, as RGB, and the red border cropped away
        np.testing.assert_allclose(episode["timestamps"], truth.get("timestamps", np.arange(length) / 30.0))
        start += length
    assert metadata["source"]["max_roll_pitch_change_rad"] == pytest.approx(0.05, abs=1e-5)
    assert BASELINE_READINGS == tactile.TactileConfig().num_baseline_readings  # the robot's and the simulator's


def test_subsampled_import_retraces_the_kept_frames(recording, tmp_path):
    path, _, truths = recording
    import_vital_pickle(path, tmp_path / "data", options(control_hz=10.0), trust_pickle=True)
    for truth, episode in zip(truths, iter_episodes(tmp_path / "data")):
        kept = np.arange(0, len(truth["yaw"]), 3)
        positions, yaws = replay(truth["positions"][0], truth["yaw"][0], episode["actions"])
        # After k composed actions the tool is at frame 3k; the last group runs to the recording's end.
        reached = np.append(kept[1:], len(truth["yaw"]) - 1)
        np.testing.assert_allclose(positions[1:], truth["positions"][reached], atol=1e-6, rtol=0)
        np.testing.assert_allclose(wrap(yaws[1:] - truth["yaw"][reached]), 0.0, atol=1e-6)
        np.testing.assert_allclose(episode["timestamps"], np.arange(len(truth["yaw"]))[kept] / 30.0
                                   if "timestamps" not in truth else truth["timestamps"][kept])


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "import_vital.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


class _CreatesFile:
    """Unpickling this calls open(marker, "w"): the arbitrary code a pickle can run."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return open, (str(self.marker), "w")


def test_cli_refuses_to_unpickle_without_trust(tmp_path):
    marker = tmp_path / "code_ran"
    hostile = tmp_path / "hostile.pkl"
    hostile.write_bytes(pickle.dumps(_CreatesFile(marker)))
    result = run_cli("--pickle", str(hostile), "--out", str(tmp_path / "data"))
    assert result.returncode != 0
    assert "refusing to construct io.open" in result.stderr  # the class, named
    assert "arbitrary code" in result.stderr and "--trust-pickle" in result.stderr
    assert not marker.exists() and not (tmp_path / "data").exists()


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_the_restricted_unpickler_rebuilds_what_a_recording_holds(protocol):
    """Builtins, numpy arrays of the recordings' dtypes (and an object array of them), numpy scalars and an
    OrderedDict come back equal, at the protocols numpy and Python write; a class outside them is refused."""
    import collections
    import io

    from vital_jax.data.vital_pickle import SafeUnpickler

    rng = np.random.default_rng(0)
    ragged = np.empty(2, dtype=object)
    ragged[:] = [np.arange(3), np.zeros((2, 2), np.float32)]
    data = {"observations": [{"pixels52": rng.integers(0, 255, (2, 4, 4, 3), dtype=np.uint8),
                              "cartesian_states": rng.normal(size=(2, 6)).astype(np.float32),
                              "fortran": np.asfortranarray(rng.normal(size=(3, 2))), "ragged": ragged}],
            "max_gripper": np.float32(1.0), "task_emb": [1, 2.5, "x", (True, None), b"raw", {3, 4}],
            "ordered": collections.OrderedDict(a=1)}
    loaded = SafeUnpickler(io.BytesIO(pickle.dumps(data, protocol=protocol))).load()
    for key in ("pixels52", "cartesian_states", "fortran"):
        np.testing.assert_array_equal(loaded["observations"][0][key], data["observations"][0][key])
        assert loaded["observations"][0][key].dtype == data["observations"][0][key].dtype
    np.testing.assert_array_equal(loaded["observations"][0]["ragged"][1], ragged[1])
    assert loaded["max_gripper"] == data["max_gripper"] and loaded["task_emb"] == data["task_emb"]
    assert loaded["ordered"] == data["ordered"]
    with pytest.raises(pickle.UnpicklingError, match=r"refusing to construct pathlib\.PosixPath"):
        SafeUnpickler(io.BytesIO(pickle.dumps({"path": Path("/tmp")}, protocol=protocol))).load()


def test_cli_imports_with_png_mask_folders(recording, tmp_path):
    path, episodes, truths = recording
    root = tmp_path / "masks"
    for index, episode in enumerate(episodes):
        folder = root / f"demonstration_{index}"
        folder.mkdir(parents=True)
        for t, mask in enumerate(episode["bitwise_masks"]):
            cv2.imwrite(str(folder / f"{t:05d}.png"), mask * 255)
    result = run_cli("--pickle", str(path), "--out", str(tmp_path / "data"), "--masks",
                     str(root), "--image-size", str(SIZE), "--control-hz", "30")
    assert result.returncode == 0, result.stderr
    data = load_dataset(tmp_path / "data")
    np.testing.assert_array_equal(data.relevance, np.concatenate([nearest_crop(t["masks"]) for t in truths]))
    assert str(tmp_path / "data") in result.stderr


def _malformed(episodes: list[dict], change: str) -> list[dict]:
    episodes = [dict(e) for e in episodes]
    if change == "missing cartesian":
        del episodes[1]["cartesian_states"]
    elif change == "mask count":
        episodes[0]["bitwise_masks"] = episodes[0]["bitwise_masks"][:-1]
    elif change == "nan":
        episodes[1]["sensor_states"] = episodes[1]["sensor_states"].copy()
        episodes[1]["sensor_states"][2, 4] = np.nan
    elif change == "gripper length":
        episodes[0]["gripper_states"] = episodes[0]["gripper_states"][:3]
    elif change == "two cameras":
        episodes[0]["pixels52"] = episodes[0]["pixels0"]
    return episodes


@pytest.mark.parametrize("change, message", [
    ("missing cartesian", r"usb\.pkl: episode 1: missing key 'cartesian_states'"),
    ("mask count", r"episode 0: key 'bitwise_masks' has 7 frames, the camera has 8"),
    ("nan", r"episode 1: key 'sensor_states' holds NaN"),
    ("gripper length", r"episode 0: key 'gripper_states' has 3 frames"),
    ("two cameras", r"episode 0: camera None not found; it has \['pixels0', 'pixels52'\]"),
])
def test_malformed_pickle_is_named_and_nothing_written(recording, tmp_path, change, message):
    path = write_pickle(tmp_path / "usb.pkl", _malformed(recording[1], change))
    with pytest.raises(DatasetError, match=message):
        import_vital_pickle(path, tmp_path / "data", options(), trust_pickle=True)
    assert not (tmp_path / "data").exists()


def test_png_folder_masks(tmp_path):
    """Palette (object ids), greyscale and RGB PNGs, ordered by the number in their names, not by text."""
    rng = np.random.default_rng(1)
    truth = rng.integers(0, 2, (11, 10, 10)).astype(np.uint8)
    for t, mask in enumerate(truth):
        name = tmp_path / f"frame_{t}.png"
        if t % 3 == 0:
            palette = Image.fromarray(mask * 3, mode="P")  # object id 3
            palette.putpalette([0, 0, 0, 255, 0, 0, 0, 255, 0, 0, 0, 255] + [0] * 756)
            palette.save(name)
        elif t % 3 == 1:
            cv2.imwrite(str(name), mask * 255)
        else:
            Image.fromarray(np.stack([mask * 200, mask * 0, mask * 10], axis=-1)).save(name)
    np.testing.assert_array_equal(masks_from_png_folder(tmp_path, 11, 10), truth)
    with pytest.raises(DatasetError, match=rf"{tmp_path}: 11 mask PNGs for 12 frames"):
        masks_from_png_folder(tmp_path, 12, 10)
    (tmp_path / "frame_11.png").write_bytes(b"not a png")
    with pytest.raises(DatasetError, match=r"frame_11\.png: unreadable mask PNG"):
        masks_from_png_folder(tmp_path, 12, 10)


def test_npz_masks(tmp_path):
    ids = np.zeros((4, 8, 12, 1), np.uint8)
    ids[:, 2:6, 4:9] = 2
    np.savez(tmp_path / "ok.npz", masks=ids)
    expected = (ids[:, :, 2:10, 0] != 0).astype(np.uint8)  # centre-cropped to 8 x 8
    np.testing.assert_array_equal(masks_from_npz(tmp_path / "ok.npz", num_frames=4, size=8), expected)
    np.savez(tmp_path / "bad.npz", flat=ids[:, :, :, 0].reshape(4, -1), soft=ids.astype(np.float32), masks=ids)
    for key, message in [("flat", r"shape \(4, 96\) in the file's header, expected \(4, H, W\)"),
                         ("soft", "dtype float32"), (None, "name the mask array"), ("other", "no array 'other'")]:
        with pytest.raises(DatasetError, match=message):
            masks_from_npz(tmp_path / "bad.npz", key, num_frames=4, size=8)
    with pytest.raises(DatasetError, match=r"ok\.npz \['masks'\]: masks have shape \(4, 8, 12, 1\) in the file's "
                                           r"header, expected \(5, H, W\)"):
        masks_from_npz(tmp_path / "ok.npz", num_frames=5, size=8)
    # Refused from the headers, before anything is decompressed: a bomb beside the masks, a giant frame.
    write_npz_bomb(tmp_path / "bomb.npz", {"masks": ids, "other": ids}, "other")
    with pytest.raises(DatasetError, match=r"bomb\.npz.*member 'other\.npy' inflates to 8388736 bytes"):
        masks_from_npz(tmp_path / "bomb.npz", "masks", num_frames=4, size=8)
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|u1", "fortran_order": False, "shape": (4, 8, 100_000)})
    with zipfile.ZipFile(tmp_path / "wide.npz", "w") as archive:
        archive.writestr("masks.npy", header.getvalue())  # declares 3.2 MB; nothing behind it is read
    with pytest.raises(DatasetError, match=r"shape \(4, 8, 100000\) in the file's header.*H and W <= 4096"):
        masks_from_npz(tmp_path / "wide.npz", num_frames=4, size=8)


def test_chroma_key_keeps_the_red_square():
    frames = np.zeros((2, 24, 24, 3), np.uint8)
    frames[:] = (40, 190, 50)  # green screen
    frames[:, 8:16, 6:14] = (200, 30, 30)  # red square
    frames[0, 2, 20] = (200, 200, 200)  # a grey speck on the screen: opened away
    frames[1, 11, 9] = (40, 190, 50)  # green spill on the square: closed
    expected = np.zeros((2, 24, 24), np.uint8)
    expected[:, 8:16, 6:14] = 1
    np.testing.assert_array_equal(chroma_key_mask(frames), expected)
