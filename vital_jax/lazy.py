"""Package namespaces whose names import their modules on first use (PEP 562).

`from vital_jax.envs import Batched` imports `vital_jax.envs.wrappers` (and so JAX and MuJoCo) when it runs,
not when any module of `vital_jax.envs` is imported: the light modules beside the heavy ones (the configs, the
task names, `vital_jax.spaces`) stay light, and the command lines answer `--help` without loading JAX
(importing it takes over a second here).
"""

from __future__ import annotations

import importlib
import sys


def exports(package: str, modules: dict[str, tuple[str, ...]]):
    """`(__getattr__, __dir__)` for `package` (its `__name__`): `modules` maps each submodule (relative name) to
    the public names it gives the package; a submodule maps to () when the package exposes only the module."""
    where = {name: sub for sub, names in modules.items() for name in names}
    clashes = set(where) & set(modules)
    if clashes:
        raise ValueError(f"{package}: names {sorted(clashes)} are both a submodule and an export")

    def __getattr__(name: str):
        if name in where:
            value = getattr(importlib.import_module(f"{package}.{where[name]}"), name)
        elif name in modules:
            value = importlib.import_module(f"{package}.{name}")
        else:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where) | set(modules))

    return __getattr__, __dir__
