"""`BCModelConfig` and its presets, importable without JAX (the command lines list its fields in `--help`)."""

from __future__ import annotations

import dataclasses

from vital_jax.spaces import TACTILE_DIM, TOUCH_MEMORY_DIM


@dataclasses.dataclass(frozen=True)
class BCModelConfig:
    """Everything that shapes the BC model. Fresh instances come from `bc_model_preset`; override with `replace`.

    Attributes:
      image_size: side of the square wrist images, pixels.
      encoder_width: channels of the ResNet stem (64 for ResNet-18); stage k has encoder_width * 2**k.
      stage_sizes: BasicBlocks per ResNet stage ((2, 2, 2, 2) is ResNet-18).
      stem_patch: 0 for ResNet's stem (7x7 / 2 convolution and 3x3 / 2 max-pool); p > 0 for one p x p
        convolution of stride p, no pool (ConvNeXt's "patchify" stem; `ResNetEncoder`).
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
    stem_patch: int = 0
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

    "paper": the original code's truncated ResNet-18 — its stem and first two stages (width 64, two
      BasicBlocks each) — read out by a spatial softmax over the 16 x 16 map at 128 px, hidden 256,
      transformer 8 layers x 4 heads x 256, chunk 10: 7.6M parameters, the paper's count (the full
      11.2M ResNet-18 trunk with mean pooling made 17.8M).
    "cpu": sized for a 2-core CPU: three ResNet stages of one BasicBlock at width 16 and 64 px, read out by a
      spatial softmax over the last 4 x 4 map, hidden 128, transformer 4 layers x 4 heads x 128, chunk 10.
      One block a stage trains about 1.6x faster than two here: small convolutions run far below the CPU's
      matmul peak. A fourth stage would leave a 2 x 2 map, too coarse to locate the target on.
    """
    if name == "paper":
        return BCModelConfig(stage_sizes=(2, 2), image_pool="spatial_softmax")
    if name == "cpu":
        return BCModelConfig(image_size=64, encoder_width=16, stage_sizes=(1, 1, 1), image_pool="spatial_softmax",
                             hidden=128, layers=4, heads=4, transformer_width=128)
    raise ValueError(f"unknown BC model preset {name!r}; known: cpu, paper")
