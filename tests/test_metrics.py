"""Tests of blobmocap.metrics on synthetic arrays with known errors (tolerance 1e-9 cm)."""

from __future__ import annotations

import numpy as np
import pytest

from blobmocap.conventions import BLOBS, JOINT_INDEX, JOINTS, LIMB_JOINTS
from blobmocap.metrics import (
    SWAP_MARGIN_M,
    blob_errors,
    joint_errors,
    mpjpe,
    summarise_joint_errors,
    swap_flags,
    swap_rate,
)

F = 10
J = len(JOINTS)


@pytest.fixture
def truth() -> np.ndarray:
    """(F, J, 3) m: random joints; the right wrist/ankle 0.4 m from the left one."""
    rng = np.random.default_rng(3)
    t = rng.uniform(-1.0, 1.0, size=(F, J, 3))
    # Put the left/right pairs well apart (0.4 m along y) so that swaps are unambiguous.
    for left, right in (("left_wrist", "right_wrist"), ("left_ankle", "right_ankle")):
        t[:, JOINT_INDEX[right]] = t[:, JOINT_INDEX[left]] + [0.0, -0.4, 0.0]
    return t


def test_joint_errors_known_offsets(truth):
    est = truth.copy()
    est[:, 0, 0] += 0.03  # 3 cm along x
    est[:, 1] += [0.03, 0.04, 0.0]  # 5 cm
    err = joint_errors(est, truth)
    assert err.shape == (F, J)
    np.testing.assert_allclose(err[:, 0], 0.03, atol=1e-12)
    np.testing.assert_allclose(err[:, 1], 0.05, atol=1e-12)
    np.testing.assert_allclose(err[:, 2:], 0.0, atol=1e-12)


def test_joint_errors_nan_where_estimate_or_truth_missing(truth):
    est = truth.copy()
    est[2, 5, 1] = np.nan
    t = truth.copy()
    t[4, 6] = np.nan
    err = joint_errors(est, t)
    assert np.isnan(err[2, 5]) and np.isnan(err[4, 6])
    assert np.isfinite(err).sum() == F * J - 2


@pytest.mark.parametrize("shape", [(F, J), (F, J, 2), (F, J, 3, 1)])
def test_joint_errors_rejects_bad_shapes(truth, shape):
    with pytest.raises(ValueError, match="expected"):
        joint_errors(np.zeros(shape), truth)


def test_joint_errors_rejects_mismatched_shapes(truth):
    with pytest.raises(ValueError, match="same"):
        joint_errors(truth[:-1], truth)


def test_summary_median_p95_coverage_in_cm():
    # One joint with errors 1..10 cm and two missing frames; one joint never estimated.
    err = np.full((12, 2), np.nan)
    err[:10, 0] = np.arange(1, 11) / 100.0
    s = summarise_joint_errors(err, ["a", "b"])
    assert s["a"]["median_cm"] == pytest.approx(5.5)
    assert s["a"]["p95_cm"] == pytest.approx(np.percentile(np.arange(1, 11), 95))
    assert s["a"]["mean_cm"] == pytest.approx(5.5)
    assert s["a"]["coverage"] == pytest.approx(10 / 12)
    assert (s["a"]["frames"], s["a"]["frames_finite"]) == (12, 10)
    assert np.isnan(s["b"]["median_cm"]) and np.isnan(s["b"]["p95_cm"])
    assert s["b"]["coverage"] == 0.0


def test_summary_rejects_wrong_number_of_names():
    with pytest.raises(ValueError, match=r"expected \(F, 3\)"):
        summarise_joint_errors(np.zeros((4, 2)), ["a", "b", "c"])


def test_mpjpe_over_limb_joints_only(truth):
    est = truth.copy()
    for name in LIMB_JOINTS:
        est[:, JOINT_INDEX[name], 2] += 0.02  # 2 cm on every limb joint
    est[:, JOINT_INDEX["head"], 2] += 1.0  # a huge head error must not count
    m = mpjpe(joint_errors(est, truth), JOINTS)
    assert m["mpjpe_cm"] == pytest.approx(2.0)
    assert m["missing_fraction"] == 0.0
    assert m["entries"] == m["entries_finite"] == F * len(LIMB_JOINTS)


def test_mpjpe_reports_missing_entries_separately(truth):
    est = truth.copy()
    est[:, JOINT_INDEX["left_knee"], 0] += 0.04
    est[:5, JOINT_INDEX["left_wrist"]] = np.nan  # 5 of F x 12 entries missing
    m = mpjpe(joint_errors(est, truth), JOINTS)
    n = F * len(LIMB_JOINTS)
    # The mean is over the finite entries: F knees at 4 cm, the rest exact.
    assert m["mpjpe_cm"] == pytest.approx(4.0 * F / (n - 5))
    assert m["missing_fraction"] == pytest.approx(5 / n)
    assert m["entries_finite"] == n - 5


def test_mpjpe_all_missing_is_nan(truth):
    m = mpjpe(np.full((F, J), np.nan), JOINTS)
    assert np.isnan(m["mpjpe_cm"]) and m["missing_fraction"] == 1.0


def test_mpjpe_unknown_subset_joint():
    with pytest.raises(ValueError, match="nose"):
        mpjpe(np.zeros((2, J)), JOINTS, subset=["nose"])


def _swap(est, left, right, frames):
    il, ir = JOINT_INDEX[left], JOINT_INDEX[right]
    est[frames, il], est[frames, ir] = est[frames, ir].copy(), est[frames, il].copy()


def test_swap_detected_per_pair_and_any(truth):
    est = truth.copy()
    _swap(est, "left_wrist", "right_wrist", [1, 2])
    _swap(est, "left_ankle", "right_ankle", [2, 7])
    r = swap_rate(est, truth)
    assert r["pairs"]["hands"] == {"rate": 2 / F, "frames_swapped": 2, "frames_evaluated": F}
    assert r["pairs"]["feet"]["frames_swapped"] == 2
    # Frames 1, 2 and 7: frame 2 has both pairs swapped but is one swapped frame.
    assert r["frames_swapped"] == 3
    assert r["rate"] == pytest.approx(3 / F)
    assert r["margin_cm"] == pytest.approx(100 * SWAP_MARGIN_M)


def test_no_swap_for_correct_labels_with_noise(truth):
    rng = np.random.default_rng(5)
    est = truth + rng.normal(0.0, 0.01, size=truth.shape)
    assert swap_rate(est, truth)["frames_swapped"] == 0


def test_swap_margin():
    """Truth hands 4 cm apart on y. Labels exchanged with each estimate d off the centre
    towards the other side: |L-Lt|+|R-Rt| - (|L-Rt|+|R-Lt|) = 4 d."""
    t = np.zeros((3, J, 3))
    t[:, JOINT_INDEX["left_wrist"]] = [0.0, 0.02, 1.0]
    t[:, JOINT_INDEX["right_wrist"]] = [0.0, -0.02, 1.0]
    t[:, JOINT_INDEX["right_ankle"]] = [0.0, -0.3, 0.1]  # feet correct, far apart
    t[:, JOINT_INDEX["left_ankle"]] = [0.0, 0.3, 0.1]
    e = t.copy()
    # Frame 0: labels exchanged exactly (d = 2 cm): difference 8 cm > 2 cm -> swap.
    e[0, JOINT_INDEX["left_wrist"]], e[0, JOINT_INDEX["right_wrist"]] = t[0, JOINT_INDEX["right_wrist"]], t[0, JOINT_INDEX["left_wrist"]]
    # Frame 1: d = 0.4 cm: difference 1.6 cm, within the 2 cm margin -> not a swap.
    e[1, JOINT_INDEX["left_wrist"]] = [0.0, -0.004, 1.0]
    e[1, JOINT_INDEX["right_wrist"]] = [0.0, 0.004, 1.0]
    # Frame 2: d = 1 cm: difference 4 cm > 2 cm -> swap.
    e[2, JOINT_INDEX["left_wrist"]] = [0.0, -0.01, 1.0]
    e[2, JOINT_INDEX["right_wrist"]] = [0.0, 0.01, 1.0]
    swapped, evaluated = swap_flags(e, t)["hands"]
    assert evaluated.all()
    assert swapped.tolist() == [True, False, True]
    # A larger margin removes frame 2, a zero margin keeps all three.
    assert swap_flags(e, t, margin_m=0.05)["hands"][0].tolist() == [True, False, False]
    assert swap_flags(e, t, margin_m=0.0)["hands"][0].tolist() == [True, True, True]


def test_swap_nan_frames_not_evaluated(truth):
    est = truth.copy()
    _swap(est, "left_wrist", "right_wrist", [0, 1])
    est[0, JOINT_INDEX["left_wrist"]] = np.nan  # frame 0 hands cannot be judged
    est[3, JOINT_INDEX["left_ankle"]] = np.nan
    r = swap_rate(est, truth)
    assert r["pairs"]["hands"]["frames_evaluated"] == F - 1
    assert r["pairs"]["hands"]["frames_swapped"] == 1
    assert r["pairs"]["feet"]["frames_evaluated"] == F - 1
    # Every frame has at least one evaluable pair.
    assert r["frames_evaluated"] == F and r["frames_swapped"] == 1


def test_swap_all_missing_rate_is_nan(truth):
    r = swap_rate(np.full_like(truth, np.nan), truth)
    assert np.isnan(r["rate"]) and r["frames_evaluated"] == 0


def test_blob_errors_per_blob(truth):
    t = truth[:, : len(BLOBS)]
    est = t.copy()
    est[:, BLOBS.index("head"), 1] -= 0.01
    est[: F // 2, BLOBS.index("left_foot")] = np.nan
    b = blob_errors(est, t)
    assert list(b) == list(BLOBS)
    assert b["head"]["median_cm"] == pytest.approx(1.0)
    assert b["torso"]["p95_cm"] == pytest.approx(0.0)
    assert b["left_foot"]["coverage"] == pytest.approx(0.5)
    assert b["right_foot"]["coverage"] == 1.0


def test_blob_errors_rejects_wrong_blob_count(truth):
    with pytest.raises(ValueError, match="expected"):
        blob_errors(truth[:, :5], truth[:, :5])
