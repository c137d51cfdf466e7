"""The legs' length and the hips' height from measured shanks (pose.fit_leg_split, and
through PoseStage.calibrate(..., shanks)).

Data: a leg drawn here, in the body frame of a pelvis placed with the prior's
proportions, whose real hip sits higher and whose real links are longer than the
prior's; over the frames its knee bends by different amounts (0-70 degrees) and its
swivel varies. The shank direction is the true ankle -> knee one, with noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from blobmocap.body.model import BodyDims
from blobmocap.stages.pose import PoseConfig, fit_leg_split


def leg_rows(prior: BodyDims, up: float, k: float, n: int = 120, noise_deg: float = 0.0, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    thigh, shank = prior.thigh * k, prior.shank * k
    rows = []
    for i in range(n):
        limb = 2 + i % 2
        side = 1.0 if limb == 2 else -1.0
        hip = np.array([0.0, side * prior.hip_half_width, up])
        # the thigh forward/back by up to 30 degrees, the knee bent 0-70 degrees
        a = math.radians(rng.uniform(-30, 30))
        flex = math.radians(rng.uniform(0, 70))
        yaw = math.radians(rng.uniform(-15, 15))
        t = np.array([math.sin(a) * math.cos(yaw), math.sin(a) * math.sin(yaw), -math.cos(a)])
        knee = hip + thigh * t
        b = a - flex
        s = np.array([math.sin(b) * math.cos(yaw), math.sin(b) * math.sin(yaw), -math.cos(b)])
        ankle = knee + shank * s
        u = -s
        if noise_deg:
            u = u + rng.normal(0, math.radians(noise_deg), 3)
            u /= np.linalg.norm(u)
        rows.append((limb, *ankle, *u))
    return np.array(rows)


PRIOR = BodyDims.from_height(1.75, ratios="mocap")
CONFIG = PoseConfig.for_images()


L0 = PRIOR.thigh + PRIOR.shank


def reach(up: float, k: float) -> float:
    """The hip's height against the legs' reach: what the shanks fix."""
    return up - (k - 1.0) * L0


@pytest.mark.parametrize("up, k", [(0.0, 1.0), (0.05, 1.0), (0.0, 1.06), (-0.04, 0.98)])
def test_the_hips_height_against_the_legs_is_recovered(up, k):
    got_up, got_k = fit_leg_split(leg_rows(PRIOR, up, k), PRIOR, CONFIG)
    # the session counts as one observation against the priors: they shrink it by ~15 %
    assert reach(got_up, got_k) == pytest.approx(reach(up, k), abs=0.15 * abs(reach(up, k)) + 0.002)


def test_hips_and_legs_changed_together_are_split_by_the_priors():
    # a hip 5 cm higher on legs 6 % longer: the same knees within 5 mm, so the fit keeps
    # near the prior rather than inventing a split
    got_up, got_k = fit_leg_split(leg_rows(PRIOR, 0.05, 1.06), PRIOR, CONFIG)
    assert abs(got_up) < 0.01 and abs(got_k - 1.0) < 0.012


def test_noisy_shanks_still_give_it_within_a_centimetre():
    got_up, got_k = fit_leg_split(leg_rows(PRIOR, 0.05, 1.0, noise_deg=4.0, n=300), PRIOR, CONFIG)
    assert reach(got_up, got_k) == pytest.approx(0.05, abs=0.01)


def test_shanks_measured_on_the_other_leg_do_not_drag_the_fit():
    rows = leg_rows(PRIOR, 0.05, 1.0, n=200)
    bad = rows[:20].copy()
    bad[:, 4:7] = [0.0, 0.6, 0.8]  # a tenth of the frames: a direction off by 37+ degrees
    got_up, got_k = fit_leg_split(np.concatenate([rows, bad]), PRIOR, CONFIG)
    assert reach(got_up, got_k) == pytest.approx(0.05, abs=0.015)


def test_the_fit_is_clamped():
    got_up, got_k = fit_leg_split(leg_rows(PRIOR, 0.3, 1.4), PRIOR, CONFIG)
    assert abs(got_up) <= 0.15 * PRIOR.neck_height + 1e-12
    assert 0.85 <= got_k <= 1.15


def test_calibrate_checks_the_shanks_shape():
    from blobmocap.stages.pose import PoseStage

    stage = PoseStage().open(PRIOR, CONFIG)
    xyz = np.full((5, 6, 3), np.nan)
    with pytest.raises(ValueError, match="shanks"):
        stage.calibrate(xyz, None, shanks=np.zeros((5, 3, 4)))
    assert dataclasses.asdict(stage.dims) == dataclasses.asdict(PRIOR)


def test_legs_given_keep_their_length_and_only_the_hips_move():
    cfg = PoseConfig.for_images(fit_shank_legs=False)
    got_up, got_k = fit_leg_split(leg_rows(PRIOR, 0.04, 1.0), PRIOR, cfg)
    assert got_k == pytest.approx(1.0, abs=1e-4)
    assert got_up == pytest.approx(0.04, abs=0.01)
