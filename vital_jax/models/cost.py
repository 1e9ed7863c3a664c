"""Model size and compute: parameter counts and XLA's FLOP estimate for a BC training step."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from vital_jax.models.policy import BCModelConfig, BCPolicy


def param_count(params) -> int:
    """Number of scalars in a parameter pytree (arrays or jax.ShapeDtypeStruct leaves)."""
    return sum(math.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(params))


def example_inputs(config: BCModelConfig, batch: int) -> dict[str, jax.ShapeDtypeStruct]:
    """Shapes of one batch of model inputs: wrist_rgb and, with use_tactile, tactile."""
    inputs = {"wrist_rgb": jax.ShapeDtypeStruct(
        (batch, config.history, config.image_size, config.image_size, 3), jnp.float32)}
    if config.use_tactile:
        inputs["tactile"] = jax.ShapeDtypeStruct((batch, config.history, config.tactile_input_dim), jnp.float32)
    return inputs


def bc_loss_fn(model: BCPolicy):
    """loss(params, inputs, target_chunks, dropout_rng) -> mean squared error over all chunk entries.

    target_chunks: (B, history, chunk, action_dim). Dropout is on, as in training."""
    def loss(params, inputs, target_chunks, dropout_rng):
        predicted = model.apply(params, **inputs, deterministic=False, rngs={"dropout": dropout_rng})
        return jnp.mean(jnp.square(predicted - target_chunks))
    return loss


def train_step_flops_per_sample(config: BCModelConfig, batch: int = 8) -> float:
    """XLA's estimate of the FLOPs of one forward + backward pass (loss and parameter gradients), per sample.

    Compiles the gradient for `batch` samples from shapes alone (nothing is initialised or run). The
    optimiser update is excluded; it is a few FLOPs per parameter per step, not per sample."""
    model = BCPolicy(config)
    inputs = example_inputs(config, batch)
    rng = jax.ShapeDtypeStruct((2,), jnp.uint32)
    params = jax.eval_shape(lambda key, x: model.init(key, **x), rng, inputs)
    targets = jax.ShapeDtypeStruct((batch, config.history, config.chunk, config.action_dim), jnp.float32)
    compiled = jax.jit(jax.grad(bc_loss_fn(model))).lower(params, inputs, targets, rng).compile()
    return compiled_cost(compiled)[0] / batch


def compiled_cost(compiled) -> tuple[float, float]:
    """XLA's (FLOPs, bytes accessed) of a compiled function (`jax.jit(f).lower(...).compile()`)."""
    analysis = compiled.cost_analysis()
    # jax returns one dict in recent versions and a list of per-program dicts in older ones.
    programs = analysis if isinstance(analysis, (list, tuple)) else [analysis]
    return (sum(program.get("flops", 0.0) for program in programs),
            sum(program.get("bytes accessed", 0.0) for program in programs))
