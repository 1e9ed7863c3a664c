"""The package users install: a wheel that carries its MJCF and entry scripts and runs from outside the
checkout, compatible ranges in its metadata, and the exact versions of constraints.txt inside those ranges."""

from __future__ import annotations

import importlib.metadata
import os
import re
import subprocess
import sys
import sysconfig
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


def test_the_wheel_installs_and_its_command_runs_from_outside_the_checkout(wheel, tmp_path):
    """pip installs the wheel into a new venv (its dependencies borrowed from this one's site-packages by a
    path, so nothing is downloaded and this checkout's editable install is not seen): the `vital` command
    runs, and the MJCF it carries composes a world."""
    fresh = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(fresh)], check=True)
    (site,) = (fresh / "lib").glob("python3*/site-packages")
    (site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(fresh / "bin" / "python"), "install", "-q",
                    "--no-deps", str(wheel)], check=True, capture_output=True)
    assert sorted(p.name for p in (site / "vital_jax" / "assets").glob("*.xml")) == \
        sorted(p.name for p in (ROOT / "assets").glob("*.xml"))
    environment = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run([str(fresh / "bin" / "vital"), "subsample", "--help"], cwd=tmp_path, env=environment,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0 and "--hz" in result.stdout, result.stderr[-3000:]
    script = ("import vital_jax, vital_jax.envs.world as world\n"
              "from vital_jax.envs.tasks import make_task\n"
              "print(vital_jax.__file__, world.build_model(make_task('usb').world).nbody)\n")
    result = subprocess.run([str(fresh / "bin" / "python"), "-c", script], cwd=tmp_path, env=environment,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    path, bodies = result.stdout.split()
    from vital_jax.envs.tasks import make_task
    from vital_jax.envs.world import build_model
    assert Path(path).is_relative_to(site) and int(bodies) == build_model(make_task("usb").world).nbody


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
