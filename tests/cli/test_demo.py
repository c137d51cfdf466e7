"""`blobmocap demo` (what `make demo` runs) renders the shipped clip and captures it back."""

from __future__ import annotations

from pathlib import Path

from blobmocap.cli import main


def test_demo_renders_and_processes(tmp_path: Path, capsys) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--seconds", "0.5", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "captured the motion back" in text
    for rel in ("calibration.toml", "videos/cam0.mp4", "truth/joints3d.csv", "output/joints3d.csv", "output/motion.bvh", "output/overlay/cam0.png"):
        assert (out / rel).exists(), rel
