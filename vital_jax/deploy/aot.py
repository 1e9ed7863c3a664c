"""The bridge's step compiled ahead of time: the one-world actor serialised with `jax.export`.

`export_act` traces the actor once on the training machine and writes its StableHLO (DIR/act.jaxexport, the
file `policy.json` names as parameters.act); `load_act` deserialises it on the robot machine, where it is
compiled by XLA without tracing any Python model code. The parameters stay arguments (read from the .npz
files), so the artefact is small and the same weights checks apply. The function takes and returns flat
lists of arrays (parameters, observation, ensembling state, in `jax.tree.leaves` order), which keeps the
serialised form free of this project's pytree classes; `load_act` rebuilds the trees and checks every input
shape and dtype against the artefact before the first call.

Lowered for the CPU, and for CUDA as well where this jaxlib can lower for it (`platforms` in policy.json).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from vital_jax import spaces
from vital_jax.deploy.format import ExportError

ACT_FILE = "act.jaxexport"
PLATFORMS = ("cpu", "cuda")


def _abstract(tree):
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x)), tree)


def observation_example(model) -> dict:
    """ShapeDtypeStructs of one observation as the actor takes it (`model`: a BCModelConfig)."""
    return {"wrist_rgb": jax.ShapeDtypeStruct((model.image_size, model.image_size, 3), np.uint8),
            "tactile": jax.ShapeDtypeStruct((model.tactile_dim,), np.float32),
            "touch": jax.ShapeDtypeStruct((spaces.TOUCH_MEMORY_DIM,), np.float32)}


def export_act(act: Callable, params, observation: dict, state) -> tuple[bytes, list[str]]:
    """Serialises `act(params, observation, state) -> (action, state)` for arguments shaped like these (arrays
    or ShapeDtypeStructs). Returns (the serialised bytes, the platforms it was lowered for)."""
    leaves, treedef = jax.tree.flatten(_abstract((params, observation, state)))

    def flat_act(*flat):
        action, new_state = act(*jax.tree.unflatten(treedef, flat))
        return (action, *jax.tree.leaves(new_state))

    try:
        exported = jax.export.export(jax.jit(flat_act), platforms=PLATFORMS)(*leaves)
    except Exception:  # noqa: BLE001 — a jaxlib that cannot lower for CUDA still exports for the CPU
        exported = jax.export.export(jax.jit(flat_act), platforms=PLATFORMS[:1])(*leaves)
    return bytes(exported.serialize()), list(exported.platforms)


def load_act(path: Path, params, observation: dict, state) -> Callable:
    """The `act(params, observation, state) -> (action, state)` of an artefact written by `export_act`, jit-
    compiled here; `params`, `observation` and `state` are examples (arrays or ShapeDtypeStructs) of what it
    will be called with. ExportError when the file is unreadable or was traced for other shapes."""
    path = Path(path)
    try:
        exported = jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception as error:  # noqa: BLE001 — flatbuffers raises struct.error, IndexError, ... on bad bytes
        raise ExportError(f"{path}: not a readable jax.export artefact ({type(error).__name__}: {error})") from None
    leaves = jax.tree.leaves(_abstract((params, observation, state)))
    expected = [(tuple(a.shape), np.dtype(a.dtype)) for a in exported.in_avals]
    got = [(tuple(a.shape), np.dtype(a.dtype)) for a in leaves]
    if expected != got:
        first = next((i for i, (e, g) in enumerate(zip(expected, got)) if e != g), min(len(expected), len(got)))
        raise ExportError(f"{path}: traced for {len(expected)} inputs, the policy has {len(got)}; input {first} is "
                          f"{expected[first] if first < len(expected) else None} there, "
                          f"{got[first] if first < len(got) else None} here")
    if jax.default_backend() not in exported.platforms:
        raise ExportError(f"{path}: lowered for {list(exported.platforms)}, this machine runs {jax.default_backend()}")
    state_def = jax.tree.structure(state)
    call = jax.jit(exported.call)

    def act(params, observation, state):
        out = call(*jax.tree.leaves((params, observation, state)))
        return out[0], jax.tree.unflatten(state_def, out[1:])

    return act
