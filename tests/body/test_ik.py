"""Tests of the analytic IK maths (blobmocap.body.ik, METHOD.md §5.3).

Ground truth comes from the independent forward kinematics of ``body/model.py`` and the
blob placement of ``body/blobs.py``. Tolerances: exact maths 1e-9 m / rad (1e-6 where a
search is involved); the secant search stops at 1e-9 rad here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from blobmocap.body import ik
from blobmocap.body.blobs import blob_centres
from blobmocap.body.model import (
    BodyDims,
    forward_kinematics,
    rotation_matrix,
    standing_dofs,
    swivel_of,
)
from blobmocap.conventions import BLOB_INDEX, DOFS, JOINT_INDEX, LIMBS

DIMS = BodyDims.from_height(1.70)
SWIVEL = ik.SwivelModel.constant_angles(arm=0.3, leg=0.2)
CONST = ik.limb_constants(DIMS)
#: Blob goals: hand blob on the forearm's axis, foot blob at a right angle to the shank.
ALONG = np.where(CONST["is_arm"], CONST["l2"] + 0.5 * CONST["l3"], CONST["l2"])
ACROSS = np.where(CONST["is_arm"], 0.0, 0.5 * CONST["l3"])
MID = [JOINT_INDEX[m] for _, _, m, _ in LIMBS]
END = [JOINT_INDEX[e] for _, _, _, e in LIMBS]
LIMB_BLOBS = [BLOB_INDEX[b] for b in ("left_hand", "right_hand", "left_foot", "right_foot")]
GAMMA = math.atan2(0.5 * DIMS.foot, DIMS.shank)  # the leg's two-solution band is (γ, 2γ)


def random_limb_dofs(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 23) poses at the origin, unrotated, limbs random, swivels = SWIVEL's."""
    q = np.tile(standing_dofs(DIMS, xy=(0.0, 0.0)), (n, 1))
    q[:, 0:3] = 0.0
    idx = ik.limb_dofs_index
    q[:, idx[:, 0]] = rng.uniform(-1.4, 1.4, (n, 4))
    q[:, idx[:, 1]] = rng.uniform(-math.pi, math.pi, (n, 4))
    q[:, idx[:, 2]] = SWIVEL.constant
    q[:, idx[:, 3]] = rng.uniform(0.05, 2.6, (n, 4))
    return q


def test_pose_joints_matches_forward_kinematics() -> None:
    rng = np.random.default_rng(1)
    q = np.tile(standing_dofs(DIMS), (64, 1)) + rng.normal(0.0, 0.7, (64, 23))
    np.testing.assert_allclose(ik.pose_joints(q, DIMS), forward_kinematics(q, DIMS), atol=1e-12)
    np.testing.assert_allclose(ik.pose_joints(q[3], DIMS), forward_kinematics(q[3], DIMS), atol=1e-12)


def test_swivel_chart_matches_model() -> None:
    """swivel_angle (vectorised), swivel_basis1 (floats) and model.swivel_of agree."""
    rng = np.random.default_rng(2)
    q = random_limb_dofs(rng, 200)
    q[:, ik.limb_dofs_index[:, 2]] = rng.uniform(-math.pi, math.pi, (200, 4))
    q[:, 3:6] = rng.normal(0.0, 0.5, (200, 3))
    J = forward_kinematics(q, DIMS)
    R = rotation_matrix(q[:, 3:6])
    roots = J[:, [JOINT_INDEX[r] for _, r, _, _ in LIMBS]]
    mid_b = np.einsum("fji,flj->fli", R, J[:, MID] - roots)
    end_b = np.einsum("fji,flj->fli", R, J[:, END] - roots)
    d = end_b / np.linalg.norm(end_b, axis=-1, keepdims=True)
    ours = ik.swivel_angle(d, mid_b)
    np.testing.assert_allclose(ik.wrap(ours - q[:, ik.limb_dofs_index[:, 2]]), 0.0, atol=1e-9)
    for i, (limb, root, mid, end) in enumerate(LIMBS):
        ref = swivel_of(J[:, JOINT_INDEX[root]], J[:, JOINT_INDEX[mid]], J[:, JOINT_INDEX[end]], R, limb)
        np.testing.assert_allclose(ik.wrap(ref - ours[:, i]), 0.0, atol=1e-9)
        e0, e90 = ik.swivel_basis(d)
        b0, b90 = ik.swivel_basis1(i, tuple(d[7, i]))
        np.testing.assert_allclose(b0, e0[7, i], atol=1e-12)
        np.testing.assert_allclose(b90, e90[7, i], atol=1e-12)


def test_middle_joint_is_the_models_elbow() -> None:
    rng = np.random.default_rng(3)
    q = random_limb_dofs(rng, 100)
    q[:, ik.limb_dofs_index[:, 2]] = sw = rng.uniform(-3.0, 3.0, (100, 4))
    J = forward_kinematics(q, DIMS)
    mid, clamped = ik.middle_joint(np.broadcast_to(CONST["root"], (100, 4, 3)), J[:, END], CONST["l1"], CONST["l2"], sw)
    np.testing.assert_allclose(mid, J[:, MID], atol=1e-9)
    assert not clamped.any()


@pytest.mark.parametrize("branch_known", [True, False])
def test_blob_goals_recover_limbs(branch_known: bool) -> None:
    """Hand/foot blob goals + the true swivel give back elbows, wrists, knees, ankles.

    With the flexion prior at the truth every pose comes back. With prior 0 (a first
    frame) legs flexed inside the two-solution band (γ, 2γ) get the straighter twin,
    which reaches the foot blob just as well.
    """
    rng = np.random.default_rng(4)
    q = random_limb_dofs(rng, 400)
    J = forward_kinematics(q, DIMS)
    goal = blob_centres(J)[:, LIMB_BLOBS]
    flex = q[:, ik.limb_dofs_index[:, 3]]
    prior = flex if branch_known else 0.0
    sol = ik.solve_limbs(CONST["root"], goal, CONST["l1"], CONST["l2"], ALONG, ACROSS, SWIVEL, flex_prior=prior, max_iter=30)
    assert np.all(np.isfinite(sol.mid)) and not sol.clamped.any()
    err = np.linalg.norm(sol.mid - J[:, MID], axis=-1)
    twin = (~CONST["is_arm"]) & (flex > GAMMA) & (flex < 2 * GAMMA)
    good = np.ones_like(twin) if branch_known else ~twin
    # A handful of arms near the chart's pole (down-back / forward-up at 45°) have a second
    # root of the constant-swivel equation; the search finds the one nearest its start.
    assert np.mean(err[good] < 1e-6) > 0.98
    np.testing.assert_allclose(np.median(err[good]), 0.0, atol=1e-9)
    # Every solution, right or twin, puts the blob back where it was.
    q2 = q.copy()
    for k, name in enumerate(("lat", "lon", "swivel", "flex")):
        q2[:, ik.limb_dofs_index[:, k]] = getattr(sol, name)
    back = blob_centres(forward_kinematics(q2, DIMS))[:, LIMB_BLOBS]
    np.testing.assert_allclose(back[sol.residual < 1e-6], goal[sol.residual < 1e-6], atol=1e-7)
    assert np.mean(sol.residual < 1e-6) > 0.98


def test_end_goal_is_closed_form() -> None:
    """A wrist/ankle goal (along = l2, across = 0) is reached exactly, swivel = model's."""
    rng = np.random.default_rng(5)
    q = random_limb_dofs(rng, 200)
    J = forward_kinematics(q, DIMS)
    goal = J[:, END]
    sol = ik.solve_limbs(CONST["root"], goal, CONST["l1"], CONST["l2"], CONST["l2"], np.zeros(4), SWIVEL, max_iter=1)
    np.testing.assert_allclose(sol.end, goal, atol=1e-12)
    np.testing.assert_allclose(sol.mid, J[:, MID], atol=1e-9)
    np.testing.assert_allclose(sol.swivel, np.broadcast_to(SWIVEL.constant, (200, 4)), atol=1e-12)
    np.testing.assert_allclose(sol.flex, q[:, ik.limb_dofs_index[:, 3]], atol=1e-7)


@pytest.mark.parametrize("blob_goal", [False, True])
def test_unreachable_goals_are_clamped_onto_the_shell(blob_goal: bool) -> None:
    root, l1, l2 = CONST["root"], CONST["l1"], CONST["l2"]
    along, across = (ALONG, ACROSS) if blob_goal else (l2, np.zeros(4))
    l2e = np.hypot(along, across)
    directions = np.array([[0.3, 0.9, -0.2], [0.1, -0.5, 0.8], [0.2, 0.1, -1.0], [-0.4, -0.2, -1.0]])
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    far = root + 5.0 * directions
    sol = ik.solve_limbs(root, far, l1, l2, along, across, SWIVEL)
    assert sol.clamped.all() and np.all(np.isfinite(sol.mid)) and np.all(np.isfinite(sol.end))
    reach_goal = sol.end + (along - l2)[:, None] * sol.lower + across[:, None] * _foot_dir(sol)
    np.testing.assert_allclose(np.linalg.norm(reach_goal - root, axis=1), l1 + l2e, atol=1e-9)
    np.testing.assert_allclose(_unit(reach_goal - root), directions, atol=1e-9)
    # A goal at the root: innermost shell, straight down the body axis, no NaN.
    near = ik.solve_limbs(root, root.copy(), l1, l2, along, across, SWIVEL)
    assert np.all(np.isfinite(near.mid)) and np.all(np.isfinite(near.end))
    reach = near.end + (along - l2)[:, None] * near.lower + across[:, None] * _foot_dir(near)
    inner = np.hypot(l1 - along, across)  # knee/elbow folded (flexion π)
    np.testing.assert_allclose(np.linalg.norm(reach - root, axis=1), inner, atol=1e-9)
    np.testing.assert_allclose(near.flex, math.pi, atol=1e-6)


def _foot_dir(sol: ik.LimbSolution) -> np.ndarray:
    return np.where(CONST["is_arm"][:, None], 0.0, sol.tip_dir)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_warm_start_converges_in_few_steps() -> None:
    """The previous frame's search state, passed back, lets a slightly moved goal converge
    in a couple of evaluations."""
    rng = np.random.default_rng(6)
    q = random_limb_dofs(rng, 1)[0]
    J = forward_kinematics(q, DIMS)
    goal = blob_centres(J)[LIMB_BLOBS]
    calls = []

    def counted(limb, d, e0, e90):
        calls.append(limb)
        return SWIVEL.angle1(limb, d, e0, e90)

    for i in range(4):
        flex = float(q[ik.limb_dofs_index[i, 3]])
        first = ik.solve_limb(i, tuple(CONST["root"][i]), tuple(goal[i]), CONST["l1"][i], CONST["l2"][i],
                              ALONG[i], ACROSS[i], counted, flex_prior=flex, max_iter=30)
        moved = tuple(goal[i] + 0.004)
        calls.clear()
        again = ik.solve_limb(i, tuple(CONST["root"][i]), moved, CONST["l1"][i], CONST["l2"][i], ALONG[i],
                              ACROSS[i], counted, flex_prior=first.flex, phi_offset=first.phi_offset,
                              slope=first.slope, tol=1e-7)
        assert again.residual <= 1e-7
        assert len(calls) <= 5  # the start point + at most 4 secant steps


@pytest.mark.parametrize("weight", [0.0, 0.3, 1.0])
@pytest.mark.parametrize("offset", [0.0, 0.04])
def test_exact_hints_fuse_to_the_exact_joint(weight: float, offset: float) -> None:
    rng = np.random.default_rng(7)
    q = random_limb_dofs(rng, 20)
    J = forward_kinematics(q, DIMS)
    blobs = blob_centres(J)[:, LIMB_BLOBS]
    for f in range(20):
        for i in range(4):
            joint, mid = J[f, END[i]], J[f, MID[i]]
            lower = _unit(joint - mid)
            hint = joint - offset * lower  # the cuff: up the forearm/shank from the joint
            goal, direction = ik.fuse_hint(i, tuple(blobs[f, i]), tuple(hint), tuple(lower), CONST["l3"][i],
                                           weight=weight, offset=offset)
            np.testing.assert_allclose(goal, joint, atol=1e-12)
            expected = lower if i < 2 else _unit(blobs[f, i] - joint)
            np.testing.assert_allclose(direction, expected, atol=1e-12)


def test_neck_from_length_round_trip() -> None:
    nh, hc = DIMS.neck_height, DIMS.head_center
    for pitch in (0.0, 0.1, 0.5, 0.9):
        v = np.array([hc * math.sin(pitch), 0.0, 0.5 * nh + hc * math.cos(pitch)])
        p, beta = ik.neck_from_length(float(np.linalg.norm(v)), DIMS)
        assert p == pytest.approx(pitch, abs=1e-7)
        assert beta == pytest.approx(math.atan2(v[0], v[2]), abs=1e-7)
    assert ik.neck_from_length(0.5 * nh + hc + 0.05, DIMS) == (0.0, 0.0)  # too long: upright
    assert ik.neck_from_length(0.0, DIMS, max_pitch=1.0)[0] == 1.0


@pytest.mark.parametrize("pan", [0.0, 1.0, math.pi / 2, 3.0, -2.0])
def test_feet_line_heading_picks_the_side_with_the_left_foot_on_the_left(pan: float) -> None:
    """Eq. 6: the feet line's direction is pan + 90°; the body faces pan, not pan + 180°."""
    forward = np.array([math.cos(pan), math.sin(pan), 0.0])
    left = np.array([-math.sin(pan), math.cos(pan), 0.0])
    lf, rf = 0.12 * left + 0.05 * forward, -0.12 * left + 0.05 * forward
    got = ik.feet_line_forward(lf, rf, np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(got, forward, atol=1e-12)
    # eq. 6 as written: pan of the feet line, arctan((y_lf - y_rf) / (x_lf - x_rf)).
    line = math.atan2(lf[1] - rf[1], lf[0] - rf[0])
    assert abs(ik.wrap(line - math.pi / 2 - pan)) < 1e-12
    np.testing.assert_allclose(ik.feet_line_forward(rf, lf, np.array([0.0, 0.0, 1.0])), -forward, atol=1e-12)
    assert np.all(np.isnan(ik.feet_line_forward(lf, lf, np.array([0.0, 0.0, 1.0]))))


def test_heading_axis_and_root_frame() -> None:
    axis = _unit(np.array([0.1, -0.2, 1.0]))
    cues = [np.array([1.0, 0.1, 0.3]), np.array([np.nan, 0.0, 0.0]), np.array([1.0, -0.1, -0.2])]
    x = ik.heading_axis(axis, cues, [1.0, 5.0, 1.0])
    assert abs(float(x @ axis)) < 1e-12 and abs(float(np.linalg.norm(x)) - 1.0) < 1e-12
    assert ik.heading_axis(axis, [axis], [1.0]) is None  # along the axis: no heading
    R = ik.root_frame(axis, x, beta=0.2)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(math.cos(0.2) * R[:, 2] + math.sin(0.2) * R[:, 0], axis, atol=1e-12)


def test_rotvec_from_matrix_round_trip() -> None:
    rng = np.random.default_rng(8)
    axes = _unit(rng.normal(size=(200, 3)))
    angles = np.concatenate([rng.uniform(0, math.pi, 190), [0.0, 1e-9, 1e-5, math.pi - 1e-9, math.pi] * 2])
    for a, t in zip(axes, angles, strict=True):
        R = rotation_matrix(a * t)
        v = ik.rotvec_from_matrix(R)
        np.testing.assert_allclose(rotation_matrix(v), R, atol=1e-9)
        assert np.linalg.norm(v) <= math.pi + 1e-9


def test_body_frame_from_joints_recovers_the_root_rotation() -> None:
    rng = np.random.default_rng(9)
    q = np.tile(standing_dofs(DIMS), (30, 1))
    q[:, 3:6] = rng.normal(0.0, 0.8, (30, 3))
    R = ik.body_frame_from_joints(forward_kinematics(q, DIMS))
    np.testing.assert_allclose(R, rotation_matrix(q[:, 3:6]), atol=1e-12)


def test_swivel_model_angle_forms_agree_and_round_trip(tmp_path) -> None:
    rng = np.random.default_rng(10)
    exps = ik.monomial_exponents(2)
    model = ik.SwivelModel("pole", np.array([0.1, 0.1, 0.2, 0.2]), exponents=exps,
                           coef_arm=rng.normal(size=(len(exps), 3)), coef_leg=rng.normal(size=(len(exps), 3)))
    d = _unit(rng.normal(size=(50, 4, 3)))
    vec = model.angle(d)
    for f in range(50):
        for i in range(4):
            e0, e90 = ik.swivel_basis1(i, tuple(d[f, i]))
            assert abs(ik.wrap(model.angle1(i, tuple(d[f, i]), e0, e90) - vec[f, i])) < 1e-12
    path = tmp_path / "model.json"
    model.save(path)
    back = ik.SwivelModel.load(path)
    np.testing.assert_allclose(back.angle(d), vec, atol=1e-12)
    # Mirror symmetry: a mirrored right limb gets the left limb's angle.
    mirrored = d.copy()
    mirrored[:, 1] = d[:, 0] * np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(model.angle(mirrored)[:, 1], vec[:, 0], atol=1e-12)
    with pytest.raises(ValueError, match="kind"):
        ik.SwivelModel("spline")
    with pytest.raises(ValueError, match="constant"):
        ik.SwivelModel("constant", np.zeros(3))


def test_default_swivel_models() -> None:
    fitted = ik.SwivelModel.default()
    assert fitted.kind == ("pole" if ik.SWIVEL_MODEL_PATH.is_file() else "constant")
    const = ik.SwivelModel.default("constant")
    assert const.kind == "constant"
    np.testing.assert_array_equal(const.constant, fitted.constant)
    np.testing.assert_array_equal(ik.SwivelModel.default("zero").constant, np.zeros(4))
    d = np.broadcast_to(_unit(np.array([0.1, 0.2, -1.0])), (4, 3))
    assert np.all(np.isfinite(fitted.angle(d)))
    with pytest.raises(ValueError):
        ik.SwivelModel.default("best")


@pytest.mark.parametrize("height", [1.55, 1.70, 1.92])
def test_estimate_height_from_standing_blobs(height: float) -> None:
    dims = BodyDims.from_height(height)
    rng = np.random.default_rng(11)
    q = np.tile(standing_dofs(dims), (100, 1))
    q[:70, DOFS.index("neck_pitch")] = rng.uniform(0.2, 0.6, 70)  # mostly nodding
    q[:, 0:2] = rng.uniform(-1.0, 1.0, (100, 2))
    xyz = blob_centres(forward_kinematics(q, dims))
    xyz[::7, 1] = np.nan
    assert ik.estimate_height(xyz) == pytest.approx(height, abs=1e-9)
    assert ik.estimate_height(xyz, method="torso_head", percentile=50) == pytest.approx(height, rel=0.03)
    assert ik.estimate_dims(xyz) == BodyDims.from_height(ik.estimate_height(xyz))
    with pytest.raises(ValueError, match="xyz"):
        ik.estimate_height(np.zeros((3, 5, 3)))
    with pytest.raises(ValueError, match="head"):
        ik.estimate_height(np.full((3, 6, 3), np.nan))


# -- BodyDims.from_height ratios -----------------------------------------------------------
def test_from_height_mocap_ratios() -> None:
    """The "mocap" ratios: the model stands about H tall, with the shorter arms, ankle →
    toe distance and higher head centre of real mocap skeletons; "drillis" stays the
    default; an unknown name is refused."""
    from blobmocap.body.model import DRILLIS_RATIOS, MOCAP_RATIOS  # noqa: PLC0415

    assert BodyDims.from_height(1.7) == BodyDims.from_height(1.7, ratios="drillis")
    assert set(MOCAP_RATIOS) == set(DRILLIS_RATIOS) == set(vars(DIMS))
    for height in (1.55, 1.70, 1.92):
        d = BodyDims.from_height(height, ratios="mocap")
        assert vars(d) == pytest.approx({k: r * height for k, r in MOCAP_RATIOS.items()})
        standing = d.ankle_height + d.shank + d.thigh + d.neck_height + d.head_top
        assert standing == pytest.approx(height, rel=0.01)
    mocap, drillis = BodyDims.from_height(1.7, ratios="mocap"), BodyDims.from_height(1.7)
    assert mocap.upper_arm + mocap.forearm < 0.9 * (drillis.upper_arm + drillis.forearm)
    assert mocap.foot < 0.75 * drillis.foot and mocap.head_center > drillis.head_center
    with pytest.raises(ValueError, match="ratios"):
        BodyDims.from_height(1.7, ratios="winter")


def test_mocap_ratios_are_what_bench_body_ratios_derives(shared_data) -> None:
    """MOCAP_RATIOS are the numbers bench/body_ratios.py measures on shared/data."""
    import importlib.util  # noqa: PLC0415
    from pathlib import Path  # noqa: PLC0415

    from blobmocap.body.model import MOCAP_RATIOS  # noqa: PLC0415

    path = Path(__file__).resolve().parents[2] / "bench" / "body_ratios.py"
    spec = importlib.util.spec_from_file_location("body_ratios", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.clips(shared_data)
    got = mod.ratios()
    for name, value in MOCAP_RATIOS.items():
        assert got[name] == pytest.approx(value, abs=1e-4), name
    assert set(mod.per_skeleton()) == {"bandai", "cmu01", "cmu11", "cmu131"}
