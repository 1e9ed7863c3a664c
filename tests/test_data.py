"""The dataset format, validation, rate conversion and the loader, against plain references."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import EXPERT_HZ, EXPERT_WORLDS
from vital_jax.data import (DatasetError, DatasetWriter, Normaliser, compose_actions, iter_episodes, load_dataset,
                            read_metadata, sample_batch, subsample_dataset)
from vital_jax.data.sim import episode_from_rollout, sim_metadata
from vital_jax.envs import Batched, registry

ROOT = Path(__file__).resolve().parents[1]
SIZE, TACTILE = 8, 15
# Per-step limits of a teleoperated arm at 6-30 Hz: 1 cm, 0.1 rad; the gripper's absolute 0..1.
SYNTHETIC_LOW, SYNTHETIC_HIGH = [-0.01, -0.01, -0.01, -0.1, 0.0], [0.01, 0.01, 0.01, 0.1, 1.0]


def synthetic_metadata(gripper: bool = True) -> dict:
    n = 5 if gripper else 4
    return {"task": "pick", "setting": "in_domain", "source": {"kind": "test"}, "control_hz": 30.0,
            "image_size": SIZE, "wrist_intrinsics": {"fx": 1.0, "fy": 1.0, "cx": 4.0, "cy": 4.0},
            "action_names": ["dx", "dy", "dz", "dyaw", "gripper"][:n], "action_units": ["m"] * n,
            "action_relative": [True] * 4 + [False] * (n - 4), "action_low": SYNTHETIC_LOW[:n],
            "action_high": SYNTHETIC_HIGH[:n],
            "tactile_dim": TACTILE, "tactile_units": "uT", "mask": {"kind": "seg", "relevant": [1, 2, 3],
                                                             "classes": ["background", "target", "tool", "hand", "table"]}}


def synthetic_episode(rng: np.random.Generator, length: int, gripper: bool = True) -> dict:
    n = 5 if gripper else 4
    return {"wrist_rgb": rng.integers(0, 256, (length, SIZE, SIZE, 3), dtype=np.uint8),
            "wrist_seg": rng.integers(0, 5, (length, SIZE, SIZE), dtype=np.uint8),
            "tactile": rng.normal(size=(length, TACTILE)).astype(np.float32),
            "tactile_baseline": rng.normal(size=TACTILE).astype(np.float32),
            "actions": rng.uniform(SYNTHETIC_LOW[:n], SYNTHETIC_HIGH[:n], (length, n)).astype(np.float32),
            "timestamps": np.arange(length) / 30.0, "success": True,
            "privileged": {"tool_pos": rng.normal(size=(length, 3))}}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """A 3-episode synthetic dataset (lengths 7, 3, 12) written through the real writer."""
    path = tmp_path_factory.mktemp("data") / "synthetic"
    rng = np.random.default_rng(0)
    writer = DatasetWriter(path, synthetic_metadata())
    episodes = [synthetic_episode(rng, n) for n in (7, 3, 12)]
    for episode in episodes:
        writer.add(episode)
    writer.close()
    return path, episodes


@pytest.mark.parametrize("edit, match", [
    (lambda s: "{not json", "not valid JSON"),
    (lambda s: {**s, "actions": {**s["actions"], "mean": s["actions"]["mean"][:-1]}}, r"actions\.mean has 4 values, "
                                                                                      r"expected 5"),
    (lambda s: {**s, "tactile": {**s["tactile"], "std": [float("nan")] * 15}}, r"tactile\.std holds NaN"),
    (lambda s: {**s, "tactile": {**s["tactile"], "std": [-1.0] * 15}}, r"tactile\.std must be non-negative"),
    (lambda s: {**s, "actions": {**s["actions"], "max": "big"}}, r"actions\.max must be a list of numbers"),
    (lambda s: {**s, "actions": {**s["actions"], "min": [9.0] * 5}}, r"actions\.min exceeds"),
    (lambda s: {"tactile": s["tactile"]}, "missing group 'actions'"),
])
def test_bad_stats_are_refused_naming_the_field(dataset, tmp_path, edit, match):
    path, _ = dataset
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    edited = edit(json.loads((copy / "stats.json").read_text()))
    (copy / "stats.json").write_text(edited if isinstance(edited, str) else json.dumps(edited))
    with pytest.raises(DatasetError, match=match):
        load_dataset(copy)


@pytest.mark.parametrize("edit, match", [
    (lambda e: e.__setitem__(0, {**e[0], "file": "../x.npz"}), r"episodes\[0\]: file must be an \.npz file name"),
    (lambda e: e.__setitem__(1, {**e[1], "file": "/abs/episode.npz"}), r"episodes\[1\]: file must be"),
    (lambda e: e[0].pop("length"), r"episodes\[0\]: missing key\(s\) \['length'\]"),
    (lambda e: e.__setitem__(2, "episode_00002.npz"), r"episodes\[2\] must be an object"),
    (lambda e: e[0].update(length=-3), r"episodes\[0\]: length must be a positive integer"),
])
def test_bad_episode_entries_are_refused_naming_the_entry(dataset, tmp_path, edit, match):
    path, _ = dataset
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    metadata = json.loads((copy / "metadata.json").read_text())
    edit(metadata["episodes"])
    (copy / "metadata.json").write_text(json.dumps(metadata))
    with pytest.raises(DatasetError, match=match):
        load_dataset(copy)


def test_inspect_reports_an_invalid_dataset(dataset, tmp_path):
    """An entry without its length: inspect_data.py exits 1 and still writes its JSON report, naming it."""
    path, _ = dataset
    copy = tmp_path / "copy"
    shutil.copytree(path, copy)
    metadata = json.loads((copy / "metadata.json").read_text())
    metadata["episodes"][0].pop("length")
    (copy / "metadata.json").write_text(json.dumps(metadata))
    report = tmp_path / "report.json"
    result = subprocess.run([sys.executable, str(ROOT / "experiments" / "inspect_data.py"), "--data", str(copy), "--json",
                             str(report)], capture_output=True, text=True)
    written = json.loads(report.read_text())
    assert result.returncode == 1 and written["valid"] is False and "episodes[0]" in written["error"]


def test_round_trip_and_stats(dataset):
    path, episodes = dataset
    back = list(iter_episodes(path))
    for original, read in zip(episodes, back):
        np.testing.assert_array_equal(read["wrist_rgb"], original["wrist_rgb"])
        np.testing.assert_array_equal(read["actions"], original["actions"])
        np.testing.assert_allclose(read["privileged_tool_pos"], original["privileged"]["tool_pos"], rtol=1e-6)
    stats = json.loads((path / "stats.json").read_text())
    actions = np.concatenate([e["actions"] for e in episodes]).astype(np.float64)
    np.testing.assert_allclose(stats["actions"]["mean"], actions.mean(0), atol=1e-9)
    np.testing.assert_allclose(stats["actions"]["std"], actions.std(0), atol=1e-7)
    np.testing.assert_allclose(stats["actions"]["max_abs"], np.abs(actions).max(0), atol=1e-9)
    # The Normaliser: actions per dimension; the 15 tactile axes one scale, the RMS of their stds (closed form).
    normaliser = Normaliser.from_stats(stats)
    tactile = np.concatenate([e["tactile"] for e in episodes]).astype(np.float64)
    np.testing.assert_allclose(normaliser.action_std, actions.std(0), rtol=1e-5)
    np.testing.assert_allclose(normaliser.tactile_std, np.full(15, np.sqrt(np.mean(tactile.var(0)))), rtol=1e-5)
    np.testing.assert_allclose(normaliser.tactile(tactile[:3]), (tactile[:3] - tactile.mean(0)) /
                               normaliser.tactile_std, rtol=1e-4, atol=1e-5)
    back = Normaliser.from_stats(normaliser.to_stats())  # an export's statistics rebuild the same normaliser
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(normaliser)):
        np.testing.assert_allclose(a, b, rtol=1e-6)


def _rewrite(path, name, **changes):
    """Rewrites one episode file with fields replaced (None deletes)."""
    with np.load(path / name) as data:
        arrays = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            del arrays[key]
        else:
            arrays[key] = value
    np.savez_compressed(path / name, **arrays)


@pytest.mark.parametrize("change, message", [
    ({"tactile": None}, r"episode_00001\.npz: missing field\(s\) \['tactile'\]"),
    ({"actions": np.zeros((3, 5), np.float64)}, r"episode_00001\.npz: field 'actions' has dtype float64"),
    ({"wrist_rgb": np.zeros((3, SIZE, SIZE + 1, 3), np.uint8)}, r"episode_00001\.npz: field 'wrist_rgb' has shape"),
    ({"tactile": np.full((3, TACTILE), np.nan, np.float32)}, r"episode_00001\.npz: field 'tactile' holds NaN"),
    ({"actions": np.zeros((4, 5), np.float32)},
     r"episode_00001\.npz: field 'actions' has shape \(4, 5\) in its header, expected \(3, 5\) \(T = 3"),
    ({"actions": np.full((3, 5), 0.5, np.float32)}, r"field 'actions' step 0 dx = 0\.5 is outside the declared"),
    ({"wrist_seg": np.full((3, SIZE, SIZE), 7, np.uint8)}, r"field 'wrist_seg' holds class 7; the mask declares 5"),
    ({"tactile": np.full((3, TACTILE), 2e5, np.float32)}, r"field 'tactile' reads 2e\+05 µT, beyond any skin"),
    ({"privileged_x": np.zeros((3, 2000), np.float32)}, r"extra field 'privileged_x' is float32 \(3, 2000\)"),
    ({"privileged_x": np.zeros((2,), np.float32)}, r"extra field 'privileged_x' is float32 \(2,\); extra fields"),
])
def test_bad_episode_is_named(dataset, tmp_path, change, message):
    import shutil

    path = tmp_path / "copy"
    shutil.copytree(dataset[0], path)
    _rewrite(path, "episode_00001.npz", **change)
    with pytest.raises(DatasetError, match=message):
        load_dataset(path)


def write_npz_bomb(path, arrays: dict, bomb: str) -> None:
    """Writes `arrays` to the .npz at `path`, member `bomb` a decompression bomb: its header declares the
    array's shape and dtype, and 8 MB of zeros follow (8 kB compressed)."""
    import io
    import zipfile

    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, np.lib.format.header_data_from_array_1_0(arrays[bomb]))
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for key, value in arrays.items():
            if key == bomb:
                archive.writestr(f"{key}.npy", header.getvalue() + bytes(8 << 20))
            else:
                buffer = io.BytesIO()
                np.save(buffer, value)
                archive.writestr(f"{key}.npy", buffer.getvalue())


def test_a_member_that_inflates_past_its_header_is_refused_unread(dataset, tmp_path):
    """A decompression bomb: 'actions.npy' declares (3, 5) float32 in its header and holds 8 MB of zeros
    behind it. Refused from the zip directory and the header, before decompression."""
    import shutil

    path = tmp_path / "copy"
    shutil.copytree(dataset[0], path)
    name = path / "episode_00001.npz"
    with np.load(name) as data:
        arrays = {k: data[k] for k in data.files}
    write_npz_bomb(name, arrays, "actions")
    with pytest.raises(DatasetError, match=r"episode_00001\.npz: member 'actions\.npy' inflates to 8388736 bytes, "
                                           r"its header declares 60"):
        load_dataset(path)


def test_truncated_file_and_bad_metadata_are_named(dataset, tmp_path):
    import shutil

    path = tmp_path / "copy"
    shutil.copytree(dataset[0], path)
    (path / "episode_00002.npz").write_bytes((path / "episode_00002.npz").read_bytes()[:500])
    with pytest.raises(DatasetError, match=r"episode_00002\.npz: unreadable or truncated"):
        load_dataset(path)
    metadata = json.loads((path / "metadata.json").read_text())
    del metadata["control_hz"]
    (path / "metadata.json").write_text(json.dumps(metadata))
    with pytest.raises(DatasetError, match=r"metadata\.json: missing key\(s\) \['control_hz'\]"):
        read_metadata(path)
    with pytest.raises(DatasetError, match="no episodes"):
        DatasetWriter(tmp_path / "empty", synthetic_metadata()).close()


def test_loader_chunks_history_and_padding(dataset):
    path, episodes = dataset
    chunk, history = 10, 3
    data = load_dataset(path, chunk=chunk, history=history)
    assert data.num_steps == 22
    arrays = data.arrays
    # Reference: a plain loop over episodes and steps.
    row = 0
    for episode in episodes:
        length = len(episode["actions"])
        for t in range(length):
            for i in range(chunk):
                expected = episode["actions"][min(t + i, length - 1)].copy()
                if t + i >= length:
                    expected[:4] = 0.0  # relative dims stay still, the gripper keeps its last command
                np.testing.assert_array_equal(arrays.action_chunks[row, i], expected)
                assert arrays.chunk_valid[row, i] == (t + i < length)
            past = [row - t + max(t - k, 0) for k in range(history - 1, -1, -1)]
            np.testing.assert_array_equal(arrays.history_index[row], past)
            row += 1
    relevant = np.isin(np.concatenate([e["wrist_seg"] for e in episodes]), [1, 2, 3])
    np.testing.assert_array_equal(arrays.relevance, relevant)


def test_sample_batch_jit(dataset):
    data = load_dataset(dataset[0], chunk=4, history=2)
    arrays = jax.device_put(data.arrays)
    batch = jax.jit(sample_batch, static_argnums=2)(jax.random.PRNGKey(0), arrays, 16)
    assert batch["wrist_rgb"].shape == (16, 2, SIZE, SIZE, 3) and batch["wrist_rgb"].dtype == jnp.uint8
    assert batch["tactile"].shape == (16, 2, TACTILE) and batch["actions"].shape == (16, 4, 5)
    # Each sample's last history entry and chunk come from the same row.
    rows = jax.random.randint(jax.random.PRNGKey(0), (16,), 0, data.num_steps)
    np.testing.assert_array_equal(batch["tactile"][:, -1], data.arrays.tactile[np.asarray(rows)])
    resized = load_dataset(dataset[0], image_size=4)
    assert resized.wrist_rgb.shape[1:] == (4, 4, 3) and resized.relevance.shape[1:] == (4, 4)


def _integrate(pose: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Reference: one relative EE-frame move of a world pose (x, y, z, yaw), as a rotation matrix."""
    c, s = np.cos(pose[3]), np.sin(pose[3])
    rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return np.concatenate([pose[:3] + rotation @ action[:3], [pose[3] + action[3]]])


def test_five_30hz_deltas_compose_to_the_6hz_delta():
    rng = np.random.default_rng(3)
    relative = np.array([True] * 4 + [False])
    for _ in range(20):
        actions = np.concatenate([rng.uniform(-0.002, 0.002, (5, 3)), rng.uniform(-0.3, 0.3, (5, 1)),
                                  rng.uniform(0, 1, (5, 1))], axis=1)
        start = np.concatenate([rng.uniform(-0.1, 0.1, 3), rng.uniform(-np.pi, np.pi, 1)])
        sequential = start
        for action in actions:
            sequential = _integrate(sequential, action)
        composed = compose_actions(actions, relative)
        np.testing.assert_allclose(_integrate(start, composed), sequential, atol=1e-12)
        assert composed[4] == actions[-1, 4]


def test_subsampled_demo_replays_within_1mm(expert_runs, tmp_path):
    """Expert demos at 30 Hz -> dataset -> 6 Hz dataset -> open-loop replay at 6 Hz from the same resets."""
    run = expert_runs("usb")
    writer = DatasetWriter(tmp_path / "raw", sim_metadata(run.env, "in_domain"))
    for episode in run.episodes:
        writer.add(episode_from_rollout(episode, EXPERT_HZ))
    writer.close()
    subsample_dataset(tmp_path / "raw", tmp_path / "six", 6.0)
    episodes = list(iter_episodes(tmp_path / "six"))
    assert read_metadata(tmp_path / "six")["control_hz"] == 6.0

    env = registry.load("usb", dataclasses.replace(run.env.config, control_hz=6.0), EXPERT_WORLDS)
    batched = Batched(env)
    keys = jax.random.split(jax.random.split(run.key)[0], EXPERT_WORLDS)  # the rollout's reset keys
    steps = max(len(e["actions"]) for e in episodes)
    actions = np.zeros((steps, EXPERT_WORLDS, env.action_size), np.float32)
    for world, episode in enumerate(episodes):
        actions[: len(episode["actions"]), world] = episode["actions"]

    @jax.jit
    def replay(keys, actions):
        state = jax.vmap(env.reset)(keys)
        start = state.obs["privileged"]["tool_pos"]

        def body(state, action):
            state = jax.vmap(env.step)(state, action)
            return state, state.obs["privileged"]["tool_pos"]

        _, tool = jax.lax.scan(body, state, actions)
        return start, tool

    start, tool = jax.device_get(replay(keys, actions))
    # Compared in free space, up to the last 6 Hz step whose demonstrated tool point is still 5 mm or more
    # above the port's entrance: the composed actions must retrace the path there. At the rim the world binds
    # (0.4 mm of clearance), so where an open-loop replay lands decides whether it goes in; that is contact,
    # not rate conversion.
    entrance = run.env.task.depth + np.asarray(run.episodes[0]["privileged"]["goal_pos"][0])[2]
    for world, (original, episode) in enumerate(zip(run.episodes, episodes)):
        np.testing.assert_allclose(start[world], original["privileged"]["tool_pos"][0], atol=1e-6)
        above = np.flatnonzero(episode["privileged_tool_pos"][:, 2] >= entrance + 0.005)
        last = int(above[-1])
        assert last >= 5, f"world {world}: only {last} steps in free space"
        error = np.linalg.norm(tool[last - 1, world] - episode["privileged_tool_pos"][last])
        assert error < 1e-3, f"world {world}: replay is {error * 1e3:.2f} mm from the demonstration at step {last}"


def test_metadata_action_limits_must_be_finite_and_ordered():
    from vital_jax.data.format import validate_metadata

    good = {**synthetic_metadata(), "format_version": 2, "episodes": []}
    validate_metadata(good, "m")
    for low, high in (([0.02] * 5, [0.01] * 5), ([-np.inf] * 5, [0.01] * 5)):
        with pytest.raises(DatasetError, match="action_low / action_high must be finite with low <= high"):
            validate_metadata({**good, "action_low": low, "action_high": high}, "m")


def _fuzz_paths(node, prefix=()):
    """Every path (tuple of keys / indices) into a JSON document."""
    yield prefix
    children = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in children:
        yield from _fuzz_paths(value, prefix + (key,))


FUZZ_VALUES = [None, -1, 0, 1, 2.5, -1e308, 1e308, float("nan"), float("inf"), "", "../x.npz", "/abs.npz", "x",
               [], [1], ["a", "b"], {}, {"a": 1}, True, False, list(range(50))]


def fuzz_document(document, rng, mutations: int = 2):
    """A copy of a JSON `document` with up to `mutations` random edits: a key deleted, or a value anywhere
    replaced by one of FUZZ_VALUES (wrong types, NaN, infinities, paths that escape, empty containers)."""
    import copy

    document = copy.deepcopy(document)
    for _ in range(rng.integers(1, mutations + 1)):
        targets = [p for p in _fuzz_paths(document) if p]
        target = targets[rng.integers(len(targets))]
        parent = document
        for key in target[:-1]:
            parent = parent[key]
        if isinstance(parent, dict) and rng.random() < 0.25:
            del parent[target[-1]]
        else:
            parent[target[-1]] = copy.deepcopy(FUZZ_VALUES[rng.integers(len(FUZZ_VALUES))])
    return document


def test_fuzzed_metadata_is_accepted_or_refused_with_the_datasets_own_error():
    """3000 random edits of a valid metadata.json: each is accepted or raises DatasetError, never a raw
    KeyError, TypeError, AttributeError or ValueError from inside the validator."""
    from vital_jax.data.format import FORMAT_VERSION, validate_metadata

    valid = {**synthetic_metadata(), "format_version": FORMAT_VERSION,
             "episodes": [{"file": "episode_00000.npz", "length": 3, "success": True}]}
    validate_metadata(valid, "valid")
    rng = np.random.default_rng(0)
    refused = 0
    for _ in range(3000):
        document = fuzz_document(valid, rng)
        try:
            validate_metadata(document, "fuzz")
        except DatasetError:
            refused += 1
        except Exception as error:  # noqa: BLE001 (the point of the test)
            pytest.fail(f"{type(error).__name__}: {error} for {document}")
    assert refused > 2000  # most edits break the document, and are caught


def read_events(directory):
    """Every event of the TFRecord files under `directory`, read by hand (uint64 length, its masked CRC, the
    Event protobuf, its masked CRC): an independent reader of what tensorboardX wrote."""
    import struct

    from tensorboardX.proto.event_pb2 import Event

    events = []
    for path in sorted(Path(directory).glob("events.out.tfevents.*")):
        data = path.read_bytes()
        offset = 0
        while offset < len(data):
            (length,) = struct.unpack("<Q", data[offset: offset + 8])
            events.append(Event.FromString(data[offset + 12: offset + 12 + length]))
            offset += 12 + length + 4
    return events


def test_metrics_log_writes_jsonl_and_tensorboard_and_resumes_at_a_checkpoint(tmp_path):
    from vital_jax.runs import MetricsLog

    with MetricsLog(tmp_path, "step") as log:
        for step in (1, 2, 3, 4):
            log.write({"step": step, "loss": 1.0 / step, "done": True, "name": "x"})
    with MetricsLog(tmp_path, "step", last=2) as log:  # resumed from the checkpoint at step 2
        log.write({"step": 3, "loss": 0.5})
    records = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [(r["step"], r["loss"]) for r in records] == [(1, 1.0), (2, 0.5), (3, 0.5)]
    events = read_events(tmp_path / "tensorboard")
    scalars = [(e.step, v.tag, v.simple_value) for e in events for v in e.summary.value]
    assert {tag for _, tag, _ in scalars} == {"loss", "loss/x"}  # booleans, strings not scalars; strings tag
    purge = [i for i, e in enumerate(events) if e.HasField("session_log") and e.session_log.status == 1]
    assert len(purge) == 1 and events[purge[0]].step == 3
    before = [(s, round(v, 6)) for s, _, v in scalars[:4]]
    after = [(e.step, v.simple_value) for e in events[purge[0]:] for v in e.summary.value]
    assert before == [(1, 1.0), (2, 0.5), (3, 0.333333), (4, 0.25)] and after == [(3, 0.5)]
    with MetricsLog(tmp_path / "other", "step", write=False) as log:
        log.write({"step": 1, "loss": 1.0})
    assert not (tmp_path / "other").exists()


class FakeWandb:
    """Records what MetricsLog asks of `wandb` (the real one is an optional extra, checked once by hand: README)."""

    def __init__(self):
        self.runs = []

    def init(self, **kwargs):
        run = types.SimpleNamespace(kwargs=kwargs, metrics=[], logged=[], finished=False)
        run.define_metric = lambda name, step_metric=None: run.metrics.append((name, step_metric))
        run.log = run.logged.append
        run.finish = lambda: setattr(run, "finished", True)
        self.runs.append(run)
        return run


def test_metrics_log_goes_to_wandb_only_when_asked_and_resumes_the_same_run(tmp_path, monkeypatch):
    from vital_jax.runs import MetricsLog

    fake = FakeWandb()
    monkeypatch.setitem(sys.modules, "wandb", fake)
    (tmp_path / "config.json").write_text(json.dumps({"bc": {"seed": 3}}))
    monkeypatch.delenv("VITAL_WANDB", raising=False)
    with MetricsLog(tmp_path, "step") as log:
        log.write({"step": 1, "loss": 1.0})
    assert fake.runs == [] and not (tmp_path / "wandb_id").exists()
    monkeypatch.setenv("VITAL_WANDB", "offline")
    for last in (0, 1):  # a run, then its resume from the checkpoint at step 1
        with MetricsLog(tmp_path, "step", last=last) as log:
            log.write({"step": 2, "loss": 0.5, "setting": "scene", "done": True})
    first, resumed = fake.runs
    assert first.kwargs["id"] == resumed.kwargs["id"] == (tmp_path / "wandb_id").read_text().strip()
    assert first.kwargs["mode"] == "offline" and first.kwargs["dir"] == str(tmp_path)
    assert first.kwargs["config"] == {"bc": {"seed": 3}} and first.kwargs["name"] == tmp_path.name
    assert first.metrics == [("step", None), ("*", "step")] and first.finished and resumed.finished
    assert first.logged == [{"step": 2, "loss/scene": 0.5}]  # the TensorBoard tags; no booleans or strings
    monkeypatch.setenv("VITAL_WANDB", "yes")
    with pytest.raises(ValueError, match="VITAL_WANDB='yes'"):
        MetricsLog(tmp_path, "step", last=2)
    monkeypatch.setenv("VITAL_WANDB", "offline")
    monkeypatch.setitem(sys.modules, "wandb", None)  # not installed
    with pytest.raises(RuntimeError, match="wandb is not installed"):
        MetricsLog(tmp_path, "step", last=2)
