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


# -- unwritable output or session folders (issue 14, deliverable 4) ----------------------
def _blocked(path: Path) -> Path:
    """``path`` made a folder nothing can be written into: read-only, or for root (whom
    chmod does not stop; CI runs as root) a regular file in its place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        path.mkdir()
        path.chmod(0o555)
    else:
        path.write_text("a file where the folder should be\n")
    return path


def _session_with_calibration(root: Path) -> Path:
    """Enough of a session for process and live to get to their output folder check."""
    root.mkdir(parents=True)
    (root / "calibration.toml").write_text("[cam_0]\nname = 'cam0'\n")
    return root


def test_process_and_live_with_an_unwritable_output_folder(tmp_path: Path) -> None:
    s = _session_with_calibration(tmp_path / "sess")
    out = _blocked(s / "output")
    one_line_error(run("process", str(s), "--quiet"), str(out), "not writable")
    one_line_error(run("live", str(s), "--quiet", "--publish", "none"), str(out), "not writable")


def test_synth_into_an_unwritable_folder(tmp_path: Path) -> None:
    out = _blocked(tmp_path / "s")
    one_line_error(run("synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "0.1"), str(out), "not writable")


def test_demo_into_an_unwritable_folder(tmp_path: Path) -> None:
    out = _blocked(tmp_path / "demo" / "output")
    one_line_error(run("demo", "--out", str(out.parent), "--headless", "--quiet"), str(out), "not writable")


def test_render_into_an_unwritable_folder(tmp_path: Path) -> None:
    from blobmocap.conventions import JOINTS, xyz_columns  # noqa: PLC0415

    s = tmp_path / "sess"
    (s / "output").mkdir(parents=True)
    header = ",".join(["frame", "time_s", *xyz_columns(JOINTS)])
    rows = [",".join([str(f), f"{f / 30:.6f}", *["0.5"] * (3 * len(JOINTS))]) for f in range(3)]
    (s / "output" / "joints3d.csv").write_text("\n".join([header, *rows]) + "\n")
    out = _blocked(s / "output" / "render")
    one_line_error(run("render", str(s), "--no-overlay", "--no-ball", "--quiet"), str(out), "not writable")


def test_learn_colors_into_an_unwritable_session_folder(tmp_path: Path) -> None:
    import cv2  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from blobmocap.studio.subject import DEFAULT_COLORS_RGB  # noqa: PLC0415

    s = tmp_path / "sess"
    ramp = np.linspace(0.35, 1.0, 32)[None, :, None] * np.ones((24, 1, 1))
    for name, rgb in DEFAULT_COLORS_RGB.items():
        (s / "colors" / name).mkdir(parents=True)
        cv2.imwrite(str(s / "colors" / name / "0.png"), np.rint(np.array(rgb[::-1]) * ramp).astype(np.uint8))
    if os.geteuid() != 0:
        s.chmod(0o555)  # colors.toml cannot be created
    else:
        (s / "colors.toml").mkdir()  # root: a folder where colors.toml is to be written
    p = run("learn-colors", str(s))
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert p.stderr.splitlines() == [ln for ln in p.stderr.splitlines() if "colors.toml" in ln] and len(p.stderr.splitlines()) == 1
    assert "cannot write the colour model" in p.stderr
    assert not (s / "colors.toml").is_file()


def test_a_file_error_no_check_caught_is_still_one_line(tmp_path: Path, monkeypatch, capsys) -> None:
    import blobmocap.cli as cli  # noqa: PLC0415

    monkeypatch.delenv("BLOBMOCAP_STRICT", raising=False)

    def denied(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "out" / "blobs3d.csv"))

    monkeypatch.setattr(cli, "_run_process", denied)
    assert cli.main(["process", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"blobmocap: error: {tmp_path / 'out' / 'blobs3d.csv'}: Permission denied"]

    def bug(args):
        raise OSError("no file named: a bug, not bad input")

    monkeypatch.setattr(cli, "_run_process", bug)
    try:
        cli.main(["process", str(tmp_path)])
    except OSError:
        pass
    else:
        raise AssertionError("an OSError naming no file must not be turned into a user error")
