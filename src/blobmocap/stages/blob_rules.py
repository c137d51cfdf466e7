"""The blob rules after the 3DPM (METHOD.md §4: "hold the previous position" when a blob
has fewer than two rays, made specific for hands and feet that merge).

Two rules move a blob the fusion could not see, for the outputs only (the predictions
follow the fusion's own state, stages/predict.py):

* hands held together are one skin region in every view: a lost hand within reach of
  the seen one is reported there (``associate.merge_lost_hand``, flag ``merged3d:<hand>``);
* a foot lost in a merge with the other walks on inside it: it is reported where the
  merge says it is (``associate.SplitMergedFeet``, flag ``mergedfeet:<foot>``);
* a hand held at the face (a boxing guard, a phone call) is skin against skin: in every
  view it joins the head's region and is lost. It is reported against the face, moving
  with the head (:class:`HandAtFace`, flag ``at_face:<hand>``), not held where it was
  last seen apart while the head moves on.

The association's own rule for skin at the head (``associate.clear_of_head``) runs before
the fusion, in the association's node of the graph.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.types import Blobs3D

_HEAD, _LH, _RH = BLOB_INDEX["head"], BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]
#: A hand last seen this near the head's centre and then lost has gone into the head's
#: skin region (m, 1.70 m subject): the head's radius (0.105 m in the studio body) plus a
#: hand's length (0.11 m), rounded: a hand touching the head anywhere, or about to.
AT_FACE_LOST_M: Final[float] = 0.20
#: Where such a hand is reported: against the face, its centre this far from the head's
#: (m, 1.70 m subject): the head's radius (0.105) and the hand's half thickness (0.037).
FACE_TOUCH_M: Final[float] = 0.142


class HandAtFace:
    """A hand lost at the face is reported against it, moving with the head.

    When a hand's fused point is within ``lost_m`` of the head blob and on the next frame
    the hand has no ray, the hand went into the head's region (skin on skin: no view
    tells them apart, the 2DPM's split needs a region larger than both). It is reported
    at its last offset from the head, shortened to ``touch_m`` (the hand rests on the
    face; it was lost on its way there), and carried with the head while it stays lost
    (``views`` 0, ``held``; flag ``at_face:<hand>``). Before, Fuse3D held it where it was
    last seen apart, which the head leaves when the subject moves (a boxer's guard).
    Outputs only; the tracking state is not affected. One instance per session, frames
    in order."""

    def __init__(self, height_m: float = 1.70, lost_m: float = AT_FACE_LOST_M, touch_m: float = FACE_TOUCH_M) -> None:
        scale = height_m / 1.70
        self.lost_m, self.touch_m = lost_m * scale, touch_m * scale
        self._offset: dict[int, np.ndarray | None] = {_LH: None, _RH: None}

    def process(self, blobs: Blobs3D) -> tuple[Blobs3D, tuple[str, ...]]:
        head = blobs.xyz[_HEAD]
        out, flags = None, []
        for hand in (_LH, _RH):
            if blobs.views[hand] > 0:
                off = blobs.xyz[hand] - head
                near = np.all(np.isfinite(off)) and float(np.linalg.norm(off)) < self.lost_m
                self._offset[hand] = off if near else None
                continue
            off = self._offset[hand]
            if off is None or not np.all(np.isfinite(head)):
                continue
            n = float(np.linalg.norm(off))
            if n > self.touch_m:
                off = off * (self.touch_m / n)
            if out is None:
                out = blobs.xyz.copy()
            out[hand] = head + off
            flags.append(f"at_face:{BLOBS[hand]}")
        if out is None:
            return blobs, ()
        return Blobs3D(blobs.frame, blobs.t_us, out, blobs.views, blobs.held), tuple(flags)


class BlobRules:
    """``open(height_m)``, ``process(blobs) -> (blobs, flags)``, ``close()``; stateful (the
    feet's rule remembers the last frames): one instance per session, frames in order."""

    def open(self, height_m: float) -> "BlobRules":
        """height_m: the subject's stature (the rules' distances scale with it; their
        speeds are measured from the frames' capture times, so no frame rate is needed)."""
        from blobmocap.stages.associate import SplitMergedFeet  # noqa: PLC0415

        self.height_m = height_m
        self._split_feet = SplitMergedFeet(height_m)
        self._at_face = HandAtFace(height_m)
        return self

    def close(self) -> None:
        pass

    def process(self, blobs: Blobs3D) -> tuple[Blobs3D, tuple[str, ...]]:
        from blobmocap.stages.associate import merge_lost_hand  # noqa: PLC0415

        blobs, hands = merge_lost_hand(blobs, self.height_m)
        if not hands:  # a hand merged with the other is where that one is
            blobs, hands = self._at_face.process(blobs)
        else:
            self._at_face.process(blobs)  # keeps its state: the offsets of the seen hands
        blobs, feet = self._split_feet.process(blobs)
        return blobs, hands + feet
