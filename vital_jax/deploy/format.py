"""The exported policy directory: parameters as named arrays, everything else as JSON (no pickle).

  DIR/policy.json          what the policy is: format_version, task, method, control_hz, the BC config (its
                           model config rebuilds the network), the observation spec, the action spec and limits
                           at the policy's control rate, the normalisation statistics, the chunk length and
                           ensembling constant, the parameter files, provenance, and a `residual` section
                           (its config and offset_scale) only when the policy has a residual part
  DIR/base_params.npz      the BC network's parameters: one array per leaf, named by its path in the flax
                           parameter tree joined with "/" (e.g. "params/action_head/...")
  DIR/residual_params.npz  the residual actor's parameters, only with a residual part
  DIR/act.jaxexport        the actor compiled ahead of time (`vital_jax.deploy.aot`; parameters.act names it,
                           optional: an export without it runs the actor traced at load)
  DIR/act.onnx             the actor as an ONNX graph for onnxruntime (`vital_jax.deploy.onnx_act`;
                           parameters.act_onnx names it, optional: written when the `onnx` extra is installed)

Arrays are read with np.load(allow_pickle=False) and checked leaf by leaf against the shapes of the network
the config builds, so loading needs neither Orbax, nor the optimiser state, nor the simulator. Writing is
`vital_jax.deploy.export`; reading is `vital_jax.deploy.Policy.load`.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import jax
import numpy as np
from flax import traverse_util

from vital_jax.npz import npz_headers

FORMAT_VERSION = 1
POLICY_JSON = "policy.json"
BASE_PARAMS = "base_params.npz"
RESIDUAL_PARAMS = "residual_params.npz"
REQUIRED = ("format_version", "task", "control_hz", "bc", "observation", "action", "normalisation", "chunk",
            "ensemble", "parameters")
# Nested fields the bridge reads, as dotted paths.
REQUIRED_NESTED = ("observation.tactile.baseline_readings", "action.names", "action.low", "action.high",
                   "normalisation.actions.mean", "normalisation.actions.std", "normalisation.tactile.mean",
                   "normalisation.tactile.std", "ensemble.enabled", "ensemble.m", "parameters.base")


def _numbers(value) -> bool:
    return isinstance(value, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)


# Nested fields -> (what they must be, the test), checked before their values are used.
NESTED_TYPES = {
    "action.names": ("a list of strings", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v)),
    "action.low": ("a list of numbers", _numbers),
    "action.high": ("a list of numbers", _numbers),
    "normalisation.actions.mean": ("a list of numbers", _numbers),
    "normalisation.actions.std": ("a list of numbers", _numbers),
    "normalisation.tactile.mean": ("a list of numbers", _numbers),
    "normalisation.tactile.std": ("a list of numbers", _numbers),
    "ensemble.enabled": ("a boolean", lambda v: isinstance(v, bool)),
    "ensemble.m": ("a number", lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)),
}


# What an export may ask of the bridge: the datasets are 6 Hz (recorded at 30), and the robot loop's step (a
# camera frame, one `act`) does not keep a shorter period; a relative step beyond these is no teleoperated
# motion (the xArm's 1 m/s at 30 Hz is 3.3 cm a step).
MAX_CONTROL_HZ = 30.0
MAX_STEP_M = 0.05
MAX_STEP_RAD = 0.5


class ExportError(ValueError):
    """A policy directory that is missing, incomplete or inconsistent; the message names the file and field."""


def flatten_params(params) -> dict[str, np.ndarray]:
    """A nested parameter dict as {"a/b/c": numpy array}, the layout of the .npz files."""
    return {k: np.asarray(v) for k, v in traverse_util.flatten_dict(jax.device_get(params), sep="/").items()}


def save_params(path: Path, params) -> None:
    np.savez(path, **flatten_params(params))


def load_params(path: Path, template) -> dict:
    """Reads an .npz of named arrays and checks it leaf by leaf against `template` (arrays or
    jax.ShapeDtypeStruct leaves); returns the nested dict. Raises ExportError naming the file and the array."""
    path = Path(path)
    if not path.is_file():
        raise ExportError(f"{path}: parameter file not found")
    expected = traverse_util.flatten_dict(template, sep="/")
    try:
        headers = npz_headers(path)  # every array checked against the network before any is decompressed
        missing, unknown = sorted(set(expected) - set(headers)), sorted(set(headers) - set(expected))
        if missing or unknown:
            raise ExportError(f"{path}: parameters do not match the config's network: missing {missing[:5]}, "
                              f"unexpected {unknown[:5]}")
        for name, leaf in expected.items():
            shape, dtype = headers[name]
            if shape != tuple(leaf.shape) or dtype != leaf.dtype:
                raise ExportError(f"{path}: array {name!r} is {dtype}{list(shape)}, the config's network needs "
                                  f"{leaf.dtype}{list(leaf.shape)}")
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except ExportError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise ExportError(f"{path}: unreadable ({type(error).__name__}: {error})") from None
    for name in expected:
        if not np.all(np.isfinite(arrays[name])):
            raise ExportError(f"{path}: array {name!r} holds NaN or Inf")
    return traverse_util.unflatten_dict(arrays, sep="/")


def read_policy_json(directory: Path) -> dict:
    """Reads and checks DIR/policy.json; ExportError naming the file and the missing or wrong field."""
    path = Path(directory) / POLICY_JSON
    if not path.is_file():
        raise ExportError(f"{path}: not found — is {directory} an exported policy directory?")
    try:
        spec = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise ExportError(f"{path}: not valid JSON ({error})") from None
    if not isinstance(spec, dict):
        raise ExportError(f"{path}: must hold a JSON object, got {type(spec).__name__}")
    missing = [k for k in REQUIRED if k not in spec]
    if missing:
        raise ExportError(f"{path}: missing field(s) {missing}")
    if spec["format_version"] != FORMAT_VERSION:
        raise ExportError(f"{path}: format_version {spec['format_version']}, this code reads {FORMAT_VERSION}")
    for dotted in REQUIRED_NESTED:
        node = spec
        for key in dotted.split("."):
            if not isinstance(node, dict) or key not in node:
                raise ExportError(f"{path}: missing field {dotted}")
            node = node[key]
    for dotted, (what, test) in NESTED_TYPES.items():
        node = spec
        for key in dotted.split("."):
            node = node[key]
        if not test(node):
            raise ExportError(f"{path}: {dotted} must be {what}, got {node!r:.80}")
    action = spec["action"]
    low, high = np.asarray(action["low"], np.float64), np.asarray(action["high"], np.float64)
    if low.shape != (len(action["names"]),) or high.shape != low.shape or not np.all(low <= high):
        raise ExportError(f"{path}: action.low / action.high must be one limit per action name with low <= high")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ExportError(f"{path}: action.low / action.high must be finite")
    relative = np.maximum(np.abs(low), np.abs(high))[:4]
    if np.any(relative[:3] > MAX_STEP_M) or (len(relative) > 3 and relative[3] > MAX_STEP_RAD):
        raise ExportError(f"{path}: action limits {relative.tolist()} exceed a physical step ({MAX_STEP_M} m, "
                          f"{MAX_STEP_RAD} rad per control step)")
    rate = spec["control_hz"]
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate <= MAX_CONTROL_HZ:
        raise ExportError(f"{path}: control_hz must be in (0, {MAX_CONTROL_HZ}], got {rate!r}")
    readings = spec["observation"]["tactile"]["baseline_readings"]
    if isinstance(readings, bool) or not isinstance(readings, int) or readings < 1:
        raise ExportError(f"{path}: observation.tactile.baseline_readings must be a positive integer, got {readings!r}")
    if not isinstance(spec["parameters"], dict):
        raise ExportError(f"{path}: parameters must be an object of file names")
    for role, name in spec["parameters"].items():
        if not isinstance(name, str) or Path(name).name != name or name in ("", ".", ".."):
            raise ExportError(f"{path}: parameters.{role} must name a file inside the export directory, got {name!r}")
    return spec
