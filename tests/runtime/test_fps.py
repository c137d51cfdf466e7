"""The session's frame rate end to end (issue 12, deliverable 2): the same motion rendered
at 30 and at 60 fps comes back as the same joints, and a session whose ``fps`` disagrees
with its videos' own rate gets a warning (and still runs)."""

from __future__ import annotations

import json
import re
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.conventions import JOINTS
from blobmocap.io.csvio import read_csv

pytestmark = pytest.mark.slow

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
SEED = 3
#: The two renders cover the same stretch of the clip: 2 s at 30 fps are the frames at
#: 0, 1/30, ... 59/30 s (60 frames); 1.97 s at 60 fps end at 118/60 = 59/30 s too (119
#: frames; 2 s would add one at 119/60 s that the 30 fps run has no counterpart of, and
#: the session-level estimates, e.g. the torso blob's depth, would see a different motion).
RENDERS = {30: (2.0, 60), 60: (1.97, 119)}  # fps -> (--seconds, frames)


def synth(out: Path, fps: float, seconds: float, *extra: str) -> Path:
    argv = ["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", str(seconds), "--fps", str(fps),
            "--seed", str(SEED), "--quiet", *extra]
    assert main(argv) == 0
    return out


def set_fps(session: Path, fps: float) -> None:
    """Rewrite session.toml's ``[session] fps`` (and check the file says so)."""
    toml = session / "session.toml"
    text, n = re.subn(r"(?m)^fps = .*$", f"fps = {fps!r}", toml.read_text())
    assert n == 1, text
    toml.write_text(text)
    assert tomllib.loads(toml.read_text())["session"]["fps"] == fps


def linked_copy(src: Path, dst: Path) -> Path:
    """A copy of a session without its outputs; the videos are symlinked."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("videos", "output"))
    (dst / "videos").symlink_to(src / "videos", target_is_directory=True)
    return dst


def joints(session: Path, which: str) -> tuple[np.ndarray, np.ndarray]:
    """(time_s (F,), joints (F, J, 3) m) of ``which``/joints3d.csv ("output" or "truth")."""
    cols, a = read_csv(session / which / "joints3d.csv")
    assert cols[:2] == ["frame", "time_s"] and len(cols) == 2 + 3 * len(JOINTS)
    return a[:, 1], a[:, 2:].reshape(len(a), len(JOINTS), 3)


def warnings_of(session: Path) -> list[str]:
    return json.loads((session / "output" / "summary.json").read_text())["warnings"]


def rate_warnings(session: Path) -> list[str]:
    return [w for w in warnings_of(session) if "own rate" in w]


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[int, Path]:
    """The walk rendered (4 cameras, mp4) and processed at 30 and at 60 fps."""
    root = tmp_path_factory.mktemp("fps")
    out = {}
    for fps, (seconds, _) in RENDERS.items():
        s = synth(root / f"walk{fps}", fps, seconds)
        assert main(["process", str(s), "--quiet"]) == 0
        out[fps] = s
    return out


def test_the_renders_show_the_same_motion_at_the_same_times(runs: dict[int, Path]) -> None:
    t30, g30 = joints(runs[30], "truth")
    t60, g60 = joints(runs[60], "truth")
    assert len(t30) == RENDERS[30][1] and len(t60) == RENDERS[60][1]
    np.testing.assert_allclose(t60[::2], t30, atol=1e-4)  # every second 60 fps frame is a 30 fps one
    np.testing.assert_allclose(t60[1::2], t30[:-1] + 1 / 60, atol=1e-4)  # and the others lie between
    # The same poses; only the centring on the volume (the pelvis' mean over the frames)
    # puts a constant horizontal offset of a few mm between the two truths.
    offset = g60[::2] - g30
    mean = offset.reshape(-1, 3).mean(axis=0)
    assert np.abs(offset - mean).max() < 1e-4, np.abs(offset - mean).max()
    assert np.linalg.norm(mean) < 0.005 and abs(mean[2]) < 1e-6, mean
    # the outputs are on the same time axis, and session.toml agrees with the mp4s
    for fps, s in runs.items():
        t, _ = joints(s, "output")
        np.testing.assert_allclose(t, joints(s, "truth")[0], atol=1e-4)
        assert tomllib.loads((s / "session.toml").read_text())["session"]["fps"] == fps
        assert rate_warnings(s) == []


def test_the_joints_agree_at_30_and_60_fps(runs: dict[int, Path]) -> None:
    """The issue's criterion: the joints agree within 1 cm median (all joints, all the 30
    fps run's frames, the 60 fps run's at the same times)."""
    t30, o30 = joints(runs[30], "output")
    t60, o60 = joints(runs[60], "output")
    at = np.searchsorted(t60, t30)
    np.testing.assert_allclose(t60[at], t30, atol=1e-4)
    # the truths' constant centring offset (see above) is not the method's
    shift = (joints(runs[60], "truth")[1][at] - joints(runs[30], "truth")[1]).reshape(-1, 3).mean(axis=0)
    d = np.linalg.norm(o60[at] - shift - o30, axis=2)  # (F, J) m
    assert np.isfinite(d).all()
    median_cm = float(np.median(d)) * 100
    assert median_cm < 1.0, f"30 vs 60 fps: median {median_cm:.2f} cm over {d.size} joint positions"


def test_a_session_fps_that_disagrees_with_the_videos_warns(runs: dict[int, Path], tmp_path: Path) -> None:
    s = linked_copy(runs[30], tmp_path / "at25")
    set_fps(s, 25.0)
    assert main(["process", str(s), "--quiet", "--max-frames", "15"]) == 0  # still runs
    _, out = joints(s, "output")
    assert len(out) == 15
    lines = rate_warnings(s)
    videos = sorted((s / "videos").glob("*.mp4"))
    assert len(videos) == 4 and len(lines) == len(videos), lines
    for v in videos:  # one line per video, naming it and both rates
        mine = [ln for ln in lines if v.name in ln]
        assert len(mine) == 1, lines
        assert "30 fps" in mine[0] and "says 25" in mine[0], mine[0]
    # within 1 % is agreement
    s = linked_copy(runs[30], tmp_path / "at30.2")
    set_fps(s, 30.2)
    assert main(["process", str(s), "--quiet", "--max-frames", "3"]) == 0
    assert rate_warnings(s) == []


def test_a_png_session_has_no_rate_to_disagree_with(tmp_path: Path) -> None:
    s = synth(tmp_path / "png", 30, 0.5, "--images", "--cameras", "2")
    assert not list((s / "videos").glob("*.mp4"))
    set_fps(s, 25.0)
    assert main(["process", str(s), "--quiet"]) == 0
    assert rate_warnings(s) == []
    assert len(joints(s, "output")[1]) == 15
