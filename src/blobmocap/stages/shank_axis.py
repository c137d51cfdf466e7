"""The shanks' directions from the trousers in the views: a measurement of the knees
(issue 14: measure the person). **[our choice]**

The six blobs of METHOD.md §5 leave each knee to the IK: on the circle that the hip, the
ankle and the two link lengths allow, at the swivel the characteristic angle predicts
(§5.2). How far a knee bends out of the hip → ankle line then follows from the gap
between that line's length and the leg's: a leg 2 cm too short for a hip 2 cm too high
is drawn straight where the real one is bent by 40°, and the knee lands 10-13 cm off.
The trousers show the shank itself: from the ankle's cuff point (the hem's centroid,
``Track2D``'s cuff) the lower leg runs as a tube of the trousers' colour towards the knee.

Per leg, :func:`shank_axis` searches the 3-D direction ``u`` from the cuff point ``C``
whose segment ``C + s u`` (s from ``START_M`` to ``length_m``) runs along the middle of
the trouser regions in every view: each view scores a sample point by its distance to
the region's edge (a distance transform of the trouser mask, capped at the tube's
expected radius in that view's pixels), so the score peaks where the projected segment
follows the tube's medial line, which is the projected shank axis. Summed over views the
two legs' tubes, which overlap in some views, part again; a view where the segment
leaves the image or the other leg hides this one only lowers every direction alike. The
search is coarse to fine over a cap round a guess direction (the knee as last solved, or
straight up).

Pure and per frame; the pose stage measures the leg/trunk split and the knees' swivel
from these directions (:mod:`blobmocap.stages.pose`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from blobmocap.colour import ColourLUT
from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera

__all__ = ["SHANK_COLUMNS", "shank_axis", "cap_directions"]

_TROUSERS = COLOR_CLASSES.index("trousers")
#: m, the first sample's distance from the cuff point (the hem's own ring is ragged)
START_M = 0.04
#: samples along the segment
N_SAMPLES = 8
#: m, a point's distance from the trousers' edge where its score saturates: about a
#: trouser leg's radius (the studio's: 4-8 cm), so that the score rises to the medial
#: line of one leg but not further into the wider region of two legs side by side
TUBE_RADIUS_M = 0.06
#: rad, the search cap round straight up, and round a guess (the last frame's shank: a
#: swinging shank turns by up to 20 degrees a frame at 30 frames/s), and the coarse and
#: fine grid steps
CAP_RAD = math.radians(60.0)
GUESS_CAP_RAD = math.radians(30.0)
COARSE_RAD = math.radians(6.0)
FINE_RAD = math.radians(1.5)
#: a direction counts when its score is at least this fraction of the best possible
#: (every sample of every view on the medial line): the rest says the segment is not on
#: a trouser tube in most views
MIN_SCORE = 0.2
#: csv columns of output/shank_axis.csv
SHANK_COLUMNS = ("frame", "leg", "ux", "uy", "uz", "score")


def _basis(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit ``g`` and to each other."""
    a = np.array([1.0, 0.0, 0.0]) if abs(g[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(g, a)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(g, e1)


def cap_directions(g: np.ndarray, cap: float, step: float) -> np.ndarray:
    """(N, 3) unit directions within ``cap`` rad of the unit ``g``, about ``step`` rad
    apart (rings of constant angle from ``g``), ``g`` first."""
    e1, e2 = _basis(g)
    out = [g]
    for k in range(1, int(cap / step) + 1):
        theta = k * step
        n = max(6, int(round(2.0 * math.pi * math.sin(theta) / step)))
        phi = np.arange(n) * (2.0 * math.pi / n)
        ring = (math.cos(theta) * g[None, :] + math.sin(theta) * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2))
        out.extend(ring)
    return np.array(out)


class _View:
    """One camera's trouser mask round the feet, as a capped distance to its edge."""

    def __init__(self, cam: Camera, image: np.ndarray, lut: ColourLUT, centre: np.ndarray, reach_m: float):
        self.cam = cam
        self.ok = False
        uv = cam.project(centre[None, :])[0]
        if not np.all(np.isfinite(uv)):
            return
        z = float(cam.to_cam(centre[None, :])[0, 2])
        px_per_m = float(cam.K[0, 0]) / z
        half = int(math.ceil(reach_m * px_per_m)) + 2
        h, w = image.shape[:2]
        x0, y0 = max(int(uv[0]) - half, 0), max(int(uv[1]) - half, 0)
        x1, y1 = min(int(uv[0]) + half + 1, w), min(int(uv[1]) + half + 1, h)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return
        mask = (lut.identify(image[y0:y1, x0:x1]) == _TROUSERS).astype(np.uint8)
        if not mask.any():
            return
        radius_px = max(TUBE_RADIUS_M * px_per_m, 1.0)
        dist = cv2.distanceTransform(mask, cv2.DIST_L2, 3)
        self.score = np.minimum(dist / radius_px, 1.0).astype(np.float32)
        self.x0, self.y0 = x0, y0
        self.ok = True

    def sample(self, points: np.ndarray) -> np.ndarray:
        """(N,) scores of world points (0 outside the crop)."""
        uv = self.cam.project(points)
        good = np.all(np.isfinite(uv), axis=1)
        uv = np.where(good[:, None], uv, -1e6)  # behind the camera: outside the crop
        x = np.round(uv[:, 0]).astype(np.int64) - self.x0
        y = np.round(uv[:, 1]).astype(np.int64) - self.y0
        h, w = self.score.shape
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        out = np.zeros(len(points), dtype=np.float64)
        out[inside] = self.score[y[inside], x[inside]]
        return out


def _scores(views: list, cuff: np.ndarray, dirs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(N,) mean score over views and samples of each direction's segment."""
    pts = (cuff[None, None, :] + s[None, :, None] * dirs[:, None, :]).reshape(-1, 3)
    total = np.zeros(len(pts))
    for v in views:
        total += v.sample(pts)
    return (total / len(views)).reshape(len(dirs), len(s)).mean(axis=1)


def shank_axis(
    images: list,
    cameras: list[Camera],
    lut: ColourLUT,
    cuffs: np.ndarray,
    guesses: np.ndarray,
    length_m: float,
) -> np.ndarray:
    """Per leg the shank's direction from its ankle cuff towards the knee.

    images : one (H, W, 3) uint8 BGR image per camera (None = no frame).
    cameras : the rig's cameras, in the same order.  lut : the session's colour table.
    cuffs : (2, 3) m world, the left and right ankle cuff points (NaN row = not seen).
    guesses : (2, 3) unit directions to search round, within ``GUESS_CAP_RAD`` (NaN row:
        straight up, within ``CAP_RAD``; so too where nothing near the guess scores).
    length_m : m, how far up the shank to follow the trousers (below the knee).
    Returns (2, 4): per leg ``(ux, uy, uz, score)``, the unit direction and its score in
    [0, 1]; NaN where the cuff is unseen, fewer than two views see the trousers there,
    or no direction reaches ``MIN_SCORE``.
    """
    out = np.full((2, 4), np.nan)
    cuffs = np.asarray(cuffs, dtype=np.float64).reshape(2, 3)
    guesses = np.asarray(guesses, dtype=np.float64).reshape(2, 3)
    s = np.linspace(START_M, length_m, N_SAMPLES)
    for leg in range(2):
        cuff = cuffs[leg]
        if not np.all(np.isfinite(cuff)):
            continue
        views = [_View(cam, img, lut, cuff, length_m + TUBE_RADIUS_M)
                 for cam, img in zip(cameras, images, strict=True) if img is not None]
        views = [v for v in views if v.ok]
        if len(views) < 2:
            continue
        g = guesses[leg]
        searches = [(np.array([0.0, 0.0, 1.0]), CAP_RAD)]
        if np.all(np.isfinite(g)) and np.linalg.norm(g) > 0:
            searches.insert(0, (g / np.linalg.norm(g), GUESS_CAP_RAD))
        best = None
        for centre, cap in searches:
            dirs = cap_directions(centre, cap, COARSE_RAD)
            dirs = dirs[dirs[:, 2] > 0.0]  # a shank runs up from the ankle (no handstands here)
            if len(dirs) == 0:
                continue
            sc = _scores(views, cuff, dirs, s)
            best = dirs[int(np.argmax(sc))]
            if sc.max() >= MIN_SCORE:
                break
        if best is None:
            continue
        fine = cap_directions(best, 1.5 * COARSE_RAD, FINE_RAD)
        sf = _scores(views, cuff, fine, s)
        # the centre of the directions near the best score: the plateau's middle, not
        # one pixel's luck
        top = sf >= sf.max() - 0.02
        u = fine[top].mean(axis=0)
        u /= np.linalg.norm(u)
        score = float(sf.max())
        if score >= MIN_SCORE:
            out[leg] = (*u, score)
    return out
