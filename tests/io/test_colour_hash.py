"""colors.toml records a SHA-256 of what it was learnt from (the patches in colors/ and
session.toml's colours); process and live relearn a stale one with one warning, and use a
hand-written one (no colors/ to learn from) as it is (issue 14, deliverable 4)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.colour import (
    colour_inputs_sha256,
    learn_colour_model,
    load_colour_model,
    save_colour_model,
    stored_inputs_sha256,
)
from blobmocap.io.inputs import colour_lut
from blobmocap.io.session import read_session_info, session_paths, write_session_info
from blobmocap.io.summary import RunSummary
from blobmocap.studio.subject import DEFAULT_COLORS_RGB


def _patch(rgb, rng) -> np.ndarray:
    """(24, 32, 4) uint8 BGRA shaded cloth with sensor noise, all opaque."""
    ramp = np.linspace(0.35, 1.0, 32)[None, :, None]
    img = np.asarray(rgb[::-1], np.float64) * ramp + rng.normal(0.0, 2.0, (24, 32, 3))
    bgr = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.dstack([bgr, np.full((24, 32), 255, np.uint8)])


def _write_patch(root: Path, name: str, rgb, seed: int) -> None:
    d = root / "colors" / name
    d.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(d / "000.png"), _patch(rgb, np.random.default_rng(seed)))


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A session folder with just session.toml and the colour patches of the four classes."""
    root = tmp_path / "s"
    root.mkdir()
    write_session_info(root, fps=30.0, height_m=1.7, colors_rgb=DEFAULT_COLORS_RGB)
    for k, (name, rgb) in enumerate(DEFAULT_COLORS_RGB.items()):
        _write_patch(root, name, rgb, seed=k)
    return root


def _lut(root: Path) -> tuple[object, RunSummary]:
    summary = RunSummary(echo=False)
    lut = colour_lut(session_paths(root), summary, read_session_info(root).colors_rgb)
    return lut, summary


def _relearnt(summary: RunSummary) -> list[str]:
    return [w for w in summary.warnings if "relearnt" in w]


def test_learnt_model_records_the_hash_and_is_reused(session: Path) -> None:
    _, first = _lut(session)
    assert not _relearnt(first)
    stored = stored_inputs_sha256(session / "colors.toml")
    assert stored == colour_inputs_sha256(session / "colors", DEFAULT_COLORS_RGB)
    assert len(stored) == 64
    before = (session / "colors.toml").read_bytes()
    _, again = _lut(session)
    assert not again.warnings  # unchanged inputs: used as is, not rewritten
    assert (session / "colors.toml").read_bytes() == before


def test_changed_patch_is_relearnt_with_one_warning(session: Path) -> None:
    _lut(session)
    old = load_colour_model(session / "colors.toml")
    _write_patch(session, "shirt", (150, 40, 60), seed=9)  # a red shirt now
    _, summary = _lut(session)
    assert len(_relearnt(summary)) == 1 and "colors.toml" in _relearnt(summary)[0]
    new = load_colour_model(session / "colors.toml")
    k = new.classes.index("shirt")
    assert not np.allclose(new.coef[k], old.coef[k])  # the shirt's model is the new colour's
    assert stored_inputs_sha256(session / "colors.toml") == colour_inputs_sha256(session / "colors", DEFAULT_COLORS_RGB)
    _, again = _lut(session)
    assert not _relearnt(again)


def test_changed_session_colours_are_relearnt(session: Path) -> None:
    _lut(session)
    colours = dict(DEFAULT_COLORS_RGB, socks=(250, 250, 250))
    write_session_info(session, fps=30.0, height_m=1.7, colors_rgb=colours)
    _, summary = _lut(session)
    assert len(_relearnt(summary)) == 1
    assert stored_inputs_sha256(session / "colors.toml") == colour_inputs_sha256(session / "colors", colours)


def test_model_without_a_hash_is_relearnt_when_its_patches_are_there(session: Path) -> None:
    _lut(session)
    save_colour_model(load_colour_model(session / "colors.toml"), session / "colors.toml")  # as before the hash
    assert stored_inputs_sha256(session / "colors.toml") is None
    _, summary = _lut(session)
    assert len(_relearnt(summary)) == 1 and "no hash" in _relearnt(summary)[0]
    assert stored_inputs_sha256(session / "colors.toml") is not None


def test_hand_written_model_without_patches_is_used_as_is(session: Path, tmp_path: Path) -> None:
    import shutil  # noqa: PLC0415

    _lut(session)
    hand = tmp_path / "hand"
    hand.mkdir()
    save_colour_model(load_colour_model(session / "colors.toml"), hand / "colors.toml")
    before = (hand / "colors.toml").read_bytes()
    _, summary = _lut(hand)
    assert not summary.warnings
    assert (hand / "colors.toml").read_bytes() == before
    # and a model with a hash whose colors/ is gone: nothing to relearn from, used as is
    shutil.rmtree(session / "colors")
    _, summary = _lut(session)
    assert not summary.warnings


def test_learn_colors_command_records_the_hash(session: Path, capsys) -> None:
    assert main(["learn-colors", str(session)]) == 0
    capsys.readouterr()
    assert stored_inputs_sha256(session / "colors.toml") == colour_inputs_sha256(session / "colors", DEFAULT_COLORS_RGB)
    # what learn-colors wrote is what a run would learn: process / live reuse it silently
    _, summary = _lut(session)
    assert not summary.warnings
    model = learn_colour_model({c: [cv2.imread(str(p), cv2.IMREAD_UNCHANGED) for p in sorted((session / "colors" / c).glob("*.png"))]
                                for c in DEFAULT_COLORS_RGB})
    np.testing.assert_array_equal(model.coef, load_colour_model(session / "colors.toml").coef)
