"""Where the offline runner sends the 3DPM's ties (FramePipeline._near, Fuse3D ``near``):
the hands' and the wrist cuffs' predictions (last position + velocity), NaN for the torso,
head, feet and ankle cuffs, and for a point held on the last frame."""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.runtime.offline import FramePipeline
from blobmocap.types import Blobs3D

LH, RH = BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]
NB = len(BLOBS)


def fused(frame: int, xyz: np.ndarray, views: np.ndarray) -> Blobs3D:
    return Blobs3D(frame, frame * 33_333, xyz, views, views == 0)


def test_near_is_the_hands_and_wrist_cuffs_predictions() -> None:
    pipe = FramePipeline.__new__(FramePipeline)  # only the state _near reads
    pipe.prev = pipe.prev2 = pipe.prev_cuffs = pipe.prev2_cuffs = None
    assert pipe._near(pipe._prediction()) is None  # the first frame: nothing expected

    rng = np.random.default_rng(0)
    b1, b2 = rng.normal(size=(NB, 3)), rng.normal(size=(NB, 3))
    c1, c2 = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
    pipe.prev2, pipe.prev = fused(0, b1, np.full(NB, 3)), fused(1, b2, np.full(NB, 3))
    views = np.array([2, 0, 3, 3])  # the right wrist cuff held on the last frame
    pipe.prev2_cuffs, pipe.prev_cuffs = fused(0, c1, np.full(4, 2)), fused(1, c2, views)
    near = pipe._near(pipe._prediction())

    assert near.shape == (NB + 4, 3)
    np.testing.assert_allclose(near[[LH, RH]], 2 * b2[[LH, RH]] - b1[[LH, RH]])
    np.testing.assert_allclose(near[NB], 2 * c2[0] - c1[0])
    others = [i for i in range(NB + 4) if i not in (LH, RH, NB)]
    assert np.isnan(near[others]).all()  # torso, head, feet; the held wrist cuff; ankles
