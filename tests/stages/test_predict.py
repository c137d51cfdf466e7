"""The 3DPM's expectation for the next frame (stages/predict.py): last position plus
velocity, the fusion's ties (``near``) for the hands and the wrist cuffs only, the priors
in every view, and a dropped frame predicting the right distance."""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.stages.predict import Predict, predict_points
from blobmocap.types import Blobs3D

LH, RH = BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]
NB = len(BLOBS)


def fused(frame: int, xyz: np.ndarray, views: np.ndarray) -> Blobs3D:
    return Blobs3D(frame, frame * 33_333, xyz, views, views == 0)


def test_near_is_the_hands_and_wrist_cuffs_predictions(rig4) -> None:
    pred = Predict().open(rig4)
    first = pred.expect()
    assert first.frame == 0 and first.near is None and first.xyz is None and first.prior(0) is None

    rng = np.random.default_rng(0)
    b1, b2 = rng.normal(size=(NB, 3)), rng.normal(size=(NB, 3))
    c1, c2 = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    pred.process(fused(0, b1, np.full(NB, 3)), fused(0, c1, np.full(4, 2)))
    views = np.array([2, 0, 3, 3])  # the right wrist cuff held on the last frame
    pred.process(fused(1, b2, np.full(NB, 3)), fused(1, c2, views))
    ex = pred.expect()
    near = ex.near

    assert ex.frame == 2
    assert near.shape == (NB + 4, 3)
    np.testing.assert_allclose(near[[LH, RH]], 2 * b2[[LH, RH]] - b1[[LH, RH]])
    np.testing.assert_allclose(near[NB], 2 * c2[0] - c1[0])
    others = [i for i in range(NB + 4) if i not in (LH, RH, NB)]
    assert np.isnan(near[others]).all()  # torso, head, feet; the held wrist cuff; ankles
    # the priors are the predicted points in every view
    np.testing.assert_allclose(ex.priors, rig4.project(ex.xyz), equal_nan=True)
    assert ex.last.frame == 1


def test_prediction_holds_without_velocity_and_skips_held_points() -> None:
    xyz = np.arange(NB * 3, dtype=float).reshape(NB, 3)
    views = np.full(NB, 2)
    views[1] = 0  # the head held: not expected
    p = predict_points(fused(4, xyz, views), None)
    np.testing.assert_array_equal(p[0], xyz[0])
    assert np.isnan(p[1]).all()
    assert predict_points(None, None) is None


def test_a_dropped_frame_doubles_the_step() -> None:
    a = np.zeros((NB, 3))
    b = np.full((NB, 3), 0.1)
    views = np.full(NB, 3)
    # consecutive frames, predicting two frames ahead (the frame between was dropped)
    np.testing.assert_allclose(predict_points(fused(6, b, views), fused(5, a, views), frame=8), 0.3)
    # a gap of two frames between the fused ones, predicting the next: half the step
    np.testing.assert_allclose(predict_points(fused(7, b, views), fused(5, a, views)), 0.15)
