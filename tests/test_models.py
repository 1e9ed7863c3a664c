"""Model shapes, causality, statelessness, parameter counts against closed forms, finite gradients, FLOPs."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from vital_jax.models import (ActionHead, BCModelConfig, BCPolicy, CausalTransformer, ResNetEncoder, TactileMLP,
                              bc_loss_fn, bc_model_preset, example_inputs, param_count,
                              train_step_flops_per_sample)
from vital_jax.models.resnet import RGB_MEAN, RGB_STD, spatial_softmax

# Two stages keep the last feature map at 4x4 px: at 1x1, GroupNorm over 2 values per group would amplify
# float rounding (from batching) far above the tolerances below.
TINY = BCModelConfig(image_size=32, encoder_width=8, stage_sizes=(1, 1), hidden=16, layers=1, heads=2,
                     transformer_width=16, chunk=10, action_dim=4)
# Visual only (BAKU), a history of 3 steps, a transformer width unlike `hidden` (an input projection), and the
# spatial-softmax readout.
VISUAL = dataclasses.replace(TINY, stage_sizes=(2, 1), use_tactile=False, transformer_width=24, heads=3, history=3,
                             image_pool="spatial_softmax")
BATCH = 2

# torchvision's resnet18 has 11,689,512 parameters, of which its 512 -> 1000 classifier holds 513,000.
# GroupNorm has the same two parameters per channel as BatchNorm, so our body must have the difference.
# torchvision's resnet18 through layer2 (conv1 9,408 + bn1 128, layer1 147,968, layer2 525,568): the
# original ViTaL code's truncated trunk, counted from torchvision's layer shapes.
RESNET18_FIRST_TWO_STAGES = 9_408 + 128 + 147_968 + 525_568


def resnet_count(config: BCModelConfig) -> int:
    """Closed-form parameter count of the ResNet encoder (bias-free convs, 2 GroupNorm params a channel)."""
    width = config.encoder_width
    kernel = config.stem_patch or 7
    count = kernel * kernel * 3 * width + 2 * width
    channels_in = width
    for stage, blocks in enumerate(config.stage_sizes):
        channels = width * 2**stage
        for block in range(blocks):
            count += 9 * channels_in * channels + 9 * channels * channels + 4 * channels
            if (stage > 0 and block == 0) or channels_in != channels:
                count += channels_in * channels + 2 * channels
            channels_in = channels
    if config.image_pool == "spatial_softmax":  # a temperature; an (x, y) keypoint per channel
        return count + 1 + 2 * channels_in * config.hidden + config.hidden
    return count + channels_in * config.hidden + config.hidden


def policy_count(config: BCModelConfig) -> int:
    """Closed-form parameter count of the whole BCPolicy."""
    h, w = config.hidden, config.transformer_width
    block = 4 * w + 4 * (w * w + w) + (w * 4 * w + 4 * w) + (4 * w * w + w)  # 2 LNs, q/k/v/out, MLP
    transformer = (h * w + w if h != w else 0) + config.history * config.tokens_per_step * w
    transformer += config.layers * block + 2 * w
    reads = config.tactile_dim + (4 if config.touch_memory else 0)  # the reading, then the touch memory
    tactile = (reads * h + h + h * h + h) if config.use_tactile else 0
    out = config.chunk * config.action_dim
    head = w * h + h + h * h + h + h * out + out
    return resnet_count(config) + tactile + h + transformer + head


def forward_conv_flops(config: BCModelConfig) -> int:
    """Closed-form FLOPs (2 per multiply-add) of the ResNet's convolutions for one image, forward only."""
    side = config.image_size // 2  # after the stride-2 stem
    flops = 2 * 49 * 3 * config.encoder_width * side**2
    side //= 2  # max-pool
    channels_in = config.encoder_width
    for stage, blocks in enumerate(config.stage_sizes):
        channels = config.encoder_width * 2**stage
        for block in range(blocks):
            if stage > 0 and block == 0:
                side //= 2
                flops += 2 * channels_in * channels * side**2  # 1x1 shortcut
            flops += 2 * 9 * (channels_in + channels) * channels * side**2
            channels_in = channels
    return flops


def random_inputs(config: BCModelConfig, batch: int = BATCH, seed: int = 0) -> dict[str, jnp.ndarray]:
    keys = jax.random.split(jax.random.key(seed), 2)
    inputs = {"wrist_rgb": jax.random.uniform(keys[0], (batch, config.history, config.image_size,
                                                        config.image_size, 3))}
    if config.use_tactile:
        inputs["tactile"] = jax.random.normal(keys[1], (batch, config.history, config.tactile_input_dim))
    return inputs


@dataclasses.dataclass
class Compiled:
    variables: dict
    apply: object  # jitted model.apply(variables, **inputs)


# XLA compiles threefry-based initialisation of many parameters slowly on the CPU; the "rbg" generator draws
# from the same distributions and compiles several times faster.
INIT_KEY = jax.random.key(1, impl="rbg")


@functools.cache
def compiled(config: BCModelConfig) -> Compiled:
    model = BCPolicy(config)
    variables = jax.jit(model.init)(INIT_KEY, **random_inputs(config))
    return Compiled(variables, jax.jit(model.apply))


def test_resnet_encoder_shape():
    # The encoder on its own, with the parameters BCPolicy initialised for it.
    encoder = ResNetEncoder(TINY.stage_sizes, TINY.encoder_width, TINY.hidden)
    variables = {"params": compiled(TINY).variables["params"]["image_encoder"]}
    rgb = jax.random.uniform(jax.random.key(0), (BATCH, 3, TINY.image_size, TINY.image_size, 3))
    apply = jax.jit(encoder.apply)
    features = apply(variables, rgb)
    assert features.shape == (BATCH, 3, TINY.hidden)
    # Leading dims are flattened, not mixed: encoding one image alone gives the same feature.
    np.testing.assert_allclose(apply(variables, rgb[1, 2]), features[1, 2], atol=1e-5)


PATCH = dataclasses.replace(TINY, stem_patch=4)


def test_patchify_stem_is_a_matmul_of_the_image_patches():
    """stem_patch = p: the stem is one p x p convolution of stride p, no pool: each map cell is the dot product
    of its own p x p patch of the normalised image with the kernel (numpy), then GroupNorm and ReLU."""
    p, side = PATCH.stem_patch, PATCH.image_size
    variables = compiled(PATCH).variables
    kernel = np.asarray(variables["params"]["image_encoder"]["stem_conv"]["kernel"])  # (p, p, 3, width)
    rgb = np.asarray(jax.random.uniform(jax.random.key(2), (2, side, side, 3)))
    _, state = BCPolicy(PATCH).apply(variables, jnp.asarray(rgb), method=lambda m, x: m.image_encoder(x),
                                     capture_intermediates=True)
    got = np.asarray(state["intermediates"]["image_encoder"]["stem_conv"]["__call__"][0])
    x = (rgb - np.asarray(RGB_MEAN)) / np.asarray(RGB_STD)
    cells = side // p
    patches = x.reshape(2, cells, p, cells, p, 3).transpose(0, 1, 3, 2, 4, 5).reshape(2, cells, cells, -1)
    np.testing.assert_allclose(got, patches @ kernel.reshape(-1, kernel.shape[-1]), atol=1e-4)
    assert got.shape[1:3] == (cells, cells)


def test_spatial_softmax_matches_a_reference_loop():
    x = np.asarray(jax.random.normal(jax.random.key(5), (2, 3, 5, 4))) * 3
    temperature = 0.7
    expected = np.zeros((2, 8))
    for n in range(2):
        for c in range(4):
            logits = x[n, :, :, c] / temperature
            weights = np.exp(logits - logits.max())
            weights /= weights.sum()
            for i in range(3):  # rows: y
                for j in range(5):  # columns: x
                    expected[n, c] += weights[i, j] * ((j + 0.5) / 5 * 2 - 1)
                    expected[n, 4 + c] += weights[i, j] * ((i + 0.5) / 3 * 2 - 1)
    np.testing.assert_allclose(spatial_softmax(jnp.asarray(x), temperature), expected, atol=1e-6)
    # A sharp peak reads out as its cell's centre: column 4 of 5 and row 0 of 3.
    peak = np.zeros((1, 3, 5, 1), np.float32)
    peak[0, 0, 4, 0] = 100.0
    np.testing.assert_allclose(spatial_softmax(jnp.asarray(peak), 1.0), [[0.8, -2 / 3]], atol=1e-6)


def test_tactile_mlp_and_action_head_shapes():
    # Shapes only: traced with eval_shape, nothing compiled.
    def output_shape(module, x):
        variables = jax.eval_shape(module.init, jax.random.key(0), x)
        return jax.eval_shape(module.apply, variables, x).shape

    assert output_shape(TactileMLP(16), jnp.ones((BATCH, 3, 15))) == (BATCH, 3, 16)
    assert output_shape(ActionHead(chunk=10, action_dim=5, hidden=16), jnp.ones((BATCH, 3, 24))) == (BATCH, 3, 10, 5)


def test_transformer_is_causal_and_drops_out_only_when_asked():
    # VISUAL's transformer: 6 tokens (3 steps x 2) of size 16, projected to width 24.
    transformer = CausalTransformer(VISUAL.layers, VISUAL.heads, VISUAL.transformer_width,
                                    VISUAL.history * VISUAL.tokens_per_step, VISUAL.dropout)
    variables = {"params": compiled(VISUAL).variables["params"]["transformer"]}
    tokens = jax.random.normal(jax.random.key(0), (BATCH, 6, VISUAL.hidden))
    apply = jax.jit(transformer.apply, static_argnames="deterministic")
    outputs = apply(variables, tokens)
    assert outputs.shape == (BATCH, 6, VISUAL.transformer_width)
    changed = apply(variables, tokens.at[:, 4:].add(1.0))
    np.testing.assert_allclose(changed[:, :4], outputs[:, :4], atol=1e-6)
    assert np.abs(changed[:, 4:] - outputs[:, 4:]).min() > 1e-3
    np.testing.assert_array_equal(apply(variables, tokens), outputs)
    noisy = apply(variables, tokens, deterministic=False, rngs={"dropout": jax.random.key(2)})
    assert not np.allclose(noisy, outputs)


def test_groupnorm_only():
    # No BatchNorm anywhere: a single "params" collection and no running statistics.
    for config in (TINY, VISUAL):
        variables = compiled(config).variables
        assert set(variables) == {"params"}
        names = {str(key) for path, _ in jax.tree_util.tree_leaves_with_path(variables) for key in path}
        assert not any("batch" in name.lower() or "mean" in name.lower() for name in names), names


@pytest.mark.parametrize("config", [TINY, VISUAL], ids=["visuotactile", "visual_history3"])
def test_policy_shapes_and_feature_split(config):
    c = compiled(config)
    assert ("tactile_encoder" in c.variables["params"]) == config.use_tactile
    inputs = random_inputs(config)
    chunks = c.apply(c.variables, **inputs)
    assert chunks.shape == (BATCH, config.history, config.chunk, config.action_dim)
    model = BCPolicy(config)

    @jax.jit
    def split(variables, inputs):
        features = model.apply(variables, **inputs, method=BCPolicy.encode)
        return features, model.apply(variables, *features, method=BCPolicy.actions_from_features)

    (image_features, tactile_features), from_features = split(c.variables, inputs)
    assert image_features.shape == (BATCH, config.history, config.hidden)
    if config.use_tactile:
        assert tactile_features.shape == (BATCH, config.history, config.hidden)
    else:
        assert tactile_features is None
    np.testing.assert_allclose(from_features, chunks, atol=1e-5)


def test_history_steps_do_not_see_the_future():
    c = compiled(VISUAL)
    inputs = random_inputs(VISUAL)
    chunks = c.apply(c.variables, **inputs)
    changed = c.apply(c.variables, wrist_rgb=inputs["wrist_rgb"].at[:, 2].set(0.0))
    np.testing.assert_allclose(changed[:, :2], chunks[:, :2], atol=1e-6)
    assert not np.allclose(changed[:, 2], chunks[:, 2])


def test_bad_inputs_raise():
    c = compiled(TINY)
    inputs = random_inputs(TINY)
    with pytest.raises(ValueError, match="wrist_rgb"):
        c.apply(c.variables, inputs["wrist_rgb"][:, :, :16], inputs["tactile"])
    with pytest.raises(ValueError, match="tactile"):
        c.apply(c.variables, inputs["wrist_rgb"])


@pytest.mark.parametrize("config", [TINY, VISUAL, PATCH], ids=["visuotactile", "visual_history3", "patch_stem"])
def test_param_count_matches_closed_form(config):
    params = compiled(config).variables["params"]
    assert param_count(params["image_encoder"]) == resnet_count(config)
    assert param_count(params) == policy_count(config)


def test_paper_preset_param_count():
    config = bc_model_preset("paper")
    shapes = jax.eval_shape(lambda key, x: BCPolicy(config).init(key, **x), jax.random.key(0),
                            example_inputs(config, 1))
    encoder = param_count(shapes["params"]["image_encoder"])
    assert encoder == resnet_count(config)
    readout = 1 + 2 * 128 * config.hidden + config.hidden  # temperature; (x, y) of 128 channels -> hidden
    assert encoder - readout == RESNET18_FIRST_TWO_STAGES
    total = param_count(shapes)
    assert total == policy_count(config)
    # The paper reports 7.6M for its BC model (the original code truncates ResNet-18 after two stages); ours
    # is 7.28M, the rest in heads whose shapes we do not copy. The full trunk made 17.8M.
    print(f"paper preset: {total:,} parameters ({encoder:,} in the truncated ResNet-18 encoder)")
    assert 7.0e6 < total < 7.8e6


def test_gradients_are_finite_and_reach_every_parameter():
    c = compiled(TINY)
    targets = jax.random.normal(jax.random.key(3), (BATCH, 1, TINY.chunk, TINY.action_dim))
    grads = jax.jit(jax.grad(bc_loss_fn(BCPolicy(TINY))))(c.variables, random_inputs(TINY), targets,
                                                           jax.random.key(4))
    for path, leaf in jax.tree_util.tree_leaves_with_path(grads):
        assert np.all(np.isfinite(leaf)), jax.tree_util.keystr(path)
        assert np.any(leaf != 0), jax.tree_util.keystr(path)


def test_flops_per_sample_count_forward_and_backward():
    # The convolutions dominate. Forward + backward is about three forward passes, less because the stem needs
    # no gradient with respect to the image and XLA does not count taps over the zero padding (~10% here);
    # a forward-only count would give about 1.
    ratio = train_step_flops_per_sample(TINY, BATCH) / forward_conv_flops(TINY)
    assert 1.8 < ratio < 3.5, ratio


@pytest.mark.parametrize("side", [32, 17])
def test_stem_max_pool_gradient_is_autodiffs(side):
    """The hand-written backward pass of the stem's max-pool against JAX's own gradient of nn.max_pool:
    on tie-free inputs, and through a ReLU (whose zeros tie), at an even and an odd size."""
    from flax import linen as nn

    from vital_jax.models.resnet import stem_max_pool

    x = jax.random.normal(jax.random.PRNGKey(side), (2, side, side, 3))
    reference = lambda v: nn.max_pool(v, (3, 3), (2, 2), padding=((1, 1), (1, 1)))  # noqa: E731
    np.testing.assert_array_equal(stem_max_pool(x), reference(x))
    weights = jax.random.normal(jax.random.PRNGKey(1), reference(x).shape)
    for inner in (lambda v: v, jax.nn.relu):
        got = jax.grad(lambda v: jnp.sum(weights * stem_max_pool(inner(v))))(x)
        want = jax.grad(lambda v: jnp.sum(weights * reference(inner(v))))(x)
        np.testing.assert_allclose(got, want, atol=1e-6)
