"""Tests of the body model and its forward kinematics (METHOD.md §5.1, §5.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blobmocap.body.model import (
    DOF_INDEX,
    PART_INDEX,
    PARTS,
    REST_DOFS,
    BodyDims,
    forward_kinematics,
    rotation_matrix,
    segment_rotations,
    standing_dofs,
    swivel_of,
)
from blobmocap.conventions import DOFS, JOINT_INDEX, JOINTS, LIMBS

DIMS = BodyDims.from_height(1.75)
LINKS = {
    "arm": (("shoulder", "elbow", "upper_arm"), ("elbow", "wrist", "forearm"), ("wrist", "hand_tip", "hand")),
    "leg": (("hip", "knee", "thigh"), ("knee", "ankle", "shank"), ("ankle", "toe", "foot")),
}


def random_dofs(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 23) random poses: any root, limbs anywhere, flex in [0, pi]."""
    dofs = np.zeros((n, len(DOFS)))
    dofs[:, 0:3] = rng.uniform(-2.0, 2.0, (n, 3))
    dofs[:, 3:6] = rng.normal(0.0, 1.0, (n, 3))
    for limb, *_ in LIMBS:
        dofs[:, DOF_INDEX[f"{limb}_lat"]] = rng.uniform(-1.5, 1.5, n)
        dofs[:, DOF_INDEX[f"{limb}_lon"]] = rng.uniform(-math.pi, math.pi, n)
        dofs[:, DOF_INDEX[f"{limb}_swivel"]] = rng.uniform(-math.pi, math.pi, n)
        dofs[:, DOF_INDEX[f"{limb}_flex"]] = rng.uniform(0.0, math.pi, n)
    dofs[:, DOF_INDEX["neck_pitch"]] = rng.uniform(-1.0, 1.0, n)
    return dofs


def joint(joints: np.ndarray, name: str) -> np.ndarray:
    return joints[..., JOINT_INDEX[name], :]


def test_parts_are_fourteen_and_chain_to_torso():
    assert len(PARTS) == 14
    for name, parent, start, end in PARTS:
        assert start in JOINT_INDEX and end in JOINT_INDEX
        assert parent is None or PART_INDEX[parent] < PART_INDEX[name]
    assert [p for p in PARTS if p[1] is None] == [("torso", None, "pelvis", "neck")]


def test_shapes_and_broadcasting():
    rng = np.random.default_rng(1)
    dofs = random_dofs(rng, 6).reshape(2, 3, 23)
    joints = forward_kinematics(dofs, DIMS)
    assert joints.shape == (2, 3, len(JOINTS), 3)
    np.testing.assert_allclose(joints[1, 2], forward_kinematics(dofs[1, 2], DIMS), atol=1e-12)
    with pytest.raises(ValueError, match=r"dofs: expected \(\.\.\., 23\)"):
        forward_kinematics(np.zeros(22), DIMS)


def test_bone_lengths_equal_dims():
    rng = np.random.default_rng(2)
    joints = forward_kinematics(random_dofs(rng, 500), DIMS)
    for side in ("left", "right"):
        for kind, links in LINKS.items():
            for a, b, length in links:
                got = np.linalg.norm(joint(joints, f"{side}_{b}") - joint(joints, f"{side}_{a}"), axis=-1)
                np.testing.assert_allclose(got, getattr(DIMS, length), atol=1e-12, err_msg=f"{side} {kind} {length}")
    neck = joint(joints, "neck")
    np.testing.assert_allclose(np.linalg.norm(joint(joints, "head") - neck, axis=-1), DIMS.head_center, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(joint(joints, "head_top") - neck, axis=-1), DIMS.head_top, atol=1e-12)
    # Foot at a right angle to the shank.
    for side in ("left", "right"):
        shank = joint(joints, f"{side}_ankle") - joint(joints, f"{side}_knee")
        foot = joint(joints, f"{side}_toe") - joint(joints, f"{side}_ankle")
        np.testing.assert_allclose(np.sum(shank * foot, axis=-1), 0.0, atol=1e-12)


def test_reach_follows_law_of_cosines_and_direction():
    rng = np.random.default_rng(3)
    dofs = random_dofs(rng, 200)
    dofs[:, 3:6] = 0.0  # body frame = world frame, translated
    joints = forward_kinematics(dofs, DIMS)
    for limb, root, _, end in LIMBS:
        l1, l2 = (DIMS.upper_arm, DIMS.forearm) if limb.endswith("arm") else (DIMS.thigh, DIMS.shank)
        lat, lon, flex = (dofs[:, DOF_INDEX[f"{limb}_{p}"]] for p in ("lat", "lon", "flex"))
        vec = joint(joints, end) - joint(joints, root)
        reach = np.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(flex))
        np.testing.assert_allclose(np.linalg.norm(vec, axis=-1), reach, atol=1e-12)
        d = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)
        np.testing.assert_allclose(vec / reach[:, None], d, atol=1e-12)


def test_zero_flex_is_a_straight_limb():
    rng = np.random.default_rng(4)
    dofs = random_dofs(rng, 100)
    for limb, *_ in LIMBS:
        dofs[:, DOF_INDEX[f"{limb}_flex"]] = 0.0
    joints = forward_kinematics(dofs, DIMS)
    for limb, root, mid, end in LIMBS:
        l1, l2 = (DIMS.upper_arm, DIMS.forearm) if limb.endswith("arm") else (DIMS.thigh, DIMS.shank)
        r, m, e = joint(joints, root), joint(joints, mid), joint(joints, end)
        np.testing.assert_allclose(np.linalg.norm(e - r, axis=-1), l1 + l2, atol=1e-12)
        np.testing.assert_allclose(m, r + (e - r) * l1 / (l1 + l2), atol=1e-12)


def test_mirrored_dofs_give_mirror_symmetric_joints():
    rng = np.random.default_rng(5)
    dofs = random_dofs(rng, 100)
    dofs[:, 3:6] = 0.0
    dofs[:, 1] = 0.0  # pelvis on the world xz-plane: the mirror is y -> -y
    for kind in ("arm", "leg"):
        for p in ("lat", "swivel", "flex"):
            dofs[:, DOF_INDEX[f"left_{kind}_{p}"]] = dofs[:, DOF_INDEX[f"right_{kind}_{p}"]]
        dofs[:, DOF_INDEX[f"left_{kind}_lon"]] = -dofs[:, DOF_INDEX[f"right_{kind}_lon"]]
    joints = forward_kinematics(dofs, DIMS)
    mirror = np.array([1.0, -1.0, 1.0])
    for i, name in enumerate(JOINTS):
        other = name.replace("left_", "right_") if name.startswith("left_") else name.replace("right_", "left_")
        np.testing.assert_allclose(joints[:, i] * mirror, joints[:, JOINT_INDEX[other]], atol=1e-12, err_msg=name)


def test_positive_swivel_turns_elbow_and_knee_outward():
    dofs = standing_dofs(DIMS)
    for limb, *_ in LIMBS:
        dofs[DOF_INDEX[f"{limb}_flex"]] = 1.0
        dofs[DOF_INDEX[f"{limb}_swivel"]] = 0.3
    neutral = dofs.copy()
    for limb, *_ in LIMBS:
        neutral[DOF_INDEX[f"{limb}_swivel"]] = 0.0
    j1, j0 = forward_kinematics(dofs, DIMS), forward_kinematics(neutral, DIMS)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        for mid in ("elbow", "knee"):
            moved = joint(j1, f"{side}_{mid}")[1] - joint(j0, f"{side}_{mid}")[1]
            assert sign * moved > 0.01, (side, mid)
    # Zero swivel: elbows point back, knees forward.
    for side in ("left", "right"):
        assert joint(j0, f"{side}_elbow")[0] < -0.05
        assert joint(j0, f"{side}_knee")[0] > 0.05


def test_root_rotation_moves_everything_rigidly():
    rng = np.random.default_rng(6)
    dofs = random_dofs(rng, 50)
    local = dofs.copy()
    local[:, 0:6] = 0.0
    joints_local = forward_kinematics(local, DIMS)
    rot = rotation_matrix(dofs[:, 3:6])
    expected = np.einsum("nij,nkj->nki", rot, joints_local) + dofs[:, None, 0:3]
    np.testing.assert_allclose(forward_kinematics(dofs, DIMS), expected, atol=1e-12)
    np.testing.assert_allclose(joint(forward_kinematics(dofs, DIMS), "pelvis"), dofs[:, 0:3], atol=1e-12)


def test_rotation_matrix_is_rodrigues():
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.normal(0, 1, (50, 3)), rng.normal(0, 1e-6, (5, 3)), np.zeros((1, 3))])
    r = rotation_matrix(v)
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, v), v, atol=1e-12)  # axis is fixed
    angle = np.arccos(np.clip((np.trace(r, axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(angle[:50], np.linalg.norm(v[:50], axis=-1) % (2 * np.pi), atol=1e-7)


def test_swivel_of_inverts_fk():
    rng = np.random.default_rng(8)
    dofs = random_dofs(rng, 500)
    dofs[:, [DOF_INDEX[f"{limb}_flex"] for limb, *_ in LIMBS]] = rng.uniform(0.05, 3.0, (500, 4))
    joints = forward_kinematics(dofs, DIMS)
    body_r = rotation_matrix(dofs[:, 3:6])
    for i, (limb, root, mid, end) in enumerate(LIMBS):
        got = swivel_of(joint(joints, root), joint(joints, mid), joint(joints, end), body_r, limb)
        want = dofs[:, DOF_INDEX[f"{limb}_swivel"]]
        np.testing.assert_allclose(np.angle(np.exp(1j * (got - want))), 0.0, atol=1e-9, err_msg=limb)
        by_index = swivel_of(joint(joints, root), joint(joints, mid), joint(joints, end), body_r, i)
        np.testing.assert_array_equal(got, by_index)
    with pytest.raises(ValueError, match="limb"):
        swivel_of(np.zeros(3), np.ones(3), np.ones(3), np.eye(3), "tail")


def test_swivel_of_straight_limb_is_zero():
    dofs = standing_dofs(DIMS)  # legs straight
    joints = forward_kinematics(dofs, DIMS)
    got = swivel_of(joint(joints, "left_hip"), joint(joints, "left_knee"), joint(joints, "left_ankle"), np.eye(3), 2)
    assert got == 0.0


def test_standing_height_from_height():
    for height in (1.5, 1.75, 1.95):
        dims = BodyDims.from_height(height)
        joints = forward_kinematics(standing_dofs(dims, xy=(0.3, -0.2), heading=0.7), dims)
        feet = joints[[JOINT_INDEX[n] for n in ("left_ankle", "right_ankle", "left_toe", "right_toe")], 2]
        measured = joint(joints, "head_top")[2] - feet.min() + dims.ankle_height
        assert abs(measured - height) < 0.02 * height
        assert abs(feet.min() - dims.ankle_height) < 1e-12  # ankles just above the floor
        assert joint(joints, "head")[2] == pytest.approx(0.935 * height)
        assert np.linalg.norm(joint(joints, "left_shoulder") - joint(joints, "right_shoulder")) == pytest.approx(
            0.20 * height
        )
    with pytest.raises(ValueError, match="height"):
        BodyDims.from_height(-1.0)


def test_from_joints_recovers_dims():
    rng = np.random.default_rng(9)
    dims = BodyDims.from_height(1.62)
    dofs = random_dofs(rng, 40)
    dofs[:, 2] = 1.0
    dofs[:, 3:6] = rng.normal(0, 0.1, (40, 3))
    joints = forward_kinematics(dofs, dims)
    # Put the lower ankle at the standing ankle height in every frame.
    low = np.fmin(joint(joints, "left_ankle")[:, 2], joint(joints, "right_ankle")[:, 2])
    joints[..., 2] += (dims.ankle_height - low)[:, None]
    joints[3, :5] = np.nan  # missing values are ignored
    got = BodyDims.from_joints(joints)
    for name, value in vars(dims).items():
        assert getattr(got, name) == pytest.approx(value, abs=1e-9), name
    with pytest.raises(ValueError, match=r"joints: expected \(F, 20, 3\)"):
        BodyDims.from_joints(np.zeros((3, 19, 3)))


def test_dims_validation():
    with pytest.raises(ValueError, match="BodyDims.thigh"):
        BodyDims(**{**vars(DIMS), "thigh": 0.0})
    with pytest.raises(ValueError, match="BodyDims.hand"):
        BodyDims(**{**vars(DIMS), "hand": float("nan")})


def test_segment_rotations_carry_rest_bones():
    rng = np.random.default_rng(10)
    dofs = random_dofs(rng, 100)
    rots = segment_rotations(dofs, DIMS)
    assert rots.shape == (100, 14, 3, 3)
    np.testing.assert_allclose(rots @ np.swapaxes(rots, -1, -2), np.broadcast_to(np.eye(3), rots.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(rots), 1.0, atol=1e-12)
    np.testing.assert_allclose(segment_rotations(REST_DOFS, DIMS), np.broadcast_to(np.eye(3), (14, 3, 3)), atol=1e-12)
    rest = forward_kinematics(REST_DOFS, DIMS)
    joints = forward_kinematics(dofs, DIMS)
    for i, (_, _, start, end) in enumerate(PARTS):
        bone_rest = rest[JOINT_INDEX[end]] - rest[JOINT_INDEX[start]]
        bone = joints[:, JOINT_INDEX[end]] - joints[:, JOINT_INDEX[start]]
        np.testing.assert_allclose(rots[:, i] @ bone_rest, bone, atol=1e-12)
