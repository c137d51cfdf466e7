"""`blobmocap learn-colors`: a separability report, and a clear warning when a clothing
colour is too close to skin."""

from __future__ import annotations

from pathlib import Path

from blobmocap.cli import main
from blobmocap.colour import load_colour_model

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"


def _render(out: Path, *extra: str) -> None:
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "0.4", "--cameras", "2", "--images", "--quiet", *extra]) == 0


def test_default_clothes_separate(tmp_path: Path, capsys) -> None:
    _render(tmp_path / "s")
    capsys.readouterr()
    assert main(["learn-colors", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out
    assert "skin" in text and "socks" in text and "no warnings" in text.lower()
    model = load_colour_model(tmp_path / "s" / "colors.toml")
    assert set(model.classes) == {"skin", "shirt", "trousers", "socks"}


def test_shirt_close_to_skin_is_warned_about(tmp_path: Path, capsys) -> None:
    _render(tmp_path / "s", "--color", "shirt=205,150,125")
    capsys.readouterr()
    assert main(["learn-colors", str(tmp_path / "s")]) == 0
    text = capsys.readouterr().out.lower()
    assert "no warnings" not in text and "warning" in text and "shirt" in text and "skin" in text
