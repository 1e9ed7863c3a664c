"""The visuotactile BC policy (BAKU / ViSk layout): encoders -> causal transformer -> action-chunk head."""

from __future__ import annotations

import jax.numpy as jnp
from flax import linen as nn

from vital_jax.models.config import BCModelConfig
from vital_jax.models.mlp import ActionHead, TactileMLP
from vital_jax.models.resnet import ResNetEncoder
from vital_jax.models.transformer import INIT_STD, CausalTransformer


class BCPolicy(nn.Module):
    """Visuotactile behaviour-cloning policy.

    Per observation step the tokens are [image feature, tactile feature (if use_tactile), learned action
    token]; the causal transformer runs over the tokens of all `history` steps and the action head reads the
    output at each step's action token. Besides `__call__`, `encode` and `actions_from_features` split the
    model at the features, for the residual RL phase, which freezes the encoders (call them with
    `apply(..., method=...)`).
    """

    config: BCModelConfig

    def setup(self):
        c = self.config
        self.image_encoder = ResNetEncoder(c.stage_sizes, c.encoder_width, c.hidden, c.image_pool, c.stem_patch)
        if c.use_tactile:
            self.tactile_encoder = TactileMLP(c.hidden)
        self.action_token = self.param("action_token", nn.initializers.normal(INIT_STD), (c.hidden,))
        self.transformer = CausalTransformer(c.layers, c.heads, c.transformer_width,
                                             c.history * c.tokens_per_step, c.dropout)
        self.action_head = ActionHead(c.chunk, c.action_dim, c.hidden)

    def encode(self, wrist_rgb: jnp.ndarray, tactile: jnp.ndarray | None = None
               ) -> tuple[jnp.ndarray, jnp.ndarray | None]:
        """Encodes observations step by step.

        Args:
          wrist_rgb: float32 (B, history, image_size, image_size, 3) in [0, 1].
          tactile: float32 (B, history, tactile_input_dim), normalised (`vital_jax.agents.bc.model_inputs`);
            required iff use_tactile.
        Returns:
          image_features (B, history, hidden) and tactile_features (B, history, hidden), or None without tactile.
        """
        c = self.config
        expected = (c.history, c.image_size, c.image_size, 3)
        if wrist_rgb.ndim != 5 or wrist_rgb.shape[1:] != expected:
            raise ValueError(f"BCPolicy: wrist_rgb must have shape (B, {', '.join(map(str, expected))}), "
                             f"got {wrist_rgb.shape}")
        image_features = self.image_encoder(wrist_rgb)
        if not c.use_tactile:
            return image_features, None
        if tactile is None or tactile.shape != wrist_rgb.shape[:2] + (c.tactile_input_dim,):
            raise ValueError(f"BCPolicy: tactile must have shape (B, {c.history}, {c.tactile_input_dim}) with "
                             f"use_tactile, got {None if tactile is None else tactile.shape}")
        return image_features, self.tactile_encoder(tactile)

    def actions_from_features(self, image_features: jnp.ndarray, tactile_features: jnp.ndarray | None = None,
                              deterministic: bool = True) -> jnp.ndarray:
        """Action chunks from `encode`'s features: (B, history, hidden) each -> (B, history, chunk, action_dim).

        deterministic=False enables dropout and needs a "dropout" rng."""
        c = self.config
        if image_features.ndim != 3 or image_features.shape[1:] != (c.history, c.hidden):
            raise ValueError(f"BCPolicy: image_features must have shape (B, {c.history}, {c.hidden}), "
                             f"got {image_features.shape}")
        batch = image_features.shape[0]
        step_tokens = [image_features]
        if c.use_tactile:
            if tactile_features is None or tactile_features.shape != image_features.shape:
                raise ValueError(f"BCPolicy: tactile_features must have image_features' shape "
                                 f"{image_features.shape} with use_tactile")
            step_tokens.append(tactile_features)
        step_tokens.append(jnp.broadcast_to(self.action_token, image_features.shape))
        tokens = jnp.stack(step_tokens, axis=2).reshape(batch, c.history * c.tokens_per_step, c.hidden)
        outputs = self.transformer(tokens, deterministic)
        action_outputs = outputs.reshape(batch, c.history, c.tokens_per_step, -1)[:, :, -1]
        return self.action_head(action_outputs)

    def __call__(self, wrist_rgb: jnp.ndarray, tactile: jnp.ndarray | None = None,
                 deterministic: bool = True) -> jnp.ndarray:
        """Action chunks (B, history, chunk, action_dim) for observations shaped as in `encode`."""
        return self.actions_from_features(*self.encode(wrist_rgb, tactile), deterministic)
