"""Bad input: one clear line naming the file and the problem, exit code 2, no traceback."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"


def run(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "BLOBMOCAP_STRICT"}
    return subprocess.run([sys.executable, "-m", "blobmocap.cli", *args], capture_output=True, text=True, env=env, timeout=120)


def one_line_error(p: subprocess.CompletedProcess, *needles: str) -> None:
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    for n in needles:
        assert n in lines[0], lines[0]


def test_zero_and_negative_camera_count(tmp_path: Path) -> None:
    one_line_error(run("synth", "--bvh", str(DEMO), "--out", str(tmp_path / "s"), "--cameras", "0"), "--cameras")
    one_line_error(run("synth", "--bvh", str(DEMO), "--out", str(tmp_path / "s"), "--cameras", "-3"), "--cameras")


def test_missing_bvh(tmp_path: Path) -> None:
    one_line_error(run("synth", "--bvh", str(tmp_path / "nope.bvh"), "--out", str(tmp_path / "s")), "nope.bvh", "not found")


def test_bvh_without_needed_joints(tmp_path: Path) -> None:
    bad = tmp_path / "tiny.bvh"
    bad.write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n"
        " End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0 0 0 0\n"
    )
    one_line_error(run("synth", "--bvh", str(bad), "--out", str(tmp_path / "s")), "tiny.bvh")


def test_malformed_bvh(tmp_path: Path) -> None:
    bad = tmp_path / "broken.bvh"
    bad.write_text("this is not a bvh file\n")
    one_line_error(run("synth", "--bvh", str(bad), "--out", str(tmp_path / "s")), "broken.bvh")


def test_unwritable_output_folder() -> None:
    # /proc refuses new folders even to root, so this runs everywhere (CI is root).
    one_line_error(run("synth", "--bvh", str(DEMO), "--out", "/proc/blobmocap-test/s", "--seconds", "0.1"), "not writable")


def test_output_path_is_a_file(tmp_path: Path) -> None:
    f = tmp_path / "file.txt"
    f.write_text("x")
    one_line_error(run("synth", "--bvh", str(DEMO), "--out", str(f / "s"), "--seconds", "0.1"), "file.txt")


def test_missing_calibration(tmp_path: Path) -> None:
    (tmp_path / "sess").mkdir()
    one_line_error(run("process", str(tmp_path / "sess")), "calibration.toml")


def test_malformed_calibration(tmp_path: Path) -> None:
    s = tmp_path / "sess"
    s.mkdir()
    (s / "calibration.toml").write_text("[cam_0]\nname = 'a'\nsize = [640, 480]\nmatrix = 'oops'\n")
    one_line_error(run("process", str(s)), "calibration.toml")


def test_help_is_instant_and_lists_jobs() -> None:
    p = run("--help")
    assert p.returncode == 0
    for job in ("synth", "learn-colors", "process", "demo"):
        assert job in p.stdout
