"""Tests of the camera rig and its calibration files (blobmocap.calib.rig).

Synthetic files are written to tmp_path; the real Pose2Sim and caliscope files come from
``shared/data`` (the ``shared_data`` fixture skips without it).
Tolerances: K, dist, t bit-exact through save/load; R 1e-14; mm -> m 1e-12 m.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import tomli_w

from blobmocap.calib.rig import MM_HEURISTIC_NORM, Rig, load_rig, save_rig
from blobmocap.errors import InputError
from blobmocap.geometry.camera import Camera
from blobmocap.types import ImageSize

POSE2SIM_CALIB = "pose2sim_demo_singleperson/calibration/Calib_qualisys.toml"
CALISCOPE_CALIB = "caliscope_charuco_hands/camera_array.toml"


def assert_same_rig(a: Rig, b: Rig, *, atol_t: float = 0.0) -> None:
    assert a.names == b.names
    for ca, cb in zip(a, b, strict=True):
        assert ca.size == cb.size
        np.testing.assert_array_equal(ca.K, cb.K)
        np.testing.assert_array_equal(ca.dist, cb.dist)
        np.testing.assert_allclose(ca.R, cb.R, rtol=0, atol=1e-14)
        np.testing.assert_allclose(ca.t, cb.t, rtol=0, atol=atol_t)


def write_toml(path: Path, doc: dict[str, Any]) -> Path:
    path.write_text(tomli_w.dumps(doc))
    return path


def rig_doc(rig: Rig, tmp_path: Path) -> dict[str, Any]:
    """The anipose document of ``rig`` as save_rig writes it (for tests to mutate)."""
    path = tmp_path / "rig_source.toml"
    save_rig(rig, path)
    return tomllib.loads(path.read_text())


def load_error(path: Path, **kwargs: Any) -> InputError:
    with pytest.raises(InputError) as info:
        load_rig(path, **kwargs)
    err = info.value
    message = str(err)
    # One clear line that names the file; no chained KeyError/ValueError behind it.
    assert err.where == str(path)
    assert message.startswith(f"{path}: ")
    assert "\n" not in message
    assert err.__cause__ is None and (err.__context__ is None or err.__suppress_context__)
    return err


# --------------------------------------------------------------------------- Rig


def test_rig_indexing_names_and_projection(rig4: Rig) -> None:
    assert len(rig4) == 4
    assert rig4.names == ("cam_0", "cam_1", "cam_2", "cam_3")
    assert rig4[2] is rig4["cam_2"] is rig4.cameras[2]
    assert rig4[np.int64(1)] is rig4.cameras[1]
    assert rig4[-1].name == "cam_3"
    assert rig4.index("cam_3") == 3
    assert [cam.name for cam in rig4] == list(rig4.names)
    with pytest.raises(KeyError, match="cam_9"):
        rig4["cam_9"]
    with pytest.raises(IndexError):
        rig4[4]

    xyz = np.array([[0.0, 0.0, 1.0], [0.3, -0.2, 1.5], [np.nan, 0.0, 0.0]])
    uv = rig4.project(xyz)
    assert uv.shape == (4, 3, 2)
    for c, cam in enumerate(rig4):
        np.testing.assert_array_equal(uv[c], cam.project(xyz))
    # Every camera looks at (0, 0, 1): it lands near the principal point of each view.
    np.testing.assert_allclose(uv[:, 0], [cam.K[:2, 2] for cam in rig4], atol=1e-6)
    assert np.all(np.isnan(uv[:, 2]))
    assert rig4.project(np.array([0.0, 0.0, 1.0])).shape == (4, 1, 2)


def test_project_view_is_camera_project(rig4: Rig) -> None:
    """Rig.project_view(c, xyz) gives Camera.project's numbers bit for bit (and
    project(xyz)[c]'s): points in front, behind the camera, NaN, a single point, a
    non-contiguous array (which takes the copying branch)."""
    rng = np.random.default_rng(4)
    for c, cam in enumerate(rig4):
        for n in (1, 2, 5, 40):
            xyz = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 2.0], (n, 3))
            np.testing.assert_array_equal(rig4.project_view(c, xyz), cam.project(xyz))
            np.testing.assert_array_equal(rig4.project_view(c, xyz), rig4.project(xyz)[c])
        xyz = rng.uniform([-1.5, -1.5, 0.0], [1.5, 1.5, 2.0], (12, 3))
        xyz[3] = cam.center - 0.5 * cam.R[2]  # behind it
        xyz[5, 1] = np.nan
        got = rig4.project_view(c, xyz)
        np.testing.assert_array_equal(got, cam.project(xyz))
        assert np.isnan(got[[3, 5]]).all() and np.isfinite(np.delete(got, [3, 5], axis=0)).all()
        strided = np.asfortranarray(xyz)
        np.testing.assert_array_equal(rig4.project_view(c, strided), cam.project(xyz))
    assert rig4.project_view(0, np.zeros((0, 3))).shape == (0, 2)


def test_rig4_geometry(rig4: Rig) -> None:
    for cam in rig4:
        assert cam.size == ImageSize(480, 640)
        np.testing.assert_allclose(np.linalg.norm(cam.center[:2]), 3.5)
        np.testing.assert_allclose(cam.center[2], 2.2)


def test_rig_rejects_duplicates_and_empty(rig4: Rig) -> None:
    with pytest.raises(ValueError, match="unique"):
        Rig((rig4[0], rig4[0]))
    with pytest.raises(ValueError, match="at least one"):
        Rig(())
    with pytest.raises(ValueError, match="Camera"):
        Rig(("cam_0",))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- round trip


def test_save_load_round_trip(rig4: Rig, tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    save_rig(rig4, path)
    doc = tomllib.loads(path.read_text())
    assert doc["metadata"] == {"units": "m"}
    assert list(doc) == ["cam_0", "cam_1", "cam_2", "cam_3", "metadata"]
    assert doc["cam_0"]["size"] == [640, 480]  # [width, height] in the file
    assert len(doc["cam_0"]["rotation"]) == 3  # anipose: Rodrigues vector
    loaded = load_rig(path)
    assert_same_rig(loaded, rig4)
    # Saving what was loaded and loading it again drifts by no more than float precision.
    again = tmp_path / "again.toml"
    save_rig(loaded, again)
    assert_same_rig(load_rig(again), rig4)


def test_round_trip_keeps_tiny_rotations_and_order_of_many_cameras(tmp_path: Path) -> None:
    # 12 cameras (section names are zero-padded so sorted names keep rig order) with
    # rotations down to 1e-7 rad, which cv2.Rodrigues would round to zero.
    cams = []
    for i in range(12):
        R = cv2.Rodrigues(np.array([1e-7 * i, -2e-7, 3e-7 * (i % 3)]))[0]
        K = np.array([[500.0 + i, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
        cams.append(Camera(f"view{i}", ImageSize(480, 640), K, np.zeros(5), R, [0.1 * i, 0.0, 3.0]))
    rig = Rig(tuple(cams))
    path = tmp_path / "many.toml"
    save_rig(rig, path)
    sections = [k for k in tomllib.loads(path.read_text()) if k != "metadata"]
    assert sections == sorted(sections) == [f"cam_{i:02d}" for i in range(12)]
    assert_same_rig(load_rig(path), rig)


def test_save_to_unwritable_path_is_input_error(rig4: Rig, tmp_path: Path) -> None:
    path = tmp_path / "no_such_folder" / "calibration.toml"
    with pytest.raises(InputError, match="cannot write"):
        save_rig(rig4, path)


# --------------------------------------------------------------------------- units


def _in_millimetres(doc: dict[str, Any]) -> dict[str, Any]:
    out = {k: dict(v) for k, v in doc.items()}
    for key, table in out.items():
        if key != "metadata":
            table["translation"] = [1000.0 * x for x in table["translation"]]
    return out


def test_mm_units_are_converted_to_metres(rig4: Rig, tmp_path: Path) -> None:
    doc = _in_millimetres(rig_doc(rig4, tmp_path))
    doc["metadata"] = {"units": "mm", "adjusted": False, "error": 0.0}
    path = write_toml(tmp_path / "mm.toml", doc)
    assert_same_rig(load_rig(path), rig4, atol_t=1e-12)
    # An explicit units= overrides the file: the translations stay as written.
    as_metres = load_rig(path, units="m")
    np.testing.assert_allclose(as_metres[1].t, 1000.0 * rig4[1].t)


def test_no_units_key_means_metres(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    doc["metadata"] = {"adjusted": False, "error": 0.0}
    assert_same_rig(load_rig(write_toml(tmp_path / "m.toml", doc)), rig4)
    del doc["metadata"]
    assert_same_rig(load_rig(write_toml(tmp_path / "bare.toml", doc)), rig4)


def test_freemocap_metadata_means_millimetres(rig4: Rig, tmp_path: Path) -> None:
    doc = _in_millimetres(rig_doc(rig4, tmp_path))
    doc["metadata"] = {"adjusted": False, "error": 0.41, "charuco_square_size": 39.0}
    path = write_toml(tmp_path / "recording_camera_calibration.toml", doc)
    assert_same_rig(load_rig(path), rig4, atol_t=1e-12)


def test_large_translations_without_units_are_read_as_millimetres(rig4: Rig, tmp_path: Path) -> None:
    doc = _in_millimetres(rig_doc(rig4, tmp_path))
    del doc["metadata"]
    assert max(np.linalg.norm(t["translation"]) for t in doc.values()) > MM_HEURISTIC_NORM
    path = write_toml(tmp_path / "heuristic.toml", doc)
    assert_same_rig(load_rig(path), rig4, atol_t=1e-12)
    assert_same_rig(load_rig(path, units="mm"), rig4, atol_t=1e-12)


def test_bad_units_argument_and_metadata(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    path = write_toml(tmp_path / "calibration.toml", doc)
    with pytest.raises(ValueError, match="units"):
        load_rig(path, units="cm")  # type: ignore[arg-type]
    doc["metadata"] = {"units": "cm"}
    err = load_error(write_toml(tmp_path / "cm.toml", doc))
    assert "units" in err.problem and "'cm'" in err.problem


def test_four_distortion_coefficients_are_padded(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    for key in ("cam_0", "cam_1", "cam_2", "cam_3"):
        doc[key]["distortions"] = doc[key]["distortions"][:4]
    rig = load_rig(write_toml(tmp_path / "four.toml", doc))
    for cam, ref in zip(rig, rig4, strict=True):
        np.testing.assert_array_equal(cam.dist, [*ref.dist[:4], 0.0])


# --------------------------------------------------------------------------- Pose2Sim


def test_pose2sim_calibration(shared_data: Path) -> None:
    path = shared_data / POSE2SIM_CALIB
    rig = load_rig(path)
    raw = tomllib.loads(path.read_text())
    assert rig.names == ("cam_01", "cam_02", "cam_03", "cam_04")
    for cam in rig:
        table = raw[cam.name]
        assert cam.size == ImageSize(height=1920, width=1088)  # file: size = [1088.0, 1920.0]
        np.testing.assert_array_equal(cam.K, table["matrix"])
        np.testing.assert_array_equal(cam.dist, [*table["distortions"], 0.0])
        np.testing.assert_array_equal(cam.t, table["translation"])  # metres
        np.testing.assert_allclose(cam.rvec, table["rotation"], atol=1e-12)
        # Qualisys studio: cameras 2-5 m from the origin, 1-3 m above the floor.
        center = -cam.R.T @ cam.t
        assert 2.0 < np.linalg.norm(center) < 5.0
        assert 1.0 < center[2] < 3.0
    # The subject balances near the origin: it is inside every (portrait) view.
    uv = rig.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert all(cam.in_image(uv[c]).all() for c, cam in enumerate(rig))


def test_pose2sim_fisheye_is_rejected(shared_data: Path, tmp_path: Path) -> None:
    text = (shared_data / POSE2SIM_CALIB).read_text()
    path = tmp_path / "Calib_fisheye.toml"
    path.write_text(text.replace("fisheye = false", "fisheye = true", 1))
    err = load_error(path)
    assert "cam_01" in err.problem and "fisheye" in err.problem


def test_fisheye_false_and_float_sizes_are_accepted(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    renamed = {}
    for key, table in doc.items():
        if key != "metadata":
            table["fisheye"] = False
            table["size"] = [float(s) for s in table["size"]]
            renamed[table["name"]] = table  # Pose2Sim names sections after the cameras
    renamed["metadata"] = {"adjusted": False, "error": 0.0}
    assert_same_rig(load_rig(write_toml(tmp_path / "Calib.toml", renamed)), rig4)


# --------------------------------------------------------------------------- caliscope


def test_caliscope_camera_array(shared_data: Path) -> None:
    path = shared_data / CALISCOPE_CALIB
    rig = load_rig(path)
    raw = tomllib.loads(path.read_text())["cameras"]
    assert rig.names == ("cam_0", "cam_1", "cam_2", "cam_3")  # the video file stems
    for i, cam in enumerate(rig):
        table = raw[str(i)]
        assert cam.size == ImageSize(height=720, width=1280)
        np.testing.assert_array_equal(cam.R, table["rotation"])  # 3x3 in the file
        np.testing.assert_array_equal(cam.t, table["translation"])
        np.testing.assert_array_equal(cam.dist, table["distortions"])
        # Webcams round a desk: within 2 m of the board origin.
        assert 0.3 < np.linalg.norm(cam.center) < 2.0
    assert rig["cam_0"].dist[0] == pytest.approx(-0.3321, abs=1e-4)  # the wide-angle lens
    uv = rig.project(np.zeros(3))
    assert all(cam.in_image(uv[c]).all() for c, cam in enumerate(rig))


def test_caliscope_ignored_cameras_are_skipped(rig4: Rig, tmp_path: Path) -> None:
    cameras = {}
    for i, cam in enumerate(rig4):
        cameras[str(i)] = {
            "cam_id": i,
            "size": [cam.size.width, cam.size.height],
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": cam.R.tolist(),
            "translation": cam.t.tolist(),
            "ignore": i == 2,
        }
    rig = load_rig(write_toml(tmp_path / "camera_array.toml", {"cameras": cameras}))
    assert rig.names == ("cam_0", "cam_1", "cam_3")
    np.testing.assert_array_equal(rig["cam_3"].R, rig4[3].R)


# --------------------------------------------------------------------------- InputError


def test_error_missing_file(tmp_path: Path) -> None:
    err = load_error(tmp_path / "nope.toml")
    assert "not found" in err.problem


def test_error_not_toml(tmp_path: Path) -> None:
    path = tmp_path / "calibration.toml"
    path.write_text("[cam_0\nname = 'a'\n")
    err = load_error(path)
    assert "not a valid TOML file" in err.problem and "line 1" in err.problem


def test_error_no_camera_sections(tmp_path: Path) -> None:
    path = write_toml(tmp_path / "calibration.toml", {"metadata": {"units": "m"}, "project": {"x": 1}})
    err = load_error(path)
    assert "no camera sections" in err.problem


def test_error_missing_key_names_camera_and_key(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    del doc["cam_2"]["translation"]
    err = load_error(write_toml(tmp_path / "calibration.toml", doc))
    assert "'cam_2'" in err.problem and "missing key 'translation'" in err.problem


def test_error_wrong_matrix_shape(rig4: Rig, tmp_path: Path) -> None:
    doc = rig_doc(rig4, tmp_path)
    doc["cam_1"]["matrix"] = doc["cam_1"]["matrix"][:2]
    err = load_error(write_toml(tmp_path / "calibration.toml", doc))
    assert "'cam_1'" in err.problem and "'matrix'" in err.problem and "(2, 3)" in err.problem


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_error_nan_or_inf(rig4: Rig, tmp_path: Path, bad: float) -> None:
    doc = rig_doc(rig4, tmp_path)
    doc["cam_3"]["translation"][1] = bad
    path = write_toml(tmp_path / "calibration.toml", doc)
    assert ("nan" if np.isnan(bad) else "inf") in path.read_text()
    err = load_error(path)
    assert "'cam_3'" in err.problem and "'translation'" in err.problem and "NaN or inf" in err.problem


@pytest.mark.parametrize("size", [[0, 480], [640, -480]])
def test_error_non_positive_size(rig4: Rig, tmp_path: Path, size: list[int]) -> None:
    doc = rig_doc(rig4, tmp_path)
    doc["cam_0"]["size"] = size
    err = load_error(write_toml(tmp_path / "calibration.toml", doc))
    assert "'cam_0'" in err.problem and "'size'" in err.problem and "positive" in err.problem


def test_error_camera_value_error_becomes_input_error(rig4: Rig, tmp_path: Path) -> None:
    # A caliscope 3x3 "rotation" that is not a rotation: Camera raises ValueError.
    doc = {"cameras": {"0": {
        "size": [640, 480],
        "matrix": rig4[0].K.tolist(),
        "distortions": rig4[0].dist.tolist(),
        "rotation": (2.0 * rig4[0].R).tolist(),
        "translation": rig4[0].t.tolist(),
    }}}
    err = load_error(write_toml(tmp_path / "camera_array.toml", doc))
    assert err.problem == "camera 'cameras.0': 'rotation' is not a rotation matrix"


@pytest.mark.parametrize(
    ("mutate", "words"),
    [
        (lambda d: d["cam_0"].__setitem__("matrix", [[1, 2, 3], [4, 5], [6, 7, 8]]), ("'matrix'", "ragged")),
        (lambda d: d["cam_0"].__setitem__("matrix", "eye(3)"), ("'matrix'", "numbers")),
        (lambda d: d["cam_0"].__setitem__("distortions", [0.0] * 8), ("'distortions'", "(8,)")),
        (lambda d: d["cam_0"].__setitem__("rotation", [0.0, 1.0]), ("'rotation'", "(2,)")),
        (lambda d: d["cam_0"].__setitem__("size", [640]), ("'size'", "(1,)")),
        (lambda d: d["cam_0"].__setitem__("name", 7), ("'name'", "string")),
        (lambda d: d["cam_1"].__setitem__("name", "cam_0"), ("unique", "cam_0")),
        (lambda d: d["cam_0"].__setitem__("fisheye", "no"), ("'fisheye'", "true or false")),
        (lambda d: d.__setitem__("metadata", 3), ("metadata", "table")),
        (lambda d: d.__setitem__("metadata", {"units": ["m"]}), ("units", "['m']")),
        (lambda d: d["cam_0"].__setitem__("size", [0.3, 480]), ("'size'", "positive")),
    ],
)
def test_error_other_malformed_values(rig4: Rig, tmp_path: Path, mutate: Any, words: tuple[str, ...]) -> None:
    doc = rig_doc(rig4, tmp_path)
    mutate(doc)
    err = load_error(write_toml(tmp_path / "calibration.toml", doc))
    for word in words:
        assert word in err.problem


def test_error_directory_and_binary(tmp_path: Path) -> None:
    assert "directory" in load_error(tmp_path).problem
    path = tmp_path / "calibration.toml"
    path.write_bytes(b"\xff\xfe\x00[cam_0]")
    assert "not a valid TOML file" in load_error(path).problem
