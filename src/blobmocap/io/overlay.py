"""The overlay picture of one view, like the seed's Fig. 2: crosses on the blobs labelled
T, H, LH, RH, LF, RF, the foreground rectangle, and the fitted skeleton."""

from __future__ import annotations

import cv2
import numpy as np

from blobmocap.conventions import BLOB_LABELS, BLOBS, JOINTS
from blobmocap.types import Blobs2D

_COLOURS = {
    "torso": (255, 255, 255),
    "head": (0, 0, 255),
    "left_hand": (0, 255, 0),
    "right_hand": (255, 0, 0),
    "left_foot": (0, 255, 255),
    "right_foot": (255, 0, 255),
}


def draw_overlay(image: np.ndarray, rect, blobs: Blobs2D, joints_uv: np.ndarray | None = None) -> np.ndarray:
    """image (H, W, 3) uint8 BGR; rect (x0, y0, x1, y1) px or None; blobs: the view's
    Blobs2D; joints_uv (J, 2) px of conventions.JOINTS or None. Returns a new image."""
    from blobmocap.body.model import PARTS  # noqa: PLC0415

    pic = image.copy()
    if rect is not None:
        x0, y0, x1, y1 = rect
        cv2.rectangle(pic, (x0, y0), (x1, y1), (200, 200, 200), 1)
    if joints_uv is not None:
        for _, _, a, b in PARTS:
            pa, pb = joints_uv[JOINTS.index(a)], joints_uv[JOINTS.index(b)]
            if np.all(np.isfinite(pa)) and np.all(np.isfinite(pb)):
                cv2.line(pic, tuple(int(x) for x in pa), tuple(int(x) for x in pb), (0, 200, 255), 1, cv2.LINE_AA)
    for i, name in enumerate(BLOBS):
        u, v = blobs.uv[i]
        if np.isfinite(u):
            col = _COLOURS[name]
            cv2.drawMarker(pic, (int(round(u)), int(round(v))), col, cv2.MARKER_CROSS, 14, 2)
            cv2.putText(pic, BLOB_LABELS[name], (int(u) + 6, int(v) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    return pic
