"""Tests of the eq. 1 colour model and eq. 2 identification (blobmocap.colour, METHOD.md
§2.1-2.2).

Data: synthetic shaded cloth made here — each class's albedo (the studio's default
clothing colours) times an intensity ramp, plus Gaussian sensor noise (sigma 2.5 DN, as
the studio renderer), seeded. Tolerances: eq. 1 recovery 1e-9 (noise-free floats);
held-out identification > 97 % per class; the full LUT equals the exact path exactly.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from blobmocap.colour import (
    DARK_FLOOR_INTENSITY,
    ColourLUT,
    ColourModel,
    build_lut,
    colour_errors,
    fit_eq1,
    identify,
    identify_exact,
    learn_colour_model,
    load_colour_model,
    load_patches,
    save_colour_model,
    separability_report,
)
from blobmocap.conventions import COLOR_CLASSES
from blobmocap.errors import InputError

DEFAULTS_RGB = {
    "skin": (214, 160, 130),
    "shirt": (40, 80, 185),
    "trousers": (45, 125, 70),
    "socks": (235, 205, 40),
}
NOISE_DN = 2.5


def shaded_patch(rgb, rng, *, size=(48, 64), shade=(0.3, 1.05), noise=NOISE_DN, alpha=True):
    """(H, W, 4) uint8 BGRA cloth: albedo x (a ramp across the patch with a random
    wobble) + Gaussian noise; alpha 255 except a transparent border column."""
    h, w = size
    ramp = np.linspace(shade[0], shade[1], w)[None, :] + rng.uniform(-0.03, 0.03, (h, 1))
    ramp = np.clip(ramp, shade[0], shade[1])
    bgr = np.asarray(rgb[::-1], np.float64)
    img = bgr * ramp[..., None] + rng.normal(0.0, noise, (h, w, 3))
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    if not alpha:
        return img
    a = np.full((h, w), 255, np.uint8)
    a[:, 0] = 0
    return np.dstack([img, a])


def make_patches(colours, seed, n=2, **kw):
    rng = np.random.default_rng(seed)
    return {c: [shaded_patch(v, rng, **kw) for _ in range(n)] for c, v in colours.items()}


@pytest.fixture(scope="module")
def model() -> ColourModel:
    return learn_colour_model(make_patches(DEFAULTS_RGB, seed=1))


@pytest.fixture(scope="module")
def lut(model) -> ColourLUT:
    return build_lut(model)


@pytest.fixture(scope="module")
def held_out() -> dict[str, np.ndarray]:
    """Per class (H, W, 3) uint8 BGR held-out shaded cloth (another seed, random shades)."""
    rng = np.random.default_rng(99)
    out = {}
    for c, v in DEFAULTS_RGB.items():
        shade = rng.uniform(0.32, 1.02, (40, 80))
        img = np.asarray(v[::-1], np.float64) * shade[..., None] + rng.normal(0, NOISE_DN, (40, 80, 3))
        out[c] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return out


def test_eq1_fit_recovers_known_coefficients_on_noise_free_data():
    # Coefficients consistent with i = (r + g + b) / 3: quadratic terms sum to 0, linear to 3.
    coef = np.array([[0.0010, 1.10], [-0.0004, 0.95], [-0.0006, 0.95]])
    i = np.linspace(20.0, 200.0, 57)
    rgb = coef[:, 0][None] * i[:, None] ** 2 + coef[:, 1][None] * i[:, None]
    np.testing.assert_allclose(rgb.mean(axis=1), i, rtol=1e-12)
    np.testing.assert_allclose(fit_eq1(rgb), coef, rtol=1e-9, atol=1e-12)


def test_learnt_coefficients_match_the_albedo(model):
    # Shading scales the albedo, so each channel is linear in i: c = 3 albedo_c / sum(albedo) i.
    for k, name in enumerate(model.classes):
        albedo = np.asarray(DEFAULTS_RGB[name], np.float64)
        np.testing.assert_allclose(model.coef[k, :, 1], 3 * albedo / albedo.sum(), atol=0.02)
        np.testing.assert_allclose(model.coef[k, :, 0], 0.0, atol=2e-4)


def test_class_order_follows_conventions(model):
    assert model.classes == COLOR_CLASSES
    assert np.all(model.intensity_range[:, 0] >= DARK_FLOOR_INTENSITY)


def test_held_out_shaded_pixels_are_identified(model, lut, held_out):
    for k, name in enumerate(model.classes):
        ids = identify(lut, held_out[name])
        assert ids.dtype == np.int8 and ids.shape == held_out[name].shape[:2]
        assert np.mean(ids == k) > 0.97, name


def test_lut_equals_exact_path(model, lut, held_out):
    rng = np.random.default_rng(5)
    random_colours = rng.integers(0, 256, (300, 400, 3), dtype=np.uint8)
    for img in (*held_out.values(), random_colours):
        np.testing.assert_array_equal(lut.identify(img), identify_exact(model, img))
    assert np.array_equal(identify(model, random_colours), identify_exact(model, random_colours))
    assert lut.table.shape == (1 << 24,) and lut.table.dtype == np.int8


def test_quantised_lut_is_close_to_exact(model, held_out):
    lut6 = build_lut(model, bits=6)
    assert lut6.table.shape == (1 << 18,)
    for img in held_out.values():
        assert np.mean(lut6.identify(img) != identify_exact(model, img)) < 0.01


def test_dark_pixels_and_foreign_colours_are_unknown(model, lut):
    dark = np.full((4, 4, 3), 8, np.uint8)  # intensity 8 < the dark floor
    dark[..., 2] = 14  # a reddish, skin-like near-black
    assert np.all(lut.identify(dark) == -1)
    grey = np.full((4, 4, 3), 128, np.uint8)  # neutral grey is none of the classes
    assert np.all(lut.identify(grey) == -1)


def test_colour_errors_are_eq2(model):
    px = np.array([[130, 160, 214], [10, 200, 30]], np.uint8)  # BGR
    e = colour_errors(model, px)
    i = px.astype(np.float64).sum(axis=1) / 3
    rgb = px[:, ::-1].astype(np.float64)
    ref = ((rgb[None] - model.model_rgb(i)) ** 2).sum(axis=2).T
    np.testing.assert_allclose(e, ref, rtol=1e-4, atol=1e-3)


def test_toml_round_trip(model, tmp_path, held_out):
    path = tmp_path / "colors.toml"
    save_colour_model(model, path)
    assert 'equation = "METHOD.md eq. 1"' in path.read_text()
    back = load_colour_model(path)
    assert back.classes == model.classes
    np.testing.assert_array_equal(back.coef, model.coef)
    np.testing.assert_array_equal(back.threshold, model.threshold)
    np.testing.assert_array_equal(back.intensity_range, model.intensity_range)
    np.testing.assert_array_equal(identify(back, held_out["skin"]), identify(model, held_out["skin"]))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("this is [not toml", "not valid TOML"),
        ("[meta]\nequation = 'something else'\n", "not a colour model"),
        ("[meta]\nequation = 'METHOD.md eq. 1'\n", "no [classes"),
        (
            "[meta]\nequation = 'METHOD.md eq. 1'\n[classes.skin]\nr = [1.0]\ng = [0.0, 1.0]\n"
            "b = [0.0, 1.0]\nthreshold = 10.0\nintensity_range = [16.0, 200.0]\n",
            "classes.skin.r",
        ),
        (
            "[meta]\nequation = 'METHOD.md eq. 1'\n[classes.skin]\nr = [0.0, 1.0]\ng = [0.0, 1.0]\n"
            "b = [0.0, 1.0]\nthreshold = -1.0\nintensity_range = [16.0, 200.0]\n",
            "threshold",
        ),
        (
            "[meta]\nequation = 'METHOD.md eq. 1'\n[classes.skin]\nr = [0.0, 1.0]\ng = [0.0, 1.0]\n"
            "b = [0.0, 1.0]\nthreshold = 5.0\nintensity_range = [200.0, 16.0]\n",
            "lo <= hi",
        ),
    ],
)
def test_malformed_model_file_is_an_input_error(tmp_path, text, needle):
    path = tmp_path / "colors.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_colour_model(path)
    assert str(path) in str(err.value) and needle in str(err.value)
    assert "\n" not in str(err.value)


def test_missing_model_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_colour_model(tmp_path / "nope.toml")


def test_separability_defaults_have_no_warning(model):
    patches = make_patches(DEFAULTS_RGB, seed=1)
    text, conf = separability_report(model, patches)
    assert "WARNING" not in text
    k = len(model.classes)
    assert conf.shape == (k, k + 1) and conf.dtype == np.int64
    n_px = [sum(int((p[..., 3] >= 128).sum()) for p in patches[c]) for c in model.classes]
    assert conf.sum(axis=1).tolist() == n_px
    assert np.all(np.diag(conf) / conf.sum(axis=1) > 0.97)


def test_separability_flags_a_shirt_close_to_skin():
    colours = dict(DEFAULTS_RGB, shirt=(200, 150, 120))
    patches = make_patches(colours, seed=2)
    close = learn_colour_model(patches)
    text, conf = separability_report(close, patches)
    warnings = [line for line in text.splitlines() if line.startswith("WARNING")]
    assert any("skin" in w and "shirt" in w for w in warnings), text
    assert not any("trousers" in w or "socks" in w for w in warnings), text
    s, h = close.classes.index("skin"), close.classes.index("shirt")
    assert conf[h, s] / conf[h].sum() > 0.02


def test_learn_validates_input():
    with pytest.raises(ValueError, match="BGRA"):
        learn_colour_model({"skin": [np.zeros((4, 4), np.uint8)]})
    with pytest.raises(ValueError, match="opaque pixels"):
        learn_colour_model({"skin": [np.zeros((8, 8, 4), np.uint8)]})
    with pytest.raises(ValueError, match="expected \\(H, W, 3\\) uint8"):
        identify_exact(learn_colour_model(make_patches({"skin": DEFAULTS_RGB["skin"]}, 3)), np.zeros((4, 4), np.uint8))


# --------------------------------------------------------------------------- load_patches


def write_colors_dir(root, patches):
    for name, imgs in patches.items():
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        for j, img in enumerate(imgs):
            assert cv2.imwrite(str(d / f"p{j}.png"), img)


def test_load_patches_round_trip(tmp_path):
    patches = make_patches(DEFAULTS_RGB, seed=4, n=1)
    patches["socks"] = [shaded_patch(DEFAULTS_RGB["socks"], np.random.default_rng(0), alpha=False)]
    write_colors_dir(tmp_path / "colors", patches)
    back = load_patches(tmp_path / "colors")
    assert list(back) == list(COLOR_CLASSES)
    np.testing.assert_array_equal(back["skin"][0], patches["skin"][0])
    socks = back["socks"][0]
    assert socks.shape[2] == 4 and np.all(socks[..., 3] == 255)  # no alpha: all opaque
    np.testing.assert_array_equal(socks[..., :3], patches["socks"][0])


def test_load_patches_input_errors(tmp_path):
    colors = tmp_path / "colors"
    with pytest.raises(InputError) as err:
        load_patches(colors)
    assert str(colors) in str(err.value)

    write_colors_dir(colors, {c: p for c, p in make_patches(DEFAULTS_RGB, 4, n=1).items() if c != "socks"})
    with pytest.raises(InputError) as err:
        load_patches(colors)
    assert str(colors / "socks") in str(err.value)

    empty = np.zeros((8, 8, 4), np.uint8)
    write_colors_dir(colors, {"socks": [empty]})
    with pytest.raises(InputError, match="empty") as err:
        load_patches(colors)
    assert str(colors / "socks") in str(err.value)

    (colors / "socks" / "p0.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="cannot read") as err:
        load_patches(colors)
    assert str(colors / "socks" / "p0.png") in str(err.value)
