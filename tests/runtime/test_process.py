"""`blobmocap process` end to end on a rendered session: outputs, exports, accuracy sanity,
real-capture conditions (absent person, black view, corrupt frame) and bad input."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.conventions import BLOBS, DOFS, JOINTS, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.io.exports import read_trc

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
N = 45  # frames rendered: 1.5 s at 30 fps


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    """A 1.5 s, 4-camera session as PNG frames (easy to damage frame by frame)."""
    out = tmp_path_factory.mktemp("proc") / "base"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "1.5", "--images", "--quiet", "--seed", "5"]) == 0
    return out


@pytest.fixture(scope="module")
def processed(rendered: Path, tmp_path_factory) -> Path:
    s = tmp_path_factory.mktemp("proc") / "s"
    shutil.copytree(rendered, s)
    assert main(["process", str(s), "--quiet", "--overlay"]) == 0
    return s


def copy_session(src: Path, dst: Path, *, link_videos: bool = True) -> Path:
    """Copy a session; video frames are symlinked unless they are to be damaged."""
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("videos", "output"))
    if link_videos:
        (dst / "videos").symlink_to(src / "videos", target_is_directory=True)
    else:
        shutil.copytree(src / "videos", dst / "videos")
    return dst


def run_cli(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "BLOBMOCAP_STRICT"}
    return subprocess.run([sys.executable, "-m", "blobmocap.cli", *args], capture_output=True, text=True, env=env, timeout=300)


def one_line_error(p: subprocess.CompletedProcess, *needles: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stderr[-2000:])
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    for n in needles:
        assert n in lines[0], lines[0]


# -- outputs ------------------------------------------------------------------------
def test_outputs_have_the_documented_columns(processed: Path) -> None:
    out = processed / "output"
    cols, b3 = read_csv(out / "blobs3d.csv")
    assert cols == ["frame", "time_s", *xyz_columns(BLOBS), *[f"{b}_views" for b in BLOBS], *[f"{b}_viewmask" for b in BLOBS]]
    assert b3.shape[0] == N
    views, masks = b3[:, 20:26].astype(int), b3[:, 26:32].astype(int)
    popcount = np.vectorize(lambda m: bin(m).count("1"))(masks)
    np.testing.assert_array_equal(popcount, views)  # the mask names the views counted
    cols, j = read_csv(out / "joints3d.csv")
    assert cols == ["frame", "time_s", *xyz_columns(JOINTS)]
    cols, p = read_csv(out / "pose.csv")
    assert cols == ["frame", "time_s", *DOFS]
    with open(out / "blobs2d.csv") as f:
        header = f.readline().strip().split(",")
    assert header[:2] == ["frame", "camera"] and len(header) == 2 + 4 * len(BLOBS)
    assert sum(1 for _ in open(out / "blobs2d.csv")) == 1 + 4 * N
    # the trunk's axis from the shirt (every 3rd frame where measured): unit, upright-ish
    cols, ax = read_csv(out / "trunk_axis.csv")
    assert cols == ["frame", "ax", "ay", "az"] and 0 < len(ax) <= (N + 2) // 3
    assert np.all(ax[:, 0] % 3 == 0)
    np.testing.assert_allclose(np.linalg.norm(ax[:, 1:], axis=1), 1.0, atol=1e-5)
    assert np.all(ax[:, 3] > 0.5)
    # the shanks from the trousers (the knees' evidence) and the hands' reach, per frame
    with open(out / "shank_axis.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows and {r["leg"] for r in rows} <= {"left_leg", "right_leg"}
    u = np.array([[float(r[k]) for k in ("ux", "uy", "uz")] for r in rows])
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-5)
    assert np.median(u[:, 2]) > 0.7  # shanks run up from the ankles, mostly upright in a walk
    with open(out / "hand_reach.csv") as f:
        reach = np.array([float(r["reach_m"]) for r in csv.DictReader(f)])
    assert reach.size and 0.03 < np.median(reach) < 0.25  # blob to fingertips
    summary = json.loads((out / "summary.json").read_text())
    assert summary["frames"] == N
    for cam in ("cam0", "cam1", "cam2", "cam3"):
        assert (out / "overlay" / f"{cam}.png").is_file()
        assert (out / "overlay" / f"{cam}.mp4").is_file()


def test_blobs_agree_with_truth(processed: Path) -> None:
    """Sanity of the whole chain on real motion: head and feet within a few cm."""
    _, est = read_csv(processed / "output" / "blobs3d.csv")
    _, truth = read_csv(processed / "truth" / "blobs3d.csv")
    err = np.linalg.norm(est[:, 2:20].reshape(-1, 6, 3) - truth[:, 2:].reshape(-1, 6, 3), axis=2)
    for name in ("head", "left_foot", "right_foot"):
        assert np.nanmedian(err[:, BLOBS.index(name)]) < 0.05, name


def test_bvh_reads_back_with_an_independent_parser(processed: Path) -> None:
    bvhio = pytest.importorskip("bvhio")
    root = bvhio.readAsHierarchy(str(processed / "output" / "motion.bvh"))
    names = [j.Name for j, _, _ in root.layout()]
    assert "pelvis" in names[0].lower() or len(names) >= 14
    bvh = bvhio.readAsBvh(str(processed / "output" / "motion.bvh"))
    assert bvh.FrameCount == N


def test_summary_reports_the_fitted_subject(processed: Path) -> None:
    """summary.json says which skeleton the IK fitted (the BVH's) and where its shoulders'
    breadth came from."""
    from blobmocap.body.model import BodyDims  # noqa: PLC0415

    subject = json.loads((processed / "output" / "summary.json").read_text())["subject"]
    assert subject["shoulders_from"] in ("slices", "reach", "prior")
    assert subject["frames"] > 0
    dims = BodyDims(**subject["dims_m"])  # every field, and valid
    assert 0.05 < dims.shoulder_half_width < 0.30 and 0.2 < dims.upper_arm < 0.4


def test_bvh_skeleton_reproduces_the_joints(processed: Path) -> None:
    """bvhio's forward kinematics of motion.bvh puts the joints where joints3d.csv has
    them: the file's offsets are the skeleton the IK fitted (the session's measured
    shoulders and arms, not the height's prior; those put the wrists 9 cm off). File
    axes (x, y, z) cm = 100 (x, z, -y) of the world's."""
    bvhio = pytest.importorskip("bvhio")
    _, j = read_csv(processed / "output" / "joints3d.csv")
    joints = j[:, 2:].reshape(-1, len(JOINTS), 3)
    root = bvhio.readAsHierarchy(str(processed / "output" / "motion.bvh"))
    for frame in (0, N // 2, N - 1):
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            if joint.Name in JOINTS:
                p = joint.PositionWorld
                world = np.array([p.x, -p.z, p.y]) / 100.0
                np.testing.assert_allclose(world, joints[frame, JOINTS.index(joint.Name)], atol=2e-4,
                                           err_msg=f"{joint.Name} frame {frame}")


def test_trc_and_c3d_hold_the_joints(processed: Path) -> None:
    ezc3d = pytest.importorskip("ezc3d")
    _, j = read_csv(processed / "output" / "joints3d.csv")
    joints = j[:, 2:].reshape(-1, len(JOINTS), 3)
    markers, trc = read_trc(processed / "output" / "motion.trc")
    assert markers == list(JOINTS)
    np.testing.assert_allclose(trc, joints, atol=2e-5)
    c = ezc3d.c3d(str(processed / "output" / "motion.c3d"))
    pts = np.transpose(c["data"]["points"][:3], (2, 1, 0))
    assert list(c["parameters"]["POINT"]["LABELS"]["value"]) == list(JOINTS)
    np.testing.assert_allclose(pts, joints, atol=1e-4)


# -- real-capture conditions: handled, recorded, never a crash ---------------------
def test_person_absent_then_black_view_then_corrupt_frame(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s", link_videos=False)
    bg = {cam: (s / "background" / f"{cam}.png").read_bytes() for cam in ("cam0", "cam1", "cam2", "cam3")}
    for cam, data in bg.items():  # nobody there for the first 8 frames
        for f in range(8):
            (s / "videos" / cam / f"{f:06d}.png").write_bytes(data)
    import cv2  # noqa: PLC0415

    black = np.zeros((480, 640, 3), np.uint8)
    for f in range(20, 28):  # cam1 goes black for a while
        cv2.imwrite(str(s / "videos" / "cam1" / f"{f:06d}.png"), black)
    (s / "videos" / "cam2" / "000030.png").write_bytes(b"not a png")  # a corrupt frame
    p = run_cli("process", str(s), "--quiet")
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Traceback" not in p.stderr
    assert "cam2" in p.stderr  # the corrupt frame is warned about
    summary = json.loads((s / "output" / "summary.json").read_text())
    assert summary["frames"] == N
    assert summary["counts"].get("no_person", 0) >= 4 * 8  # recorded per view
    _, b3 = read_csv(s / "output" / "blobs3d.csv")
    assert np.all(np.isnan(b3[:8, 2:20]))  # nobody seen: NaN, not a made-up position
    assert np.all(np.isfinite(b3[35:, 2:20]))  # and the subject is picked up afterwards


# -- bad input: one line, exit 2 --------------------------------------------------------
def test_missing_colour_patches(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s")
    shutil.rmtree(s / "colors")
    (s / "colors.toml").unlink(missing_ok=True)
    one_line_error(run_cli("process", str(s)), "colors")


def test_empty_colour_patches(rendered: Path, tmp_path: Path) -> None:
    import cv2  # noqa: PLC0415

    s = copy_session(rendered, tmp_path / "s")
    (s / "colors.toml").unlink(missing_ok=True)
    for p in (s / "colors" / "socks").glob("*.png"):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        img[..., 3] = 0
        cv2.imwrite(str(p), img)
    one_line_error(run_cli("process", str(s)), "socks")


def test_missing_background(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s")
    (s / "background" / "cam2.png").unlink()
    one_line_error(run_cli("process", str(s)), "cam2")


def test_frame_counts_disagree(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s", link_videos=False)
    (s / "videos" / "cam3" / f"{N - 1:06d}.png").unlink()
    one_line_error(run_cli("process", str(s)), "frame counts")


def test_camera_with_no_frames(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s", link_videos=False)
    for p in (s / "videos" / "cam1").glob("*.png"):
        p.unlink()
    one_line_error(run_cli("process", str(s)), "cam1", "no frames")


def test_size_disagrees_with_calibration(rendered: Path, tmp_path: Path) -> None:
    s = copy_session(rendered, tmp_path / "s")
    text = (s / "calibration.toml").read_text()
    (s / "calibration.toml").write_text(text.replace("640", "800", 1))
    one_line_error(run_cli("process", str(s)), "calibration")


def test_nan_in_calibration(rendered: Path, tmp_path: Path) -> None:
    import tomllib  # noqa: PLC0415

    import tomli_w  # noqa: PLC0415

    s = copy_session(rendered, tmp_path / "s")
    doc = tomllib.loads((s / "calibration.toml").read_text())
    first = next(k for k in doc if k.startswith("cam"))
    doc[first]["translation"][0] = float("nan")
    (s / "calibration.toml").write_bytes(tomli_w.dumps(doc).encode())
    one_line_error(run_cli("process", str(s)), "calibration.toml")
