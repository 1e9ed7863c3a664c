"""The BC agent: the three methods as configs, one update, determinism, and resume-identical training."""

from __future__ import annotations

import dataclasses
import functools
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import run_processes
from test_data import synthetic_episode, synthetic_metadata
from vital_jax import config as config_io
from vital_jax.agents import bc, residual
from vital_jax.data import DatasetWriter, load_dataset, sample_batch
from vital_jax.runs import RunMismatch
from vital_jax.train import train_bc

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import chaos  # noqa: E402


def tiny(method: str) -> bc.BCConfig:
    config = bc.bc_preset("cpu", method, action_dim=5)
    model = dataclasses.replace(config.model, image_size=16, encoder_width=4, stage_sizes=(1, 1), hidden=16,
                                layers=1, heads=2, transformer_width=16, chunk=4)
    return dataclasses.replace(config, model=model, batch_size=4, iterations=6, log_every=1, checkpoint_every=3,
                               eval_every=0)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("bc") / "data"
    rng = np.random.default_rng(1)
    writer = DatasetWriter(path, synthetic_metadata())
    for length in (9, 6):
        writer.add(synthetic_episode(rng, length))
    writer.close()
    return path


def test_methods_are_configs():
    baku, visk, vital, baku_semantic = (bc.bc_preset("paper", m, 4) for m in bc.METHODS)
    assert not baku.model.use_tactile and visk.model.use_tactile and vital.model.use_tactile
    assert not baku.augment.semantic and not visk.augment.semantic and vital.augment.semantic
    assert not baku_semantic.model.use_tactile and baku_semantic.augment.semantic  # Table 4's "visual BC + Aug."
    assert baku.augment.crop_pad > 0 and baku.augment.colour_jitter  # every method: shift + colour jitter
    assert (vital.learning_rate, vital.batch_size, vital.iterations, vital.model.image_size) == (1e-4, 256, 20_000, 128)
    with pytest.raises(ValueError, match="semantic"):
        dataclasses.replace(visk, augment=vital.augment)
    assert config_io.from_dict(bc.BCConfig, config_io.to_dict(vital)) == vital
    assert config_io.override(vital, ["model.layers=2", "iterations=7"]).model.layers == 2
    with pytest.raises(ValueError, match="no field 'layer'"):
        config_io.override(vital, ["model.layer=2"])
    # Overrides are refused before any work, naming the field (the hostile values of the hardening issue).
    for assignment, match in [("model=3", "'model' is a section"), ("iterations=-5", "iterations must be > 0"),
                              ("checkpoint_every=0", "checkpoint_every must be > 0"),
                              ("learning_rate=nan", "learning_rate must be finite"),
                              ("learning_rate=inf", "learning_rate must be finite"),
                              ("batch_size=many", "invalid literal"), ("seed.x=1", "'seed' is a value"),
                              ("eval_every=-1", "eval_every must be >= 0")]:
        with pytest.raises(ValueError, match=match):
            config_io.override(vital, [assignment])
    rl = residual.rl_preset("cpu", "vital")
    for assignment, match in [("discount=1.5", "discount must be in"), ("utd=0", "utd must be > 0"),
                              ("offset_fraction=-0.1", "offset_fraction must be in"), ("tau=nan", "finite")]:
        with pytest.raises(ValueError, match=match):
            config_io.override(rl, [assignment])


def test_help_lists_every_field_set_accepts_with_its_type_and_value():
    cpu, paper = bc.bc_preset("cpu", "vital_bc", 4), bc.bc_preset("paper", "vital_bc", 4)

    def leaves(tree, prefix=""):  # the flattened JSON record: an independent walk over the same fields
        for name, value in tree.items():
            yield from leaves(value, prefix + name + ".") if isinstance(value, dict) else [(prefix + name, value)]

    listed = {}
    for line in config_io.describe(cpu, paper).splitlines():
        match = re.fullmatch(r"  ([\w.]+): (\S[^=]*) = (.+?)(?:  \(paper: (.+)\))?", line)
        assert match, line
        listed[match[1]] = match
    flat_cpu, flat_paper = dict(leaves(config_io.to_dict(cpu))), dict(leaves(config_io.to_dict(paper)))
    assert list(listed) == list(flat_cpu)
    for path, match in listed.items():
        value = functools.reduce(getattr, path.split("."), cpu)
        assert match[3] == repr(value) and match[2].split("[")[0] == type(value).__name__, (path, match[0])
        assert (match[4] is not None) == (flat_paper[path] != flat_cpu[path]), path
        config_io.override(cpu, [f"{path}={','.join(map(str, value)) if isinstance(value, tuple) else value}"])
    assert listed["model.image_size"][4] == "128" and listed["model.layers"][2] == "int"


def test_loss_counts_only_the_real_steps_of_each_chunk(data_dir):
    """Chunks that run past their episode's end are padded; the loss is the mean over the real steps only,
    recomputed here from the network's own prediction, and padding targets do not move it. With
    `contact_weight` = 3 it is the mean weighted 3 on the samples whose touch memory has felt contact and 1 on
    the others (numpy, from the same prediction)."""
    config = tiny("vital_bc")
    data = load_dataset(data_dir, chunk=config.model.chunk, image_size=config.model.image_size)
    batch = sample_batch(jax.random.PRNGKey(0), jax.device_put(data.arrays), 32)
    valid = np.asarray(batch["chunk_valid"])
    assert valid[:, 0].all() and not valid.all()  # a chunk starts at a real step; some run past the end
    state = bc.init(jax.random.PRNGKey(3), config, data.normaliser())
    inputs = bc.model_inputs(config, state.normaliser, batch["wrist_rgb"], batch["tactile"], batch["touch"],
                             batch["relevance"], jax.random.PRNGKey(4))
    target = state.normaliser.actions(batch["actions"])
    key = jax.random.PRNGKey(5)
    scrambled = np.where(valid[..., None], np.asarray(target), 1e3)
    felt = {**batch, "touch": batch["touch"].at[::3, :, 0].set(1.0)}  # the synthetic episodes never touch

    @jax.jit  # one compiled program: op by op, the network's apply alone took half a minute
    def losses_and_prediction(params):
        loss = functools.partial(bc.loss_fn, config, params, inputs)
        predicted = bc.BCPolicy(config.model).apply(params, **inputs, deterministic=False, rngs={"dropout": key})
        weighted = loss(target, bc.sample_weights(dataclasses.replace(config, contact_weight=3.0), felt), key)
        return (loss(target, batch["chunk_valid"], key), loss(scrambled, batch["chunk_valid"], key), weighted,
                predicted)

    loss, scrambled_loss, weighted_loss, predicted = jax.device_get(losses_and_prediction(state.params))
    squared = np.square(predicted[:, -1] - np.asarray(target)).mean(-1)
    assert float(loss) == pytest.approx(float(squared[valid].mean()), rel=1e-5)
    assert float(scrambled_loss) == pytest.approx(float(loss), rel=1e-6)  # padding targets do not count
    touched = np.asarray(felt["touch"])[:, -1, 0]
    weights = valid * np.where(touched > 0, 3.0, 1.0)[:, None]
    assert float(weighted_loss) == pytest.approx(float((weights * squared).sum() / weights.sum()), rel=1e-5)
    np.testing.assert_array_equal(bc.sample_weights(config, batch), valid)  # the default weighs all alike


def test_tactile_noise_augmentation_adds_fresh_noise_of_its_std_to_training_inputs_only(data_dir):
    """`augment.tactile_noise_std`: in training (a key) each reading gets fresh Gaussian noise of that std in µT
    (seen through the normaliser: std sigma / its scale, a new draw for another key); the images' draws are
    those of the config without it; without a key (evaluation, deployment) nothing is added."""
    config = tiny("visk")
    data = load_dataset(data_dir, chunk=config.model.chunk, image_size=config.model.image_size)
    batch = sample_batch(jax.random.PRNGKey(0), jax.device_put(data.arrays), 4096)
    normaliser = data.normaliser()
    noisy = dataclasses.replace(config, augment=dataclasses.replace(config.augment, tactile_noise_std=2.0))
    args = (normaliser, batch["wrist_rgb"], batch["tactile"], batch["touch"], batch["relevance"])
    plain = bc.model_inputs(config, *args, jax.random.PRNGKey(4))
    first, second = (bc.model_inputs(noisy, *args, jax.random.PRNGKey(k)) for k in (4, 7))
    axes = config.model.tactile_input_dim - 4  # the readings; the touch memory after them is not noised
    delta = np.asarray(first["tactile"] - plain["tactile"])[..., :axes] * np.asarray(normaliser.tactile_std)
    assert np.std(delta) == pytest.approx(2.0, rel=0.02) and abs(np.mean(delta)) < 0.02
    np.testing.assert_array_equal(np.asarray(first["tactile"])[..., axes:], np.asarray(plain["tactile"])[..., axes:])
    assert not np.allclose(np.asarray(first["tactile"]), np.asarray(second["tactile"]))
    np.testing.assert_array_equal(np.asarray(first["wrist_rgb"]), np.asarray(plain["wrist_rgb"]))
    raw = np.asarray(normaliser.tactile(batch["tactile"]))  # no key: the readings as recorded
    np.testing.assert_array_equal(np.asarray(bc.model_inputs(noisy, *args[:4])["tactile"])[..., :axes], raw)
    with pytest.raises(ValueError, match="tactile_noise_std"):
        dataclasses.replace(config.augment, tactile_noise_std=-1.0)


def test_update_changes_params_and_is_deterministic(data_dir):
    config = tiny("vital_bc")
    data = load_dataset(data_dir, chunk=config.model.chunk, image_size=config.model.image_size)
    batch = sample_batch(jax.random.PRNGKey(0), jax.device_put(data.arrays), config.batch_size)
    losses = []
    for _ in range(2):
        state = bc.init(jax.random.PRNGKey(3), config, data.normaliser())
        before = jax.tree.map(np.asarray, state.params)
        state, metrics = bc.update(config, state, batch)
        losses.append(float(metrics["loss"]))
        changed = jax.tree.map(lambda a, b: not np.array_equal(a, b), before, jax.device_get(state.params))
        assert all(jax.tree.leaves(changed)), "every parameter moves after one Adam step"
    assert np.isfinite(losses[0]) and losses[0] == losses[1]
    baku = tiny("baku")
    params = bc.init(jax.random.PRNGKey(3), baku, data.normaliser()).params
    assert not any("tactile" in "/".join(map(str, p)) for p, _ in jax.tree_util.tree_leaves_with_path(params))


def _losses(run_dir: Path) -> list[tuple[int, float]]:
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    return [(r["step"], r["loss"]) for r in map(json.loads, lines) if "loss" in r]


def test_killed_run_resumes_with_the_same_losses(data_dir, tmp_path):
    config = tiny("visk")
    train_bc(config, "pick", data_dir, tmp_path / "whole", eval_settings=())
    train_bc(config, "pick", data_dir, tmp_path / "killed", eval_settings=(), stop_after=4)  # last checkpoint: 3
    assert [s for s, _ in _losses(tmp_path / "killed")] == [1, 2, 3, 4]
    train_bc(config, "pick", data_dir, tmp_path / "killed", eval_settings=())
    whole, resumed = _losses(tmp_path / "whole"), _losses(tmp_path / "killed")
    assert [s for s, _ in resumed] == list(range(1, 7))
    assert resumed == whole
    loaded, params, normaliser, run = bc.load(tmp_path / "killed")
    assert loaded == config and run["task"] == "pick"
    final = bc.load(tmp_path / "whole")[1]
    assert all(jax.tree.leaves(jax.tree.map(np.array_equal, params, final)))
    with pytest.raises(RunMismatch, match="different bc"):
        train_bc(dataclasses.replace(config, learning_rate=1e-3), "pick", data_dir, tmp_path / "whole", ())
    other = tmp_path / "other_data"
    shutil.copytree(data_dir, other)
    with pytest.raises(RunMismatch, match="different data"):
        train_bc(config, "pick", other, tmp_path / "whole", ())


def test_seeds_trained_in_one_program_equal_each_seed_trained_alone(data_dir, tmp_path):
    """Seeds 0 and 1 trained together, vmapped (seed_batch 2, the GPU path), killed after 4 of 6 updates and
    resumed: each seed's run equals that seed trained alone by a plain loop over the step (not train_bc; a
    group of one seed is the plain program, compiled by the suite's other runs), within float tolerance:
    its own initial draw, batches, augmentation and dropout."""
    config = tiny("visk")
    runs = tmp_path / "seeds"
    train_bc(config, "pick", data_dir, runs, eval_settings=(), stop_after=4, seeds=(0, 1), seed_batch=2)
    states = train_bc(config, "pick", data_dir, runs, eval_settings=(), seeds=(0, 1), seed_batch=2)
    data = load_dataset(data_dir, chunk=config.model.chunk, image_size=config.model.image_size)
    arrays = jax.device_put(data.arrays)
    for index, seed in enumerate((0, 1)):
        state = bc.stack_states([bc.init(jax.random.PRNGKey(seed), config, data.normaliser())])
        alone = []
        for _ in range(config.iterations):
            state, metrics = bc.train_step_seeds(config, state, arrays)
            alone.append(float(metrics["loss"][0]))
        state = bc.unstack_state(state, 0)
        together = _losses(runs / f"seed{seed}")
        assert [s for s, _ in together] == list(range(1, 7))
        np.testing.assert_allclose([loss for _, loss in together], alone, rtol=1e-4)
        loaded, params, _, _ = bc.load(runs / f"seed{seed}")
        assert loaded == dataclasses.replace(config, seed=seed)
        for saved, returned, reference in zip(*map(jax.tree.leaves, (params, bc.unstack_state(states, index).params,
                                                                     state.params))):
            np.testing.assert_array_equal(saved, returned)
            # Adam moves each parameter by about the learning rate (1e-4) a step whatever the gradient's size,
            # so rounding in a near-zero gradient shows up to ~1e-6; a different update would be ~1e-4 off.
            np.testing.assert_allclose(saved, reference, rtol=1e-4, atol=1e-5)
    assert _losses(runs / "seed0") != _losses(runs / "seed1")
    check_seeds_act_alike(runs / "seed0", runs / "seed1")


def check_seeds_act_alike(first: Path, second: Path) -> None:
    """Two seeds of a method load as the same actor functions (so an evaluation compiles each setting's rollout
    once for both: `eval.py --run A B`), and that shared actor, given the second seed's parameters, acts as
    an actor built from the second seed's own config alone."""
    from vital_jax.policy.ensemble import DEFAULT_M
    from vital_jax.policy.evaluate import eval_env, policy_env_config
    from vital_jax.policy.load import load_policy
    from vital_jax.policy.visuotactile import _bc_actor

    policies = [load_policy(run) for run in (first, second)]
    assert policies[0].bc_config != policies[1].bc_config  # they differ by their seeds
    assert policies[0].act is policies[1].act and policies[0].init is policies[1].init
    config = policy_env_config(policies[1])
    assert eval_env("pick", "in_domain", config, 2) is eval_env("pick", "in_domain", policy_env_config(policies[0]), 2)
    own, own_init = _bc_actor.__wrapped__(policies[1].bc_config, DEFAULT_M)  # uncached: the seed's whole config
    size = config.image_size
    observation = {"wrist_rgb": np.random.default_rng(0).integers(0, 255, (size, size, 3), np.uint8),
                   "tactile": np.linspace(-40, 40, 15, dtype=np.float32), "touch": np.zeros(4, np.float32)}
    shared = jax.jit(policies[0].act)(policies[1].params, observation, policies[0].init(None))[0]
    alone = jax.jit(own)(policies[1].params, observation, own_init(None))[0]
    np.testing.assert_array_equal(shared, alone)


# The tiny network of `tiny` as train_bc.py overrides of the cpu preset.
TINY_OVERRIDES = ["model.image_size=16", "model.encoder_width=4", "model.stage_sizes=1,1", "model.hidden=16",
                  "model.layers=1", "model.heads=2", "model.transformer_width=16", "model.chunk=4", "batch_size=4",
                  "eval_every=0"]


def test_a_sigkilled_training_process_resumes_to_the_same_parameters(data_dir, tmp_path):
    """Chaos: a real train_bc.py process killed with SIGKILL at a moment after its first checkpoint (mid-step or
    mid-save), then the same command again: the run completes with the parameters and the loss record of an
    uninterrupted run."""
    overrides = TINY_OVERRIDES + ["iterations=100", "checkpoint_every=10", "log_every=5"]
    command = [sys.executable, str(Path(__file__).resolve().parents[1] / "experiments" / "train_bc.py"),
               "--task", "pick", "--method", "visk", "--data", str(data_dir), "--out", str(tmp_path / "killed"),
               "--eval-setting", "--set", *overrides]
    checkpoint = tmp_path / "killed" / "checkpoints" / "10"
    # Killed, not finished: the test cannot pass vacuously.
    assert chaos.run_killed(command, tmp_path / "train_bc.log", checkpoint.is_dir, 0.05, timeout=240)
    killed_at = _losses(tmp_path / "killed")[-1][0]
    assert 10 <= killed_at < 100
    done = subprocess.run(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert done.returncode == 0, done.stderr
    config = config_io.override(bc.bc_preset("cpu", "visk", 5), overrides)
    train_bc(config, "pick", data_dir, tmp_path / "whole", eval_settings=())
    assert _losses(tmp_path / "killed") == _losses(tmp_path / "whole")
    params, whole = bc.load(tmp_path / "killed")[1], bc.load(tmp_path / "whole")[1]
    assert all(jax.tree.leaves(jax.tree.map(np.array_equal, params, whole)))


# One process of a multi-process BC run (`conftest.run_processes`): joins the run (`parallel.initialize`, from
# the JAX_* variables), trains, and saves the parameters it ends with.
PROCESS = """
import logging, sys
sys.path.insert(0, sys.argv.pop(1))  # this checkout's vital_jax
from pathlib import Path
import jax, numpy as np
from vital_jax import config as config_io, parallel
from vital_jax.agents import bc
from vital_jax.train import train_bc
data, out, overrides = sys.argv[1], Path(sys.argv[2]), sys.argv[3:]
parallel.initialize()
logging.basicConfig(level=logging.INFO if parallel.is_main() else logging.WARNING, force=True)
assert (jax.process_count(), jax.local_device_count(), jax.device_count()) == (2, 2, 4)
config = config_io.override(bc.bc_preset("cpu", "visk", 5), overrides)
state = train_bc(config, "pick", Path(data), out, eval_settings=())
np.savez(out.parent / f"process{jax.process_index()}.npz", *[np.asarray(x) for x in jax.tree.leaves(state.params)])
"""


def test_bc_on_two_processes_of_two_devices_equals_one_device(data_dir, tmp_path):
    """The mesh across hosts, on this machine: two CPU processes of 2 forced host devices each (a mesh of 4;
    collectives over gloo, the coordinator on a free local port) train one run, each batch split 4 ways and
    the gradient all-reduced by XLA, against the same run on this process's one device (the suite's compiled
    step). Both processes end with its parameters (to a tenth of an Adam step), only the first wrote the
    run's files and logs, and the checkpoint Orbax wrote once restores here, on one device."""
    overrides = TINY_OVERRIDES + ["iterations=6", "log_every=1", "checkpoint_every=3"]
    config = config_io.override(bc.bc_preset("cpu", "visk", 5), overrides)
    assert config == tiny("visk")  # the suite's compiled step
    errors = run_processes([sys.executable, "-c", PROCESS, str(chaos.ROOT), str(data_dir), str(tmp_path / "four"),
                            *overrides], tmp_path / "logs")
    assert "batch split over 4 devices" in errors[0] and "batch split" not in errors[1]
    reference = train_bc(config, "pick", data_dir, tmp_path / "one", eval_settings=())
    four, one = _losses(tmp_path / "four"), _losses(tmp_path / "one")
    assert [s for s, _ in four] == [s for s, _ in one] == list(range(1, 7))
    np.testing.assert_allclose([loss for _, loss in four], [loss for _, loss in one], rtol=1e-5)
    assert sorted(p.name for p in (tmp_path / "four" / "checkpoints").iterdir()) == ["3", "6"]
    restored = bc.load(tmp_path / "four")[1]
    assert all(leaf.devices() == {jax.devices()[0]} for leaf in jax.tree.leaves(restored))
    ends = [np.load(tmp_path / f"process{i}.npz") for i in range(2)]
    for i, (a, b) in enumerate(zip(jax.tree.leaves(restored), jax.tree.leaves(reference.params))):
        for params in (a, ends[0][f"arr_{i}"], ends[1][f"arr_{i}"]):
            np.testing.assert_allclose(params, b, rtol=1e-4, atol=1e-5)  # atol: a tenth of an Adam step (above)


def test_resume_drops_a_torn_metrics_line_and_a_killed_save(tmp_path):
    """What a SIGKILL leaves: the last metrics line cut short, and Orbax's temporary directory of a save."""
    from vital_jax.runs import TMP_MARKER, Checkpointer, truncate_metrics

    metrics = tmp_path / "metrics.jsonl"
    metrics.write_text('{"step": 1, "loss": 0.5}\n{"step": 2, "loss": 0.4}\n{"step": 3, "lo')
    truncate_metrics(metrics, "step", 2)
    assert metrics.read_text() == '{"step": 1, "loss": 0.5}\n{"step": 2, "loss": 0.4}\n'
    metrics.write_text('{"step": 1}\n{"ste\n{"step": 3}\n')
    with pytest.raises(ValueError, match="line 2 is not JSON"):
        truncate_metrics(metrics, "step", 3)
    torn = tmp_path / "checkpoints" / f"5.{TMP_MARKER}-123"
    torn.mkdir(parents=True)
    (torn / "partial").write_text("x")
    checkpointer = Checkpointer(tmp_path)
    assert not torn.exists() and checkpointer.latest_step() is None
    checkpointer.close()
