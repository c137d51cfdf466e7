"""How far each hand's skin reaches beyond its blob: where the hand blob sits on the hand
(issue 14: measure the person). **[our choice]**

The pose stage puts the wrist ``hand_blob_m`` behind the hand blob, along the forearm
(METHOD.md §5.2: the blob is rigid with link 2). The blob is the centroid of the skin
region, which is the hand and whatever of the forearm the sleeve leaves bare, and of a
palm wider than the fingers: on the randomised draws it lies 2-8.5 cm beyond the wrist,
where half the hand's length (the prior) is 8-10 cm, so every wrist came out 3-5 cm up
the forearm. The region's far end is steadier: it is the fingertips, one hand's length
beyond the wrist, whatever the sleeve and the hand's shape.

Per hand and view, :func:`hand_reach` takes the skin pixels of the component that holds
the blob's projection, inside a crop round it, and their farthest extent along the
projected direction cuff → blob (the forearm's, continued by the hand); that extent, in
metres along the 3-D line through the blob, is the reach. Views that see the line end-on,
whose component is larger than a hand could be (the face or the other hand merged with
it) or reaches the crop's edge, give none; the reach is the median of the rest.

Pure and per frame; the pose stage measures ``hand_blob_m`` from the session's reaches
(``PoseStage.calibrate(..., hand_reach)``).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from blobmocap.colour import ColourLUT
from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera

__all__ = ["hand_reach"]

_SKIN = COLOR_CLASSES.index("skin")
#: m, the crop's half size round the blob: beyond any hand's reach from its centroid
CROP_M = 0.3
#: a view whose projected cuff -> blob line is shorter than this fraction of its true
#: length sees it too end-on to measure along it
MIN_FORESHORTENING = 0.5
#: m², a component larger than this is not one hand (a hand is about 0.19 x 0.09 m seen
#: flat; with the bare forearm and a large adult's hand, under 0.035)
MAX_AREA_M2 = 0.045


def _view_reach(cam: Camera, image: np.ndarray, lut: ColourLUT, blob: np.ndarray, direction: np.ndarray) -> float:
    """The reach (m) seen in one view, or NaN."""
    uv = cam.project(np.stack([blob, blob + 0.1 * direction]))
    if not np.all(np.isfinite(uv)):
        return math.nan
    z = float(cam.to_cam(blob[None, :])[0, 2])
    px_per_m = float(cam.K[0, 0]) / z
    line = (uv[1] - uv[0]) / 0.1  # px per m along the 3-D line, and its image direction
    along_px_per_m = float(np.linalg.norm(line))
    if along_px_per_m < MIN_FORESHORTENING * px_per_m:
        return math.nan
    d = line / along_px_per_m
    half = int(math.ceil(CROP_M * px_per_m))
    h, w = image.shape[:2]
    cx, cy = int(round(uv[0, 0])), int(round(uv[0, 1]))
    x0, y0, x1, y1 = cx - half, cy - half, cx + half + 1, cy + half + 1
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        return math.nan  # the crop leaves the image: the reach may be cut off
    skin = (lut.identify(image[y0:y1, x0:x1]) == _SKIN).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(skin, connectivity=8)
    label = int(labels[cy - y0, cx - x0])
    if label == 0:
        return math.nan  # the centroid off the skin (a bent hand's centroid may be): no component
    area_m2 = stats[label, cv2.CC_STAT_AREA] / px_per_m**2
    bx, by, bw, bh = (int(stats[label, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                       cv2.CC_STAT_HEIGHT))
    if area_m2 > MAX_AREA_M2 or bx == 0 or by == 0 or bx + bw == skin.shape[1] or by + bh == skin.shape[0]:
        return math.nan
    ys, xs = np.nonzero(labels == label)
    along = (xs + x0 - uv[0, 0]) * d[0] + (ys + y0 - uv[0, 1]) * d[1]
    return float(along.max() + 0.5) / along_px_per_m


def hand_reach(images: list, cameras: list[Camera], lut: ColourLUT, blobs: np.ndarray, cuffs: np.ndarray) -> np.ndarray:
    """Per hand how far its skin reaches beyond its blob along cuff → blob (m).

    images : one (H, W, 3) uint8 BGR image per camera (None = no frame).
    cameras : the rig's cameras, in the same order.  lut : the session's colour table.
    blobs : (2, 3) m world, the left and right hand blobs; cuffs : (2, 3) m, the wrist
        cuffs (NaN rows = not seen).
    Returns (2,) m, NaN where a blob or cuff is missing or no view measures it.
    """
    out = np.full(2, np.nan)
    blobs = np.asarray(blobs, dtype=np.float64).reshape(2, 3)
    cuffs = np.asarray(cuffs, dtype=np.float64).reshape(2, 3)
    for k in range(2):
        b, c = blobs[k], cuffs[k]
        if not (np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
            continue
        v = b - c
        n = float(np.linalg.norm(v))
        if n < 1e-3:
            continue
        found = [_view_reach(cam, img, lut, b, v / n) for cam, img in zip(cameras, images, strict=True)
                 if img is not None]
        found = [f for f in found if math.isfinite(f)]
        if found:
            out[k] = float(np.median(found))
    return out
