"""The blob rules after the 3DPM (METHOD.md §4: "hold the previous position" when a blob
has fewer than two rays, made specific for hands and feet that merge).

Two rules move a blob the fusion could not see, for the outputs only (the predictions
follow the fusion's own state, stages/predict.py):

* hands held together are one skin region in every view: a lost hand within reach of
  the seen one is reported there (``associate.merge_lost_hand``, flag ``merged3d:<hand>``);
* a foot lost in a merge with the other walks on inside it: it is reported where the
  merge says it is (``associate.SplitMergedFeet``, flag ``mergedfeet:<foot>``).

The association's own rule for skin at the head (``associate.clear_of_head``) runs before
the fusion, in the association's node of the graph.
"""

from __future__ import annotations

from blobmocap.types import Blobs3D


class BlobRules:
    """``open(height_m)``, ``process(blobs) -> (blobs, flags)``, ``close()``; stateful (the
    feet's rule remembers the last frames): one instance per session, frames in order."""

    def open(self, height_m: float) -> "BlobRules":
        """height_m: the subject's stature (the rules' distances scale with it; their
        speeds are measured from the frames' capture times, so no frame rate is needed)."""
        from blobmocap.stages.associate import SplitMergedFeet  # noqa: PLC0415

        self.height_m = height_m
        self._split_feet = SplitMergedFeet(height_m)
        return self

    def close(self) -> None:
        pass

    def process(self, blobs: Blobs3D) -> tuple[Blobs3D, tuple[str, ...]]:
        from blobmocap.stages.associate import merge_lost_hand  # noqa: PLC0415

        blobs, hands = merge_lost_hand(blobs, self.height_m)
        blobs, feet = self._split_feet.process(blobs)
        return blobs, hands + feet
