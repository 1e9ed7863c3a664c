"""Flax (linen) models: ResNet image encoder, tactile MLP, causal transformer, action head, BC policy.
All are stateless apart from their parameters (GroupNorm, no BatchNorm), so they can be frozen and vmapped.
The names below import their modules on first use (`vital_jax.lazy`); `BCModelConfig` imports without JAX.
"""

from vital_jax.lazy import exports

__getattr__, __dir__ = exports(__name__, {
    "config": ("BCModelConfig", "bc_model_preset"),
    "cost": ("bc_loss_fn", "compiled_cost", "example_inputs", "param_count", "train_step_flops_per_sample"),
    "mlp": ("MLP", "ActionHead", "TactileMLP"),
    "policy": ("BCPolicy",),
    "resnet": ("BasicBlock", "ResNetEncoder"),
    "transformer": ("CausalTransformer", "TransformerBlock"),
})
