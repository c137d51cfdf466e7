"""Tests of the BVH reader and its forward kinematics (METHOD.md §5.1 body model data).

Ground truth comes from two independent parsers: ``bvhio`` (its own hierarchy and
float32 glm maths: agreement to 1e-6 of the clip's extent) and the ``bvh`` package's
tokens fed to a plain per-frame FK written here with explicit rotation matrices
(float64: agreement to 1e-9). Real data in ../shared/data (skips without it).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.bvh_read import BvhClip, read_bvh
from blobmocap.errors import InputError

CMU_0101 = "cmu_mocap/bvh/01_01.bvh"
CMU_13101 = "cmu_mocap/bvh/131_01.bvh"
BANDAI_WALK = "bandai_namco_motion/dataset-1/dataset-1_walk_normal_001.bvh"
BANDAI_WAVE = "bandai_namco_motion/dataset-2/dataset-2_wave-right-hand_normal_001.bvh"


# ----------------------------------------------------------------- reference FK


def _elementary(axis: str, degrees: float) -> np.ndarray:
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    if axis == "X":
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if axis == "Y":
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def reference_positions(path: Path, frames: list[int]) -> tuple[list[str], np.ndarray]:
    """Joint + End Site world positions from the ``bvh`` package's parse, one frame at a
    time, local rotation = product of the channels' elementary rotations in file order.

    Returns names (joints, then ``<joint>_end``) and (len(frames), N, 3) positions.
    """
    import bvh

    mocap = bvh.Bvh(path.read_text())
    names = mocap.get_joints_names()
    joints = mocap.get_joints()
    parents = [mocap.joint_parent_index(n) for n in names]
    offsets = [np.array(mocap.joint_offset(n)) for n in names]
    channels = [mocap.joint_channels(n) for n in names]
    starts = np.cumsum([0] + [len(c) for c in channels])[:-1]
    ends = [
        (j, np.array([float(v) for v in end["OFFSET"]]))
        for j, joint in enumerate(joints)
        for end in joint.filter("End")
    ]
    out = np.empty((len(frames), len(names) + len(ends), 3))
    for a, f in enumerate(frames):
        values = [float(v) for v in mocap.frames[f]]
        pos, rot = [], []
        for j in range(len(names)):
            t = offsets[j].copy()
            r = np.eye(3)
            for k, ch in enumerate(channels[j]):
                v = values[starts[j] + k]
                if ch.endswith("position"):
                    t["XYZ".index(ch[0])] = v
                else:
                    r = r @ _elementary(ch[0], v)
            if parents[j] < 0:
                pos.append(t)
                rot.append(r)
            else:
                p = parents[j]
                pos.append(pos[p] + rot[p] @ t)
                rot.append(rot[p] @ r)
        ends_xyz = [pos[j] + rot[j] @ off for j, off in ends]
        out[a] = np.array(pos + ends_xyz)
    return names + [f"{names[j]}_end" for j, _ in ends], out


def bvhio_positions(path: Path, names: tuple[str, ...], frames: list[int]) -> np.ndarray:
    """(len(frames), J, 3) world joint positions computed by ``bvhio``."""
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    by_name = {joint.Name: joint for joint, _, _ in root.layout()}
    out = np.empty((len(frames), len(names), 3))
    for a, f in enumerate(frames):
        root.loadPose(f)
        out[a] = [np.array(by_name[n].PositionWorld, dtype=np.float64) for n in names]
    return out


# ----------------------------------------------------------------- real files


@pytest.fixture(scope="module")
def cmu_0101(shared_data: Path) -> BvhClip:
    return read_bvh(shared_data / CMU_0101)


def test_cmu_0101_structure(cmu_0101: BvhClip) -> None:
    clip = cmu_0101
    assert clip.n_frames == 2752
    assert clip.n_joints == 31
    assert clip.motion.shape == (2752, 6 + 30 * 3)
    assert clip.fps == pytest.approx(120.0, rel=1e-4)
    assert clip.joint_names[0] == "Hips" and clip.parents[0] == -1
    assert clip.channels[0] == (
        "Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"
    )
    assert "LeftToeBase_end" in clip.end_site_names and "Head_end" in clip.end_site_names
    np.testing.assert_allclose(clip.offsets[clip.joint_names.index("LeftUpLeg")], [1.36306, -1.79463, 0.83929])
    assert clip.positions().shape == (2752, 31 + 7, 3)


def test_mixed_line_ends_and_channel_orders(shared_data: Path) -> None:
    """131_01 mixes CRLF and LF, and its arms list Z X Y while the rest lists Z Y X."""
    path = shared_data / CMU_13101
    raw = path.read_bytes()
    crlf = raw.count(b"\r\n")
    assert crlf > 0 and raw.count(b"\n") - crlf > 0  # both kinds of line end
    clip = read_bvh(path)
    assert clip.n_frames == 994 and clip.n_joints == 31
    assert clip.channels[clip.joint_names.index("LeftShoulder")] == ("Zrotation", "Xrotation", "Yrotation")
    assert clip.channels[clip.joint_names.index("LeftHip")] == ("Zrotation", "Yrotation", "Xrotation")


def test_bandai_has_six_channels_everywhere(shared_data: Path) -> None:
    clip = read_bvh(shared_data / BANDAI_WALK)
    assert clip.n_joints == 22 and clip.n_frames == 195
    assert all(len(c) == 6 for c in clip.channels)
    assert clip.fps == pytest.approx(30.0, rel=1e-5)
    # End Sites have zero offset in this rig.
    np.testing.assert_array_equal(clip.end_site_offsets, 0.0)


@pytest.mark.filterwarnings("ignore:Importing PyGLM:PendingDeprecationWarning")
@pytest.mark.parametrize("rel", [CMU_13101, BANDAI_WALK, BANDAI_WAVE])
def test_fk_matches_bvhio(shared_data: Path, rel: str) -> None:
    """Joint positions equal bvhio's within 1e-6 of the clip's extent (bvhio is float32)."""
    path = shared_data / rel
    clip = read_bvh(path)
    frames = sorted({0, 1, clip.n_frames // 3, clip.n_frames // 2, clip.n_frames - 1})
    ours = clip.positions()[frames, : clip.n_joints]
    theirs = bvhio_positions(path, clip.joint_names, frames)
    extent = np.abs(ours).max()
    assert np.abs(ours - theirs).max() <= 1e-6 * extent


@pytest.mark.parametrize("rel", [CMU_0101, CMU_13101, BANDAI_WALK])
def test_fk_matches_reference_fk(shared_data: Path, rel: str) -> None:
    """Joints and End Sites equal a per-frame FK over the ``bvh`` package's parse (float64)."""
    path = shared_data / rel
    clip = read_bvh(path)
    frames = [0, 1, 7, clip.n_frames // 2, clip.n_frames - 1]
    names, theirs = reference_positions(path, frames)
    assert tuple(names) == clip.point_names
    ours = clip.positions()[frames]
    extent = np.abs(ours).max()
    assert np.abs(ours - theirs).max() <= 1e-9 * extent


def test_parse_and_fk_speed(shared_data: Path) -> None:
    """01_01 (2752 frames, 31 joints): parse + FK well under 2 s (about 0.3 s here)."""
    t0 = time.perf_counter()
    clip = read_bvh(shared_data / CMU_0101)
    clip.positions()
    assert time.perf_counter() - t0 < 2.0


# ----------------------------------------------------------------- synthetic files

TWO_JOINTS = """HIERARCHY
ROOT Base
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  JOINT Arm
  {
    OFFSET 0 1 0
    CHANNELS 4 Yposition Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 0 2
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0 5 0 0 0
10 20 30 90 0 0 7 90 0 0
"""


def _write(tmp_path: Path, text: str, name: str = "clip.bvh", newline: str = "\n") -> Path:
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def test_position_channels_replace_offset(tmp_path: Path) -> None:
    """A position channel replaces that OFFSET component (Bandai); rotations compose
    intrinsically in channel order."""
    clip = read_bvh(_write(tmp_path, TWO_JOINTS))
    pos = clip.positions()
    assert clip.point_names == ("Base", "Arm", "Arm_end")
    # Frame 0: root at its position channels (0, 0, 0), not its OFFSET (1, 2, 3); Arm's
    # Yposition channel (5) replaces OFFSET y (1).
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [0, 5, 0], [0, 5, 2]], atol=1e-12)
    # Frame 1: root at (10, 20, 30) turned 90° about Y: local (x, y, z) -> (z, y, -x).
    # Arm (0, 7, 0) -> (10, 27, 30); Arm turns 90° about Z: its (0, 0, 2) stays (0, 0, 2)
    # locally, then the root's Y turn gives (2, 0, 0).
    np.testing.assert_allclose(pos[1], [[10, 20, 30], [10, 27, 30], [12, 27, 30]], atol=1e-12)
    assert clip.frame_time == 0.04 and clip.fps == pytest.approx(25.0)


def test_crlf_and_lf_parse_alike(tmp_path: Path) -> None:
    a = read_bvh(_write(tmp_path, TWO_JOINTS, "lf.bvh"))
    b = read_bvh(_write(tmp_path, TWO_JOINTS, "crlf.bvh", newline="\r\n"))
    np.testing.assert_array_equal(a.motion, b.motion)
    np.testing.assert_array_equal(a.positions(), b.positions())


def test_rotation_order_is_intrinsic(tmp_path: Path) -> None:
    """Channels ``Zrotation Xrotation`` give R = Rz @ Rx (checked with explicit matrices)."""
    text = TWO_JOINTS.replace(
        "0 0 0 0 0 0 5 0 0 0\n10 20 30 90 0 0 7 90 0 0", "0 0 0 0 0 0 1 30 40 0\n0 0 0 0 0 0 1 0 0 0"
    )
    clip = read_bvh(_write(tmp_path, text))
    _, rot = clip.forward_kinematics()
    np.testing.assert_allclose(rot[0, 1], _elementary("Z", 30) @ _elementary("X", 40), atol=1e-12)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "no HIERARCHY"),
        ("MOTION\nFrames: 1\n", "no HIERARCHY"),
        (TWO_JOINTS.replace("10 20 30 90 0 0 7 90 0 0\n", ""), "truncated MOTION"),
        (TWO_JOINTS.split("MOTION")[0], "no MOTION"),
        (TWO_JOINTS.replace("Frame Time: 0.04\n", ""), "Frame Time"),
        (TWO_JOINTS.replace("7 90 0 0", "7 90 0"), "9 values in a frame line, expected 10"),
        (TWO_JOINTS.replace("7 90 0 0", "7 90 zero 0"), "non-numeric value 'zero'"),
        (TWO_JOINTS.replace("7 90 0 0", "7 90 nan 0"), "non-finite"),
        (TWO_JOINTS.replace("OFFSET 0 1 0", "OFFSET 0 one 0"), "not a number"),
        (TWO_JOINTS.replace("Yrotation\n", "Wrotation\n"), "unknown channel"),
    ],
)
def test_bad_input_is_one_line_input_error(tmp_path: Path, text: str, needle: str) -> None:
    path = _write(tmp_path, text)
    with pytest.raises(InputError) as info:
        read_bvh(path)
    message = str(info.value)
    assert needle in message
    assert str(path) in message and "\n" not in message


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="file not found"):
        read_bvh(tmp_path / "nope.bvh")
