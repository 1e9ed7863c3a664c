"""Augmentation: what is kept, what changes, determinism, the shift against numpy, colour jitter algebra.

Images are 32 x 40 (not square, to catch swapped axes) with backgrounds drawn on a 16 px grid, so the
upsampling path runs; every compiled function is shared through module fixtures.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage

from vital_jax.augment import FAMILIES, AugmentConfig, augment, colour_jitter, random_shift, semantic_background
from vital_jax.augment.transforms import _bilinear_upsample, jitter_mask, scaled_pixels, translate

BATCH, HEIGHT, WIDTH = 6, 32, 40
CONFIG = AugmentConfig(background_size=16)
EXACT = dataclasses.replace(CONFIG, mask_jitter=0)  # relevant pixels kept bit for bit
NO_COLOUR = dataclasses.replace(CONFIG, brightness=0.0, contrast=0.0, saturation=0.0, hue=0.0)


@pytest.fixture(scope="module")
def batch():
    """uint8 wrist images (B, H, W, 3) of smooth random content and bool masks (B, H, W): a disc per image
    plus a block touching the bottom border (like the gripper)."""
    rng = np.random.default_rng(0)
    coarse = rng.integers(0, 256, (BATCH, 4, 5, 3)).astype(np.float32)
    images = ndimage.zoom(coarse, (1, HEIGHT / 4, WIDTH / 5, 1), order=1).astype(np.uint8)
    v, u = np.mgrid[:HEIGHT, :WIDTH]
    masks = np.zeros((BATCH, HEIGHT, WIDTH), bool)
    for i in range(BATCH):
        cv, cu = rng.uniform(8, 24), rng.uniform(8, 32)
        masks[i] = ((v - cv) ** 2 + (u - cu) ** 2 < 30) | ((v > 26) & (np.abs(u - 20) < 5))
    return images, masks


@pytest.fixture(scope="module")
def semantic_exact():
    return jax.jit(functools.partial(semantic_background, config=EXACT))


@pytest.fixture(scope="module")
def semantic_jittered():
    return jax.jit(functools.partial(semantic_background, config=CONFIG))


@pytest.fixture(scope="module")
def augment_full():
    return jax.jit(functools.partial(augment, config=CONFIG))


def as_float(images: np.ndarray) -> jax.Array:
    return jnp.asarray(images, jnp.float32) / 255.0


def test_semantic_keeps_relevant_pixels_exactly(batch, semantic_exact):
    images, masks = batch
    out = np.asarray(semantic_exact(jax.random.key(0), as_float(images), jnp.asarray(masks)))
    np.testing.assert_array_equal(out[masks], np.asarray(as_float(images))[masks])


def test_semantic_replaces_the_background_differently_per_key_and_image(batch, semantic_exact):
    images, masks = batch
    original = np.asarray(as_float(images))
    out0 = np.asarray(semantic_exact(jax.random.key(0), as_float(images), jnp.asarray(masks)))
    out1 = np.asarray(semantic_exact(jax.random.key(1), as_float(images), jnp.asarray(masks)))
    background = ~masks
    assert np.mean(np.abs(out0 - original).max(-1)[background] > 1e-3) > 0.95
    assert np.mean(np.abs(out0 - out1)[background]) > 0.05
    # Each image of a batch gets its own background.
    assert all(np.mean(np.abs(out0[0] - out0[i])[background[0] & background[i]]) > 0.05 for i in range(1, BATCH))
    assert out0.dtype == np.float32 and out0.min() >= 0.0 and out0.max() <= 1.0


def test_semantic_prob_replaces_a_fraction_and_leaves_the_rest_untouched(batch):
    images, masks = batch
    config = dataclasses.replace(EXACT, semantic_prob=0.5)
    many = 16  # the fixture batch, repeated: each copy draws its own coin
    original = np.tile(np.asarray(as_float(images)), (many, 1, 1, 1))
    out = np.asarray(jax.jit(functools.partial(semantic_background, config=config))(
        jax.random.key(3), jnp.asarray(original), jnp.asarray(np.tile(masks, (many, 1, 1)))))
    untouched = np.all(out == original, axis=(1, 2, 3))
    replaced = np.tile(~masks, (many, 1, 1))
    changed = np.array([np.mean(np.abs(o - x).max(-1)[b] > 1e-3) > 0.95 for o, x, b in zip(out, original, replaced)])
    assert np.all(untouched | changed)  # each image is either left alone or given a whole new background
    assert 0.3 < untouched.mean() < 0.7, untouched.mean()
    with pytest.raises(ValueError, match="semantic_prob"):
        AugmentConfig(semantic_prob=1.5)


def test_mask_jitter_stays_within_one_pixel_of_the_mask(batch, semantic_jittered):
    images, masks = batch
    assert scaled_pixels(CONFIG.mask_jitter, HEIGHT) == 1
    original = np.asarray(as_float(images))
    out = np.asarray(semantic_jittered(jax.random.key(3), as_float(images), jnp.asarray(masks)))
    kept = np.all(out == original, axis=-1)
    square = np.ones((1, 3, 3), bool)
    # Erosion keeps pixels beyond the border: a mask touching it stays attached.
    eroded = ndimage.binary_erosion(masks, square, border_value=1)
    dilated = ndimage.binary_dilation(masks, square)
    assert kept[eroded].all()
    assert np.mean(kept[~dilated]) < 0.01  # a random background may match a pixel by chance, not more
    assert (kept != masks).any()  # the masks were really jittered


def test_jitter_mask_matches_scipy_morphology(batch):
    masks = batch[1][:5]
    radius = np.array([-2, -1, 0, 1, 2])
    out = np.asarray(jax.jit(jitter_mask, static_argnums=2)(jnp.asarray(masks), jnp.asarray(radius), 2))
    for i, r in enumerate(radius):
        square = np.ones((2 * abs(r) + 1,) * 2, bool)
        if r < 0:
            expected = ndimage.binary_erosion(masks[i], square, border_value=1)
        else:
            expected = ndimage.binary_dilation(masks[i], square) if r > 0 else masks[i]
        np.testing.assert_array_equal(out[i], expected, err_msg=f"radius {r}")


def test_augment_is_deterministic_in_range_and_float32(batch, augment_full):
    images, masks = batch
    out = augment_full(jax.random.key(7), jnp.asarray(images), jnp.asarray(masks))
    again = augment_full(jax.random.key(7), jnp.asarray(images), jnp.asarray(masks))
    other = augment_full(jax.random.key(8), jnp.asarray(images), jnp.asarray(masks))
    assert out.shape == (BATCH, HEIGHT, WIDTH, 3) and out.dtype == jnp.float32
    np.testing.assert_array_equal(np.asarray(out), np.asarray(again))
    assert float(jnp.mean(jnp.abs(out - other))) > 0.05
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0


def test_augment_under_vmap_matches_separate_calls(batch, augment_full):
    """A leading axis (e.g. time or devices) mapped with vmap gives what each slice gives on its own; the
    mapped images go in as floats in [0, 1], which must give what the uint8 images give."""
    images, masks = batch
    keys = jax.random.split(jax.random.key(2), 2)
    stacked_images = np.stack([images, images[::-1]])
    stacked_masks = np.stack([masks, masks[::-1]])
    mapped = jax.jit(jax.vmap(functools.partial(augment, config=CONFIG)))(
        keys, as_float(stacked_images), jnp.asarray(stacked_masks))
    for i in range(2):
        alone = augment_full(keys[i], jnp.asarray(stacked_images[i]), jnp.asarray(stacked_masks[i]))
        np.testing.assert_allclose(np.asarray(mapped[i]), np.asarray(alone), atol=1e-6)


def numpy_window(image: np.ndarray, row: int, col: int, pad: int) -> np.ndarray:
    """The reference shift: replicate-pad by `pad` and slice the H x W window at (row, col)."""
    padded = np.pad(image, ((pad, pad), (pad, pad), (0, 0)), mode="edge")
    return padded[row:row + image.shape[0], col:col + image.shape[1]]


def test_translate_matches_numpy_pad_and_slice(batch):
    images = np.asarray(as_float(batch[0]))
    pad = 3
    offsets = np.array([[0, 0], [6, 6], [0, 6], [6, 0], [2, 5], [3, 3]])
    out = np.asarray(jax.jit(translate, static_argnums=2)(jnp.asarray(images), jnp.asarray(offsets), pad))
    for i, (row, col) in enumerate(offsets):
        np.testing.assert_array_equal(out[i], numpy_window(images[i], row, col, pad))


def test_random_shift_is_one_of_the_numpy_windows(batch):
    images = np.asarray(as_float(batch[0]))
    pad = 2
    out = np.asarray(jax.jit(random_shift, static_argnums=2)(jax.random.key(4), jnp.asarray(images), pad))
    found = []
    for i in range(BATCH):
        matches = [(row, col) for row in range(2 * pad + 1) for col in range(2 * pad + 1)
                   if np.array_equal(out[i], numpy_window(images[i], row, col, pad))]
        assert len(matches) == 1, f"image {i}: {len(matches)} matching windows"
        found.append(matches[0])
    assert len(set(found)) > 1  # the offsets are drawn per image
    np.testing.assert_array_equal(np.asarray(random_shift(jax.random.key(4), jnp.asarray(images), 0)), images)


def test_background_upsampling_is_bilinear():
    """The coarse-to-full resize against jax.image.resize (which takes another route: scale_and_translate)."""
    coarse = jax.random.uniform(jax.random.key(9), (2, 16, 20, 3))
    shapes = [(37, 53)]  # upsampling by a non-integer factor; (HEIGHT, WIDTH) runs in the tests above
    both = jax.jit(lambda x: [(_bilinear_upsample(x, s), jax.image.resize(x, (2, *s, 3), "linear")) for s in shapes])
    for ours, reference in both(coarse):
        np.testing.assert_allclose(np.asarray(ours), np.asarray(reference), atol=2e-6)


@pytest.fixture(scope="module")
def family_images():
    """Three images (3, 16, 20, 3) of every family, from one compiled function."""
    keys = jax.random.split(jax.random.key(5), 3)
    paint_all = jax.jit(lambda keys: {name: jax.vmap(lambda key: family(key, (16, 20)))(keys)
                                      for name, family in FAMILIES.items()})
    return {name: np.asarray(images) for name, images in paint_all(keys).items()}


@pytest.mark.parametrize("name", list(FAMILIES))
def test_each_family_paints_varied_images(name, family_images):
    images = family_images[name]
    assert images.shape == (3, 16, 20, 3) and images.dtype == np.float32
    assert np.isfinite(images).all() and images.min() >= 0.0 and images.max() <= 1.0
    assert all(images[i].std(axis=(0, 1)).max() > 0.02 for i in range(3)), "a constant image"
    assert np.abs(images[0] - images[1]).mean() > 0.02


BRIGHTNESS = dataclasses.replace(NO_COLOUR, brightness=0.3)
CHROMA = dataclasses.replace(NO_COLOUR, saturation=0.5, hue=0.5)


@pytest.fixture(scope="module")
def jittered(batch):
    """colour_jitter under the configs of the tests below, from one compiled function: of the batch, of the
    batch halved (so that 1.3x brightness does not clip) and of a grey ramp."""
    images = as_float(batch[0])
    greys = jnp.broadcast_to(jnp.linspace(0.1, 0.9, WIDTH)[None, None, :, None], (BATCH, HEIGHT, WIDTH, 3))

    @jax.jit
    def run(key):
        return {"identity": colour_jitter(key, images, NO_COLOUR),
                "brightness": colour_jitter(key, images * 0.5, BRIGHTNESS),
                "chroma": colour_jitter(key, images, CHROMA), "chroma_greys": colour_jitter(key, greys, CHROMA)}

    return np.asarray(images), np.asarray(greys), {k: np.asarray(v) for k, v in run(jax.random.key(6)).items()}


def test_colour_jitter_with_zero_strength_is_the_identity(jittered):
    images, _, out = jittered
    np.testing.assert_array_equal(out["identity"], images)


def test_colour_jitter_brightness_scales_and_hue_saturation_keep_greys(jittered):
    images, greys, out = jittered
    halved = images * 0.5
    ratio = out["brightness"] / np.maximum(halved, 1e-3)
    valid = halved > 0.05
    for i in range(BATCH):
        factor = np.median(ratio[i][valid[i]])
        assert 0.7 <= factor <= 1.3
        np.testing.assert_allclose(ratio[i][valid[i]], factor, rtol=1e-4)
    np.testing.assert_allclose(out["chroma_greys"], greys, atol=1e-5)
    # ... while coloured pixels do change.
    assert np.abs(out["chroma"] - images).mean() > 0.02


def test_bad_input_raises_naming_the_argument(batch):
    images, masks = batch
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="wrist_rgb"):
        augment(key, jnp.asarray(images[..., 0]), jnp.asarray(masks), CONFIG)
    with pytest.raises(ValueError, match="wrist_rgb"):
        augment(key, jnp.asarray(images, jnp.int32), jnp.asarray(masks), CONFIG)
    with pytest.raises(ValueError, match="relevance"):
        augment(key, jnp.asarray(images), jnp.asarray(masks[:, :-1]), CONFIG)
    with pytest.raises(ValueError, match="relevance"):
        augment(key, jnp.asarray(images), jnp.asarray(masks, jnp.uint8), CONFIG)
    with pytest.raises(ValueError, match="relevance"):
        augment(key, jnp.asarray(images), None, CONFIG)
    with pytest.raises(ValueError, match="images_float"):
        semantic_background(key, jnp.asarray(images), jnp.asarray(masks), CONFIG)
    with pytest.raises(ValueError, match="images"):
        random_shift(key, jnp.asarray(images, jnp.float32)[..., :2], 2)
    with pytest.raises(ValueError, match="family_weights"):
        AugmentConfig(family_weights=(1.0, 1.0))
    with pytest.raises(ValueError, match="crop_pad"):
        AugmentConfig(crop_pad=-1)


def test_pixel_amounts_scale_with_image_size():
    assert [scaled_pixels(4, size) for size in (128, 64, 32, 256)] == [4, 2, 1, 8]
    assert scaled_pixels(1, 64) == 1 and scaled_pixels(0, 128) == 0
