"""The visuotactile BC policy (BAKU / ViSk layout): encoders -> causal transformer -> action-chunk head."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import linen as nn

from vital_jax.models.mlp import ActionHead, TactileMLP
from vital_jax.models.resnet import ResNetEncoder
from vital_jax.models.transformer import INIT_STD, CausalTransformer
from vital_jax.spaces import TACTILE_DIM, TOUCH_MEMORY_DIM


@dataclasses.dataclass(frozen=True)
class BCModelConfig:
    """Everything that shapes the BC model. Fresh instances come from `bc_model_preset`; override with `replace`.

    Attributes:
      image_size: side of the square wrist images, pixels.
      encoder_width: channels of the ResNet stem (64 for ResNet-18); stage k has encoder_width * 2**k.
      stage_sizes: BasicBlocks per ResNet stage ((2, 2, 2, 2) is ResNet-18).
      image_pool: the ResNet's readout, "mean" (global average pool, as torchvision) or "spatial_softmax".
      hidden: size of the image and tactile features and of the MLP hidden layers (paper: 256).
      tactile_dim: values in one AnySkin reading (5 magnetometers x 3 axes).
      use_tactile: feed a tactile token (ViSk / ViTaL) or not (BAKU).
      touch_memory: the tactile token also reads the touch memory (`vital_jax.spaces.touch_memory_update`:
        whether the skin has felt contact, and the hand's commanded moves since). Not in the paper, whose
        policy sees one frame and one reading: on the real AnySkin a touch tells where the rim was, but the
        simulated skin tells +y from -y nowhere (README, "Does the skin say where the hole is?"), so the
        search by feel has a state, and a memoryless policy cannot follow it. False gives the paper's inputs.
      layers, heads, transformer_width: the causal transformer.
      dropout: transformer dropout rate (minGPT: 0.1).
      chunk: future actions predicted per step (action chunking).
      action_dim: values per action; the env's `action_size` (4, or 5 with a gripper command).
      history: observation steps fed to the transformer at once.
    """

    image_size: int = 128
    encoder_width: int = 64
    stage_sizes: tuple[int, ...] = (2, 2, 2, 2)
    image_pool: str = "mean"
    hidden: int = 256
    tactile_dim: int = TACTILE_DIM
    use_tactile: bool = True
    touch_memory: bool = True
    layers: int = 8
    heads: int = 4
    transformer_width: int = 256
    dropout: float = 0.1
    chunk: int = 10
    action_dim: int = 4
    history: int = 1

    @property
    def feature_dim(self) -> int:
        """Size of one step's features from `BCPolicy.encode`, image and tactile concatenated."""
        return self.hidden * (2 if self.use_tactile else 1)

    @property
    def tactile_input_dim(self) -> int:
        """Values the tactile encoder reads per step: the reading, then the touch memory if used."""
        return self.tactile_dim + (TOUCH_MEMORY_DIM if self.touch_memory else 0)

    @property
    def tokens_per_step(self) -> int:
        """Transformer tokens per observation step: image, tactile (if used), action."""
        return 3 if self.use_tactile else 2


def bc_model_preset(name: str) -> BCModelConfig:
    """Returns a fresh BCModelConfig.

    "paper": ResNet-18 (width 64) at 128 px, hidden 256, transformer 8 layers x 4 heads x 256, chunk 10.
    "cpu": sized for a 2-core CPU: three ResNet stages of one BasicBlock at width 16 and 64 px, read out by a
      spatial softmax over the last 4 x 4 map, hidden 128, transformer 4 layers x 4 heads x 128, chunk 10.
      One block a stage trains about 1.6x faster than two here: small convolutions run far below the CPU's
      matmul peak. A fourth stage would leave a 2 x 2 map, too coarse to locate the target on.
    """
    if name == "paper":
        return BCModelConfig()
    if name == "cpu":
        return BCModelConfig(image_size=64, encoder_width=16, stage_sizes=(1, 1, 1), image_pool="spatial_softmax",
                             hidden=128, layers=4, heads=4, transformer_width=128)
    raise ValueError(f"unknown BC model preset {name!r}; known: cpu, paper")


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
        self.image_encoder = ResNetEncoder(c.stage_sizes, c.encoder_width, c.hidden, c.image_pool)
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
