"""The One-Euro filter and its stages (stages/smooth.py): noise is reduced, a ramp is
followed with the lag the formula gives, time comes from t_us (a dropped frame changes
nothing), NaN restarts an element, angles are filtered unwrapped, shapes and configs
are checked. Seeded RNGs; tolerances stated at each check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from blobmocap.body import ik
from blobmocap.body.model import BodyDims, rotation_matrix, standing_dofs
from blobmocap.conventions import DOFS, JOINT_INDEX, time_us
from blobmocap.stages.smooth import (
    ANGLE_DEFAULT,
    POSITION_DEFAULT,
    OneEuroConfig,
    OneEuroFilter,
    SmoothBlobs,
    SmoothPose,
    SmoothPoseConfig,
    filter_sequence,
)
from blobmocap.types import Blobs3D, Pose

FPS = 30.0
DIMS = BodyDims.from_height(1.70)


def _t(n: int, fps: float = FPS) -> np.ndarray:
    return time_us(np.arange(n), fps)


def _steady_lag(v: float, cfg: OneEuroConfig) -> float:
    """The module docstring's lag of a ramp at speed v: v / (2 pi (min_cutoff + beta v))."""
    return v / (2 * math.pi * (cfg.min_cutoff_hz + cfg.beta * abs(v)))


# ----------------------------------------------------------------------------- the filter
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_constant_plus_noise_std_falls_more_than_3x(seed):
    rng = np.random.default_rng(seed)
    x = 1.25 + rng.normal(0.0, 0.002, (600, 8))  # 20 s of 8 signals, 2 mm noise
    cfg = OneEuroConfig(min_cutoff_hz=0.5, beta=1.0)  # a rest setting: std ratio ~ 0.22
    y = filter_sequence(x, _t(len(x)), cfg)[30:]  # past the first second
    assert np.all(x[30:].std(axis=0) / y.std(axis=0) > 3.0)
    assert abs(y.mean() - 1.25) < 1e-3  # no bias (m)


@pytest.mark.parametrize("seed", [0, 1])
def test_defaults_cut_the_jitter_of_noise_more_than_3x(seed):
    """bench/jitter.py's measure (RMS second difference) on white noise, with the defaults."""
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 0.002, (600, 6, 3))
    y = filter_sequence(x, _t(len(x)))

    def jitter(a):
        return np.sqrt(np.mean((a[2:] - 2 * a[1:-1] + a[:-2]) ** 2))

    assert jitter(x[30:]) / jitter(y[30:]) > 3.0


@pytest.mark.parametrize("v", [0.05, 0.5, 2.0, 5.0, -3.0])
def test_ramp_is_followed_with_the_formula_lag(v):
    t = _t(120)
    x = 0.3 + v * t * 1e-6
    y = filter_sequence(x, t)
    lag = (x - y)[60:]  # settled after 2 s (the speed's low-pass: tau = 80 ms)
    expected = math.copysign(_steady_lag(v, POSITION_DEFAULT), v)
    np.testing.assert_allclose(lag, expected, rtol=1e-6, atol=1e-9)
    assert abs(expected) < 1.0 / (2 * math.pi * POSITION_DEFAULT.beta) + 1e-12  # the cap
    if abs(v) == 2.0:
        assert abs(expected) < 0.01  # a 2 m/s hand trails by under 1 cm


def test_a_dropped_frame_changes_nothing_on_a_ramp():
    """Te comes from t_us: a missing frame is the same motion sampled less often."""
    t = _t(90)
    x = 2.0 * t * 1e-6
    keep = np.ones(90, dtype=bool)
    keep[[40, 61, 62]] = False  # one dropped frame, then two in a row
    y_all = filter_sequence(x, t)
    y_drop = filter_sequence(x[keep], t[keep])
    np.testing.assert_allclose(y_drop[30:], y_all[keep][30:], atol=1e-9)  # m


def test_irregular_timestamps_behave_like_regular_ones():
    rng = np.random.default_rng(3)
    t_reg = _t(200)
    t_irr = t_reg + rng.integers(-6000, 6000, 200)  # ±6 ms of capture-time jitter
    t_irr[0] = 0
    for t in (t_reg, t_irr):
        x = 1.5 * t * 1e-6
        lag = (x - filter_sequence(x, t))[60:]
        np.testing.assert_allclose(lag, _steady_lag(1.5, POSITION_DEFAULT), rtol=1e-6)


def test_nan_outputs_nan_and_restarts_the_element():
    f = OneEuroFilter(POSITION_DEFAULT)
    ref = OneEuroFilter(POSITION_DEFAULT)  # the other element, alone
    rng = np.random.default_rng(4)
    t = _t(60).tolist()
    other = rng.normal(0.0, 0.01, 60)
    for i in range(30):
        y = f(np.array([1.0, other[i]]), t[i])
        assert y[1] == ref(other[i], t[i])
    y = f(np.array([np.nan, other[30]]), t[30])
    assert math.isnan(y[0]) and y[1] == ref(other[30], t[30])
    y = f(np.array([5.0, other[31]]), t[31])
    assert y[0] == 5.0  # a fresh start: nothing of the old 1.0 smeared in
    assert y[1] == ref(other[31], t[31])
    y = f(np.array([5.0, other[32]]), t[32])
    assert y[0] == 5.0  # and a constant stays exactly constant


def test_first_sample_and_constant_pass_unchanged():
    y = filter_sequence(np.full((10, 4), 0.7), _t(10))
    np.testing.assert_array_equal(y, 0.7)


@settings(max_examples=20, deadline=None)
@given(shape=st.lists(st.integers(1, 4), min_size=0, max_size=3), seed=st.integers(0, 2**31 - 1))
def test_every_element_is_filtered_independently(shape, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 0.05, (25, *shape)).cumsum(axis=0)
    x[rng.random(x.shape) < 0.1] = np.nan
    t = np.cumsum(rng.integers(20_000, 50_000, 25))
    y = filter_sequence(x, t)
    assert y.shape == x.shape and y.dtype == np.float64
    flat_x, flat_y = x.reshape(25, -1), y.reshape(25, -1)
    for k in range(flat_x.shape[1]):
        np.testing.assert_array_equal(filter_sequence(flat_x[:, k], t), flat_y[:, k])


def test_shape_and_time_errors():
    f = OneEuroFilter()
    f(np.zeros((6, 3)), 0)
    with pytest.raises(ValueError, match=r"x: expected shape \(6, 3\)"):
        f(np.zeros((5, 3)), 33_333)
    with pytest.raises(ValueError, match="t_us: expected a time after"):
        f(np.zeros((6, 3)), 0)
    with pytest.raises(ValueError, match="t_us: expected an integer"):
        f(np.zeros((6, 3)), 66_666.0)
    f.reset()
    assert np.all(f(np.ones((5, 3)), 0) == 1.0)  # after reset any shape and time start afresh
    with pytest.raises(ValueError, match="t_us: expected shape"):
        filter_sequence(np.zeros((4, 2)), np.arange(3))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"min_cutoff_hz": 0.0, "beta": 1.0}, "min_cutoff_hz"),
        ({"min_cutoff_hz": -1.0, "beta": 1.0}, "min_cutoff_hz"),
        ({"min_cutoff_hz": math.nan, "beta": 1.0}, "min_cutoff_hz"),
        ({"min_cutoff_hz": 1.0, "beta": -0.1}, "beta"),
        ({"min_cutoff_hz": 1.0, "beta": math.inf}, "beta"),
        ({"min_cutoff_hz": 1.0, "beta": "1"}, "beta"),
        ({"min_cutoff_hz": True, "beta": 1.0}, "min_cutoff_hz"),
        ({"min_cutoff_hz": 1.0, "beta": 1.0, "d_cutoff_hz": 0.0}, "d_cutoff_hz"),
    ],
)
def test_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=rf"OneEuroConfig\.{field}: expected a finite number"):
        OneEuroConfig(**kwargs)


def test_config_accepts_zero_beta_and_numpy_numbers():
    OneEuroConfig(min_cutoff_hz=np.float64(1.0), beta=0, d_cutoff_hz=np.int64(1))
    with pytest.raises(ValueError, match="SmoothPoseConfig.angle"):
        SmoothPoseConfig(angle=1.0)
    with pytest.raises(ValueError, match="OneEuroFilter: config"):
        OneEuroFilter({"min_cutoff_hz": 1.0})


# ----------------------------------------------------------------------------- stages
def test_smooth_blobs_filters_xyz_and_keeps_the_rest():
    rng = np.random.default_rng(5)
    stage = SmoothBlobs().open()
    t = _t(40).tolist()
    views = np.array([3, 2, 0, 4, 2, 2])
    held = views == 0
    xyz = 1.0 + rng.normal(0.0, 0.003, (40, 6, 3))
    xyz[:, 5] = np.nan  # never seen
    ref = filter_sequence(xyz, np.array(t))
    for i in range(40):
        out = stage.process(Blobs3D(i, t[i], xyz[i], views, held))
        assert (out.frame, out.t_us) == (i, t[i])
        assert out.views is views and out.held is held
        np.testing.assert_array_equal(out.xyz, ref[i])
    assert np.all(np.isnan(out.xyz[5]))
    stage.close()
    out = stage.process(Blobs3D(40, 0, xyz[0], views, held))  # afresh, time may restart
    np.testing.assert_array_equal(out.xyz, xyz[0])
    with pytest.raises(ValueError, match=r"blobs.xyz: expected \(B, 3\)"):
        stage.process(Blobs3D(41, 50_000, np.zeros((6, 2)), views, held))
    with pytest.raises(ValueError, match="call open"):
        SmoothBlobs().process(Blobs3D(0, 0, xyz[0], views, held))
    with pytest.raises(ValueError, match="config expected a OneEuroConfig"):
        SmoothBlobs().open(SmoothPoseConfig())


def _poses(dofs: np.ndarray, fps: float = FPS) -> list[Pose]:
    t = time_us(np.arange(len(dofs)), fps).tolist()
    return [Pose(i, t[i], d, ik.pose_joints(d, DIMS), ("held:root",) if i == 3 else ()) for i, d in enumerate(dofs)]


def _run(poses: list[Pose], fk=DIMS, config=None) -> list[Pose]:
    stage = SmoothPose().open(fk, config)
    return [stage.process(p) for p in poses]


def _moving_dofs(n: int, seed: int = 6) -> np.ndarray:
    """A standing pose whose DOFs wander smoothly (a walk-like drift plus sways)."""
    rng = np.random.default_rng(seed)
    base = standing_dofs(DIMS)
    s = np.arange(n) / FPS
    dofs = np.tile(base, (n, 1))
    phase = rng.uniform(0, 2 * math.pi, 23)
    dofs += 0.15 * np.sin(2 * math.pi * 0.7 * s[:, None] + phase)
    dofs[:, 0] += 0.8 * s  # walks along x
    return dofs


def test_smooth_pose_constant_pose_passes_and_joints_are_fk():
    dofs = np.tile(standing_dofs(DIMS), (10, 1))
    out = _run(_poses(dofs))
    for p, q in zip(_poses(dofs), out, strict=True):
        np.testing.assert_allclose(q.dofs, p.dofs, atol=1e-12)
        np.testing.assert_allclose(q.joints, ik.pose_joints(q.dofs, DIMS), atol=1e-12)
        assert (q.frame, q.t_us, q.flags) == (p.frame, p.t_us, p.flags)


def test_smooth_pose_recomputes_joints_with_the_given_fk():
    dofs = _moving_dofs(30)
    calls = []

    def fk(d):
        calls.append(d.copy())
        return ik.pose_joints(d, DIMS)

    out = _run(_poses(dofs), fk=fk)
    assert len(calls) == 30
    for q, d in zip(out, calls, strict=True):
        np.testing.assert_array_equal(q.dofs, d)
        assert q.joints.shape == (len(JOINT_INDEX), 3)
    # the pelvis is filtered with the position config, the angles with the angle config
    lag = dofs[-1, 0] - out[-1].dofs[0]
    assert 0 < lag < 1.0 / (2 * math.pi * POSITION_DEFAULT.beta) + 1e-9
    with pytest.raises(ValueError, match="fk expected BodyDims or a callable"):
        SmoothPose().open(3.0)
    with pytest.raises(ValueError, match="SmoothPoseConfig"):
        SmoothPose().open(DIMS, POSITION_DEFAULT)
    with pytest.raises(ValueError, match=r"pose.dofs: expected \(23,\)"):
        SmoothPose().open(DIMS).process(Pose(0, 0, np.zeros(22), np.zeros((20, 3))))
    with pytest.raises(ValueError, match="call open"):
        SmoothPose().process(_poses(dofs)[0])


@pytest.mark.parametrize("dof", ["right_arm_swivel", "neck_pitch", "left_leg_flex"])
def test_angle_wrap_is_a_small_step(dof):
    """+3.1 -> -3.1 rad is a step of 0.083 rad across π, not a jump of 6.2."""
    i = DOFS.index(dof)
    dofs = np.tile(standing_dofs(DIMS), (40, 1))
    dofs[:20, i] = 3.1
    dofs[20:, i] = -3.1
    out = _run(_poses(dofs))
    step = 2 * math.pi - 6.2
    for q in out[20:]:
        d = q.dofs[i]
        assert -math.pi <= d <= -3.1 + 1e-12 or d >= 3.1  # between the two, across π
        assert abs(ik.wrap(d - 3.1)) <= step + 1e-12
    assert abs(out[-1].dofs[i] + 3.1) < 1e-6  # settles on the raw value, in its branch
    # the joints move by no more than the small step moves them
    moved = max(np.abs(q.joints - out[19].joints).max() for q in out[20:])
    unfiltered = np.abs(ik.pose_joints(dofs[20], DIMS) - ik.pose_joints(dofs[19], DIMS)).max()
    assert moved <= unfiltered + 1e-9


def _rotvec(R: np.ndarray) -> np.ndarray:
    return ik.rotvec_from_matrix(R)


def _angle_between(Ra: np.ndarray, Rb: np.ndarray) -> float:
    c = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, c)))


def test_root_rotation_spins_through_pi_and_whole_turns():
    """A subject turning 2 whole turns at 1 turn/s about a tilted axis: the canonical
    rotation vector (angle in [0, π]) flips at every half turn; the filtered rotation
    stays within its lag of the raw one (ω tau = ω / (2 pi (1 + 32 ω)) = 5 mrad)."""
    n = 60
    tilt = rotation_matrix(np.array([0.25, -0.1, 0.0]))
    dofs = np.tile(standing_dofs(DIMS), (n, 1))
    omega = 2 * math.pi
    for k in range(n):
        R = rotation_matrix(np.array([0.0, 0.0, omega * k / FPS])) @ tilt
        dofs[k, 3:6] = _rotvec(R)
    out = _run(_poses(dofs))
    lag = omega / (2 * math.pi * (ANGLE_DEFAULT.min_cutoff_hz + ANGLE_DEFAULT.beta * omega))
    for k in range(15, n):
        err = _angle_between(rotation_matrix(out[k].dofs[3:6]), rotation_matrix(dofs[k, 3:6]))
        assert err < 2.5 * lag, (k, err)
        # in the raw branch: the output vector is near the raw vector, not 2π off it
        assert np.linalg.norm(out[k].dofs[3:6] - dofs[k, 3:6]) < 0.05


def test_equivalent_representations_give_the_same_motion():
    """The pose stage may hand (lat, lon) or its twin (π - lat, lon + π), a rotation vector
    θ a or (θ - 2π) a, an angle or it + 2π: the joints do not change."""
    dofs = _moving_dofs(50)
    dofs[:, 3:6] = [0.0, 0.0, 2.9]  # facing nearly backwards, turning
    dofs[:, 5] += np.linspace(0.0, 0.6, 50)
    odd = dofs.copy()
    lat = [DOFS.index(f"{limb}_lat") for limb in ("left_arm", "right_arm", "left_leg", "right_leg")]
    lon = [DOFS.index(f"{limb}_lon") for limb in ("left_arm", "right_arm", "left_leg", "right_leg")]
    swivel = DOFS.index("left_arm_swivel")
    for k in range(1, 50, 2):
        odd[k, lat] = math.pi - dofs[k, lat]
        odd[k, lon] = dofs[k, lon] + math.pi
        theta = np.linalg.norm(dofs[k, 3:6])
        odd[k, 3:6] = dofs[k, 3:6] * (theta - 2 * math.pi) / theta
        odd[k, swivel] = dofs[k, swivel] - 2 * math.pi
    for p in _poses(odd):  # the same bodies
        np.testing.assert_allclose(p.joints, ik.pose_joints(dofs[p.frame], DIMS), atol=1e-9)
    a, b = _run(_poses(dofs)), _run(_poses(odd))
    for k in range(50):
        np.testing.assert_allclose(b[k].joints, a[k].joints, atol=1e-9)  # m
        # the output is in the input's branch
        np.testing.assert_allclose(b[k].dofs[3:6], odd[k, 3:6], atol=0.05)
        assert abs(b[k].dofs[swivel] - odd[k, swivel]) < 0.05


def _jitter(a: np.ndarray) -> float:
    """RMS second difference of (F, P, 3) points (bench/jitter.py's measure)."""
    return float(np.sqrt(np.mean(np.sum((a[2:] - 2 * a[1:-1] + a[:-2]) ** 2, axis=-1))))


def test_smooth_pose_cuts_the_jitter_of_a_still_pose():
    rng = np.random.default_rng(7)
    clean = np.tile(standing_dofs(DIMS), (150, 1))
    noisy = clean + rng.normal(0.0, 0.002, clean.shape)  # 2 mm, 2 mrad per DOF
    out = _run(_poses(noisy))
    truth = ik.pose_joints(clean, DIMS)
    err_raw = ik.pose_joints(noisy, DIMS) - truth
    err_f = np.stack([q.joints for q in out]) - truth
    assert _jitter(err_raw[30:]) / _jitter(err_f[30:]) > 3.0
    assert np.sqrt(np.mean(np.sum(err_f**2, -1))) < 0.6 * np.sqrt(np.mean(np.sum(err_raw**2, -1)))


def test_smooth_pose_follows_motion_with_bounded_lag():
    """Every DOF swaying (0.15 m or rad at 0.7 Hz) while walking at 0.8 m/s: each DOF stays
    within 3x its steady-state cap 1 / (2 pi beta) (where the motion accelerates, the
    speed estimate's own low-pass adds to the lag: ~2x measured)."""
    clean = _moving_dofs(150)
    out = np.stack([q.dofs for q in _run(_poses(clean))])
    cap = np.full(23, 1.0 / (2 * math.pi * ANGLE_DEFAULT.beta))
    cap[:3] = 1.0 / (2 * math.pi * POSITION_DEFAULT.beta)
    assert np.all(np.abs(out - clean)[30:] < 3.0 * cap)


def test_smooth_pose_nan_restarts():
    rng = np.random.default_rng(8)
    gap = _moving_dofs(100) + rng.normal(0.0, 0.002, (100, 23))
    gap[80, 3] = np.nan  # one root component: the whole rotation vector restarts
    gap[80, DOFS.index("neck_pitch")] = np.nan
    out = _run(_poses(gap))
    assert np.all(np.isnan(out[80].dofs[3:6])) and math.isnan(out[80].dofs[DOFS.index("neck_pitch")])
    assert np.all(np.isfinite(np.delete(out[80].dofs, [3, 4, 5, DOFS.index("neck_pitch")])))
    np.testing.assert_array_equal(out[81].dofs[3:6], gap[81, 3:6])  # a fresh start
    assert out[81].dofs[DOFS.index("neck_pitch")] == gap[81, DOFS.index("neck_pitch")]
    assert np.all(np.isfinite(out[81].joints))
