"""The deploy bridge: export -> load -> act against the simulator evaluation's actor, the safety checks, the
adapters (the AnySkin protocol over a pseudo-terminal, the xArm SDK's units), and the robot loop on fake
hardware for a full episode. One tiny trained run and one loaded Policy are shared by the whole module."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
import tty
import types
from pathlib import Path
from types import SimpleNamespace

import cv2
import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

from test_data import synthetic_episode, synthetic_metadata, write_npz_bomb
from vital_jax import config as config_io
from vital_jax import spaces
from vital_jax.agents import bc, residual
from vital_jax.data import DatasetWriter, load_dataset
from vital_jax.deploy import (BadObservation, ExportError, NotCalibrated, Policy, SafetyConfig, SafetyStop,
                              StaleSensor, UnsafeInput, tactile_magnitude)
from vital_jax.deploy.aot import export_act
from vital_jax.deploy.export import ResidualPart, export_policy, export_run
from vital_jax.deploy.fakes import AnySkinDevice, FakeArm, FakeCamera, FakeClock
from vital_jax.deploy.format import FORMAT_VERSION, flatten_params, read_policy_json
from vital_jax.deploy.onnx_act import export_onnx_act
from vital_jax.deploy.hardware import AdapterTimeout, AnySkin, OpenCVCamera, XArm
from vital_jax.deploy.loop import LoopConfig, Terminated, read_log, run_episode
from vital_jax.envs import tactile as sim_tactile
from vital_jax.data import Normaliser
from vital_jax.policy.residual import make_frozen, residual_actor
from vital_jax.policy.visuotactile import bc_actor, bc_chunk
from vital_jax.train import train_bc

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import run_robot  # noqa: E402

SIZE = 16  # the tiny policy's training resolution; the dataset's frames are 8 px and resized by the loader
STEPS = 8
# Integer baseline and deltas in 1/256 µT: raw = delta + baseline and raw - baseline are exact in float32.
BASELINE = (np.arange(15) * 10.0 - 70.0).astype(np.float32)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A ViSk run trained for 2 updates on a synthetic 6 Hz dataset, and its export."""
    root = tmp_path_factory.mktemp("deploy")
    writer = DatasetWriter(root / "data", {**synthetic_metadata(), "control_hz": 6.0})
    rng = np.random.default_rng(3)
    for length in (9, 7):
        writer.add(synthetic_episode(rng, length))
    writer.close()
    config = bc.bc_preset("cpu", "visk", action_dim=5)
    model = dataclasses.replace(config.model, image_size=SIZE, encoder_width=4, stage_sizes=(1, 1), hidden=16,
                                layers=1, heads=2, transformer_width=16, chunk=4)
    config = dataclasses.replace(config, model=model, batch_size=4, iterations=2, log_every=1, checkpoint_every=2,
                                 eval_every=0)
    train_bc(config, "pick", root / "data", root / "run", eval_settings=())
    export_run(root / "run", root / "export")
    return SimpleNamespace(root=root, data=root / "data", dir=root / "run", export=root / "export")


@pytest.fixture(scope="module")
def policy(run):
    return Policy.load(run.export)


def simulator_actions(actor, params, frames, deltas, low, high) -> np.ndarray:
    """The actions (T, A) of a simulator actor `(act, init_policy)` over an episode, its touch memory kept as the
    env keeps it (`spaces.touch_memory_update` from the executed actions: clipped to [low, high])."""
    act, init_policy = actor
    act, state, actions = jax.jit(act), init_policy(None), []
    touch, executed = np.zeros(spaces.TOUCH_MEMORY_DIM, np.float32), np.zeros(len(low), np.float32)
    for frame, delta in zip(frames, deltas):
        touch = spaces.touch_memory_update(touch, delta, executed)
        action, state = act(params, {"wrist_rgb": frame, "tactile": delta, "touch": touch}, state)
        actions.append(np.asarray(action))
        executed = np.clip(actions[-1], low, high)
    return np.stack(actions)


@pytest.fixture(scope="module")
def episode(run, policy):
    """STEPS observations (frames at the training size, baseline-subtracted tactile, touching the skin from the
    fourth step on) and the simulator evaluation actor's actions for them, from the run's checkpoint."""
    data = load_dataset(run.data, chunk=4, image_size=SIZE)
    frames = data.wrist_rgb[:STEPS]
    deltas = (np.round(data.arrays.tactile[:STEPS] * 256) / 256).astype(np.float32)
    deltas[3:, 4] += 2 * spaces.TOUCH_UT  # a touch: the touch memory starts counting the moves
    config, params, normaliser, _ = bc.load(run.dir)
    actions = simulator_actions(bc_actor(config), (params, normaliser), frames, deltas, policy.action_low,
                                policy.action_high)
    return SimpleNamespace(frames=frames, deltas=deltas, actions=actions, params=params)


def calibrate(policy: Policy, baseline: np.ndarray = BASELINE) -> None:
    """reset(), then 5 distinct readings whose per-axis median is `baseline`."""
    policy.reset()
    for offset in (-2.0, 1.0, 0.0, 2.0, -1.0):
        assert policy.calibrate(baseline + np.float32(offset)) == (offset == -1.0)


def test_act_equals_the_simulator_evaluation_actor(policy, episode):
    """The default runtime on this CPU, the export's ONNX graph (vital_jax.deploy.onnx_act, run by onnxruntime),
    acts as the simulator's JAX actor does, to 1e-5 (another convolution and matmul library: not bit for bit)."""
    assert policy.runtime == "onnx"
    calibrate(policy)
    np.testing.assert_array_equal(policy.baseline, BASELINE)
    got = np.stack([policy.act(f, d + BASELINE) for f, d in zip(episode.frames, episode.deltas)])
    assert got.dtype == np.float32 and got.shape == (STEPS, 5)
    np.testing.assert_allclose(got, np.clip(episode.actions, policy.action_low, policy.action_high), atol=1e-5)
    assert not np.allclose(got[0], got[1])
    # Any resolution: each frame 2x upscaled, with 5 extra columns on each side, crops and resizes back exactly.
    rng = np.random.default_rng(0)
    calibrate(policy)
    for frame, delta, expected in zip(episode.frames, episode.deltas, got):
        big = np.repeat(np.repeat(frame, 2, axis=0), 2, axis=1)
        pad = rng.integers(0, 256, (2 * SIZE, 5, 3), dtype=np.uint8)
        np.testing.assert_array_equal(policy.act(np.concatenate([pad, big, pad], axis=1), delta + BASELINE), expected)


def test_a_cropped_policy_acts_on_the_square_of_the_frame_it_was_trained_on(run, episode, tmp_path):
    """An export whose policy saw `EnvConfig.wrist_crop` = (0.5, 0.125) (its policy.json's crop) acts on a
    camera frame as the uncropped export acts on that frame's square of half the side, an eighth of it below
    the centre: here each training frame 2x upscaled into rows 1.5-3.5 and columns 1-3 (in SIZE units) of a
    4 SIZE square of noise, with 5 more noise columns on each side. An export that says nothing has the whole
    frame; a crop outside the frame is refused at load, naming the field."""
    assert read_policy_json(run.export)["observation"]["wrist_rgb"]["crop"] == [1.0, 0.0]
    cropped = tmp_path / "cropped"
    shutil.copytree(run.export, cropped)
    spec = read_policy_json(cropped)
    spec["observation"]["wrist_rgb"]["crop"] = [0.5, 0.125]
    (cropped / "policy.json").write_text(json.dumps(spec))
    policy = Policy.load(cropped)
    expected = np.clip(episode.actions, policy.action_low, policy.action_high)
    rng = np.random.default_rng(1)
    calibrate(policy)
    for frame, delta, want in zip(episode.frames, episode.deltas, expected):
        canvas = rng.integers(0, 256, (4 * SIZE, 4 * SIZE + 10, 3), dtype=np.uint8)
        canvas[SIZE * 3 // 2: SIZE * 7 // 2, 5 + SIZE: 5 + 3 * SIZE] = np.repeat(np.repeat(frame, 2, 0), 2, 1)
        np.testing.assert_allclose(policy.act(canvas, delta + BASELINE), want, atol=1e-5)
    with pytest.raises(BadObservation, match="smaller"):  # the crop must still hold the training size
        policy.act(np.zeros((2 * SIZE - 1, 2 * SIZE - 1, 3), np.uint8), BASELINE)
    spec["observation"]["wrist_rgb"]["crop"] = [0.5, 0.4]
    (cropped / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(ExportError, match="crop"):
        Policy.load(cropped)


def test_the_onnx_normalisation_equations_equal_flax():
    """The ONNX export traces flax's GroupNorm and LayerNorm as one equation each (written as ONNX
    InstanceNormalization / LayerNormalization); those equations, jit-compiled by JAX (their lowering is the
    ONNX graph's arithmetic), equal flax's layers on inputs far from zero mean, where the two ways of taking
    the variance differ most."""
    from flax import linen as nn
    from vital_jax.deploy.onnx_act import _norm_as_one_equation
    from vital_jax.models.resnet import group_norm

    rng = np.random.default_rng(0)
    x = (3.0 * rng.standard_normal((2, 4, 4, 16)) + 5.0).astype(np.float32)
    for module, primitive in ((group_norm(16), "onnx_group_norm"), (nn.LayerNorm(), "onnx_layer_norm")):
        params = {"params": {"scale": rng.standard_normal(16).astype(np.float32),
                             "bias": rng.standard_normal(16).astype(np.float32)}}
        with nn.intercept_methods(_norm_as_one_equation):
            traced = jax.make_jaxpr(lambda p, x: module.apply(p, x))(params, x)
        assert [e.primitive.name for e in traced.jaxpr.eqns] == [primitive]
        got = jax.jit(jax.extend.core.jaxpr_as_fun(traced))(*jax.tree.leaves((params, x)))[0]
        np.testing.assert_allclose(got, jax.jit(module.apply)(params, x), atol=1e-5)


def test_jax_export_act_equals_the_simulator_evaluation_actor(run, policy, episode):
    """The export's jax.export artefact (vital_jax.deploy.aot: XLA, as the simulator) acts as the simulator's
    actor to 1e-6."""
    aot = Policy.load(run.export, runtime="jax.export")
    assert aot.runtime == "jax.export"
    calibrate(aot)
    got = np.stack([aot.act(f, d + BASELINE) for f, d in zip(episode.frames, episode.deltas)])
    np.testing.assert_allclose(got, np.clip(episode.actions, policy.action_low, policy.action_high), atol=1e-6)


def test_the_actors_act_as_the_config_ensembles(run, policy, episode):
    """The BC actor and the residual RL's base follow BCConfig.ensemble: off (the cpu preset), the newest
    chunk's first action (a reference actor built from bc_chunk alone); on, the temporal ensemble, which
    differs once there are two predictions to average."""
    config, params, normaliser, _ = bc.load(run.dir)
    assert not config.ensemble
    low, high = policy.action_low, policy.action_high  # the fixture's executed moves

    def newest(params, obs, state):
        return bc_chunk(config, *params, obs)[0], state

    def actions(actor, actor_params):
        return simulator_actions(actor, actor_params, episode.frames, episode.deltas, low, high)

    first = actions((newest, lambda rng: None), (params, normaliser))
    np.testing.assert_allclose(episode.actions, first, atol=1e-6)  # the fixture's: bc_actor(config)
    ensembled = actions(bc_actor(dataclasses.replace(config, ensemble=True)), (params, normaliser))
    np.testing.assert_allclose(ensembled[0], first[0], atol=1e-6)
    assert not np.allclose(ensembled[1:], first[1:], atol=1e-4)
    rl_config = dataclasses.replace(residual.rl_preset("cpu", "vital"), actor_hidden=(8,), critic_hidden=(8, 8))
    zero = residual.init(jax.random.PRNGKey(5), rl_config, 2 * config.model.hidden, config.model.action_dim).actor
    frozen = make_frozen(config, rl_config, params, normaliser)  # a fresh residual is zero: the base acts
    np.testing.assert_allclose(actions(residual_actor(config), (zero, frozen)), first, atol=1e-5)
    # Another seed of the same configs is the same program: the same actor functions and a Frozen of the same
    # static structure (a jit traces once for both); another value of a real field is another program.
    seeded = [dataclasses.replace(c, seed=7) for c in (config, rl_config)]
    assert jax.tree.structure(make_frozen(*seeded, params, normaliser)) == jax.tree.structure(frozen)
    assert residual_actor(seeded[0]) is residual_actor(config) and bc_actor(seeded[0]) is bc_actor(config)
    other = dataclasses.replace(rl_config, actor_lr=3e-4)
    assert jax.tree.structure(make_frozen(config, other, params, normaliser)) != jax.tree.structure(frozen)
    assert bc_actor(dataclasses.replace(config, ensemble=True)) is not bc_actor(config)


def test_baseline_is_the_simulators_median(policy):
    readings = np.random.default_rng(1).normal(0, 50, (5, 15)).astype(np.float32)
    policy.reset()
    assert [policy.calibrate(r) for r in readings] == [False] * 4 + [True]
    np.testing.assert_array_equal(policy.baseline, np.asarray(sim_tactile.baseline(jnp.asarray(readings))))
    with pytest.raises(RuntimeError, match="already set"):
        policy.calibrate(readings[0])


def test_export_describes_itself(run, episode):
    spec = json.loads((run.export / "policy.json").read_text())
    record = json.loads((run.dir / "config.json").read_text())
    assert (spec["format_version"], spec["task"], spec["method"], spec["control_hz"]) == (FORMAT_VERSION, "pick",
                                                                                           "visk", 6.0)
    assert spec["bc"] == record["bc"] and spec["chunk"] == 4 and spec["ensemble"] == {"enabled": False, "m": 0.01}
    assert spec["observation"]["wrist_rgb"]["shape"] == [SIZE, SIZE, 3]
    assert (spec["observation"]["tactile"]["dim"], spec["observation"]["tactile"]["baseline_readings"]) == (15, 5)
    assert spec["observation"]["touch"]["used_by_policy"] and spec["observation"]["touch"]["dim"] == 4
    assert spec["action"]["names"] == record["dataset"]["action_names"]
    assert (spec["action"]["low"], spec["action"]["high"]) == (record["dataset"]["action_low"],
                                                              record["dataset"]["action_high"])
    stats = json.loads((run.dir / "stats.json").read_text())
    assert spec["normalisation"] == Normaliser.from_stats(stats).to_stats()  # the checkpoint's: the dataset's
    np.testing.assert_allclose(spec["normalisation"]["actions"]["mean"], stats["actions"]["mean"], rtol=1e-6)
    assert "residual" not in spec and spec["source"]["checkpoint_step"] == 2
    with np.load(run.export / "base_params.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    expected = flatten_params(episode.params)
    assert sorted(arrays) == sorted(expected)
    for name, value in expected.items():
        np.testing.assert_array_equal(arrays[name], value)


def test_residual_export_acts_like_the_simulator_actor(run, policy, episode, tmp_path):
    """An RL export (BC base + residual actor) loads and acts as `residual_actor` does in evaluation."""
    rl_config = dataclasses.replace(residual.rl_preset("cpu", "vital"), actor_hidden=(8,), critic_hidden=(8, 8))
    config, _, normaliser, _ = bc.load(run.dir)
    stats = json.loads((run.dir / "stats.json").read_text())
    actor = residual.init(jax.random.PRNGKey(5), rl_config, 2 * config.model.hidden, config.model.action_dim).actor
    actor = jax.tree.map(lambda x: x + 0.3, actor)  # a fresh residual is zero; this one moves the action
    frozen = make_frozen(config, rl_config, episode.params, normaliser)
    export_policy(tmp_path, config, episode.params, normaliser, policy.spec["action"], "pick",
                  ResidualPart(config_io.to_dict(rl_config), actor, np.asarray(frozen.offset_scale)))
    spec = json.loads((tmp_path / "policy.json").read_text())
    assert spec["parameters"] == {"base": "base_params.npz", "residual": "residual_params.npz",
                                  "act": "act.jaxexport", "act_onnx": "act.onnx"}
    np.testing.assert_allclose(spec["residual"]["offset_scale"], 0.2 * np.asarray(stats["actions"]["max_abs"]),
                               rtol=1e-6)
    expected = simulator_actions(residual_actor(config), (actor, frozen), episode.frames, episode.deltas,
                                 policy.action_low, policy.action_high)
    for runtime, atol in (("jax.export", 1e-6), ("onnx", 1e-5)):
        loaded = Policy.load(tmp_path, runtime=runtime)
        calibrate(loaded)
        got = np.stack([loaded.act(f, d + BASELINE) for f, d in zip(episode.frames, episode.deltas)])
        np.testing.assert_allclose(got, np.clip(expected, loaded.action_low, loaded.action_high), atol=atol)
        assert not np.allclose(got, np.clip(episode.actions, loaded.action_low, loaded.action_high))  # offset acts


def _edited_copy(run, tmp_path, edit_spec=None, edit_arrays=None) -> Path:
    out = tmp_path / "edited"
    shutil.copytree(run.export, out)
    if edit_spec:
        spec = json.loads((out / "policy.json").read_text())
        edit_spec(spec)
        (out / "policy.json").write_text(json.dumps(spec))
    if edit_arrays:
        with np.load(out / "base_params.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        edit_arrays(arrays)
        np.savez(out / "base_params.npz", **arrays)
    return out


def _first_kernel(arrays: dict) -> str:
    return next(k for k in sorted(arrays) if k.endswith("kernel"))


@pytest.mark.parametrize("edit_spec, edit_arrays, match", [
    (lambda s: s.update(format_version=99), None, "format_version 99"),
    (lambda s: s["normalisation"]["tactile"].pop("std"), None, "missing field normalisation.tactile.std"),
    (lambda s: s.pop("action"), None, r"missing field\(s\) \['action'\]"),
    (lambda s: s["action"].update(low=[2.0] * 5), None, "low <= high"),
    (lambda s: s["action"].update(high=[float("inf")] * 5), None, "must be finite"),
    (lambda s: s["action"].update(low=[-0.2] * 5, high=[0.2] * 5), None, "exceed a physical step"),
    (lambda s: s.update(control_hz=0), None, r"control_hz must be in \(0, 30"),
    (lambda s: s.update(control_hz=60), None, "control_hz must be in"),
    (lambda s: s["observation"]["tactile"].update(baseline_readings=0), None, "baseline_readings must be"),
    (lambda s: s["parameters"].update(base="../other.npz"), None, "inside the export directory"),
    (lambda s: s["bc"]["model"].update(encoder_width=8), None, "needs float32"),
    (None, lambda a: a.update({_first_kernel(a): a[_first_kernel(a)][..., :1]}), "needs float32"),
    (None, lambda a: a.pop(_first_kernel(a)), "missing"),
    (None, lambda a: a[_first_kernel(a)].flat.__setitem__(0, np.nan), "NaN"),
])
def test_load_refuses_a_broken_export(run, tmp_path, edit_spec, edit_arrays, match):
    with pytest.raises(ExportError, match=match):
        Policy.load(_edited_copy(run, tmp_path, edit_spec, edit_arrays))


def test_load_refuses_a_parameter_bomb_unread(run, tmp_path):
    """A parameter file whose first kernel's member inflates past its header: refused from the headers."""
    out = _edited_copy(run, tmp_path)
    with np.load(out / "base_params.npz", allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    write_npz_bomb(out / "base_params.npz", arrays, _first_kernel(arrays))
    with pytest.raises(ExportError, match=r"base_params\.npz: unreadable .*inflates to 8388\d+ bytes"):
        Policy.load(out)


def test_fuzzed_policy_json_is_accepted_or_refused_with_the_exports_own_error(run, tmp_path):
    """1000 random edits of a real export's policy.json (test_data.fuzz_document): `read_policy_json`, the
    check `Policy.load` starts with, accepts each or raises ExportError, never a raw exception."""
    from test_data import fuzz_document
    from vital_jax.deploy.format import POLICY_JSON, read_policy_json

    valid = json.loads((run.export / POLICY_JSON).read_text())
    rng = np.random.default_rng(1)
    refused = 0
    for _ in range(1000):
        document = fuzz_document(valid, rng)
        (tmp_path / POLICY_JSON).write_text(json.dumps(document))
        try:
            read_policy_json(tmp_path)
        except ExportError:
            refused += 1
        except Exception as error:  # noqa: BLE001 (the point of the test)
            pytest.fail(f"{type(error).__name__}: {error} for {json.dumps(document)[:400]}")
    assert refused > 100


def test_load_refuses_an_artefact_that_is_not_this_policys(run, tmp_path):
    """The ahead-of-time `act` is checked before use: unreadable bytes, or one traced for another network."""
    out = _edited_copy(run, tmp_path)
    (out / "act.jaxexport").write_bytes(b"not flatbuffers")
    with pytest.raises(ExportError, match="not a readable jax.export artefact"):
        Policy.load(out, runtime="jax.export")
    observation = {"wrist_rgb": np.zeros((SIZE, SIZE, 3), np.uint8), "tactile": np.zeros(15, np.float32),
                   "touch": np.zeros(4, np.float32)}
    other, _ = export_act(lambda params, obs, state: (obs["tactile"][:5], state), {"w": np.zeros(3, np.float32)},
                          observation, {"buffer": np.zeros(2, np.float32)})  # another network's inputs
    (out / "act.jaxexport").write_bytes(other)
    with pytest.raises(ExportError, match="traced for"):
        Policy.load(out, runtime="jax.export")
    # The ONNX graph likewise; and a runtime the export lacks, or that does not exist, is refused by name.
    (out / "act.onnx").write_bytes(b"not protobuf")
    with pytest.raises(ExportError, match="not a readable ONNX artefact"):
        Policy.load(out)  # the default runtime here
    (out / "act.onnx").write_bytes(export_onnx_act(lambda params, obs, state: (obs["tactile"][:5] * params["w"][0],
                                                                               state),
                                                   {"w": np.zeros(3, np.float32)}, observation,
                                                   {"buffer": np.zeros(2, np.float32)}))
    with pytest.raises(ExportError, match=r"converted for 5 inputs, the policy has \d+; input 'params/0/params/"):
        Policy.load(out, runtime="onnx")
    spec = json.loads((out / "policy.json").read_text())
    del spec["parameters"]["act_onnx"]
    (out / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(ExportError, match="no onnx artefact .*parameters.act_onnx"):
        Policy.load(out, runtime="onnx")
    with pytest.raises(ValueError, match="runtime must be one of"):
        Policy.load(out, runtime="tflite")
    with pytest.raises(ValueError, match="threads must be a positive int and only goes with runtime 'onnx'"):
        Policy.load(out, runtime="jax.export", threads=1)


def test_bad_input_never_returns_an_action(policy, episode):
    rng = np.random.default_rng(2)

    def image():
        return rng.integers(0, 256, (SIZE + 4, SIZE, 3), dtype=np.uint8)

    reading = BASELINE + 1.0
    policy.reset()
    with pytest.raises(NotCalibrated, match="calibrate"):
        policy.act(image(), reading)
    calibrate(policy)
    cases = [
        (image().astype(np.float32) / 255, reading, "dtype uint8"),
        (image()[..., 0], reading, r"shape \(H, W, 3\)"),
        (np.concatenate([image(), image()[..., :1]], axis=-1), reading, r"shape \(H, W, 3\)"),
        (image()[:SIZE - 1], reading, "smaller than"),
        (image().tolist(), reading, "numpy array"),
        (image(), reading[:14], r"shape \(15,\)"),
        (image(), np.where(np.arange(15) == 3, np.nan, reading), r"NaN or Inf at index \[3\]"),
        (image(), np.where(np.arange(15) == 0, np.inf, reading), "NaN or Inf"),
        (image(), reading > 0, "real numbers"),
        (image(), reading.astype(np.complex64), "real numbers"),
        (image(), np.where(np.arange(15) == 0, 2e5, reading), "beyond the sensor's range"),
        (image(), None, "needs the tactile"),
    ]
    for bad_image, bad_tactile, match in cases:
        with pytest.raises(BadObservation, match=match) as raised:
            policy.act(bad_image, bad_tactile)
        assert isinstance(raised.value, (UnsafeInput, ValueError))
    # None of it reached the ensembling buffer: the first good observation acts as the episode's first.
    np.testing.assert_allclose(policy.act(episode.frames[0], episode.deltas[0] + BASELINE),
                               np.clip(episode.actions[0], policy.action_low, policy.action_high), atol=1e-6)


def test_a_frozen_sensor_stops(run, episode):
    strict = Policy.load(run.export, SafetyConfig(max_identical=3))
    calibrate(strict)
    frame = episode.frames[0]
    strict.act(frame, BASELINE + 5.0)  # (not one of the calibration's readings, which the window holds)
    strict.act(episode.frames[1], BASELINE + 5.0)
    with pytest.raises(StaleSensor, match="skin: 3 readings in a row repeat one of its last 8"):
        strict.act(episode.frames[2], BASELINE + 5.0)
    calibrate(strict)
    strict.act(frame, BASELINE + 5.0)
    strict.act(frame, BASELINE + 6.0)
    with pytest.raises(StaleSensor, match="camera"):
        strict.act(frame, BASELINE + 7.0)
    strict.reset()
    strict.calibrate(BASELINE)
    strict.calibrate(BASELINE)
    with pytest.raises(StaleSensor):
        strict.calibrate(BASELINE)
    # A camera that loops over two stale frames: every frame differs from the one before, yet it stops.
    calibrate(strict)
    strict.act(episode.frames[0], BASELINE + 11.0)
    strict.act(episode.frames[1], BASELINE + 12.0)
    strict.act(episode.frames[0], BASELINE + 13.0)
    with pytest.raises(StaleSensor, match="camera: 3 readings in a row"):
        strict.act(episode.frames[1], BASELINE + 14.0)


def test_contact_above_the_limit_stops(policy, episode):
    direction = np.random.default_rng(4).normal(size=15).astype(np.float32)
    direction /= np.linalg.norm(direction)
    assert math.isclose(tactile_magnitude(3 * direction), 3.0, rel_tol=1e-6)
    calibrate(policy)
    policy.act(episode.frames[0], BASELINE + 399.0 * direction)
    with pytest.raises(SafetyStop, match="tactile magnitude 401.0 µT exceeds the limit 400"):
        policy.act(episode.frames[1], BASELINE + 401.0 * direction)


def test_every_action_is_clipped_to_the_exported_limits(run, episode, tmp_path):
    limit = np.float32(1e-3)
    narrow = Policy.load(_edited_copy(run, tmp_path, lambda s: s["action"].update(low=[-1e-3] * 5, high=[1e-3] * 5)))
    calibrate(narrow)
    got = np.stack([narrow.act(f, d + BASELINE) for f, d in zip(episode.frames, episode.deltas)])
    assert np.all(np.abs(got) <= limit) and np.any(np.abs(got) == limit)
    # The touch memory counts the executed (clipped) moves, so the simulator actor runs with the same limits.
    config, params, normaliser, _ = bc.load(run.dir)
    expected = simulator_actions(bc_actor(config), (params, normaliser), episode.frames, episode.deltas,
                                 narrow.action_low, narrow.action_high)
    np.testing.assert_allclose(got, np.clip(expected, -limit, limit), atol=1e-6)


def test_anyskin_protocol_over_a_pseudo_terminal():
    rest = np.arange(15) * 10.0 - 70.0
    device = AnySkinDevice(rest=rest, noise_std=0.0)
    skin = AnySkin(device.port, timeout_s=0.5)
    try:
        reading = skin.read()  # decoded by the anyskin package's reader, the temperatures dropped
        assert reading.dtype == np.float32 and reading.shape == (15,)
        np.testing.assert_array_equal(reading, rest.astype(np.float32))
        device.press = np.full(15, 50.0)
        time.sleep(0.05)
        np.testing.assert_array_equal(skin.read(), (rest + 50.0).astype(np.float32))
    finally:
        skin.close()
        device.close()
    master, slave = os.openpty()  # a board that sends nothing
    tty.setraw(slave)
    silent = AnySkin(os.ttyname(slave), timeout_s=0.05)
    try:
        with pytest.raises(AdapterTimeout, match="no message within 0.05 s"):
            silent.read()
    finally:
        silent.close()
        os.close(master)
        os.close(slave)


def test_xarm_moves_in_mm_and_degrees_in_the_base_frame(monkeypatch):
    calls = []

    class XArmAPI:  # the SDK's interface, as the adapter uses it; every call succeeds (code 0)
        def __init__(self, ip, is_radian):
            assert is_radian is False
            self.last_used_position = [300.0, 0.0, 200.0, 180.0, 0.0, 90.0]  # mm, degrees: heading +y

        def __getattr__(self, name):
            return lambda *args, **kwargs: calls.append((name, args, kwargs)) or 0

    monkeypatch.setitem(sys.modules, "xarm", types.ModuleType("xarm"))
    monkeypatch.setitem(sys.modules, "xarm.wrapper", types.SimpleNamespace(XArmAPI=XArmAPI))
    arm = XArm("192.0.2.1", speed_mm_s=60.0)
    arm.move(np.array([0.01, 0.0, -0.002, 0.1, 1.0], np.float32))
    arm.stop()
    moves = [kwargs for name, _, kwargs in calls if name == "set_position"]
    assert len(moves) == 1 and moves[0]["relative"] is True and moves[0]["speed"] == 60.0
    # 1 cm forward in the heading frame of a tool at yaw 90° is +10 mm along the base y axis.
    np.testing.assert_allclose([moves[0][k] for k in ("x", "y", "z", "yaw")], [0.0, 10.0, -2.0, math.degrees(0.1)],
                               atol=1e-4)
    assert ("set_gripper_position", (0.0,), {"wait": False}) in calls  # 1 = closed = pulse 0
    assert calls[-1] == ("set_state", (4,), {})
    # A boundary is set on the controller (reduced mode, speed capped) before the arm is made ready.
    calls.clear()
    XArm("192.0.2.1", speed_mm_s=60.0, boundary_mm=(500, 200, 150, -150, 300, 50))
    names = [name for name, _, _ in calls]
    assert names.index("set_reduced_tcp_boundary") < names.index("set_reduced_mode") < names.index("set_state")
    assert ("set_reduced_tcp_boundary", ([500.0, 200.0, 150.0, -150.0, 300.0, 50.0],), {}) in calls
    assert ("set_reduced_max_tcp_speed", (60.0,), {}) in calls and ("set_fense_mode", (True,), {}) in calls
    for bad in ({"speed_mm_s": -5.0}, {"speed_mm_s": 1e4}, {"speed_mm_s": 60.0, "boundary_mm": (1, 2, 3, 4, 5, 6)}):
        with pytest.raises(ValueError, match="XArm"):
            XArm("192.0.2.1", **bad)


def test_opencv_camera_gives_rgb(tmp_path):
    path = str(tmp_path / "red.avi")
    writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 6.0, (32, 24))
    for _ in range(2):
        writer.write(np.full((24, 32, 3), (0, 0, 255), np.uint8))  # pure red, in OpenCV's BGR order
    writer.release()
    camera = OpenCVCamera(path)
    frame = camera.read()
    camera.close()
    assert frame.shape == (24, 32, 3) and frame.dtype == np.uint8
    assert frame[..., 0].mean() > 200 and frame[..., 2].mean() < 50


def test_robot_loop_runs_a_full_episode_on_fake_hardware(run, tmp_path):
    out = tmp_path / "episode"
    # A randomly initialised policy drifts: over 60 steps of up to 1 cm it may leave the default 10 cm
    # workspace (test_robot_loop_limits_faults_and_signals checks that stop); here the box is opened wide.
    result = run_robot.main(["--policy", str(run.export), "--out", str(out), "--fake", "--realsense",
                             "--steps", "60", "--workspace", "1", "1", "1"], clock=FakeClock())
    assert (result["reason"], result["steps"]) == ("completed", 60)
    records = read_log(out / "episode.jsonl")
    events = [r["event"] for r in records]
    assert events == ["start", "warm_up", "rgbd"] + ["calibrate"] * 6 + ["step"] * 60 + ["end"]
    assert records[1]["runtime"] == "onnx"  # the default on a CPU
    assert np.load(out / "episode_rgbd.npz")["depth"].shape == (48, 64)
    steps = [r for r in records if r["event"] == "step"]
    np.testing.assert_allclose([r["t_s"] for r in steps], np.arange(60) / 6.0, atol=1e-6)  # the fake clock's 6 Hz
    actions = np.array([r["action"] for r in steps])
    low, high = np.array(records[0]["action_low"]), np.array(records[0]["action_high"])
    assert actions.shape == (60, 5) and np.all((actions >= low) & (actions <= high))
    assert all(len(r["tactile_raw"]) == 15 and r["tactile_magnitude"] < 50 for r in steps)  # skin noise only
    assert all((out / r["frame"]).is_file() for r in steps)
    replay = run_robot.main(["--policy", str(run.export), "--replay", str(out / "episode.jsonl")])
    assert replay == {"steps": 60, "max_difference": 0.0}


@pytest.mark.parametrize("argv, message", [
    (["--steps", "-3"], "steps must be a positive integer"),
    (["--arm-speed", "-1"], "--arm-speed must be in"),
    (["--arm-speed", "5000"], "--arm-speed must be in"),
    (["--timeout", "0"], "camera_timeout_s must be in"),
    (["--max-step-mm", "80"], "max_step_m must be in"),
    (["--workspace", "0.1", "0", "0.1"], "workspace_m must be"),
    (["--max-identical", "1"], "max_identical must be at least 2"),
])
def test_run_robot_refuses_bad_limits(run, tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit):
        run_robot.main(["--policy", str(run.export), "--out", str(tmp_path / "x"), "--fake", *argv])
    assert message in capsys.readouterr().err and not (tmp_path / "x").exists()


class UnpluggedSkin:
    """Calibrates, then raises what a serial port raises when its cable is pulled."""

    def __init__(self, readings):
        self.readings = list(readings)

    def read(self):
        if self.readings:
            return self.readings.pop(0)
        raise OSError(5, "Input/output error")

    def close(self):
        pass


class LoopingCamera:
    """Two stale frames in turn: every frame differs from the one before it."""

    def __init__(self):
        self.frames, self.count = [FakeCamera(SIZE, SIZE + 8, seed=k).read() for k in (1, 2)], 0

    def read(self):
        self.count += 1
        return self.frames[self.count % 2]

    def close(self):
        pass


def test_robot_loop_limits_faults_and_signals(policy, tmp_path):
    """Each ending stops the arm and writes the stop record: a move beyond the loop's step limit or out of its
    workspace (refused before it is sent), a skin unplugged mid-episode (the device's OSError becomes a
    HardwareError), a camera looping over two stale frames, and SIGTERM."""
    calibration = [BASELINE + np.float32(k) for k in (-2, 1, 0, 2, -1)]

    def noisy_skin(n=400):
        rng = np.random.default_rng(3)
        return ScriptedSkin(calibration + [BASELINE + rng.normal(0, 2, 15).astype(np.float32) for _ in range(n)])

    def run(camera, skin, config, name):
        arm = FakeArm()
        result = run_episode(policy, camera, skin, arm, tmp_path / f"{name}.jsonl", config, FakeClock())
        records = read_log(tmp_path / f"{name}.jsonl")
        assert arm.stopped and records[-1]["event"] == "stop"
        return result, arm, records

    result, arm, records = run(FakeCamera(SIZE, SIZE + 8), noisy_skin(), LoopConfig(steps=20, max_step_m=1e-6),
                               "step")
    assert result["reason"] == "SafetyStop" and "beyond the loop's step limit" in result["message"]
    assert arm.moves == [] and "refused_action" in records[-2]
    result, arm, records = run(FakeCamera(SIZE, SIZE + 8), noisy_skin(), LoopConfig(steps=400, workspace_m=(0.004,) * 3),
                               "workspace")
    assert result["reason"] == "SafetyStop" and "outside the workspace" in result["message"]
    assert np.all(np.abs(arm.pose[:3]) <= 0.004)  # every move sent stayed inside
    result, arm, _ = run(FakeCamera(SIZE, SIZE + 8), UnpluggedSkin(calibration + [BASELINE + 5]), LoopConfig(steps=10),
                         "unplugged")
    assert (result["reason"], result["steps"]) == ("HardwareError", 1) and "skin: OSError" in result["message"]
    result, arm, _ = run(LoopingCamera(), noisy_skin(), LoopConfig(steps=10), "looping")
    assert result["reason"] == "StaleSensor" and "camera" in result["message"]
    assert len(arm.moves) == 3  # frames B, A (fresh), B, A: the 3rd in a row of repeats stops before its move

    class TerminatingCamera(FakeCamera):
        def read(self):
            os.kill(os.getpid(), signal.SIGTERM)
            return super().read()

    with pytest.raises(Terminated):
        run(TerminatingCamera(SIZE, SIZE + 8), noisy_skin(), LoopConfig(steps=10), "sigterm")
    records = read_log(tmp_path / "sigterm.jsonl")
    assert records[-1]["event"] == "stop" and records[-1]["reason"] == "Terminated"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL  # the loop's handler is gone again


class ScriptedSkin:
    def __init__(self, readings):
        self.readings = iter(readings)

    def read(self):
        return next(self.readings)

    def close(self):
        pass


class HangingCamera:
    def read(self):
        threading.Event().wait(2.0)

    def close(self):
        pass


def test_robot_loop_stops_the_arm_and_sends_nothing_after_unsafe_input(policy, tmp_path):
    calibration = [BASELINE + np.float32(k) for k in (-2, 1, 0, 2, -1)]
    pressed = BASELINE + np.float32(500.0 / math.sqrt(15))  # |B| = 500 µT
    arm = FakeArm()
    result = run_episode(policy, FakeCamera(SIZE, SIZE + 8), ScriptedSkin(calibration + [BASELINE + 5, BASELINE + 6,
                                                                                         pressed]),
                         arm, tmp_path / "stop.jsonl", LoopConfig(steps=10), FakeClock())
    assert (result["reason"], result["steps"]) == ("SafetyStop", 2) and "500.0 µT" in result["message"]
    assert len(arm.moves) == 2 and arm.stopped
    records = read_log(tmp_path / "stop.jsonl")
    assert records[-1]["event"] == "stop" and records[-2]["event"] == "step" and "action" not in records[-2]
    arm = FakeArm()
    result = run_episode(policy, HangingCamera(), ScriptedSkin(calibration), arm, tmp_path / "hang.jsonl",
                         LoopConfig(steps=10, camera_timeout_s=0.05), FakeClock())
    assert result["reason"] == "AdapterTimeout" and "camera" in result["message"]
    assert arm.moves == [] and arm.stopped
