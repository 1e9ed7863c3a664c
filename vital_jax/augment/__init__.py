"""Image augmentation for training: semantic background replacement, DrQ's random shift, colour jitter.

  config = AugmentConfig(semantic=True)
  images = jax.jit(augment, static_argnames="config")(key, wrist_rgb, relevance, config)  # float32 in [0, 1]

The names import their modules on first use (`vital_jax.lazy`); `AugmentConfig` imports without JAX.
"""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "backgrounds": ("FAMILIES",),
    "config": ("AugmentConfig", "FAMILY_NAMES"),
    "transforms": ("augment", "colour_jitter", "random_shift", "semantic_background"),
})
