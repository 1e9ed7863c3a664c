"""The package users install: a wheel that carries its MJCF and entry scripts and runs from outside the
checkout, compatible ranges in its metadata, and the exact versions of constraints.txt inside those ranges."""

from __future__ import annotations

import importlib.metadata
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def constraints() -> dict[str, str]:
    """constraints.txt as {canonical name: exact version}."""
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, version = line.split("==")
            pins[canonicalize_name(name)] = version
    return pins


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out),
                    str(ROOT)], check=True, capture_output=True)
    (path,) = out.glob("vital_jax-*.whl")
    return path


def test_the_wheel_runs_from_outside_the_checkout(wheel, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as archive:  # a pure-Python wheel installs by unpacking
        archive.extractall(site)
        entry_points = archive.read(next(n for n in archive.namelist() if n.endswith("entry_points.txt"))).decode()
    assert re.search(r"^vital = vital_jax\.cli:main$", entry_points, re.M)
    assert sorted(p.name for p in (site / "vital_jax" / "assets").glob("*.xml")) == \
        sorted(p.name for p in (ROOT / "assets").glob("*.xml"))
    script = (
        "import vital_jax, vital_jax.envs.world as world\n"
        "assert vital_jax.__file__.startswith(%r), vital_jax.__file__\n"
        "from vital_jax.envs.tasks import make_task\n"
        "model = world.build_model(make_task('usb').world)\n"
        "print('bodies', model.nbody)\n"
        "from vital_jax.cli import main\n"
        "main(['subsample', '--help'])\n" % str(site))
    environment = {**os.environ, "PYTHONPATH": str(site)}
    result = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=environment, capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert re.search(r"^bodies \d+$", result.stdout, re.M) and "--hz" in result.stdout


def test_the_metadata_states_ranges_and_the_lock_falls_inside_them(wheel):
    with zipfile.ZipFile(wheel) as archive:
        metadata = archive.read(next(n for n in archive.namelist() if n.endswith("METADATA"))).decode()
    requirements = [Requirement(line.split(":", 1)[1].strip()) for line in metadata.splitlines()
                    if line.startswith("Requires-Dist:")]
    assert requirements and not [r for r in requirements if "==" in str(r.specifier)], "pins belong in the lock"
    pins = constraints()
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    tested = [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["test"]]
    for requirement in tested:
        version = pins.get(canonicalize_name(requirement.name))
        assert version is not None, f"{requirement.name} is not in constraints.txt"
        assert requirement.specifier.contains(version, prereleases=True), f"{requirement.name}=={version} vs {requirement}"


def test_this_environment_is_the_lock():
    """Everything installed here (the suite's .venv, built by `make` from constraints.txt) is pinned there at
    the version installed: nothing came in unconstrained."""
    pins = constraints()
    installed = {canonicalize_name(d.metadata["Name"]): d.version for d in importlib.metadata.distributions()}
    installed.pop("vital-jax", None)
    installed.pop("pip", None)
    installed.pop("setuptools", None) if "setuptools" not in pins else None
    loose = {name: version for name, version in installed.items() if pins.get(name) != version}
    assert not loose, f"installed but not pinned (or at another version) in constraints.txt: {loose}"
