"""Acting with trained models: temporal ensembling of action chunks, the BC actor, base + residual
composition, loading a run's actor, and closed-loop evaluation in the simulator."""

from vital_jax.policy.ensemble import (DEFAULT_M, EnsembleState, empty_ensembles, ensemble_init, ensemble_reset,
                                       temporal_ensemble)
