"""The synthetic studio writes a complete session whose ground truth agrees with its pixels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blobmocap.calib.rig import load_rig
from blobmocap.cli import main
from blobmocap.colour import build_lut, learn_colour_model, load_patches
from blobmocap.conventions import BLOBS, COLOR_CLASSES, JOINTS, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.io.video import count_frames, iter_frames
from blobmocap.studio.render import ray_capsule
from blobmocap.studio.subject import pose_capsules

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "session"
    rc = main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "2", "--quiet", "--seed", "3"])
    assert rc == 0
    return out


def test_session_folder_is_complete(session: Path) -> None:
    rig = load_rig(session / "calibration.toml")
    assert len(rig) == 4
    for cam in rig:
        assert tuple(cam.size) == (480, 640)
        assert count_frames(session / "videos" / f"{cam.name}.mp4") == 60
        assert (session / "background" / f"{cam.name}.png").is_file()
    for cls in COLOR_CLASSES:
        assert list((session / "colors" / cls).glob("*.png")), cls
    cols, blobs = read_csv(session / "truth" / "blobs3d.csv")
    assert cols == ["frame", "time_s", *xyz_columns(BLOBS)]
    assert blobs.shape == (60, 2 + 18)
    np.testing.assert_allclose(blobs[:, 1], np.arange(60) / 30.0, atol=1e-5)
    cols, joints = read_csv(session / "truth" / "joints3d.csv")
    assert cols == ["frame", "time_s", *xyz_columns(JOINTS)]
    assert np.all(np.isfinite(joints))
    assert (session / "session.toml").is_file()


def _class_at(lut, img: np.ndarray, uv: np.ndarray) -> list[int]:
    """Colour classes of the 3x3 pixels around uv (full resolution)."""
    u, v = int(round(uv[0])), int(round(uv[1]))
    patch = img[max(v - 1, 0) : v + 2, max(u - 1, 0) : u + 2]
    return lut.identify(patch).ravel().tolist()


def _centre_unoccluded(cam, joints: np.ndarray, blob: int, centre: np.ndarray) -> bool:
    """True when the first body surface on the camera ray through the blob centre
    belongs to that blob (the renderer's own capsules, ray-cast independently here)."""
    caps = pose_capsules(joints)
    o = cam.center
    d = centre - o
    d = (d / np.linalg.norm(d))[None]
    ts = np.array([ray_capsule(o, d, caps.a[i], caps.b[i], caps.radius[i])[0][0] for i in range(len(caps.radius))])
    return bool(np.isfinite(ts.min()) and caps.blob[int(np.argmin(ts))] == blob)


def test_truth_agrees_with_pixels(session: Path) -> None:
    """The projected head centre lands on skin, the feet on socks, where not occluded."""
    rig = load_rig(session / "calibration.toml")
    model = learn_colour_model(load_patches(session / "colors"))
    lut = build_lut(model)
    skin, socks = model.classes.index("skin"), model.classes.index("socks")
    _, blobs = read_csv(session / "truth" / "blobs3d.csv")
    xyz = blobs[:, 2:].reshape(-1, len(BLOBS), 3)
    _, joints = read_csv(session / "truth" / "joints3d.csv")
    joints = joints[:, 2:].reshape(-1, len(JOINTS), 3)
    want = {"head": skin, "left_foot": socks, "right_foot": socks}
    checks = {name: [0, 0] for name in want}
    for cam in rig:
        for f, img in enumerate(iter_frames(session / "videos" / f"{cam.name}.mp4")):
            for name in checks:
                b = BLOBS.index(name)
                if not _centre_unoccluded(cam, joints[f], b, xyz[f, b]):
                    continue
                uv = cam.project(xyz[f, b][None])[0]
                checks[name][1] += 1
                checks[name][0] += want[name] in _class_at(lut, img, uv)
    for name, (hit, total) in checks.items():
        assert total > 100, name
        assert hit / total > 0.95, f"{name}: {hit}/{total} projected centres on the right colour"


def test_rendering_is_deterministic(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    for out in (a, b):
        assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "0.2", "--quiet", "--images", "--cameras", "2"]) == 0
    for cam in ("cam0", "cam1"):
        fa = sorted((a / "videos" / cam).glob("*.png"))
        fb = sorted((b / "videos" / cam).glob("*.png"))
        assert len(fa) == 6 and [p.read_bytes() for p in fa] == [p.read_bytes() for p in fb]


def test_shading_varies_over_surfaces(session: Path) -> None:
    """Every cloth class shows a wide range of intensities (eq. 1 needs that)."""
    model = learn_colour_model(load_patches(session / "colors"))
    lo, hi = model.intensity_range[:, 0], model.intensity_range[:, 1]
    assert np.all(hi / np.maximum(lo, 1) > 2.0)
