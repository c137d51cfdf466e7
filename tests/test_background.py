"""Tests of background learning and subtraction (blobmocap.background, METHOD.md §3 step 1).

Data: a synthetic room made here — colour gradients, a smooth texture and a sharp edge,
with Gaussian sensor noise of 2.5 DN per channel (as the studio renderer), seeded. A
foreground square of a clothing colour and a shadow (the room dimmed to 60 %) are
painted in. Tolerances: square found > 99 %, shadow flagged < 1 %, false positives on a
fresh empty frame < 0.5 % (they are in fact 0 after the opening).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.stats import chi2

from blobmocap.background import (
    BackgroundModel,
    _chi2_3_isf,
    bounding_rect,
    foreground_mask,
    learn_background,
    load_backgrounds,
)
from blobmocap.errors import InputError
from blobmocap.types import ImageSize

NOISE_DN = 2.5
SQUARE = (200, 60, 260, 120)  # x0, y0, x1, y1 (exclusive)
SHADOW = (20, 150, 120, 200)


def room(h=240, w=320, seed=0) -> np.ndarray:
    """(H, W, 3) float32 BGR noise-free empty room."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    img = np.dstack([90 + 60 * xx / w, 110 + 40 * yy / h, 140 - 30 * xx / w])
    tex = cv2.GaussianBlur(rng.normal(0, 15, (h, w)).astype(np.float32), (0, 0), 2)
    img = img + tex[..., None]
    img[:, w // 2 : w // 2 + 4] += 60  # a door frame: a sharp edge
    return img.astype(np.float32)


def shoot(img: np.ndarray, rng) -> np.ndarray:
    """One camera frame: + sensor noise, rounded to uint8."""
    return np.clip(np.rint(img + rng.normal(0, NOISE_DN, img.shape)), 0, 255).astype(np.uint8)


def scene(base: np.ndarray) -> np.ndarray:
    out = base.copy()
    x0, y0, x1, y1 = SQUARE
    out[y0:y1, x0:x1] = (70, 125, 45)  # BGR of the studio's green trousers
    x0, y0, x1, y1 = SHADOW
    out[y0:y1, x0:x1] *= 0.6
    return out


@pytest.mark.parametrize("n_images", [1, 3])
def test_mask_finds_the_square_not_the_shadow(n_images):
    rng = np.random.default_rng(1)
    base = room()
    model = learn_background([shoot(base, rng) for _ in range(n_images)])
    assert isinstance(model, BackgroundModel) and model.n_images == n_images
    mask = foreground_mask(model, shoot(scene(base), rng))
    assert mask.dtype == bool and mask.shape == base.shape[:2]
    x0, y0, x1, y1 = SQUARE
    assert mask[y0:y1, x0:x1].mean() > 0.99
    sx0, sy0, sx1, sy1 = SHADOW
    assert mask[sy0:sy1, sx0:sx1].mean() < 0.01
    outside = mask.copy()
    outside[y0:y1, x0:x1] = False
    assert outside.mean() < 0.005
    rect = bounding_rect(mask)
    assert rect is not None and np.all(np.abs(np.subtract(rect, SQUARE)) <= 1), rect


def test_shadow_suppression_can_be_turned_off():
    rng = np.random.default_rng(2)
    base = room()
    model = learn_background([shoot(base, rng)])
    mask = foreground_mask(model, shoot(scene(base), rng), shadow_ratio=None)
    sx0, sy0, sx1, sy1 = SHADOW
    assert mask[sy0:sy1, sx0:sx1].mean() > 0.99  # a 40 % dimming is far beyond the noise


@pytest.mark.parametrize("pre_test", [True, False])
def test_pixels_marked_not_shadow_are_kept(pre_test):
    """``not_shadow`` keeps the shadow's pixels it marks (the left half) and only those,
    in the whole frame and in a window, with the integer pre-test and without."""
    rng = np.random.default_rng(5)
    base = room()
    model = learn_background([shoot(base, rng)])
    frame = shoot(scene(base), rng)
    keep = np.zeros(base.shape[:2], bool)
    keep[:, :70] = True
    sx0, sy0, sx1, sy1 = SHADOW
    if not pre_test:
        object.__setattr__(model, "_pre_ok", False)
    try:
        mask = foreground_mask(model, frame, not_shadow=keep, open_px=0)
        assert mask[sy0 + 1 : sy1 - 1, sx0 + 1 : 70].mean() > 0.99
        assert mask[sy0:sy1, 72:sx1].mean() < 0.01
        win = (10, 140, 200, 230)
        part = foreground_mask(model, frame[140:230, 10:200], window=win, not_shadow=keep[140:230, 10:200], open_px=0)
        np.testing.assert_array_equal(part, mask[140:230, 10:200])
        with pytest.raises(ValueError, match="not_shadow"):
            foreground_mask(model, frame, not_shadow=keep[:10])
    finally:
        object.__setattr__(model, "_pre_ok", True)


@pytest.mark.parametrize("n_images", [1, 2, 5])
def test_false_positive_rate_on_a_fresh_empty_frame(n_images):
    rng = np.random.default_rng(3)
    base = room()
    model = learn_background([shoot(base, rng) for _ in range(n_images)])
    frame = shoot(base, rng)
    assert foreground_mask(model, frame).mean() < 0.005
    assert foreground_mask(model, frame, open_px=0).mean() < 0.005  # even before the opening
    assert bounding_rect(foreground_mask(model, frame)) is None


def test_noise_estimate_is_close_to_the_truth():
    rng = np.random.default_rng(4)
    flat = np.full((120, 160, 3), 120.0, np.float32)
    one = learn_background([shoot(flat, rng)], jitter_px=0.0)
    # new frame - stored frame: both noisy, so sqrt(2) x the sensor noise
    assert np.median(one.sigma) == pytest.approx(math.sqrt(2) * NOISE_DN, rel=0.1)
    many = learn_background([shoot(flat, rng) for _ in range(6)])
    assert np.median(many.sigma) == pytest.approx(math.sqrt(1 + 1 / 6) * NOISE_DN, rel=0.15)


def test_chi2_quantile():
    for p in (1e-2, 1e-4, 1e-6):
        assert _chi2_3_isf(p) == pytest.approx(chi2.isf(p, 3), rel=1e-6)


def test_bounding_rect_groups_nearby_regions_and_ignores_far_ones():
    mask = np.zeros((240, 320), bool)
    assert bounding_rect(mask) is None
    mask[50:150, 100:140] = True  # body
    mask[60:70, 150:158] = True  # a hand 10 px off the body
    mask[200:204, 5:9] = True  # a speck far away
    assert bounding_rect(mask) == (100, 50, 158, 150)
    assert bounding_rect(mask, gap_frac=0.0) == (100, 50, 140, 150)


def test_input_validation():
    with pytest.raises(ValueError, match="at least one"):
        learn_background([])
    with pytest.raises(ValueError, match="uint8 BGR"):
        learn_background([np.zeros((10, 10), np.uint8)])
    with pytest.raises(ValueError, match="like images\\[0\\]"):
        learn_background([np.zeros((10, 10, 3), np.uint8), np.zeros((10, 12, 3), np.uint8)])
    model = learn_background([shoot(room(60, 80), np.random.default_rng(0))])
    with pytest.raises(ValueError, match="expected \\(60, 80, 3\\)"):
        foreground_mask(model, np.zeros((60, 81, 3), np.uint8))
    with pytest.raises(ValueError, match="bool"):
        bounding_rect(np.zeros((4, 4), np.uint8))


def test_load_backgrounds(tmp_path):
    rng = np.random.default_rng(5)
    base = room()
    bg = tmp_path / "background"
    (bg / "cam_1").mkdir(parents=True)
    assert cv2.imwrite(str(bg / "cam_0.png"), shoot(base, rng))
    for j in range(3):
        assert cv2.imwrite(str(bg / "cam_1" / f"{j:06d}.png"), shoot(base, rng))
    models = load_backgrounds(bg, ["cam_0", "cam_1"])
    assert models["cam_0"].n_images == 1 and models["cam_1"].n_images == 3
    small = load_backgrounds(bg, ["cam_0"], size=ImageSize(120, 160))
    assert small["cam_0"].size == ImageSize(120, 160)

    with pytest.raises(InputError) as err:
        load_backgrounds(bg, ["cam_0", "cam_7"])
    assert str(bg / "cam_7.png") in str(err.value)
    with pytest.raises(InputError, match="not found"):
        load_backgrounds(tmp_path / "nowhere", ["cam_0"])
    (bg / "cam_2.png").write_bytes(b"garbage")
    with pytest.raises(InputError, match="cannot read") as err:
        load_backgrounds(bg, ["cam_2"])
    assert str(bg / "cam_2.png") in str(err.value)
