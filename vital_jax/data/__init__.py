"""Demonstration datasets on disk (format.py), rate conversion (rate.py), normalisation (stats.py), the
training-batch loader (loader.py) and the simulator's recordings in that format (sim.py). The names import
their modules on first use (`vital_jax.lazy`)."""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "errors": ("DatasetError",),
    "format": ("FORMAT_VERSION", "DatasetWriter", "iter_episodes", "read_episode", "read_metadata",
               "relevance_mask", "validate_episode", "write_json"),
    "loader": ("Dataset", "DatasetArrays", "load_dataset", "sample_batch"),
    "rate": ("compose_actions", "subsample_dataset", "subsample_episode"),
    "normaliser": ("Normaliser",),
    "stats": ("read_stats",),
})
