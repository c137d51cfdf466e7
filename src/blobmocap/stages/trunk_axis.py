"""The trunk's axis from the shirt's silhouette in the views: a measurement of how the
trunk itself leans, apart from the head (issue 3 item 5: the body axis; METHOD.md §5.3
takes the body axis from the torso and head blobs). **[our choice]**

The body axis of §5.3 runs from the torso blob to the head blob. How far the head sits
forward of the trunk's line differs between people and postures, so the pose stage tilts
that direction back by the head's lean measured over the session, assuming the trunk
upright on average (``PoseConfig.neck = "lean"``). That assumption breaks where the head
moves on its own: a subject who walks with the head upright and then thrusts it forward
30-45° from the neck (CMU 131_02) would be given a trunk leaning back by as much for the
first part. The head blob cannot tell a head thrust from a trunk lean; the shirt can: in
a lean the shirt's silhouette tilts with the head, in a head thrust it does not.

Per view, :func:`trunk_axis` takes the shirt pixels inside the view's foreground
rectangle, opens them with a disc of ``open_frac`` x the rectangle's height (the sleeves
and other thin parts go, the trunk stays), keeps the largest region, and takes its long
axis (second moments). That image line and the camera centre span a plane that contains
the 3-D axis; the planes of the views, weighted by how elongated each view's region is
(a trunk seen end-on or a round blob says nothing about a direction), meet in the axis:
the least-squares direction perpendicular to all their normals.

The silhouette is biased by the arms (raised arms lengthen the shirt's region upwards,
arms hanging in front of the trunk thicken it) by several degrees, and the shirt's hem
and collar are the clothes', not the body's. So the pose stage uses only lasting changes
of the head's lean against this axis (``PoseConfig.lean_window_frames``,
``lean_deadband_rad``), never its absolute value.

Pure and per frame; NaN where fewer than two views give an elongated region, or where
the planes do not fix a direction within 60° of vertical.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from blobmocap.colour import ColourLUT
from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera

__all__ = ["trunk_axis", "view_axis"]

_SHIRT = COLOR_CLASSES.index("shirt")
#: the opening's disc, as a fraction of the foreground rectangle's height (about the
#: stature: 8 cm across at 1.70 m; the upper arms are 10 cm thick, the trunk 30 or more)
OPEN_FRAC = 0.05
#: a view's region needs this many pixels (of every 2nd) after the opening to give a direction
MIN_PIXELS = 50
#: the 3-D axis must lie within this angle of vertical (rad)
MAX_TILT_RAD = math.radians(60.0)


def view_axis(
    image: np.ndarray, rect: tuple[int, int, int, int], lut: ColourLUT, open_frac: float = OPEN_FRAC
) -> tuple[float, float, float, float, float] | None:
    """The shirt region's centroid and long axis in one view, or None.

    image : (H, W, 3) uint8 BGR.  rect : (x0, y0, x1, y1) px, the foreground rectangle
    (x1, y1 exclusive).  Returns ``(u, v, du, dv, elongation)``: the centroid in full-image
    px, the unit long axis, and the square root of the second moments' eigenvalue ratio
    (1 for a round region).
    """
    x0, y0, x1, y1 = (int(c) for c in rect)
    h, w = image.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 - x0 < 4 or y1 - y0 < 4:
        return None
    # every 2nd pixel: a direction needs no more, and it is a quarter of the work
    shirt = (lut.identify(image[y0:y1:2, x0:x1:2]) == _SHIRT).astype(np.uint8)
    k = max(3, int(round(open_frac * (y1 - y0) / 2)) | 1)
    shirt = cv2.morphologyEx(shirt, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(shirt, connectivity=8)
    if n < 2:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[best, cv2.CC_STAT_AREA] < MIN_PIXELS:
        return None
    m = cv2.moments((labels == best).astype(np.uint8), binaryImage=True)
    cov = np.array([[m["mu20"], m["mu11"]], [m["mu11"], m["mu02"]]]) / m["m00"]
    eigenvalues, vectors = np.linalg.eigh(cov)  # ascending: the long axis is the last
    du, dv = float(vectors[0, 1]), float(vectors[1, 1])
    elongation = math.sqrt(eigenvalues[1] / max(eigenvalues[0], 1e-9))
    # (the subsampled grid's px back to full-image px: x = x0 + 2 i)
    return x0 + 2.0 * m["m10"] / m["m00"], y0 + 2.0 * m["m01"] / m["m00"], du, dv, elongation


def trunk_axis(
    images: list, cameras: list[Camera], lut: ColourLUT, rects: list, open_frac: float = OPEN_FRAC
) -> np.ndarray:
    """The trunk's 3-D axis (3,) unit, pointing up, from the views' shirt regions; NaN if
    not measured.

    images : one (H, W, 3) uint8 BGR image per camera (None = no frame).
    cameras : the rig's cameras, in the same order.  lut : the session's colour table.
    rects : per camera the foreground rectangle (x0, y0, x1, y1) px full image, or None.
    """
    normals = []
    for cam, image, rect in zip(cameras, images, rects, strict=True):
        if image is None or rect is None:
            continue
        found = view_axis(image, rect, lut, open_frac)
        if found is None:
            continue
        u, v, du, dv, elongation = found
        weight = elongation - 1.0
        if not weight > 0:
            continue
        _, rays = cam.rays(np.array([[u, v], [u + 20.0 * du, v + 20.0 * dv]]))
        normal = np.cross(rays[0], rays[1])
        length = float(np.linalg.norm(normal))
        if not length > 0:
            continue
        normals.append(normal * (weight / length))
    if len(normals) < 2:
        return np.full(3, np.nan)
    axis = np.linalg.svd(np.array(normals))[2][-1]  # the direction nearest every plane
    if axis[2] < 0:
        axis = -axis
    if axis[2] < math.cos(MAX_TILT_RAD):
        return np.full(3, np.nan)
    return axis
