"""Where the hand blob and the ankle cuffs sit, measured from the session
(pose.hand_blob_from_reach; estimate_subject's leg offset from the floor)."""

from __future__ import annotations

import numpy as np
import pytest

from blobmocap.body.model import BodyDims
from blobmocap.stages.pose import PoseConfig, SubjectEstimate, estimate_subject, hand_blob_from_reach

DIMS = BodyDims.from_height(1.8, ratios="mocap")


def test_the_hand_blob_is_the_hands_length_less_the_median_reach():
    rng = np.random.default_rng(0)
    reach = 0.12 + rng.normal(0, 0.005, (60, 2))
    reach[::7, 1] = np.nan  # frames a hand was not measured
    reach[::11, 0] = 0.4  # a hand merged with something: the median does not care
    assert hand_blob_from_reach(reach, DIMS) == pytest.approx(DIMS.hand - 0.12, abs=0.003)


def test_too_few_reaches_keep_the_prior_and_the_result_is_clamped():
    assert hand_blob_from_reach(np.full((7, 2), 0.1), DIMS) is None
    assert hand_blob_from_reach(np.full((30, 2), 0.0), DIMS) == pytest.approx(0.7 * DIMS.hand)
    assert hand_blob_from_reach(np.full((30, 2), 1.0), DIMS) == pytest.approx(0.1 * DIMS.hand)


def ankle_samples(hem_above_ankle: float, n: int = 100) -> dict:
    rng = np.random.default_rng(1)
    # planted feet most of the time, a swing now and then
    z = DIMS.ankle_height + hem_above_ankle + np.where(rng.random(n) < 0.6, 0.0, rng.uniform(0.0, 0.3, n))
    return {"hand": [DIMS.hand / 2 + 0.03] * n, "foot": [], "lean": [], "reach": [], "ankle_cuff_z": list(z)}


@pytest.mark.parametrize("hem", [0.02, 0.07])
def test_the_ankle_cuffs_offset_is_their_planted_height_above_the_ankle(hem):
    cfg = PoseConfig.for_images()
    est = estimate_subject(ankle_samples(hem), SubjectEstimate.from_prior(DIMS, cfg), cfg)
    assert est.leg_hint_offset_m == pytest.approx(hem, abs=0.003)
    assert est.arm_hint_offset_m == pytest.approx(0.03, abs=1e-9)  # the sleeves' own


def test_without_the_floor_measure_the_legs_take_the_arms_offset():
    cfg = PoseConfig.for_images(leg_offset_from_floor=False)
    est = estimate_subject(ankle_samples(0.07), SubjectEstimate.from_prior(DIMS, cfg), cfg)
    assert est.leg_hint_offset_m == pytest.approx(est.arm_hint_offset_m)
