"""BVH export round trips through independent PyPI parsers (METHOD.md §5.1 skeleton).

Two references: ``bvhio`` (its own hierarchy maths, joints only: it drops End Sites) and the
``bvh`` package (a tokenizer only) with the test's own BVH forward kinematics below, which
also checks the End Sites. Tolerance: 1 mm on every joint, as the exporter promises.
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from pathlib import Path

import bvh
import bvhio
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from blobmocap.body.bvh_write import BVH_FROM_WORLD, BvhWriter, write_bvh
from blobmocap.body.model import DOF_INDEX, REST_DOFS, BodyDims, forward_kinematics, standing_dofs
from blobmocap.conventions import DOFS, JOINT_INDEX, JOINTS, LIMBS

DIMS = BodyDims.from_height(1.8)
TOL_M = 1e-3
#: End Site of each BVH joint that has one -> our joint name.
END_SITES = {
    "head": "head_top",
    "left_wrist": "left_hand_tip",
    "right_wrist": "right_hand_tip",
    "left_ankle": "left_toe",
    "right_ankle": "right_toe",
}


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 23) random poses around a standing pose, plus some wild ones."""
    dofs = np.tile(standing_dofs(DIMS), (n, 1))
    dofs[:, 0:3] += rng.uniform(-1.0, 1.0, (n, 3))
    dofs[:, 3:6] = rng.normal(0.0, 1.0, (n, 3))
    for limb, *_ in LIMBS:
        dofs[:, DOF_INDEX[f"{limb}_lat"]] = rng.uniform(-1.5, 1.5, n)
        dofs[:, DOF_INDEX[f"{limb}_lon"]] = rng.uniform(-math.pi, math.pi, n)
        dofs[:, DOF_INDEX[f"{limb}_swivel"]] = rng.uniform(-math.pi, math.pi, n)
        dofs[:, DOF_INDEX[f"{limb}_flex"]] = rng.uniform(0.0, math.pi, n)
    dofs[:, DOF_INDEX["neck_pitch"]] = rng.uniform(-1.0, 1.0, n)
    # Gimbal-lock pose of the ZXY order: arms hanging straight down from the T-pose rest.
    dofs[0] = standing_dofs(DIMS, arm_lat=-math.pi / 2)
    dofs[0, [DOF_INDEX[f"{side}_arm_flex"] for side in ("left", "right")]] = 0.0
    return dofs


def to_world_m(xyz_file: np.ndarray, units_per_m: float = 100.0) -> np.ndarray:
    """BVH file coordinates (y up, file units) -> our world (z up, m)."""
    return np.asarray(xyz_file) @ BVH_FROM_WORLD / units_per_m  # row vectors: C^T x


def bvh_package_fk(path: Path) -> tuple[np.ndarray, dict[str, int]]:
    """Joint and End Site positions (F, N, 3) in file units via the ``bvh`` tokenizer.

    Implements the BVH convention independently: world = parent_world @ T(offset) @
    R(channels in listed order, intrinsic), degrees.
    """
    mocap = bvh.Bvh(path.read_text())
    names = mocap.get_joints_names()
    n_channels = sum(len(mocap.joint_channels(n)) for n in names)
    rows = [r for r in mocap.frames if len(r) == n_channels]
    values = np.array(rows, dtype=np.float64).reshape(len(rows), n_channels)
    index: dict[str, int] = {}
    out = []
    rot_world: dict[str, np.ndarray] = {}
    pos_world: dict[str, np.ndarray] = {}
    column = 0
    for name in names:
        channels = mocap.joint_channels(name)
        offset = np.array(mocap.joint_offset(name))
        data = values[:, column : column + len(channels)]
        column += len(channels)
        pos = np.broadcast_to(offset, (len(rows), 3)).copy()
        for k, ch in enumerate(channels):
            if ch.endswith("position"):
                pos[:, "XYZ".index(ch[0])] = data[:, k]
        rot_names = [ch for ch in channels if ch.endswith("rotation")]
        order = "".join(ch[0] for ch in rot_names)
        angles = np.stack([data[:, channels.index(ch)] for ch in rot_names], axis=-1)
        local_rot = Rotation.from_euler(order.upper(), angles, degrees=True).as_matrix()
        parent = mocap.joint_parent(name)
        if parent is None:
            pos_world[name] = pos
            rot_world[name] = local_rot
        else:
            pname = parent.name
            pos_world[name] = pos_world[pname] + np.einsum("fij,fj->fi", rot_world[pname], pos)
            rot_world[name] = rot_world[pname] @ local_rot
        index[name] = len(out)
        out.append(pos_world[name])
        end = mocap.get_joint(name)
        for child in end.filter("End"):
            end_offset = np.array([float(v) for v in child["OFFSET"]])
            index[END_SITES[name]] = len(out)
            out.append(pos_world[name] + rot_world[name] @ end_offset)
    return np.stack(out, axis=1), index


def bvhio_fk(path: Path) -> tuple[np.ndarray, list[str]]:
    """Joint positions (F, N, 3) in file units via bvhio's hierarchy (no End Sites)."""
    root = bvhio.readAsHierarchy(str(path))
    layout = root.layout()
    n_frames = root.getKeyframeRange()[1] + 1
    out = np.zeros((n_frames, len(layout), 3))
    for f in range(n_frames):
        root.loadPose(f, recursive=True)
        for k, (joint, _, _) in enumerate(layout):
            out[f, k] = np.array(joint.PositionWorld)
    return out, [joint.Name for joint, _, _ in layout]


@pytest.fixture(scope="module")
def poses() -> np.ndarray:
    return random_poses(np.random.default_rng(42), 25)


def test_round_trip_bvh_package(tmp_path, poses):
    path = tmp_path / "roundtrip_bvhpkg.bvh"
    write_bvh(path, poses, DIMS, fps=30.0)
    got_file, index = bvh_package_fk(path)
    assert got_file.shape[0] == len(poses)
    assert set(index) == set(JOINTS) | {"spine"}
    got = to_world_m(got_file)
    want = forward_kinematics(poses, DIMS)
    for name in JOINTS:
        err = np.linalg.norm(got[:, index[name]] - want[:, JOINT_INDEX[name]], axis=-1)
        assert err.max() < TOL_M, (name, err.max())
    mocap = bvh.Bvh(path.read_text())
    assert mocap.nframes == len(poses)
    assert mocap.frame_time == pytest.approx(1 / 30.0)


def test_round_trip_bvhio(tmp_path, poses):
    path = tmp_path / "roundtrip_bvhio.bvh"
    write_bvh(path, poses, DIMS, fps=25.0)
    got_file, names = bvhio_fk(path)
    assert got_file.shape[0] == len(poses)
    got = to_world_m(got_file)
    want = forward_kinematics(poses, DIMS)
    checked = 0
    for k, name in enumerate(names):
        if name in JOINT_INDEX:
            err = np.linalg.norm(got[:, k] - want[:, JOINT_INDEX[name]], axis=-1)
            assert err.max() < TOL_M, (name, err.max())
            checked += 1
    assert checked == len(JOINTS) - len(END_SITES)


def test_rest_pose_writes_zero_rotations(tmp_path):
    path = tmp_path / "rest.bvh"
    write_bvh(path, REST_DOFS[None], DIMS, fps=30.0)
    row = np.array(bvh.Bvh(path.read_text()).frames[0], dtype=float)
    np.testing.assert_allclose(row, 0.0, atol=1e-6)


def test_killed_writer_leaves_readable_file(tmp_path, poses):
    path = tmp_path / "killed.bvh"
    writer = BvhWriter(path, DIMS, fps=30.0)  # flush=True: live-capture mode
    for row in poses[:7]:
        writer.write_frame(row)
    # Simulate a kill: read the file while the writer is still open, never closed.
    assert bvhio.readAsBvh(str(path)).FrameCount == 7
    got_file, names = bvhio_fk(path)
    assert got_file.shape[0] == 7
    got_pkg, index = bvh_package_fk(path)
    assert got_pkg.shape[0] == 7
    want = forward_kinematics(poses[:7], DIMS)
    err = np.linalg.norm(to_world_m(got_pkg)[:, index["left_toe"]] - want[:, JOINT_INDEX["left_toe"]], axis=-1)
    assert err.max() < TOL_M
    # A partial last line (a kill in the middle of a write) is skipped by both readers.
    with open(path, "ab") as f:
        f.write(b"1.0 2.0 3.0")
    assert bvhio.readAsBvh(str(path)).FrameCount == 7
    assert bvh_package_fk(path)[0].shape[0] == 7
    writer._file.close()  # release the handle without the final count rewrite


def test_sigkilled_writer_leaves_readable_file(tmp_path, poses):
    """A real SIGKILL after 5 frames: the file reads back with 5 frames in both readers."""
    path = tmp_path / "sigkill.bvh"
    np.save(tmp_path / "poses.npy", poses[:5])
    script = (
        "import os, signal, sys, numpy as np\n"
        "from blobmocap.body.bvh_write import BvhWriter\n"
        "from blobmocap.body.model import BodyDims\n"
        "w = BvhWriter(sys.argv[1], BodyDims.from_height(1.8), fps=30.0)\n"
        "for row in np.load(sys.argv[2]):\n"
        "    w.write_frame(row)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script, str(path), str(tmp_path / "poses.npy")], check=False, timeout=120
    )
    assert done.returncode == -signal.SIGKILL
    assert bvhio.readAsBvh(str(path)).FrameCount == 5
    got, index = bvh_package_fk(path)
    want = forward_kinematics(poses[:5], DIMS)
    err = np.linalg.norm(to_world_m(got)[:, index["right_toe"]] - want[:, JOINT_INDEX["right_toe"]], axis=-1)
    assert got.shape[0] == 5 and err.max() < TOL_M


def test_writer_close_and_context(tmp_path, poses):
    path = tmp_path / "ctx.bvh"
    with BvhWriter(path, DIMS, fps=60.0, flush=False) as writer:
        writer.write_frames(poses[:3])
        writer.write_frame(poses[3])
        assert writer.frames == 4
    assert writer.closed
    writer.close()  # idempotent
    assert bvhio.readAsBvh(str(path)).FrameCount == 4
    with pytest.raises(ValueError, match="closed"):
        writer.write_frame(poses[0])


def test_writer_validation(tmp_path):
    with pytest.raises(ValueError, match="fps"):
        BvhWriter(tmp_path / "a.bvh", DIMS, fps=0.0)
    with BvhWriter(tmp_path / "b.bvh", DIMS, fps=30.0) as writer:
        with pytest.raises(ValueError, match=r"dofs: expected \(23,\)"):
            writer.write_frame(np.zeros(22))
        bad = np.zeros(len(DOFS))
        bad[4] = np.nan
        with pytest.raises(ValueError, match="finite"):
            writer.write_frame(bad)


def test_euler_angles_are_continuous(tmp_path):
    """A slow sweep through the gimbal-lock pose writes no 360°/180° jumps."""
    n = 60
    dofs = np.tile(standing_dofs(DIMS), (n, 1))
    dofs[:, 5] = np.linspace(0, 4 * math.pi, n)  # two full turns of heading
    for side in ("left", "right"):
        dofs[:, DOF_INDEX[f"{side}_arm_lat"]] = np.linspace(0.3, -math.pi / 2 - 0.3, n)
    path = tmp_path / "sweep.bvh"
    write_bvh(path, dofs, DIMS, fps=30.0)
    rows = np.array(bvh.Bvh(path.read_text()).frames, dtype=float)
    step = np.abs(np.diff(rows[:, 3:], axis=0))
    assert step.max() < 30.0
    got, index = bvh_package_fk(path)
    want = forward_kinematics(dofs, DIMS)[:, JOINT_INDEX["left_wrist"]]
    err = np.linalg.norm(to_world_m(got)[:, index["left_wrist"]] - want, axis=-1)
    assert err.max() < TOL_M
