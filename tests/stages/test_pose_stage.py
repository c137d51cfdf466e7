"""Tests of the pose stage (blobmocap.stages.pose, METHOD.md §5).

Ground truth: poses of the model (``model.forward_kinematics``) turned into blobs by
``body.blobs.blob_centres``, the IK asked to give them back. Tolerances: 1 mm for the
recovered joints (observed ~1e-9 m), 1e-9 for held values.

"Plausible" poses (:func:`plausible_pose`) are those the blobs determine: swivels equal to
the swivel model's; legs mirror images of each other (eq. 6's feet line is then exactly
perpendicular to the heading) and not crossed; arms at least 35° from the swivel chart's
pole (±(-1, 0, -1)/√2, where a constant swivel has a second solution); knees outside the
band (γ, 2γ) in which a foot blob has two solutions (ik.solve_limb).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from blobmocap.body import ik
from blobmocap.body.blobs import blob_centres
from blobmocap.body.model import BodyDims, forward_kinematics, rotation_matrix, standing_dofs
from blobmocap.conventions import BLOB_INDEX, DOFS, JOINT_INDEX, LIMB_JOINTS
from blobmocap.stages.pose import PoseConfig, PoseStage, head_lean_plan, solve_sequence
from blobmocap.types import Blobs3D, Pose

DIMS = BodyDims.from_height(1.70)
SWIVEL = ik.SwivelModel.constant_angles(arm=0.3, leg=0.2)
CONFIG = PoseConfig(swivel=SWIVEL)
IDX = ik.limb_dofs_index
GAMMA = math.atan2(0.5 * DIMS.foot, DIMS.shank)
ARM_POLE = np.array([-1.0, 0.0, -1.0]) / math.sqrt(2.0)
HINT_JOINTS = [JOINT_INDEX[n] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")]
MIDS = [JOINT_INDEX[n] for n in ("left_elbow", "right_elbow", "left_knee", "right_knee")]


def plausible_pose(rng: np.random.Generator, *, heading: float | None = None) -> np.ndarray:
    """A random (23,) pose the blobs determine (see the module docstring)."""
    while True:
        q = standing_dofs(DIMS, xy=tuple(rng.uniform(-1.0, 1.0, 2)),
                          heading=rng.uniform(-math.pi, math.pi) if heading is None else heading)
        q[3:5] += rng.normal(0.0, 0.12, 2)  # lean
        q[DOFS.index("neck_pitch")] = rng.uniform(0.0, 0.45)
        for limb, side in ((0, 1.0), (1, -1.0)):
            q[IDX[limb, 0]] = rng.uniform(-1.3, 1.2)
            q[IDX[limb, 1]] = side * rng.uniform(-0.4, 2.6)
            q[IDX[limb, 3]] = rng.uniform(0.1, 2.3)
        bent = rng.random() < 0.6
        flex = rng.uniform(0.7, 1.6) if bent else rng.uniform(0.0, 0.25)
        lat, lon = -math.pi / 2 + rng.uniform(0.0, 0.7), rng.uniform(-0.2, 1.0)
        q[IDX[2]] = (lat, lon, 0.0, flex)
        q[IDX[3]] = (lat, -lon, 0.0, flex)
        q[IDX[:, 2]] = SWIVEL.constant
        arm_d = np.stack([ik._direction(q[IDX[i, 0]], q[IDX[i, 1]]) for i in (0, 1)])
        if np.max(np.abs(arm_d @ ARM_POLE)) > math.cos(math.radians(35.0)):
            continue
        J = forward_kinematics(q, DIMS)
        R = rotation_matrix(q[3:6])
        feet = blob_centres(J)[[BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]]]
        if (R.T @ (feet[0] - feet[1]))[1] > 0.05:  # left foot clearly on the left
            return q


def blobs3d(xyz: np.ndarray, frame: int = 0) -> Blobs3D:
    return Blobs3D(frame, frame * 33_333, xyz, np.full(6, 4), np.zeros(6, dtype=bool))


def test_random_plausible_poses_come_back_within_1mm() -> None:
    rng = np.random.default_rng(20)
    worst = 0.0
    for k in range(150):
        q = plausible_pose(rng)
        J = forward_kinematics(q, DIMS)
        stage = PoseStage().open(DIMS, CONFIG)
        pose = stage.process(blobs3d(blob_centres(J), k))
        assert isinstance(pose, Pose) and pose.frame == k and pose.t_us == k * 33_333
        worst = max(worst, float(np.abs(pose.joints - J).max()))
        np.testing.assert_allclose(pose.joints, forward_kinematics(pose.dofs, DIMS), atol=1e-9)
        assert not [f for f in pose.flags if not f.startswith("neutral:heading")]
    assert worst < 1e-3


def test_exact_hints_give_exact_joints_whatever_the_swivel() -> None:
    """With exact wrist/ankle hints the ends are exact; with hint_swivel_weight = 1 the
    elbows/knees too, even where the swivel model is wrong (random arm swivels)."""
    rng = np.random.default_rng(21)
    cfg = PoseConfig(swivel=SWIVEL, hint_swivel_weight=1.0, hint_weight=0.3)
    for _ in range(60):
        q = plausible_pose(rng)
        q[IDX[:2, 2]] = rng.uniform(-1.5, 1.5, 2)
        J = forward_kinematics(q, DIMS)
        pose = PoseStage().open(DIMS, cfg).process(blobs3d(blob_centres(J)), J[HINT_JOINTS])
        np.testing.assert_allclose(pose.joints, J, atol=1e-9)
        assert {"hint:left_arm", "hint:right_arm", "hint:left_leg", "hint:right_leg"} <= set(pose.flags)
        # Without the measured swivel the ends stay exact but the elbows follow the model.
        plain = PoseStage().open(DIMS, CONFIG).process(blobs3d(blob_centres(J)), J[HINT_JOINTS])
        np.testing.assert_allclose(plain.joints[HINT_JOINTS], J[HINT_JOINTS], atol=1e-9)


def test_cuff_offset_hints_converge_over_frames() -> None:
    """Hints 3 cm (arms) / 5 cm (legs) up the forearm/shank: the arm is exact at once,
    the leg's correction uses the shank direction and is exact after a few frames."""
    rng = np.random.default_rng(22)
    q = plausible_pose(rng)
    J = forward_kinematics(q, DIMS)
    hints = J[HINT_JOINTS].copy()
    for k, (c, mid) in enumerate(zip((0.03, 0.03, 0.05, 0.05), MIDS, strict=True)):
        up = J[mid] - J[HINT_JOINTS[k]]
        hints[k] += c * up / np.linalg.norm(up)
    stage = PoseStage().open(DIMS, PoseConfig(swivel=SWIVEL, arm_hint_offset_m=0.03, leg_hint_offset_m=0.05))
    first = stage.process(blobs3d(blob_centres(J)), hints)
    np.testing.assert_allclose(first.joints[HINT_JOINTS[:2]], J[HINT_JOINTS[:2]], atol=1e-9)
    for _ in range(8):
        last = stage.process(blobs3d(blob_centres(J)), hints)
    np.testing.assert_allclose(last.joints, J, atol=1e-6)


def test_unreachable_goal_is_clamped_without_nan() -> None:
    rng = np.random.default_rng(23)
    q = plausible_pose(rng)
    J = forward_kinematics(q, DIMS)
    xyz = blob_centres(J)
    R = rotation_matrix(q[3:6])
    xyz[BLOB_INDEX["left_hand"]] = J[JOINT_INDEX["left_shoulder"]] + R @ np.array([0.2, 3.0, 0.5])
    pose = PoseStage().open(DIMS, CONFIG).process(blobs3d(xyz))
    assert "clamped:left_arm" in pose.flags
    assert np.all(np.isfinite(pose.dofs)) and np.all(np.isfinite(pose.joints))
    shoulder, hand = pose.joints[JOINT_INDEX["left_shoulder"]], pose.joints[JOINT_INDEX["left_hand_tip"]]
    blob = 0.5 * (pose.joints[JOINT_INDEX["left_wrist"]] + hand)
    reach = DIMS.upper_arm + DIMS.forearm + 0.5 * DIMS.hand
    assert np.linalg.norm(blob - shoulder) == pytest.approx(reach, abs=1e-9)  # on the shell
    direction = (xyz[BLOB_INDEX["left_hand"]] - shoulder) / np.linalg.norm(xyz[BLOB_INDEX["left_hand"]] - shoulder)
    np.testing.assert_allclose((blob - shoulder) / reach, direction, atol=1e-9)  # towards the goal
    # The other limbs are unaffected.
    others = [JOINT_INDEX[n] for n in LIMB_JOINTS if not n.startswith("left_") or "hip" in n or "knee" in n or "ankle" in n]
    np.testing.assert_allclose(pose.joints[others], J[others], atol=1e-6)


def test_nan_goal_holds_the_previous_limb_with_a_flag() -> None:
    rng = np.random.default_rng(24)
    q0 = plausible_pose(rng)
    stage = PoseStage().open(DIMS, CONFIG)
    first = stage.process(blobs3d(blob_centres(forward_kinematics(q0, DIMS))))
    q1 = q0.copy()
    q1[0:3] += (0.05, -0.02, 0.0)
    q1[IDX[1, 0]] += 0.2
    q1[IDX[2, 3]] = min(q0[IDX[2, 3]] + 0.1, 1.6)
    xyz = blob_centres(forward_kinematics(q1, DIMS))
    xyz[BLOB_INDEX["right_hand"]] = np.nan
    xyz[BLOB_INDEX["left_foot"], 1] = np.nan
    second = stage.process(blobs3d(xyz, 1))
    assert "held:right_arm" in second.flags and "held:left_leg" in second.flags
    for limb in (1, 2):  # held: the previous frame's limb DOFs, exactly
        np.testing.assert_array_equal(second.dofs[IDX[limb]], first.dofs[IDX[limb]])
    np.testing.assert_allclose(second.dofs[IDX[0]], q1[IDX[0]], atol=1e-6)  # the others move on
    np.testing.assert_allclose(second.dofs[0:3], q1[0:3], atol=1e-9)
    np.testing.assert_allclose(second.joints, forward_kinematics(second.dofs, DIMS), atol=1e-9)
    # A hint alone (blob unseen) is used as the goal.
    hints = np.full((4, 3), np.nan)
    hints[1] = forward_kinematics(q1, DIMS)[HINT_JOINTS[1]]
    third = stage.process(blobs3d(xyz, 2), hints)
    assert "hint_only:right_arm" in third.flags
    np.testing.assert_allclose(third.joints[HINT_JOINTS[1]], hints[1], atol=1e-9)


def test_unknown_torso_or_head_holds_the_root() -> None:
    rng = np.random.default_rng(25)
    q = plausible_pose(rng)
    xyz = blob_centres(forward_kinematics(q, DIMS))
    stage = PoseStage().open(DIMS, CONFIG)
    first = stage.process(blobs3d(xyz))
    moved = xyz.copy()
    moved[2:] += 0.03
    moved[BLOB_INDEX["head"]] = np.nan
    second = stage.process(blobs3d(moved, 1))
    assert "held:root" in second.flags
    np.testing.assert_array_equal(second.dofs[0:6], first.dofs[0:6])
    np.testing.assert_array_equal(second.dofs[DOFS.index("neck_pitch")], first.dofs[DOFS.index("neck_pitch")])
    assert np.all(np.isfinite(second.dofs))


@pytest.mark.parametrize("missing", ["all", "torso"])
def test_nothing_known_at_the_start_gives_a_neutral_pose(missing: str) -> None:
    xyz = np.full((6, 3), np.nan)
    if missing == "torso":
        xyz[BLOB_INDEX["left_foot"]] = (0.4, 0.2, 0.05)
        xyz[BLOB_INDEX["right_foot"]] = (0.4, 0.0, 0.05)
    pose = PoseStage().open(DIMS, CONFIG).process(blobs3d(xyz))
    assert "neutral:root" in pose.flags
    assert np.all(np.isfinite(pose.dofs)) and np.all(np.isfinite(pose.joints))
    if missing == "all":
        assert {f"neutral:{n}" for n in ik.LIMB_NAMES} <= set(pose.flags)
        np.testing.assert_allclose(pose.dofs, standing_dofs(DIMS), atol=1e-12)
    else:
        np.testing.assert_allclose(pose.dofs[0:2], (0.4, 0.1), atol=1e-12)


def smooth_sequence(n: int = 240) -> np.ndarray:
    """(n, 23) a continuous motion: turning on the spot through ±π, arms waving, legs
    swinging through straight down (the lat/lon chart's pole), knees bending."""
    t = np.linspace(0.0, 8.0, n)
    q = np.tile(standing_dofs(DIMS), (n, 1))
    q[:, 0] = 0.3 * np.sin(0.5 * t)
    q[:, 5] = 2.5 + 0.9 * t  # heading passes +π and keeps going
    q[:, 4] = 0.1 * np.sin(1.3 * t)
    q[:, DOFS.index("neck_pitch")] = 0.2 + 0.15 * np.sin(t)
    q[:, IDX[0, 0]] = -0.6 + 0.8 * np.sin(2.0 * t)
    q[:, IDX[0, 1]] = 1.2 + 0.5 * np.cos(1.5 * t)
    q[:, IDX[1, 0]] = -0.9 + 0.5 * np.cos(2.0 * t)
    q[:, IDX[1, 1]] = -1.3 + 0.4 * np.sin(1.1 * t)
    q[:, IDX[:2, 3]] = (1.0 + 0.6 * np.sin(3.0 * t))[:, None]
    swing = 0.45 * np.sin(2.5 * t)  # forward/backward through straight down
    for limb in (2, 3):
        d = np.stack([np.sin(swing), np.full(n, 0.0), -np.cos(swing)], axis=-1)
        d[:, 1] = 0.03 if limb == 2 else -0.03
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        q[:, IDX[limb, 0]] = np.arcsin(d[:, 2])
        q[:, IDX[limb, 1]] = np.arctan2(d[:, 1], d[:, 0])
        q[:, IDX[limb, 3]] = 1.0 + 0.4 * np.sin(2.5 * t + 1.0)
    q[:, IDX[:, 2]] = SWIVEL.constant
    return q


def check_root_rotation(dofs: np.ndarray, truth: np.ndarray, tol: float = 1e-6) -> None:
    """The root rotation follows the truth, and its rotation vector is unwrapped: it passes
    the angle π without a jump; it restarts only past 3π/2 (to the equivalent angle
    below π/2; near 2π ≡ 0 a rotation vector cannot stay continuous through whole turns
    about a tilting axis)."""
    R, R_true = rotation_matrix(dofs[:, 3:6]), rotation_matrix(truth[:, 3:6])
    assert np.linalg.norm(R - R_true, axis=(1, 2)).max() < tol * 3
    angle = np.linalg.norm(dofs[:, 3:6], axis=1)
    step = np.linalg.norm(np.diff(dofs[:, 3:6], axis=0), axis=1)
    restart = (np.maximum(angle[1:], angle[:-1]) > 1.4 * math.pi) & (np.minimum(angle[1:], angle[:-1]) < 0.6 * math.pi)
    assert np.all(step[~restart] < 0.15)
    crossing = ((angle[1:] - math.pi) * (angle[:-1] - math.pi) < 0) & ~restart
    assert crossing.any()


def test_smooth_sequence_gives_continuous_dofs() -> None:
    q = smooth_sequence()
    J = forward_kinematics(q, DIMS)
    # No heading or neck memory: each frame is then exact (memory lags a turn).
    exact = PoseConfig(swivel=SWIVEL, heading_memory_s=0.0, neck_memory_s=0.0)
    dofs, joints = solve_sequence(blob_centres(J), None, DIMS, exact)
    assert dofs.shape == (len(q), 23) and joints.shape == J.shape
    np.testing.assert_allclose(joints, J, atol=1e-3)
    jumps = np.abs(np.diff(dofs, axis=0))
    # The truth moves < 0.12 rad (or m) per frame; the unwrapped DOFs as little: no 2π
    # wraps of longitude or swivel, no twin (lat, lon) ≡ (π - lat, lon + π) flips.
    # Longitude itself is exempt within 10° of the lat/lon pole (a leg swinging 3 cm beside
    # straight down turns its longitude by ~1 rad per frame there: fast but continuous, a
    # property of the conventions.DOFS chart, not of the IK).
    lat = dofs[:, IDX[:, 0]]
    pole = np.abs(np.cos(lat)) < math.sin(math.radians(10.0))
    near_pole = pole[1:] | pole[:-1]
    assert near_pole.any()  # the sequence does pass the pole
    jumps[:, IDX[:, 1]] = np.where(near_pole, 0.0, jumps[:, IDX[:, 1]])
    assert jumps[:, 6:].max() < 0.15, DOFS[6 + int(np.argmax(jumps[:, 6:].max(axis=0)))]
    assert jumps[:, :3].max() < 0.05
    check_root_rotation(dofs, q)
    elbows = joints[:, MIDS]
    assert np.linalg.norm(np.diff(elbows, axis=0), axis=-1).max() < 0.08  # no elbow/knee flips
    # The default config (heading memory) lags the turn a little, smoothly.
    lagged, _ = solve_sequence(blob_centres(J), None, DIMS, CONFIG)
    check_root_rotation(lagged, q, tol=0.15)
    # With 5 mm blob noise: no flips either. (Near full extension the flexion is very
    # sensitive to the goal's distance, so the elbow may move several cm in a frame; a
    # flip would swing it to the other side of the shoulder → hand line.)
    rng = np.random.default_rng(26)
    noisy, nj = solve_sequence(blob_centres(J) + rng.normal(0.0, 0.005, (len(q), 6, 3)), None, DIMS, CONFIG)
    assert np.all(np.isfinite(noisy))
    assert np.abs(np.diff(noisy[:, IDX[:, 2]], axis=0)).max() < 0.15  # swivel continuous
    roots = nj[:, [JOINT_INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")]]
    ends = nj[:, HINT_JOINTS]
    d = (ends - roots) / np.linalg.norm(ends - roots, axis=-1, keepdims=True)
    off = nj[:, MIDS] - roots
    off -= (off * d).sum(-1, keepdims=True) * d
    r = np.linalg.norm(off, axis=-1)
    bent = (r[1:] > 0.03) & (r[:-1] > 0.03)
    assert np.all((off[1:] * off[:-1]).sum(-1)[bent] > 0)


def test_heading_from_eq6_picks_the_correct_side() -> None:
    """Facing +y (pan π/2) with the feet side by side: the stage's heading is +y, not -y;
    swapping the two foot blobs (left foot on the right) turns it around."""
    rng = np.random.default_rng(27)
    q = plausible_pose(rng, heading=math.pi / 2)
    q[3:5] = 0.0
    xyz = blob_centres(forward_kinematics(q, DIMS))
    pose = PoseStage().open(DIMS, CONFIG).process(blobs3d(xyz))
    x_axis = rotation_matrix(pose.dofs[3:6])[:, 0]
    np.testing.assert_allclose(x_axis, (0.0, 1.0, 0.0), atol=1e-9)
    swapped = xyz.copy()
    swapped[[BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]]] = xyz[[BLOB_INDEX["right_foot"], BLOB_INDEX["left_foot"]]]
    turned = PoseStage().open(DIMS, CONFIG).process(blobs3d(swapped))
    x_turned = rotation_matrix(turned.dofs[3:6])[:, 0]
    assert math.atan2(x_turned[1], x_turned[0]) == pytest.approx(-math.pi / 2, abs=1e-9)


def test_toe_hints_steer_the_heading_when_the_feet_line_misleads() -> None:
    """Mid-stride the feet line runs along the heading; with ankle hints the feet's own
    directions give it back."""
    q = standing_dofs(DIMS, heading=0.4)
    for limb, swing in ((2, 0.35), (3, -0.35)):  # left leg forward, right leg back
        q[IDX[limb]] = (-math.pi / 2 + abs(swing), 0.0 if swing > 0 else math.pi, 0.2, 0.3)
    J = forward_kinematics(q, DIMS)
    cfg = PoseConfig(swivel=SWIVEL, heading_memory_s=0.0)
    plain = PoseStage().open(DIMS, cfg).process(blobs3d(blob_centres(J)))
    hinted = PoseStage().open(DIMS, cfg).process(blobs3d(blob_centres(J)), J[HINT_JOINTS])
    pan = lambda p: math.atan2(*rotation_matrix(p.dofs[3:6])[[1, 0], 0])  # noqa: E731
    assert abs(ik.wrap(pan(plain) - 0.4)) > 0.3
    assert abs(ik.wrap(pan(hinted) - 0.4)) < 0.05


def test_a_swinging_foot_steers_the_heading_less() -> None:
    """The toe cue of a foot lifted in its swing (toe_lift_m): the right foot hangs behind,
    10 cm above the left, its toe cue pointing back and to the side; the heading is led
    astray unless that cue is down-weighted (to 0 at 8 cm above the other foot, here)."""
    q = standing_dofs(DIMS, heading=0.4)
    J = forward_kinematics(q, DIMS)
    xyz = blob_centres(J)
    hints = J[HINT_JOINTS].copy()
    fwd = np.array([math.cos(0.4), math.sin(0.4), 0.0])
    rf = BLOB_INDEX["right_foot"]
    xyz[rf] += np.array([0.0, 0.0, 0.10]) - 0.10 * fwd
    back = np.array([math.cos(0.4 + 2.2), math.sin(0.4 + 2.2), 0.0])  # back and to the side
    hints[3] = xyz[rf] - 0.12 * back + np.array([0.0, 0.0, 0.02])  # its toe cue points that way
    cfg = PoseConfig(swivel=SWIVEL, heading_memory_s=0.0, feet_line_weight=0.0)
    pan = lambda p: math.atan2(*rotation_matrix(p.dofs[3:6])[[1, 0], 0])  # noqa: E731
    plain = PoseStage().open(DIMS, cfg).process(blobs3d(xyz), hints)
    lifted = PoseStage().open(DIMS, dataclasses.replace(cfg, toe_lift_m=0.08)).process(blobs3d(xyz), hints)
    assert abs(ik.wrap(pan(plain) - 0.4)) > 0.3
    assert abs(ik.wrap(pan(lifted) - 0.4)) < 0.05


def test_solve_sequence_equals_the_stage_and_checks_shapes() -> None:
    q = smooth_sequence(30)
    xyz = blob_centres(forward_kinematics(q, DIMS))
    dofs, joints = solve_sequence(xyz, None, DIMS, CONFIG)
    stage = PoseStage().open(DIMS, CONFIG)
    for k in range(30):
        pose = stage.process(blobs3d(xyz[k], k))
        np.testing.assert_array_equal(pose.dofs, dofs[k])
        np.testing.assert_allclose(pose.joints, joints[k], atol=1e-12)
    stage.close()
    with pytest.raises(ValueError, match="xyz"):
        solve_sequence(xyz[:, :5], None, DIMS, CONFIG)
    with pytest.raises(ValueError, match="hints"):
        solve_sequence(xyz, np.zeros((30, 3, 3)), DIMS, CONFIG)


def test_open_and_config_validation() -> None:
    stage = PoseStage().open(None, PoseConfig(height_m=1.8))
    assert stage.dims == BodyDims.from_height(1.8)
    with pytest.raises(ValueError, match="height_m"):
        PoseStage().open(None, PoseConfig())
    with pytest.raises(ValueError, match="open"):
        PoseStage().process(blobs3d(np.zeros((6, 3))))
    with pytest.raises(ValueError, match="xyz"):
        stage.solve(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="hints"):
        stage.solve(np.zeros((6, 3)), np.zeros((2, 3)))
    for bad in (dict(neck="tilt"), dict(hint_weight=1.5), dict(heading_memory_s=-1.0), dict(swivel="best"),
                dict(max_iter=-1), dict(feet_line_soft_m=0.0), dict(height_m=-1.0)):
        with pytest.raises(ValueError):
            PoseConfig(**bad)
    assert PoseConfig().swivel_model().kind in ("pole", "constant")
    assert PoseConfig(swivel="zero").swivel_model().kind == "constant"


def test_real_clip_with_exact_hints(shared_data) -> None:
    """A real walk (Bandai, retargeted at 1.70 m): blobs and hints from its joints; the
    rigid-torso model cannot follow the spine, but the limb joints stay within a few cm."""
    from blobmocap.body.retarget import load_motion

    motion = load_motion(shared_data / "bandai_namco_motion" / "dataset-2" / "dataset-2_walk_normal_001.bvh",
                         height_m=1.70).window(1.0, 2.0)
    J = motion.joints
    dims = BodyDims.from_joints(J)
    _, fitted = solve_sequence(blob_centres(J), J[:, HINT_JOINTS], dims, PoseConfig())
    idx = [JOINT_INDEX[n] for n in LIMB_JOINTS]
    err = np.linalg.norm(fitted[:, idx] - J[:, idx], axis=-1)
    assert err.mean() < 0.03  # 1.2 cm observed (bench/characteristic_angle.py)
    np.testing.assert_allclose(fitted[:, HINT_JOINTS[:2]], J[:, HINT_JOINTS[:2]], atol=0.03)


def test_torso_blob_depth_is_estimated_from_the_data() -> None:
    """A torso blob higher than the pelvis-neck midpoint (a shirt's centroid) still gives
    the right pelvis once the stage has seen the subject upright for a while."""
    from blobmocap.body.model import forward_kinematics, standing_dofs  # noqa: PLC0415
    from blobmocap.conventions import JOINT_INDEX  # noqa: PLC0415

    dofs = standing_dofs(DIMS)
    J = forward_kinematics(dofs, DIMS)
    xyz = blob_centres(J)
    pelvis, neck = J[JOINT_INDEX["pelvis"]], J[JOINT_INDEX["neck"]]
    xyz[0] = pelvis + 0.7 * (neck - pelvis)  # 70 % of the way up, not 50 %
    cfg = PoseConfig(swivel=SWIVEL, estimate_torso_blob=True)
    stage = PoseStage().open(DIMS, cfg)
    for _ in range(30):
        pose = stage.process(blobs3d(xyz))
    np.testing.assert_allclose(pose.joints[JOINT_INDEX["pelvis"]], pelvis, atol=0.005)
    plain = PoseStage().open(DIMS, PoseConfig(swivel=SWIVEL))
    for _ in range(30):
        off = plain.process(blobs3d(xyz))
    assert np.linalg.norm(off.joints[JOINT_INDEX["pelvis"]] - pelvis) > 0.05


# -- subject estimation (PoseConfig.estimate_dims, PoseStage.calibrate) ---------------------
from blobmocap.stages.pose import IMAGE_SETTINGS, SubjectEstimate, estimate_subject, fit_reach_sphere  # noqa: E402


def cuff_hints(J: np.ndarray, arm: float, leg: float) -> np.ndarray:
    """(..., 4, 3) wrist/ankle hints moved ``arm``/``leg`` m up the forearm/shank."""
    hints = J[..., HINT_JOINTS, :].copy()
    for k, mid in enumerate(MIDS):
        up = J[..., mid, :] - J[..., HINT_JOINTS[k], :]
        hints[..., k, :] += (arm if k < 2 else leg) * up / np.linalg.norm(up, axis=-1, keepdims=True)
    return hints


def test_estimate_subject_measures_cuff_offsets_and_the_foot_blob() -> None:
    """|hand - cuff| = hand/2 + offset gives the offset; |foot - cuff|² = foot_blob² + offset²."""
    rng = np.random.default_rng(40)
    cfg = PoseConfig(estimate_dims=True)
    prior = SubjectEstimate.from_prior(DIMS, cfg)
    assert (prior.hand_blob_m, prior.foot_blob_m) == (0.5 * DIMS.hand, 0.5 * DIMS.foot)
    assert (prior.arm_hint_offset_m, prior.leg_hint_offset_m, prior.frames) == (0.0, 0.0, 0)
    samples = {
        "hand": list(0.5 * DIMS.hand + 0.032 + rng.normal(0.0, 0.005, 200)),
        "foot": list(math.hypot(0.11, 0.032) + rng.normal(0.0, 0.005, 200)),
    }
    est = estimate_subject(samples, prior, cfg)
    assert est.arm_hint_offset_m == pytest.approx(0.032, abs=0.002)
    assert est.leg_hint_offset_m == est.arm_hint_offset_m  # the same ring of pixels
    assert est.foot_blob_m == pytest.approx(0.11, abs=0.003)
    assert est.dims == DIMS  # no reach samples: the dimensions stay the prior's
    # Offsets fixed in the config are kept; too few samples keep the prior.
    fixed = PoseConfig(estimate_dims=True, arm_hint_offset_m=0.01, leg_hint_offset_m=0.02)
    est = estimate_subject(samples, SubjectEstimate.from_prior(DIMS, fixed), fixed)
    assert (est.arm_hint_offset_m, est.leg_hint_offset_m) == (0.01, 0.02)
    few = estimate_subject({"hand": samples["hand"][:5], "foot": []}, prior, cfg)
    assert dataclasses.replace(few, frames=0) == prior


def test_fit_reach_sphere_finds_the_root_and_the_reach() -> None:
    """Ends on a sphere when straight, inside it when bent: the expectile fit finds the
    centre and radius; a tight prior keeps them."""
    rng = np.random.default_rng(41)
    centre, radius = np.array([0.0, 0.12, 0.44]), 0.47
    d = rng.normal(0.0, 1.0, (600, 3))
    d[:, 2] -= 1.0  # mostly downwards, like arms
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = radius * np.where(rng.random(600) < 0.4, 1.0, rng.uniform(0.5, 0.95, 600))
    pts = centre + d * r[:, None] + rng.normal(0.0, 0.005, (600, 3))
    prior_c = np.array([0.0, 0.16, 0.48])
    c, rad = fit_reach_sphere(pts, prior_c, 0.50, (1, 2), np.array([1.0, 1.0, 1.0]))
    assert c[0] == 0.0  # not a fitted coordinate
    np.testing.assert_allclose(c[1:], centre[1:], atol=0.01)
    assert rad == pytest.approx(radius, abs=0.01)
    c, rad = fit_reach_sphere(pts, prior_c, 0.50, (1, 2), np.array([1e-4, 1e-4, 1e-4]))
    np.testing.assert_allclose(c, prior_c, atol=1e-3)
    assert rad == pytest.approx(0.50, abs=1e-3)


def _subject_session(rng: np.random.Generator, dims: BodyDims, n: int = 240) -> np.ndarray:
    """(n, 23) poses of ``dims``: upright, turning, arms often straight, legs below."""
    q = np.tile(standing_dofs(dims), (n, 1))
    t = np.arange(n)
    q[:, 5] = 0.02 * t  # turning slowly
    q[:, 0] = 0.3 * np.sin(0.05 * t)
    for limb, side in ((0, 1.0), (1, -1.0)):
        q[:, IDX[limb, 0]] = rng.uniform(-1.4, 0.9, n)
        q[:, IDX[limb, 1]] = side * rng.uniform(0.2, 2.4, n)
        q[:, IDX[limb, 3]] = np.where(rng.random(n) < 0.5, rng.uniform(0.0, 0.1, n), rng.uniform(0.3, 1.8, n))
    q[:, IDX[:2, 2]] = SWIVEL.constant[:2]
    for limb, side in ((2, 1.0), (3, -1.0)):
        q[:, IDX[limb, 0]] = -math.pi / 2 + 0.15 * np.sin(0.1 * t)
        q[:, IDX[limb, 1]] = side * 0.3
        q[:, IDX[limb, 2]] = SWIVEL.constant[2]
        q[:, IDX[limb, 3]] = np.where(rng.random(n) < 0.6, 0.0, rng.uniform(0.3, 0.9, n))
    return q


def _narrow_subject():
    """A subject with narrower, lower shoulders and shorter arms than the (mocap) prior, its
    session (_subject_session), blobs, cuffs 3 cm up the forearm/shank and the settings:
    (prior, truth, q, J, xyz, hints, cfg)."""
    rng = np.random.default_rng(42)
    prior = BodyDims.from_height(1.70, ratios="mocap")
    truth = dataclasses.replace(prior, shoulder_half_width=0.12, shoulder_height=0.44, upper_arm=0.25, forearm=0.19)
    q = _subject_session(rng, truth)
    J = forward_kinematics(q, truth)
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, neck="length", hint_swivel_weight=0.0,
                                arm_reach_flexion_rad=0.0)  # half the frames have straight arms
    return prior, truth, q, J, blob_centres(J), cuff_hints(J, 0.03, 0.03), cfg


def test_calibrate_measures_the_subject_from_a_session() -> None:
    """A subject with narrower, lower shoulders and shorter arms than the (mocap) prior,
    cuffs 3 cm up the forearm/shank: the first pass finds the offsets, moves the arms'
    dimensions towards the truth, and the fit improves on the prior's."""
    prior, truth, q, J, xyz, hints, cfg = _narrow_subject()
    stage = PoseStage().open(prior, cfg)
    est = stage.calibrate(xyz, hints)
    assert stage.estimate is est and stage.dims == est.dims and stage.prior_dims == prior
    assert est.arm_hint_offset_m == pytest.approx(0.03, abs=0.003)
    assert est.leg_hint_offset_m == pytest.approx(0.03, abs=0.003)

    def arm(d: BodyDims) -> np.ndarray:
        return np.array([d.shoulder_half_width, d.shoulder_height, d.upper_arm + d.forearm])

    before, after = np.abs(arm(prior) - arm(truth)), np.abs(arm(est.dims) - arm(truth))
    assert np.all(after < before) and after.sum() < 0.6 * before.sum()  # observed 0.5
    assert est.dims.upper_arm / est.dims.forearm == pytest.approx(prior.upper_arm / prior.forearm)
    limb = [JOINT_INDEX[n] for n in LIMB_JOINTS]

    def mpjpe(s: PoseStage) -> float:
        out = np.array([s.process(blobs3d(xyz[f], f), hints[f]).joints for f in range(len(q))])
        return float(np.linalg.norm(out[:, limb] - J[:, limb], axis=-1).mean())

    calibrated = mpjpe(stage)
    plain = mpjpe(PoseStage().open(prior, dataclasses.replace(cfg, estimate_dims=False)))
    assert calibrated < 0.7 * plain
    # calibrate() without estimate_dims keeps the prior.
    off = PoseStage().open(prior, dataclasses.replace(cfg, estimate_dims=False))
    assert off.calibrate(xyz, hints).dims == prior
    with pytest.raises(ValueError, match="xyz"):
        stage.calibrate(xyz[:, :5], hints)
    with pytest.raises(ValueError, match="hints"):
        stage.calibrate(xyz, hints[:-1])


def test_calibrate_says_how_sure_each_measurement_is() -> None:
    """The estimate carries a jackknife spread per quantity: small for what the session
    measures well (the cuff offset, the arm), 0 for what it does not measure (the legs
    keep the prior's ratios), and larger when the cuffs are noisier."""
    prior, truth, q, J, xyz, hints, cfg = _narrow_subject()
    est = PoseStage().open(prior, cfg).calibrate(xyz, hints)
    sp = est.spread
    assert sp is not None and set(sp) >= {"upper_arm", "thigh", "shoulder_half_width", "foot_blob_m", "head_lean_rad"}
    assert sp["thigh"] == 0.0 and sp["shank"] == 0.0  # not measured: the prior's
    assert sp["arm_hint_offset_m"] < 0.003  # exact cuffs: the same median in every block
    assert 0.0 < sp["upper_arm"] < 0.02
    rng = np.random.default_rng(7)
    noisy = hints + rng.normal(0.0, 0.01, hints.shape)
    sp2 = PoseStage().open(prior, cfg).calibrate(xyz, noisy).spread
    assert sp2["arm_hint_offset_m"] > sp["arm_hint_offset_m"]


def test_online_estimation_settles_and_freezes() -> None:
    """Online, the estimate follows the data over the first ``estimate_s`` (60 frames at
    30 fps) and then stays; every frame stays fast enough for video rate."""
    rng = np.random.default_rng(43)
    q = _subject_session(rng, DIMS, n=120)
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), cuff_hints(J, 0.025, 0.025)
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, estimate_s=2.0, estimate_every_s=0.5)
    stage = PoseStage().open(DIMS, cfg)
    seen = []
    for f in range(len(q)):
        stage.process(blobs3d(xyz[f], f), hints[f])
        seen.append(stage.estimate)
    assert seen[0].frames == 0 and seen[0].arm_hint_offset_m == 0.0
    assert seen[59].arm_hint_offset_m == pytest.approx(0.025, abs=0.003)
    assert all(e is seen[59] for e in seen[60:])  # frozen after the warm-up
    # close() + open() start over from the prior.
    stage.close()
    assert stage.open(DIMS, cfg).estimate.frames == 0


def test_neck_lean_mode_recovers_a_forward_head() -> None:
    """An upright trunk with the head nodded 0.4 rad throughout: "lean" measures the head's
    constant forward offset against the vertical and gives back trunk and nod."""
    rng = np.random.default_rng(44)
    q = _subject_session(rng, DIMS, n=90)
    q[:, DOFS.index("neck_pitch")] = 0.4
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), cuff_hints(J, 0.0, 0.0)
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, hint_swivel_weight=0.0)
    stage = PoseStage().open(DIMS, cfg)
    est = stage.calibrate(xyz, hints)
    beta = math.atan2(DIMS.head_center * math.sin(0.4), 0.5 * DIMS.neck_height + DIMS.head_center * math.cos(0.4))
    # (measured against the previous frame's heading, which lags the turn by 0.02 rad)
    assert est.head_lean_rad == pytest.approx(beta, abs=1e-3)
    for f in range(0, 90, 10):
        pose = stage.process(blobs3d(xyz[f], f), hints[f])
        assert pose.dofs[DOFS.index("neck_pitch")] == pytest.approx(0.4, abs=1e-2)
        np.testing.assert_allclose(pose.joints[[JOINT_INDEX["pelvis"], JOINT_INDEX["neck"]]],
                                   J[f, [JOINT_INDEX["pelvis"], JOINT_INDEX["neck"]]], atol=5e-3)  # heading lag
    # The blob distance of "axis" gives no pitch: the trunk is then tilted by beta.
    axis = PoseStage().open(DIMS, dataclasses.replace(cfg, neck="axis", estimate_dims=False))
    tilted = axis.process(blobs3d(xyz[0]), hints[0])
    z = rotation_matrix(tilted.dofs[3:6])[:, 2]
    assert math.acos(min(z[2], 1.0)) == pytest.approx(beta, abs=0.02)


def _trunk_lean_deg(joints: np.ndarray) -> float:
    """The pelvis -> neck direction's angle from the vertical (deg)."""
    v = joints[JOINT_INDEX["neck"]] - joints[JOINT_INDEX["pelvis"]]
    return math.degrees(math.acos(v[2] / np.linalg.norm(v)))


def test_a_head_thrust_midway_is_told_from_a_trunk_lean_by_the_trunk_axes() -> None:
    """An upright trunk whose head is upright for 80 frames, then nodded 0.7 rad for 160
    (CMU 131_02's head thrust). The session's median head lean is the nodded one, so
    without the trunk's own axis the first 80 frames get a trunk leaning back; with the
    trunk axes (here the true pelvis -> neck, upright throughout) the head's lean changes
    with the frames and the trunk leans back by no more than the deadband."""
    rng = np.random.default_rng(45)
    q = _subject_session(rng, DIMS, n=240)
    q[80:, DOFS.index("neck_pitch")] = 0.7
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), cuff_hints(J, 0.0, 0.0)
    axes = J[:, JOINT_INDEX["neck"]] - J[:, JOINT_INDEX["pelvis"]]
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    axes[1::3] = np.nan  # measured on some frames only, as the runner does
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, hint_swivel_weight=0.0)
    assert cfg.lean_window_s is not None
    leans = {}
    for name, trunk_axes in (("without", None), ("with", axes)):
        stage = PoseStage().open(DIMS, cfg)
        stage.calibrate(xyz, hints, trunk_axes=trunk_axes)
        out = []
        for f in range(240):
            out.append(_trunk_lean_deg(stage.process(blobs3d(xyz[f], f), hints[f]).joints))
        leans[name] = np.array(out)
    # the head's nod given to the trunk; with the axes all of it but the deadband (8°) goes
    assert np.median(leans["without"][:40]) > 15.0
    assert np.max(leans["with"][:40]) < math.degrees(cfg.lean_deadband_rad) + 1.0
    assert np.max(leans["with"][130:]) < 4.0
    assert np.max(leans["without"][130:]) < 4.0


def test_head_lean_plan_keeps_only_lasting_changes() -> None:
    """``head_lean_plan``: the head's lean against the trunk axis, a running median less
    its session median, shrunk by the deadband. A trunk that leans with the head (a bow)
    and noise under the deadband change nothing; a step of the head alone does."""
    n, window, deadband = 240, 30, math.radians(8.0)
    rng = np.random.default_rng(46)
    headings = np.tile([1.0, 0.0, 0.0], (n, 1))

    def scene(head_deg: np.ndarray, trunk_deg: np.ndarray):
        xyz = np.zeros((n, 6, 3))
        xyz[:, BLOB_INDEX["torso"]] = [0.0, 0.0, 1.2]
        h = np.radians(head_deg)
        xyz[:, BLOB_INDEX["head"]] = np.stack([0.4 * np.sin(h), 0 * h, 1.2 + 0.4 * np.cos(h)], axis=1)
        a = np.radians(trunk_deg)
        return xyz, np.stack([np.sin(a), 0 * a, np.cos(a)], axis=1)

    step = np.where(np.arange(n) < 80, 5.0, 35.0)
    xyz, axes = scene(step, np.zeros(n))
    plan = head_lean_plan(xyz, headings, axes, window, deadband)
    assert plan[: 80 - window] == pytest.approx(np.radians(-30.0) + deadband, abs=1e-9)
    assert plan[80 + window :] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(plan) >= -1e-12)  # from one to the other without overshoot

    bow = 40.0 * np.clip(np.sin(np.linspace(0, np.pi, n)) * 1.5, 0, 1)
    xyz, axes = scene(bow + 6.0, bow + rng.normal(0.0, 3.0, n))
    assert np.all(head_lean_plan(xyz, headings, axes, window, deadband) == 0.0)

    xyz, axes = scene(np.full(n, 6.0), np.full(n, np.nan))
    assert np.all(head_lean_plan(xyz, headings, axes, window, deadband) == 0.0)  # no axes: no change


def test_a_cuff_off_its_limb_is_rejected() -> None:
    """A wrist cuff 10 cm from where a cuff on the forearm would be is dropped (flagged);
    the hand blob alone then places the wrist, as without hints."""
    rng = np.random.default_rng(45)
    q = plausible_pose(rng)
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), J[HINT_JOINTS].copy()
    up = J[MIDS[0]] - J[HINT_JOINTS[0]]
    hints[0] += 0.10 * up / np.linalg.norm(up)  # 10 cm up the forearm
    cfg = PoseConfig(swivel=SWIVEL, hint_gate_m=0.04)
    pose = PoseStage().open(DIMS, cfg).process(blobs3d(xyz), hints)
    assert "hint_rejected:left_arm" in pose.flags and "hint:right_arm" in pose.flags
    np.testing.assert_allclose(pose.joints, J, atol=1e-6)
    kept = PoseStage().open(DIMS, CONFIG).process(blobs3d(xyz), hints)
    assert np.linalg.norm(kept.joints[HINT_JOINTS[0]] - J[HINT_JOINTS[0]]) > 0.01


def test_image_settings_and_new_config_validation() -> None:
    cfg = PoseConfig.for_images(hint_gate_m=0.05)
    for name, value in IMAGE_SETTINGS.items():
        if name != "hint_gate_m":
            assert getattr(cfg, name) == value
    assert cfg.hint_gate_m == 0.05
    for bad in ({"hint_gate_m": -0.1}, {"arm_hint_offset_m": float("nan")}, {"estimate_s": 0.0},
                {"estimate_every_s": -0.5}, {"lean_window_s": 0.0}, {"foot_hold_s": float("nan")}, {"leg_hint_swivel_weight": 2.0}, {"neck": "nod"}):
        with pytest.raises(ValueError):
            PoseConfig(**bad)


# -- the shoulders' breadth from shoulder-level slices (PoseStage.calibrate ``slices``) ----------
from blobmocap.stages.pose import fit_shoulder_breadth, shoulder_breadth_samples  # noqa: E402
from blobmocap.stages.shoulder_slice import SLICE_BELOW_HEAD  # noqa: E402


def ellipse_slices(y_axes: np.ndarray, shw: float, cfg: PoseConfig, dims: BodyDims, z: np.ndarray,
                   view_yaw: np.ndarray) -> np.ndarray:
    """(F, 2, 4) slices of an elliptic cross-section (half width the shoulders' half breadth
    plus the silhouette's reach beyond them, half depth chest_depth / 2) seen by two views
    with perpendicular image rows at ``view_yaw`` (rad, per frame), the body's lateral
    axes ``y_axes`` (F, 3)."""
    from blobmocap.stages.pose import _stature

    A = shw + cfg.slice_edge * _stature(dims)
    B = 0.5 * cfg.chest_depth * _stature(dims)
    out = np.empty((len(z), 2, 4))
    for k, yaw in enumerate((view_yaw, view_yaw + math.pi / 2)):
        e = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        cos = np.abs((e * y_axes[:, :2]).sum(-1)) / np.linalg.norm(y_axes[:, :2], axis=-1)
        out[:, k] = np.column_stack([e, 2.0 * np.sqrt(A * A * cos * cos + B * B * (1 - cos * cos)), z])
    return out


def test_shoulder_breadth_from_two_perpendicular_views_needs_no_heading() -> None:
    """Whatever the body's heading and the views' directions, two views with perpendicular
    image rows give the breadth exactly (the ellipse); frames whose wrists are raised,
    and views that are not perpendicular, give no sample."""
    rng = np.random.default_rng(60)
    n = 50
    psi = rng.uniform(-math.pi, math.pi, n)
    y = np.column_stack([np.cos(psi), np.sin(psi), np.zeros(n)])
    z = np.full(n, 1.3)
    slices = ellipse_slices(y, 0.11, CONFIG, DIMS, z, rng.uniform(-math.pi, math.pi, n))
    wrists = np.full((n, 2), 0.9)
    got = shoulder_breadth_samples(slices, wrists, DIMS, CONFIG)
    np.testing.assert_allclose(got, 0.11, atol=1e-12)
    assert fit_shoulder_breadth(got, DIMS, CONFIG) == pytest.approx(0.11)
    wrists[: n // 2, 1] = 1.2  # a hand above the slice - 0.25 m: those frames are left out
    assert len(shoulder_breadth_samples(slices, wrists, DIMS, CONFIG)) == n - n // 2
    skew = slices.copy()
    skew[:, 1, :2] = slices[:, 0, :2] @ np.array([[math.cos(0.5), math.sin(0.5)], [-math.sin(0.5), math.cos(0.5)]])
    assert len(shoulder_breadth_samples(skew, wrists, DIMS, CONFIG)) == 0  # 29° off perpendicular
    # too few samples: no measurement; an implausible one is clamped to 1.5 x the prior's
    assert fit_shoulder_breadth(got[: CONFIG.slice_min_rows - 1], DIMS, CONFIG) is None
    assert fit_shoulder_breadth(np.full(40, 1.0), DIMS, CONFIG) == pytest.approx(1.5 * DIMS.shoulder_half_width)


def test_calibrate_takes_the_measured_shoulder_breadth() -> None:
    """The session of test_calibrate_measures_the_subject_from_a_session with slices of
    its true shoulders (two perpendicular views per frame): the breadth is the measured
    one, closer to the truth than the reach fit's; the reach still fits the rest."""
    prior, truth, q, J, xyz, hints, cfg = _narrow_subject()
    y = np.stack([rotation_matrix(r)[:, 1] for r in q[:, 3:6]])
    z = xyz[:, BLOB_INDEX["head"], 2] - SLICE_BELOW_HEAD * 1.70
    slices = ellipse_slices(y, 0.12, cfg, prior, z, np.full(len(q), 0.3))
    reach_only = PoseStage().open(prior, cfg).calibrate(xyz, hints)
    stage = PoseStage().open(prior, cfg)
    est = stage.calibrate(xyz, hints, slices)
    assert est.shoulder_half_width_m == pytest.approx(0.12, abs=1e-3)
    assert est.dims.shoulder_half_width == est.shoulder_half_width_m
    assert abs(est.dims.shoulder_half_width - 0.12) < abs(reach_only.dims.shoulder_half_width - 0.12)
    assert abs(est.dims.shoulder_height - 0.44) < abs(prior.shoulder_height - 0.44)
    assert est.dims.upper_arm != prior.upper_arm  # the arm's length is still fitted
    with pytest.raises(ValueError, match="slices"):
        stage.calibrate(xyz, hints, slices[:-1])


def test_arm_reach_flexion_lengthens_the_links_by_the_law_of_cosines() -> None:
    """Wrists that reach 0.45 m from the shoulder at most: with arm_reach_flexion_rad 0 the
    arm is 0.45 m long; with 0.4 rad the links are those that span 0.45 m at that flexion."""
    rng = np.random.default_rng(61)
    prior = BodyDims.from_height(1.70, ratios="mocap")
    centre = np.array([0.0, prior.shoulder_half_width, prior.shoulder_height])
    d = rng.normal(0.0, 1.0, (400, 3))
    d[:, 2] -= 1.0
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    pts = centre + 0.45 * d
    reach = [(limb, *(p if limb == 0 else p * (1, -1, 1))) for limb in (0, 1) for p in pts]
    for flex in (0.0, 0.4):
        cfg = PoseConfig(estimate_dims=True, fit_sigma_m=1.0, arm_reach_flexion_rad=flex)
        est = estimate_subject({"reach": reach}, SubjectEstimate.from_prior(prior, cfg), cfg)
        a, b = est.dims.upper_arm, est.dims.forearm
        span = math.sqrt(a * a + b * b + 2 * a * b * math.cos(flex))
        assert span == pytest.approx(0.45, abs=2e-3)
        assert a / b == pytest.approx(prior.upper_arm / prior.forearm)


# -- the offline heading smoother (PoseConfig.heading_smooth_s) -----------------------------
from blobmocap.stages.pose import smooth_directions  # noqa: E402


def test_smooth_directions_averages_unit_vectors_and_bridges_gaps() -> None:
    rng = np.random.default_rng(60)
    n = 200
    angle = 0.02 * np.arange(n)  # a steady turn
    truth = np.stack([np.cos(angle), np.sin(angle), np.zeros(n)], axis=1)
    noisy = truth + rng.normal(0.0, 0.15, truth.shape)  # ~8 degrees of noise per frame
    noisy[50:55] = np.nan  # frames without a heading of their own
    out = smooth_directions(noisy, 8.0)
    assert np.all(np.isfinite(out))
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    err = lambda x: np.degrees(np.arccos(np.clip((x * truth).sum(1), -1, 1)))  # noqa: E731
    raw = err(noisy / np.linalg.norm(noisy, axis=1, keepdims=True))
    assert np.median(err(out)) < 0.35 * np.nanmedian(raw)
    assert err(out)[50:55].max() < 3.0  # the gap takes its neighbours' heading
    # a constant direction stays; nothing known gives NaN
    np.testing.assert_allclose(smooth_directions(np.tile([0.0, 1.0, 0.0], (10, 1)), 3.0), np.tile([0.0, 1.0, 0.0], (10, 1)))
    assert np.all(np.isnan(smooth_directions(np.full((10, 3), np.nan), 3.0)))


def test_calibrate_smooths_the_heading_over_time() -> None:
    """A slowly turning subject whose foot blobs and cuffs carry 1.5 cm of noise (the
    heading's cues: feet line and toes): with heading_smooth_s each frame gets the
    centred average of the headings around it, nearer the truth than its own; a frame
    solved without its index, or outside the session, keeps the per-frame heading."""
    rng = np.random.default_rng(61)
    q = _subject_session(rng, DIMS)
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), cuff_hints(J, 0.03, 0.03)
    feet = [BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]]
    xyz[:, feet] += rng.normal(0.0, 0.015, (len(q), 2, 3))
    hints[:, 2:] += rng.normal(0.0, 0.015, (len(q), 2, 3))
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, neck="length")
    assert cfg.heading_smooth_s * 30 == 8.0

    def heading_error(stage: PoseStage, frames: bool = True) -> np.ndarray:
        out = []
        for f in range(len(q)):
            dofs, _ = stage.solve(xyz[f], hints[f], frame=f if frames else None)
            x, x_true = rotation_matrix(dofs[3:6])[:2, 0], rotation_matrix(q[f, 3:6])[:2, 0]
            out.append(abs(math.atan2(x[0] * x_true[1] - x[1] * x_true[0], x @ x_true)))
        return np.degrees(np.array(out))

    smoothed = PoseStage().open(DIMS, cfg)
    smoothed.calibrate(xyz, hints)
    plain = PoseStage().open(DIMS, dataclasses.replace(cfg, heading_smooth_s=None))
    plain.calibrate(xyz, hints)
    err_smooth, err_plain = heading_error(smoothed), heading_error(plain)
    assert np.mean(err_smooth) < 0.7 * np.mean(err_plain)  # observed 0.4
    smoothed.calibrate(xyz, hints)
    np.testing.assert_allclose(heading_error(smoothed, frames=False), err_plain, atol=1e-9)
    # process() takes the frame from the Blobs3D; a frame past the session: per-frame cues
    smoothed.calibrate(xyz, hints)
    assert smoothed.process(blobs3d(xyz[0], 0), hints[0]).frame == 0
    smoothed.calibrate(xyz, hints)
    d_far, _ = smoothed.solve(xyz[0], hints[0], frame=len(q) + 5)
    plain.calibrate(xyz, hints)
    d_plain, _ = plain.solve(xyz[0], hints[0])
    np.testing.assert_allclose(d_far, d_plain, atol=1e-12)
    # a frame without a root (no torso blob) keeps the frames and their headings aligned
    gap = xyz.copy()
    gap[100, BLOB_INDEX["torso"]] = np.nan
    smoothed.calibrate(gap, hints)
    assert smoothed._heading_plan.shape == (len(q), 3)
    assert np.mean(heading_error(smoothed)) < 0.7 * np.mean(err_plain)
    with pytest.raises(ValueError, match="heading_smooth_s"):
        PoseConfig(heading_smooth_s=0.0)


def test_an_ankle_cuff_nearer_the_other_foot_is_dropped() -> None:
    """leg_hint_other_foot: the left ankle cuff at its usual distance from the left foot
    blob, but with the right foot blob 3 cm from it (the right leg's hem, feet passing
    close): dropped, flagged; without the test it is used."""
    rng = np.random.default_rng(62)
    q = plausible_pose(rng)
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), J[HINT_JOINTS].copy()
    xyz[BLOB_INDEX["right_foot"]] = hints[2] + np.array([0.0, 0.03, 0.0])
    cfg = PoseConfig(swivel=SWIVEL, hint_gate_m=0.04)
    kept = PoseStage().open(DIMS, cfg).process(blobs3d(xyz), hints)
    assert "hint:left_leg" in kept.flags
    tested = PoseStage().open(DIMS, dataclasses.replace(cfg, leg_hint_other_foot=True)).process(blobs3d(xyz), hints)
    assert "hint_rejected:left_leg" in tested.flags and "hint:left_arm" in tested.flags


def test_a_foot_keeps_its_direction_while_its_cuff_is_hidden() -> None:
    """A standing pose whose left knee plane is turned 0.5 rad from the swivel model's:
    the foot blob alone puts the ankle where the model's plane would (cm off), the cuff
    puts it right. With foot_hold_s the cuff's foot direction carries the ankle
    through frames without the cuff (flag foot_held), until the hold runs out."""
    rng = np.random.default_rng(63)
    q = plausible_pose(rng)
    q[IDX[2, 2]] += 0.5
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), J[HINT_JOINTS].copy()
    ankle = HINT_JOINTS[2]

    def run(frames: int) -> tuple[list[float], list[tuple[str, ...]]]:
        stage = PoseStage().open(DIMS, PoseConfig(swivel=SWIVEL, foot_hold_s=frames / 30))
        err, flags = [], []
        for f in range(12):
            h = hints.copy()
            if f >= 3:
                h[2] = np.nan  # the left cuff hidden from frame 3
            pose = stage.process(blobs3d(xyz, f), h)
            err.append(float(np.linalg.norm(pose.joints[ankle] - J[ankle])))
            flags.append(pose.flags)
        return err, flags

    plain, _ = run(0)
    held, flags = run(5)
    assert max(plain[:3]) < 1e-6 and min(plain[3:]) > 0.01  # the model's plane is off
    assert max(held[:8]) < 1e-6  # frames 3-7: the held direction, exact for a still foot
    assert all("foot_held:left_leg" in fl for fl in flags[3:8]) and "foot_held:left_leg" not in flags[8]
    assert held[8] == pytest.approx(plain[8], abs=1e-9)  # after 5 frames the hold ends
    with pytest.raises(ValueError, match="foot_hold_s"):
        PoseConfig(foot_hold_s=-1.0)


def test_calibrate_smooths_the_torso_blob_about_the_head() -> None:
    """axis_smooth_s: a session whose torso blob jitters by 1.5 cm per frame: the
    torso is put back on the smoothed head -> torso direction at its own distance from
    the head, and the pelvis comes out nearer the truth than from the raw blob."""
    from blobmocap.stages.pose import smooth_torso_direction

    rng = np.random.default_rng(64)
    q = _subject_session(rng, DIMS)
    J = forward_kinematics(q, DIMS)
    xyz, hints = blob_centres(J), cuff_hints(J, 0.03, 0.03)
    torso, head = BLOB_INDEX["torso"], BLOB_INDEX["head"]
    xyz[:, torso] += rng.normal(0.0, 0.015, (len(q), 3))
    xyz[7, head] = np.nan
    out = smooth_torso_direction(xyz, 2.0)
    assert np.all(np.isnan(out[7])) and np.all(np.isfinite(np.delete(out, 7, axis=0)))
    ok = np.arange(len(q)) != 7
    np.testing.assert_allclose(np.linalg.norm(out[ok] - xyz[ok, head], axis=1),
                               np.linalg.norm(xyz[ok, torso] - xyz[ok, head], axis=1))
    cfg = PoseConfig.for_images(swivel=SWIVEL, estimate_torso_blob=False, neck="length", heading_smooth_s=None)
    assert cfg.axis_smooth_s * 30 == 2.0
    pelvis = JOINT_INDEX["pelvis"]

    def pelvis_error(config: PoseConfig) -> float:
        stage = PoseStage().open(DIMS, config)
        stage.calibrate(xyz, hints)
        joints = np.array([stage.process(blobs3d(xyz[f], f), hints[f]).joints for f in range(len(q))])
        return float(np.nanmean(np.linalg.norm(joints[ok, pelvis] - J[ok, pelvis], axis=-1)))

    assert pelvis_error(cfg) < 0.85 * pelvis_error(dataclasses.replace(cfg, axis_smooth_s=None))  # observed 0.74
    with pytest.raises(ValueError, match="axis_smooth_s"):
        PoseConfig(axis_smooth_s=-1.0)


def test_a_wrist_cuff_at_the_other_wrist_is_dropped() -> None:
    """arm_hint_other_wrist_m: a wrist cuff within 7 cm of the other arm's wrist as last
    solved (clasped hands: the seen hand's region carries the other sleeve's cuff) does
    not count; one farther away, the legs', or with the setting off, does."""
    cfg = PoseConfig(hint_gate_m=0.04, arm_hint_other_wrist_m=0.07)
    stage = PoseStage().open(DIMS, cfg)
    R, pelvis = rotation_matrix(np.array([0.0, 0.0, 0.6])), np.array([0.3, -0.2, 0.95])
    left_wrist = np.array([0.45, -0.05, 1.05])  # world, the left arm's last solve
    stage._wrist_world = [tuple(left_wrist), None]

    def body(x):  # a world point in this frame's body frame: R^T (x - p)
        return list((np.asarray(x) - pelvis) @ R)

    cols, p = R.T.tolist(), pelvis.tolist()  # what _solve_limbs hands it: R's columns, floats

    assert stage._cuff_at_other_wrist(1, body(left_wrist + [0.03, 0.04, 0.0]), cols, p)  # 5 cm
    assert not stage._cuff_at_other_wrist(1, body(left_wrist + [0.0, -0.12, 0.0]), cols, p)  # 12 cm
    assert not stage._cuff_at_other_wrist(0, body(left_wrist), cols, p)  # the right wrist: unknown
    assert not stage._cuff_at_other_wrist(3, body(left_wrist), cols, p)  # a leg
    off = PoseStage().open(DIMS, PoseConfig(hint_gate_m=0.04))
    off._wrist_world = [tuple(left_wrist), None]
    assert not off._cuff_at_other_wrist(1, body(left_wrist), cols, p)
