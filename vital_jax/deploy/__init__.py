"""Deployment: the exported policy format, the numpy bridge `Policy`, its safety checks, and the robot loop.

`Policy` and the safety errors import without the simulator; `vital_jax.deploy.export` (which writes policy
directories from training runs) and the hardware adapters are imported by name where needed. The names below
import their modules on first use (`vital_jax.lazy`).
"""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "format": ("ExportError", "read_policy_json"),
    "policy": ("Policy",),
    "safety": ("BadObservation", "NotCalibrated", "SafetyConfig", "SafetyStop", "StaleSensor", "UnsafeInput",
               "tactile_magnitude"),
})
