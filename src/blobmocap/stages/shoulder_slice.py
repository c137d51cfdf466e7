"""The shirt's width at shoulder level in each view: a measurement of the subject's
shoulder breadth (issue 3 item 5: the subject's dimensions estimated from the data;
METHOD.md §5.2 takes link lengths from a height or the data). **[our choice]**

Skeletons differ most across the shoulders: the shoulder joints of real mocap subjects
of the same stature lie 10 to 18 cm from the midline, and the wrists' reach
(``pose.fit_reach_sphere``) cannot tell a narrow subject whose hanging arms splay out
from a broad one whose arms hang straight. The images can: just below the shoulder
joints the upper arms leave the trunk, so the shirt's silhouette there spans the
shoulder breadth plus the two upper arms' thickness.

Per frame and per view, :func:`shoulder_slice` takes the point Q above the torso blob at
``SLICE_BELOW_HEAD`` x stature below the head blob (the shoulder joints lie 0.12-0.13 x
stature below the head centre in the CMU and Bandai skeletons of shared/data; a slice a
few cm lower cuts the upper arms rather than the shoulders' round tops), finds the run of
shirt pixels through Q's projection on that image row (one row of the full image through
the colour look-up table: cheap), and reports its width in metres at Q's depth together
with the world direction of the image row. The pose stage
(:meth:`~blobmocap.stages.pose.PoseStage.calibrate`) turns the widths of frames whose arms
hang into the shoulder breadth: seen from a direction at angle θ to the body's lateral
axis, a cross-section of width W and depth D spans about W |cos θ| + D |sin θ|.

Pure and per frame; NaN where the row does not show a run of shirt through Q (no head or
torso blob, Q outside the image or not on the shirt, the run cut by the image border).
"""

from __future__ import annotations

import math

import numpy as np

from blobmocap.colour import ColourLUT
from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera

__all__ = ["BRIDGE_M", "SLICE_BELOW_HEAD", "shoulder_slice"]

#: The slice's depth below the head blob, as a fraction of the stature.
SLICE_BELOW_HEAD = 0.16
#: m, the widest gap in the run of shirt pixels that is taken as a seam within the shirt
#: and bridged: where an upper arm lies over the trunk in a view, the shading at its
#: contour leaves a pixel or two that the colour table does not call shirt, and the run
#: stopped there, counting the arm out (docs/accuracy-notes.md, "The shoulder slices'
#: seams"). A real gap between a hanging arm and the trunk is left open when wider.
BRIDGE_M = 0.02
_SHIRT = COLOR_CLASSES.index("shirt")


def _bridge(shirt: np.ndarray, max_px: float) -> np.ndarray:
    """``shirt`` (W,) bool with every run of False no wider than ``max_px`` between two
    shirt pixels set True."""
    if not max_px >= 1:
        return shirt
    edges = np.flatnonzero(np.diff(shirt.astype(np.int8)))
    out = shirt.copy()
    # a gap starts after a shirt pixel (edge e: shirt[e] and not shirt[e + 1]) and ends
    # before the next shirt pixel
    for e0, e1 in zip(edges[:-1], edges[1:]):
        if shirt[e0] and not shirt[e0 + 1] and e1 - e0 <= max_px:
            out[e0 + 1 : e1 + 1] = True
    return out


def shoulder_slice(
    images: list,
    cameras: list[Camera],
    lut: ColourLUT,
    head: np.ndarray,
    torso: np.ndarray,
    stature_m: float,
    bridge_m: float = BRIDGE_M,
) -> np.ndarray:
    """The shirt's width through the shoulder-level point Q in each view.

    images : one (H, W, 3) uint8 BGR image per camera (None = no frame).
    cameras : the rig's cameras, in the same order.  lut : the session's colour table.
    head, torso : (3,) m world, this frame's head and torso blobs (NaN = unknown).
    stature_m : m, the subject's height.
    bridge_m : m at Q's depth, gaps in the row's shirt no wider than this are taken as
        shirt (seams of shading where an arm's contour lies over the trunk).
    Returns (V, 4) float64 rows ``(ex, ey, width_m, z_m)``: the unit horizontal world
    direction of the view's image rows, the run's width in metres at Q's depth and Q's
    height (the slice's z); NaN rows where there is no measurement.
    """
    out = np.full((len(cameras), 4), np.nan)
    head = np.asarray(head, dtype=np.float64)
    torso = np.asarray(torso, dtype=np.float64)
    if not (np.all(np.isfinite(head)) and np.all(np.isfinite(torso))):
        return out
    q = np.array([torso[0], torso[1], head[2] - SLICE_BELOW_HEAD * stature_m])
    for v, (cam, image) in enumerate(zip(cameras, images, strict=True)):
        if image is None:
            continue
        uv = cam.project(q[None])[0]
        if not np.all(np.isfinite(uv)):
            continue
        col, row = int(round(uv[0])), int(round(uv[1]))
        h, w = image.shape[:2]
        if not (0 <= row < h and 0 <= col < w):
            continue
        shirt = lut.identify(image[row : row + 1])[0] == _SHIRT
        if not shirt[col]:
            continue
        depth = float(cam.to_cam(q[None])[0, 2])
        if not depth > 0:
            continue
        shirt = _bridge(shirt, bridge_m * float(cam.K[0, 0]) / depth)
        gaps_left = np.flatnonzero(~shirt[:col])
        gaps_right = np.flatnonzero(~shirt[col:])
        if gaps_left.size == 0 or gaps_right.size == 0:
            continue  # the run reaches the image border: its width is unknown
        first, last = gaps_left[-1] + 1, col + gaps_right[0] - 1
        # the image row's direction in the world, made horizontal
        ex, ey = float(cam.R[0, 0]), float(cam.R[0, 1])
        n = math.hypot(ex, ey)
        if not n > 1e-6:
            continue  # a camera looking straight down: its rows have no horizontal direction
        out[v] = (ex / n, ey / n, (last - first + 1) * depth / float(cam.K[0, 0]), q[2])
    return out
