"""Flax (linen) models: ResNet image encoder, tactile MLP, causal transformer, action head, BC policy.

All are stateless apart from their parameters (GroupNorm, no BatchNorm), so they can be frozen and vmapped.
"""

from vital_jax.models.cost import (bc_loss_fn, compiled_cost, example_inputs, param_count,
                                   train_step_flops_per_sample)
from vital_jax.models.mlp import MLP, ActionHead, TactileMLP
from vital_jax.models.policy import BCModelConfig, BCPolicy, bc_model_preset
from vital_jax.models.resnet import BasicBlock, ResNetEncoder
from vital_jax.models.transformer import CausalTransformer, TransformerBlock
