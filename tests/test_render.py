"""`blobmocap render` (render.py): the avatar video and the overlay videos of a processed
session, read back and checked pixel by pixel where the projections say; bad input."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from blobmocap.calib.rig import load_rig
from blobmocap.cli import main
from blobmocap.conventions import JOINT_INDEX, JOINTS, xyz_columns
from blobmocap.errors import InputError
from blobmocap.io.csvio import CsvWriter
from blobmocap.io.video import iter_frames
from blobmocap.render import (
    BACKGROUND_BGR,
    BALL_BGR,
    RenderConfig,
    draw_avatar,
    read_joints,
    render_session,
    simulate_ball,
    view_camera,
)
from blobmocap.types import BallState, ImageSize

DEMO = Path(__file__).resolve().parents[1] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
N = 30  # frames: 1 s at 30 fps
#: Per-channel tolerance for a colour read back from an H.264 file (crf 17, 4:2:0 chroma).
TOL = 30


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    """A processed 1 s, 2-camera session."""
    out = tmp_path_factory.mktemp("render") / "s"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "1", "--cameras", "2", "--quiet"]) == 0
    assert main(["process", str(out), "--quiet"]) == 0
    return out


def frames_of(path: Path) -> list[np.ndarray]:
    return list(iter_frames(path))


def px(img: np.ndarray, uv) -> np.ndarray:
    return img[int(round(uv[1])), int(round(uv[0]))].astype(int)


def free_ball_spot(session: Path, joints0: np.ndarray, avatar_cam) -> np.ndarray:
    """A floor point 1.2 m from the subject whose ball is inside every view, clear of the
    projected body (and of the captions) in all of them."""
    rig = load_rig(session / "calibration.toml")
    pelvis = joints0[JOINT_INDEX["pelvis"]]
    for a in np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False):
        xyz = np.array([pelvis[0] + 1.2 * math.cos(a), pelvis[1] + 1.2 * math.sin(a), 0.11])
        if np.any(np.abs(xyz[:2]) > 2.3):
            continue
        ok = True
        for cam in (*rig.cameras, avatar_cam):
            uv = cam.project(xyz)[0]
            h, w = cam.size
            body = cam.project(joints0)
            if not (np.all(np.isfinite(uv)) and 60 < uv[0] < w - 60 and 60 < uv[1] < h - 60):
                ok = False
                break
            if np.min(np.linalg.norm(body - uv, axis=1)) < 60:
                ok = False
                break
        if ok:
            return xyz
    raise AssertionError("no free spot for the ball")


def test_render_writes_the_videos(session: Path, capsys) -> None:
    frames, t_us, joints = read_joints(session / "output" / "joints3d.csv")
    cfg = RenderConfig()
    vcam = view_camera(np.nanmean(joints[:, JOINT_INDEX["pelvis"]], axis=0), cfg.view, cfg.size, cfg.fov_deg)
    ball = free_ball_spot(session, joints[0], vcam)
    capsys.readouterr()
    assert main(["render", str(session), "--quiet", "--ball=" + ",".join(f"{v:.4f}" for v in ball)]) == 0
    printed = capsys.readouterr().out
    assert "avatar.mp4, overlay_cam0.mp4, overlay_cam1.mp4" in printed and f"rendered {N} frames" in printed
    out = session / "output" / "render"

    avatar = frames_of(out / "avatar.mp4")
    assert len(avatar) == N and avatar[0].shape == (540, 960, 3)
    bg = np.array(BACKGROUND_BGR)
    for f in (0, N // 2, N - 1):
        head = vcam.project(joints[f, JOINT_INDEX["head"]])[0]
        assert np.abs(px(avatar[f], head) - bg).max() > 60, f"frame {f}: background at the head"
        assert np.abs(avatar[f][0, -1].astype(int) - bg).max() <= 8, f"frame {f}: the far corner is not background"
    # the ball at rest where it was put, on the first frame
    assert np.abs(px(avatar[0], vcam.project(ball)[0]) - np.array(BALL_BGR)).max() <= TOL

    rig = load_rig(session / "calibration.toml")
    for cam in rig.cameras:
        over = frames_of(out / f"overlay_{cam.name}.mp4")
        orig = frames_of(session / "videos" / f"{cam.name}.mp4")
        assert len(over) == N and over[0].shape == orig[0].shape == (cam.size.height, cam.size.width, 3)
        for f in (0, N // 2):
            head = cam.project(joints[f, JOINT_INDEX["head"]])[0]
            assert np.abs(px(over[f], head) - px(orig[f], head)).sum() > 60, f"{cam.name} frame {f}: no skeleton"
        uv = cam.project(ball)[0]
        assert np.abs(px(over[0], uv) - np.array(BALL_BGR)).max() <= TOL, f"{cam.name}: no ball"
        assert np.abs(px(orig[0], uv) - np.array(BALL_BGR)).max() > TOL  # (the room is not the ball's colour)
        # away from the skeleton, the ball and the caption the video is unchanged
        assert np.abs(over[0][5:60, -60:].astype(int) - orig[0][5:60, -60:].astype(int)).mean() < 3


def test_default_ball_is_placed_for_the_kick_and_no_ball(session: Path, capsys) -> None:
    frames, t_us, joints = read_joints(session / "output" / "joints3d.csv")
    balls, how = simulate_ball(t_us, joints, 30.0, frames=frames)
    assert how.startswith("in front of the") and "kick at frame" in how
    assert len(balls) == N and all(np.all(np.isfinite(b.xyz)) for b in balls)
    again, _ = simulate_ball(t_us, joints, 30.0, frames=frames)  # offline: the same poses give the same ball
    assert all(np.array_equal(a.xyz, b.xyz) for a, b in zip(balls, again))

    capsys.readouterr()
    assert main(["render", str(session), "--quiet", "--no-overlay", "--max-frames", "3", "--size", "320x180"]) == 0
    assert "ball: in front of the" in capsys.readouterr().out
    avatar = frames_of(session / "output" / "render" / "avatar.mp4")
    assert len(avatar) == 3 and avatar[0].shape == (180, 320, 3)

    assert main(["render", str(session), "--quiet", "--no-ball", "--no-avatar", "--camera", "cam1",
                 "--max-frames", "4"]) == 0
    assert "ball: none" in capsys.readouterr().out
    assert len(frames_of(session / "output" / "render" / "overlay_cam1.mp4")) == 4


def test_gaps_hold_the_last_pose_and_no_calibration_warns(tmp_path: Path, capsys) -> None:
    """A live run's joints3d.csv with a dropped frame: one video frame per frame number;
    without a calibration there are no overlays, with a warning."""
    s = tmp_path / "live"
    (s / "output").mkdir(parents=True)
    joints = np.zeros((len(JOINTS), 3))
    joints[:, 2] = np.linspace(0.0, 1.7, len(JOINTS))  # a vertical stick of joints
    with CsvWriter(s / "output" / "joints3d.csv", ["frame", "time_s", *xyz_columns(JOINTS)]) as w:
        for f in (2, 3, 5):
            w.write([f, f / 30.0, *joints.ravel()])
    capsys.readouterr()
    assert main(["render", str(s), "--quiet", "--no-ball"]) == 0
    io = capsys.readouterr()
    assert "rendered 4 frames: avatar.mp4" in io.out and "calibration.toml: not found" in io.err
    avatar = frames_of(s / "output" / "render" / "avatar.mp4")
    assert len(avatar) == 4
    # frame 4 (no row) holds frame 3's pose: only the caption differs
    assert np.abs(avatar[2][60:].astype(int) - avatar[1][60:].astype(int)).mean() < 1.0


def test_draw_avatar_unit() -> None:
    size = ImageSize(120, 160)
    cam = view_camera(np.array([0.0, 0.0, 1.0]), (0.0, 10.0, 4.0), size, 50.0)
    target = cam.project(np.array([0.0, 0.0, 1.0]))[0]
    np.testing.assert_allclose(target, [(160 - 1) / 2, (120 - 1) / 2], atol=1e-9)
    # nothing seen: only the floor and the background, no error
    empty = draw_avatar(cam, np.full((len(JOINTS), 3), np.nan), None)
    assert empty.shape == (120, 160, 3) and np.array_equal(empty[0, 0], BACKGROUND_BGR)
    ball = BallState(np.array([0.0, 0.0, 1.0]), np.zeros(3), 0.11)
    pic = draw_avatar(cam, np.full((len(JOINTS), 3), np.nan), ball)
    c = np.round(target).astype(int)
    assert np.array_equal(pic[c[1], c[0]], BALL_BGR)


@pytest.mark.parametrize(
    "argv, where",
    [
        (["--view", "30,95,4"], "--view"),
        (["--view", "a,b"], "--view"),
        (["--size", "961x540"], "--size"),
        (["--ball", "1,2"], "--ball"),
        (["--fov", "0.5"], "--fov"),
        (["--camera", "nope"], "calibration.toml"),
        (["--no-avatar", "--no-overlay"], "nothing to render"),
    ],
)
def test_bad_options_are_one_line(session: Path, capsys, argv, where) -> None:
    capsys.readouterr()
    assert main(["render", str(session), "--quiet", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("blobmocap: error: ") and where in err[0]


def test_missing_joints_is_exit_2(tmp_path: Path, capsys, session: Path) -> None:
    s = tmp_path / "unprocessed"
    shutil.copytree(session, s, ignore=shutil.ignore_patterns("output", "videos"))
    capsys.readouterr()
    assert main(["render", str(s), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"blobmocap: error: {s / 'output' / 'joints3d.csv'}: no joints3d.csv: run blobmocap process or live first"]
    assert not (s / "output" / "render").exists()
    assert main(["render", str(tmp_path / "nowhere"), "--quiet"]) == 2
    with pytest.raises(InputError, match="columns"):
        (s / "output").mkdir()
        (s / "output" / "joints3d.csv").write_text("frame,time_s,x\n0,0,1\n")
        render_session(s, RenderConfig(progress=False))
