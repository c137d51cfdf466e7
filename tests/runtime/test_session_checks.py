"""Nothing silently wrong (issue 14, deliverable 4): a blob never found over a session,
the facing never measured, or a given stature that the head blob contradicts by more than
5 cm is a warning in summary.json and on the terminal, from process and from live."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.io.session import read_session_info, write_session_info
from blobmocap.io.summary import RunSummary
from blobmocap.runtime.checks import STATURE_TOL_M, SessionChecks, warn_session

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
B = len(BLOBS)


# -- the checks on made-up frames -----------------------------------------------------
def _frame(count, views, head_z=1.6):
    """A Perceived-like frame: one view with the given per-blob pixel counts, fused blobs
    with the given view counts, the head at ``head_z``."""
    xyz = np.zeros((B, 3))
    xyz[BLOB_INDEX["head"], 2] = head_z
    bl = SimpleNamespace(count=np.asarray(count))
    cuffs = SimpleNamespace(xyz=np.full((4, 3), np.nan), held=np.zeros(4, bool))  # no ankles: no stride correction
    return SimpleNamespace(blobs2d=(bl, None), blobs3d=SimpleNamespace(xyz=xyz, views=np.asarray(views)), cuffs3d=cuffs)


def _head_z(stature_m: float) -> float:
    """The head blob's height that body/stature.py reads as ``stature_m`` (it is linear in it)."""
    from blobmocap.body.stature import estimate_stature  # noqa: PLC0415

    return 1.6 * stature_m / estimate_stature(np.full(20, 1.6)).stature_m


def _checked(frames, facing, height=None) -> RunSummary:
    checks = SessionChecks()
    for per in frames:
        checks.add(per, facing)
    summary = RunSummary(echo=False)
    warn_session(summary, checks, Path("s/session.toml"), height)
    return summary


def test_a_clean_session_gives_no_warning() -> None:
    z = _head_z(1.75)  # the head of a 1.75 m subject
    summary = _checked([_frame([50] * B, [2] * B, z) for _ in range(20)], np.array([1.0, 0.0, 0.0]), 1.75)
    assert summary.warnings == []
    assert summary.subject["stature_measured_m"] == pytest.approx(1.75, abs=1e-3)


def test_each_problem_is_one_warning() -> None:
    count = [50] * B
    count[BLOB_INDEX["left_foot"]] = 0  # never in a view
    views = [2] * B
    views[BLOB_INDEX["left_foot"]] = 0
    views[BLOB_INDEX["right_hand"]] = 0  # in a view, never fused
    z = _head_z(1.70 + STATURE_TOL_M + 0.02)
    summary = _checked([_frame(count, views, z) for _ in range(20)], np.full(3, np.nan), 1.70)
    text = "\n".join(summary.warnings)
    assert len(summary.warnings) == 4, text
    assert "left_foot blob never found in any view" in text and "'socks'" in text
    assert "right_hand blob found in the views but never located in 3-D" in text
    assert "facing was never measured" in text
    assert "subject.height_m is 1.70 m but the head blob measures 1.77 m" in text
    assert summary.counts["never_found:left_foot"] == 1 and summary.counts["stature_disagrees"] == 1


def test_a_clamped_stature_beyond_the_same_end_is_no_contradiction() -> None:
    # a 2.20 m subject's head gives 2.10 m (clamped): 2.20 m given is not contradicted ...
    frames = [_frame([50] * B, [2] * B, _head_z(2.2)) for _ in range(20)]
    assert _checked(frames, np.array([0.0, 1.0, 0.0]), 2.20).warnings == []
    # ... but 1.70 m given is
    assert len(_checked(frames, np.array([0.0, 1.0, 0.0]), 1.70).warnings) == 1


def test_no_frames_no_warnings() -> None:
    assert _checked([], np.full(3, np.nan), 1.70).warnings == []


# -- end to end: process and live -----------------------------------------------------
@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A 0.8 s, 3-camera session as PNG frames (subject 1.70 m, session.toml says so)."""
    out = tmp_path_factory.mktemp("checks") / "base"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "0.8", "--cameras", "3", "--images",
                 "--quiet", "--seed", "5"]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("videos", "output", "colors.toml"))
    (dst / "videos").symlink_to(src / "videos", target_is_directory=True)
    return dst


def _without_skin(src: Path, dst: Path) -> Path:
    """A copy whose skin patches show a magenta nobody wears: no skin is ever found."""
    s = _copy(src, dst)
    for p in (s / "colors" / "skin").glob("*.png"):
        p.unlink()
    ramp = np.linspace(0.3, 1.0, 40)[None, :, None]
    bgr = np.clip(np.rint(np.array([200.0, 40.0, 200.0]) * ramp * np.ones((30, 1, 1))), 0, 255).astype(np.uint8)
    assert cv2.imwrite(str(s / "colors" / "skin" / "magenta.png"), bgr)
    return s


def _warnings(s: Path) -> list[str]:
    return json.loads((s / "output" / "summary.json").read_text())["warnings"]


def test_process_warns_when_the_head_is_never_found(rendered: Path, tmp_path: Path, capsys) -> None:
    s = _without_skin(rendered, tmp_path / "s")
    assert main(["process", str(s), "--quiet", "--max-frames", "12"]) == 0
    err = capsys.readouterr().err
    found = [w for w in _warnings(s) if w.startswith("head blob never found in any view")]
    assert len(found) == 1 and "'skin'" in found[0]
    assert "warning: head blob never found" in err  # on the terminal too
    assert any(w.startswith("left_hand blob never found") for w in _warnings(s))
    assert not [w for w in _warnings(s) if "torso blob" in w or "foot blob" in w]  # the others were found


def test_process_warns_when_the_given_stature_is_contradicted(rendered: Path, tmp_path: Path, capsys) -> None:
    s = _copy(rendered, tmp_path / "s")
    info = read_session_info(s)
    write_session_info(s, fps=info.fps, height_m=1.90, colors_rgb=info.colors_rgb)  # the subject is 1.70 m
    assert main(["process", str(s), "--quiet", "--max-frames", "20"]) == 0
    err = capsys.readouterr().err
    warnings = _warnings(s)
    stature = [w for w in warnings if "subject.height_m is 1.90 m but the head blob measures" in w]
    assert len(stature) == 1 and "session.toml" in stature[0] and stature[0] in err
    assert not [w for w in warnings if "never found" in w or "never located" in w or "facing" in w], warnings
    measured = json.loads((s / "output" / "summary.json").read_text())["subject"]["stature_measured_m"]
    assert 1.55 < measured < 1.80


@pytest.mark.slow
def test_live_warns_when_the_head_is_never_found(rendered: Path, tmp_path: Path) -> None:
    from blobmocap.runtime.live import LiveConfig, run_live  # noqa: PLC0415

    s = _without_skin(rendered, tmp_path / "s")
    cfg = LiveConfig(realtime=False, lossless=True, smooth=False, publish=None, status=False, workers=1, max_frames=12)
    summary, _ = run_live(s, cfg)
    assert any(w.startswith("head blob never found in any view") for w in summary.warnings)
    assert any(w.startswith("head blob never found in any view") for w in _warnings(s))


# -- a background that dims to a blob's colour ------------------------------------------
def _lut():
    """A colour table learnt from flat patches: skin (BGR 120, 150, 200) and three others,
    each at several brightnesses."""
    from blobmocap.colour import build_lut, learn_colour_model  # noqa: PLC0415

    looks = {"skin": (120, 150, 200), "shirt": (200, 60, 40), "trousers": (60, 160, 60), "socks": (200, 60, 200)}
    patches = {}
    for name, bgr in looks.items():
        ramp = np.linspace(0.35, 1.0, 64)[:, None, None] * np.asarray(bgr, np.float64)[None, None, :]
        patches[name] = [np.repeat(ramp, 8, axis=1).round().astype(np.uint8)]
    return build_lut(learn_colour_model(patches))


def test_a_background_that_dims_to_skin_is_measured() -> None:
    from blobmocap.runtime.checks import shadow_lookalikes  # noqa: PLC0415

    lut = _lut()
    floor = SimpleNamespace(mean=np.full((40, 40, 3), (150, 187, 250), np.float32))  # skin's hue, brighter
    grey = SimpleNamespace(mean=np.full((40, 40, 3), (128, 128, 128), np.float32))
    assert shadow_lookalikes(floor, lut)["skin"] == 1.0
    assert shadow_lookalikes(grey, lut) == {"skin": 0.0, "shirt": 0.0, "trousers": 0.0, "socks": 0.0}


def test_hands_unseen_before_such_a_background_are_a_warning() -> None:
    from blobmocap.runtime.checks import UNSEEN_SHARE  # noqa: PLC0415

    lut = _lut()
    floor = SimpleNamespace(mean=np.full((40, 40, 3), (150, 187, 250), np.float32))
    grey = SimpleNamespace(mean=np.full((40, 40, 3), (128, 128, 128), np.float32))
    z = _head_z(1.70)
    seen, unseen = [3] * B, [3] * B
    unseen[BLOB_INDEX["left_hand"]] = 0
    n_unseen = int(20 * UNSEEN_SHARE) + 2  # more than the share
    frames = [_frame([50] * B, unseen if f < n_unseen else seen, z) for f in range(20)]

    def warned(backgrounds, frames=frames):
        checks = SessionChecks()
        for per in frames:
            checks.add(per, np.array([1.0, 0.0, 0.0]))
        summary = RunSummary(echo=False)
        warn_session(summary, checks, Path("s/session.toml"), 1.70, backgrounds, lut)
        return summary

    s = warned({"cam0": grey, "cam1": floor})
    assert len(s.warnings) == 1, s.warnings
    assert s.warnings[0].startswith(f"left_hand not located in 3-D on {100 * n_unseen // 20} % of the 20 frames")
    assert "cam1 100 %" in s.warnings[0] and "cam0" not in s.warnings[0]
    assert s.counts == {"shadow_lookalike:left_hand": 1}
    # the same frames before a grey room: a hand hidden as often for another reason, no warning
    assert warned({"cam0": grey}).warnings == []
    # the right hand located on every frame, but from two views only on more than
    # TWO_VIEW_SHARE of them (the others lose it there: two views' rays can meet at a
    # ghost): warned of too; on fewer, not
    for n_two, expect in ((13, True), (9, False)):
        two = list(seen)
        two[BLOB_INDEX["right_hand"]] = 2
        frames2 = [_frame([50] * B, two if f < n_two else seen, z) for f in range(20)]
        s = warned({"cam0": grey, "cam1": floor}, frames2)
        assert bool(s.warnings) == expect, s.warnings
        if expect:
            assert s.warnings[0].startswith(f"right_hand not located in 3-D on 0 % of the 20 frames and from two views "
                                            f"only on {100 * n_two // 20} %")
            assert s.counts == {"shadow_lookalike:right_hand": 1}
