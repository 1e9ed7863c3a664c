"""Acting with trained models: temporal ensembling of action chunks, the BC actor, base + residual
composition, loading a run's actor, and closed-loop evaluation in the simulator. The names import their
modules on first use (`vital_jax.lazy`)."""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "ensemble": ("DEFAULT_M", "EnsembleState", "empty_ensembles", "ensemble_init", "ensemble_reset",
                 "temporal_ensemble"),
})
