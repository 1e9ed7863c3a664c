"""The command lines: every script's parser is built without JAX (so `--help` is fast), and the same things
have the same flag names across `experiments/` (a walk over every parser)."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from vital_jax import config as config_io
from vital_jax.agents.config import BC_METHODS, RL_METHODS, bc_preset, rl_preset
from vital_jax.envs.names import SETTING_NAMES, TASKS
from vital_jax.reach.config import LocaliserConfig, TrainConfig

ROOT = Path(__file__).resolve().parents[1]

# Importing any of these takes a large part of a second or more here (JAX alone over one).
HEAVY = ("jax", "jaxlib", "flax", "optax", "orbax", "mujoco", "warp", "matplotlib", "tensorboardX", "torch")

# Builds every command's parser in one fresh interpreter, in turn, and records what each one imported.
WALK = """
import argparse, json, sys
from vital_jax import cli
out = {}
for name in cli.commands():
    before = {m.split(".")[0] for m in sys.modules}
    parser = cli.parser(name)
    loaded = sorted({m.split(".")[0] for m in sys.modules} - before)
    actions = [{"flags": a.option_strings, "dest": a.dest, "type": getattr(a.type, "__name__", None),
                "choices": list(a.choices) if a.choices is not None else None, "required": a.required,
                "help": a.help} for a in parser._actions if not isinstance(a, argparse._HelpAction)]
    out[name] = {"loaded": loaded, "actions": actions, "epilog": parser.epilog or ""}
print(json.dumps(out))
"""

# Words for things the vocabulary already names: a run directory is --run, a dataset --data, what a
# command writes --out, a config override --set.
SYNONYMS = ("--checkpoint", "--ckpt", "--run-dir", "--rundir", "--dataset", "--data-dir", "--demos", "--output",
            "--output-dir", "--outdir", "--out-dir", "--env", "--env-name", "--task-name", "--config", "--override")
# Positional arguments only where the issue spells them: `lerobot_export.py DIR --out LRDIR`,
# `lerobot_import.py LRDIR --out DIR`.
POSITIONAL = {"lerobot-export": ["dataset"], "lerobot-import": ["root"]}
# The importers' --task names a recorded task, any name (a real robot's task need not be one of ours).
FREE_TASK = ("import-vital", "lerobot-import")


@pytest.fixture(scope="module")
def walk() -> dict:
    result = subprocess.run([sys.executable, "-c", WALK], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


def flags(walk, flag: str) -> dict[str, dict]:
    """command -> the action of `flag`, for every command that has it."""
    return {name: a for name, c in walk.items() for a in c["actions"] if flag in a["flags"]}


def test_every_script_is_a_command_and_builds_its_parser_without_jax(walk):
    scripts = sorted(p.stem.replace("_", "-") for p in (ROOT / "experiments").glob("*.py") if p.stem != "common")
    assert sorted(walk) == scripts
    heavy = {name: [m for m in c["loaded"] if m in HEAVY] for name, c in walk.items()}
    assert {name: mods for name, mods in heavy.items() if mods} == {}
    assert "numpy" in {m for c in walk.values() for m in c["loaded"]}  # the record sees imports at all


def test_the_same_things_have_the_same_flags(walk):
    used = {flag for c in walk.values() for a in c["actions"] for flag in a["flags"]}
    assert used.isdisjoint(SYNONYMS), sorted(used & set(SYNONYMS))
    positional = {name: [a["dest"] for a in c["actions"] if not a["flags"]] for name, c in walk.items()}
    assert {name: p for name, p in positional.items() if p} == POSITIONAL
    for flag in ("--run", "--data", "--out", "--bc", "--json", "--localiser", "--policy"):
        assert {name: a["type"] for name, a in flags(walk, flag).items() if a["type"] != "Path"} == {}, flag
    for flag in ("--seed", "--episodes", "--worlds", "--steps"):
        assert {name: a["type"] for name, a in flags(walk, flag).items() if a["type"] != "int"} == {}, flag
    for flag in ("--preset", "--presets"):
        assert {name: a["choices"] for name, a in flags(walk, flag).items() if a["choices"] != ["cpu", "paper"]} == {}
    for flag in ("--task", "--tasks"):
        for name, a in flags(walk, flag).items():
            if name not in FREE_TASK:
                assert a["choices"] and set(a["choices"]) <= set(TASKS), (name, flag, a["choices"])
    for flag in ("--setting", "--eval-setting"):
        for name, a in flags(walk, flag).items():
            assert a["choices"] and set(a["choices"]) <= set(SETTING_NAMES), (name, flag)
    for flag in ("--method", "--methods"):
        for name, a in flags(walk, flag).items():
            assert a["choices"] and set(a["choices"]) <= set(BC_METHODS + RL_METHODS), (name, flag)
    assert len(flags(walk, "--run")) >= 4 and len(flags(walk, "--out")) >= 10  # the walk saw the scripts


def leaf_fields(config, prefix: str = "") -> dict[str, object]:
    """Every settable field of a (nested) config dataclass: dotted path -> value."""
    out = {}
    for field in dataclasses.fields(config):
        value = getattr(config, field.name)
        if dataclasses.is_dataclass(value):
            out |= leaf_fields(value, prefix + field.name + ".")
        else:
            out[prefix + field.name] = value
    return out


def as_text(value) -> str:
    """A value as `--set` takes it."""
    return ",".join(map(str, value)) if isinstance(value, tuple) else str(value)


@pytest.mark.parametrize("command, config", [
    ("train-bc", bc_preset("cpu", "vital_bc", 4)),
    ("train-rl", rl_preset("cpu", "vital")),
    ("train-localiser", TrainConfig(localiser=LocaliserConfig(task="usb"))),
])
def test_help_lists_every_set_field_and_each_is_accepted(walk, command, config):
    listed = re.findall(r"^  ([a-z0-9_.]+): [^=]+ = ", walk[command]["epilog"], re.MULTILINE)
    fields = leaf_fields(config)
    assert listed == list(fields)
    for path, value in fields.items():  # each listed field takes its own value back through --set
        assert config_io.override(config, [f"{path}={as_text(value)}"]) == config, path
    assert any("FIELD=VALUE" in (a["help"] or "") or a["dest"] == "set" for a in walk[command]["actions"])
