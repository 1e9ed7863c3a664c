"""The reaching phase: localise the target in a third-person RGB-D view and deproject it to the robot frame.
`camera` maps pixels and depth to robot-frame points (and back) for a calibrated RGB-D camera; `localisers`
find the target's pixel from a prompt (an oracle with VLM-like errors, Molmo locally or over HTTP).
The names import their modules on first use (`vital_jax.lazy`)."""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "camera": ("deproject", "depth_at", "project", "undistort"),
    "config": ("TARGET_PROMPTS",),
    "localisers": ("Detection", "Localiser", "LocaliserError", "MolmoHTTPLocaliser", "MolmoLocaliser",
                   "MolmoParseError", "NotFound", "OracleLocaliser", "detection_from_molmo", "parse_molmo_points"),
})
