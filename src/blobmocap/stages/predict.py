"""Where the blobs are expected next (METHOD.md §4.1: the 3DPM's predicted positions,
sent back to every 2DPM as the centres of their searches).

The prediction is the last fused position plus the velocity of the last two fused
frames, carried forward by the frames between (a live stream that dropped a frame still
predicts the right distance). It follows the fusion's own state, before the blob rules
(stages/blob_rules.py) that move a lost hand or foot for the outputs only.

From it, every frame gets an :class:`~blobmocap.types.Expectation`: the points, their
pixels in every view (the 2DPM's priors), and where the fusion's ties go (``near``).
"""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.types import Blobs3D, Expectation

#: The blobs whose fusion ties go to their prediction (Fuse3D ``near``), and the wrist cuffs
#: (track2d.CUFFS: left_wrist, right_wrist first).
_HANDS = [BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]]
_WRISTS = slice(0, 2)


def predict_points(prev: Blobs3D | None, prev2: Blobs3D | None, frame: int | None = None) -> np.ndarray | None:
    """(N, 3) points expected on ``frame`` (default: the one after ``prev``) from the last
    two fused frames: the last position plus the velocity where both were fused, the last
    position where only it was, NaN where it was held; None before the first frame.

    The velocity is per frame of the sequence numbers, so consecutive frames add exactly
    ``prev - prev2`` and a dropped frame doubles the step.
    """
    if prev is None:
        return None
    xyz = prev.xyz.copy()
    if prev2 is not None and prev.frame > prev2.frame:
        ahead = 1 if frame is None else frame - prev.frame
        vel = prev.xyz - prev2.xyz
        gap = prev.frame - prev2.frame
        if gap != 1 or ahead != 1:
            vel = vel * (ahead / gap)
        xyz = np.where(np.isfinite(vel) & (prev2.views[:, None] > 0), xyz + vel, xyz)
    xyz[prev.views == 0] = np.nan
    return xyz


class Predict:
    """The 3DPM's expectation for the next frame: ``process(fused blobs, fused cuffs)``
    after each frame's fusion, :meth:`expect` before the next one.

    Why ``near`` holds only the hands and the wrist cuffs: with four cameras two disjoint
    pairs of views can each agree: one hand before the other on the line of sight in two
    views makes one skin region there (and one sleeve ring), whose two rays meet 30 cm off
    both hands; the hands' ties go to the pair nearer where they are expected. Not the
    feet: at crossing steps a foot's prediction carries it into the other foot's views
    (docs and figures: README "How it works", Fuse3D's tie-break).
    """

    def open(self, rig) -> "Predict":
        """rig : calib.rig.Rig, the cameras the priors are projected into."""
        self.rig = rig
        self._blobs: list[Blobs3D] = []  # the last two fused frames, oldest first
        self._cuffs: list[Blobs3D] = []
        return self

    def close(self) -> None:
        self._blobs, self._cuffs = [], []

    def process(self, blobs: Blobs3D, cuffs: Blobs3D) -> None:
        """Take one frame's fused blobs (B points) and cuff points (4), in time order."""
        self._blobs = [*self._blobs[-1:], blobs]
        self._cuffs = [*self._cuffs[-1:], cuffs]

    def _last_two(self, kept: list[Blobs3D]) -> tuple[Blobs3D | None, Blobs3D | None]:
        if not kept:
            return None, None
        return kept[-1], (kept[-2] if len(kept) > 1 else None)

    def expect(self, frame: int | None = None) -> Expectation:
        """The expectation for ``frame`` (default: the one after the last fused frame)."""
        prev, prev2 = self._last_two(self._blobs)
        if frame is None:
            frame = 0 if prev is None else prev.frame + 1
        pred = predict_points(prev, prev2, frame)
        cuffs = predict_points(*self._last_two(self._cuffs), frame)
        near = None
        if pred is not None or cuffs is not None:
            nb = len(BLOBS)
            near = np.full((nb + 4, 3), np.nan)
            if pred is not None:
                near[_HANDS] = pred[_HANDS]
            if cuffs is not None:
                near[nb : nb + 2] = cuffs[_WRISTS]
        priors = None if pred is None else self.rig.project(pred)
        return Expectation(frame, pred, near, priors, prev)
