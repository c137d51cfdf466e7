"""2DPM: 2-D colour-blob tracking in one view (METHOD.md §3, reliability §4.1).

Per frame, at the seed's internal resolution (320x240 by default):

1. background subtraction and the foreground's bounding rectangle. **[our choice]** The
   subject's shadows fall round the feet: a pixel of the upper body's colours that the
   test takes for a shadow is kept where its ray meets the floor farther than
   ``shadow_reach_m`` from the feet as predicted (a hand before a floor that dims to skin);
2. a low-resolution pass (every 2nd pixel) of colour identification in the rectangle:
   the torso (shirt) centroid and a rough body region. **[our choice]** The centroid is
   taken after a binary opening wider than a sleeve and narrower than the trunk
   (``trunk_open_px``), so raised or outstretched arms do not pull it;
3. full internal resolution: skin and sock pixels in the rectangle are grouped into the
   head / hand / foot blobs. Connected regions are matched to the blobs' predicted
   positions (the previous centroids, or a prediction handed in by the runtime, e.g.
   the last 3-D blobs projected into this view); a region claimed by two blobs (a hand
   in front of the face, feet passing) is split by k-means seeded at the predictions,
   whose criteria are colour class and distance to the predicted centroids;
4. labelling at initialisation and after a tracking failure by the seed's heuristics
   (head = skin region nearest the top of the rectangle; the subject's left hand / foot
   = the region nearer the rectangle's right side, as for a subject facing the camera).
   Views that see the subject from behind get left and right swapped by this
   heuristic; the multi-view association (stages/associate.py) fixes that in 3-D.

Tracking failure, per blob: no pixels within the search gate (lost), a jump larger
than ``max_jump_wps`` allows from the prediction, or two labels on one region that
k-means cannot separate. A failed blob is reported as NaN with reliability 0 and re-labelled by
the heuristics on the next frame it is seen.

Besides the six blobs, the stage reports *cuff points*: the centroid of the sleeve
(shirt) pixels next to each hand and of the trouser pixels next to each foot. They lie
close to the wrists and ankles and are fused in 3-D like blobs (issue 3: use what the
images show beyond the six centroids). **[our choice]** A cuff ring that wraps round
more than half of its part (``cuff_min_side``) is dropped: that is a hand in front of the
shirt or a foot before the other trouser leg, not the sleeve or the hem. **[our choice]**
Of an elongated part (a hand or foot seen side-on), only the ring's pixels beyond its
centroid along its long axis, on the sleeve's side, count (``cuff_axis_ratio``): a hand
hanging against the trunk is otherwise pulled towards the trunk's shirt.
"""

from __future__ import annotations

import math
import numbers
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS, COLOR_CLASSES
from blobmocap.geometry.rays import reliability
from blobmocap.types import Blobs2D

SKIN = COLOR_CLASSES.index("skin")
SHIRT = COLOR_CLASSES.index("shirt")
TROUSERS = COLOR_CLASSES.index("trousers")
SOCKS = COLOR_CLASSES.index("socks")

_SKIN_BLOBS = (BLOB_INDEX["head"], BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"])
_SOCK_BLOBS = (BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"])
#: Track2DConfig.shadow_reach_m keeps the upper body's colours only: the feet and the
#: lower legs stand next to their own shadows, within reach, where the rule cannot help
#: them, and the edge of a shadow on a floor that dims to their colour would pass for them.
_UNSHADED_CLASSES = (SKIN, SHIRT)
#: Cuff points, in this order; each is next to the blob of the same index in _CUFF_OF.
CUFFS: tuple[str, ...] = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
_CUFF_OF = (BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"], BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"])
_CUFF_CLASS = (SHIRT, SHIRT, TROUSERS, TROUSERS)
_LIMB_HEAD = np.array([*_SKIN_BLOBS, *_SOCK_BLOBS])


def session_fps(fps, where: str) -> float:
    """``fps`` (the session's frame rate, frames per second) as a float, checked: a finite
    real number > 0, else ValueError naming ``where``. The stages' ``open`` take it to turn
    their settings in seconds and speeds into frames and per-frame steps."""
    if isinstance(fps, bool) or not isinstance(fps, numbers.Real) or not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"{where}: fps expected the session's frame rate, a finite number > 0, got {fps!r}")
    return float(fps)


def frames_of(seconds: float, fps: float, least: int = 1) -> int:
    """A duration (s) as the nearest whole number of frames at ``fps``, at least ``least``."""
    return max(least, round(seconds * fps))


def numba_warning() -> type[Warning]:
    """numba's warning class (imported only by the numba path)."""
    from numba.core.errors import NumbaWarning  # noqa: PLC0415

    return NumbaWarning


@dataclass(frozen=True)
class Track2DConfig:
    """Settings of the 2DPM. Pixel values are at the internal resolution; the gates are
    speeds in image widths per second (``*_wps``), which :meth:`Track2D.open` turns into
    px per frame at the internal width and the session's fps (the figures in brackets:
    320 px wide, 30 fps)."""

    internal_width: int = 320  # the seed's 320x240
    n_min: int = 6  # least pixels for a blob to exist (eq. 3)
    min_region_px: int = 3  # smaller colour regions are noise
    #: search radius around a prediction, widths/s (15 px a frame; a hand moves < 10)
    gate_wps: float = 1.40625
    max_jump_wps: float = 3.75  # a larger jump from the prediction is a failure (40 px a frame)
    cuff_radius_px: float = 5.0  # ring around a hand/foot region for its cuff point
    #: A cuff ring must lie on one side of its part [our choice]: the mean resultant
    #: length of the unit vectors from the part's centroid to the ring's pixels is at
    #: least this (1: all in one direction; a half ring 2/pi = 0.64; a ring all round 0),
    #: else the cuff is dropped. A ring that wraps round more than half the part is a
    #: hand in front of the shirt, or a foot before the other trouser leg: its centroid
    #: falls on the part, not at the sleeve or trouser hem. 0 = keep every cuff.
    #: bench/accuracy.py pooled MPJPE: 0 (keep all) 5.23 cm, 0.5 5.29, 2/pi 5.09.
    cuff_min_side: float = 2.0 / math.pi
    #: A cuff ring keeps only its pixels on the sleeve's / hem's side of an elongated
    #: part [our choice]: when the part's larger second moment about its centroid exceeds
    #: the smaller by this ratio squared (the long axis over the short at least this), the
    #: ring pixels beyond the line through the centroid across its long axis, on the side
    #: the ring lies on, are kept (if two or more). A hand hanging beside the trunk has
    #: trunk shirt next to its whole length; those pixels pulled the cuff sideways, off
    #: the forearm. 0 = the whole ring.
    #: bench/accuracy.py pooled MPJPE: 0 (whole ring) 4.83 cm, 1.5 4.70 (held out 4.74, 4.73).
    cuff_axis_ratio: float = 1.5
    kmeans_iters: int = 6
    #: how fast (widths/s) the foreground rectangle may grow or move before the search
    #: window around the last one falls back to the whole frame (12 px a frame); None:
    #: always the whole frame.
    window_wps: float | None = 1.125
    #: The torso centroid's opening (§3 step 2, [our choice]): an ellipse this many px
    #: wide (at the low resolution, every 2nd internal px; odd) removes the long sleeves,
    #: narrower than it, from the shirt pixels and keeps the trunk, wider than it; raised
    #: sleeves no longer pull the centroid up and back. 0 = off (the seed's centroid).
    #: bench/accuracy.py, pooled MPJPE: off 5.58 cm, 5 px 5.24, 7 px 5.23.
    trunk_open_px: int = 7
    #: m: the subject's own shadows fall within this of the feet (contact shadows, and
    #: shadows under a room's overhead lights). Farther out, a pixel of the upper body's
    #: colours (skin, shirt: the feet and the shins are always within reach of their own
    #: shadows) that the background test takes for a shadow, a dimmed copy of the
    #: background, is the body: a hand before a floor whose tiles dim to skin [our
    #: choice]. Needs the view's floor points (``Track2D.open``'s ``floor_xy``) and a
    #: predicted foot in the view; None: a shadow anywhere.
    shadow_reach_m: float | None = 1.0
    #: "numba": the per-pixel work in compiled kernels (stages/_kernels.py); "numpy": the
    #: same decisions with numpy and OpenCV calls (the reference; the outputs are equal).
    kernel: str = "numba"


@dataclass(frozen=True)
class Tracked2D:
    """The 2DPM's full result: the six blobs plus cuff points and the bounding rect.

    blobs : Blobs2D (uv in full-resolution px).
    cuffs_uv : (4, 2) float64 px full resolution, in CUFFS order (NaN = not found).
    cuffs_count : (4,) int64 pixels (internal resolution).
    rect : (x0, y0, x1, y1) full-resolution px of the foreground (x1, y1 exclusive), or None.
    """

    blobs: Blobs2D
    cuffs_uv: np.ndarray
    cuffs_count: np.ndarray
    rect: tuple[int, int, int, int] | None
    hands: "Candidates | None" = None
    feet: "Candidates | None" = None


@dataclass(frozen=True)
class Candidates:
    """Unlabelled colour regions that may be hands (skin, minus the head) or feet (socks).

    uv : (N, 2) float64 px full resolution, region centroids.
    count : (N,) int64 pixels (internal resolution).
    cuff_uv : (N, 2) float64 px full resolution, the cuff point next to each (NaN = none).
    cuff_count : (N,) int64.
    label : (N,) int64 blob index this view's own 2-D tracking gave the region, or -1.
    """

    uv: np.ndarray
    count: np.ndarray
    cuff_uv: np.ndarray
    cuff_count: np.ndarray
    label: np.ndarray

    @staticmethod
    def empty() -> "Candidates":
        return Candidates(np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0, np.int64))


class _Part:
    """One colour region of the rectangle, or the share of one that k-means gave a blob.

    comp, label, origin : a connected-components image, the region's label in it and the
        roi px of its pixel (0, 0) (whole regions); or label -1 with ``ys``, ``xs`` (roi px)
        for a k-means share.
    box : (x0, y0, x1, y1) roi px (x1, y1 exclusive); uv : (2,) internal px centroid.
    """

    __slots__ = ("comp", "origin", "label", "box", "ys", "xs", "count", "uv", "blob", "cuff")

    def __init__(self, comp, label, box, count, uv, blob, ys=None, xs=None, origin=(0, 0)) -> None:
        self.comp, self.label, self.box, self.count, self.uv, self.blob = comp, label, box, count, uv, blob
        self.ys, self.xs = ys, xs
        self.origin = origin  # roi px of comp's pixel (0, 0)
        self.cuff = None  # (uv (2,) internal px or NaN, count), computed once when asked

    def mask(self, wx0: int, wy0: int, wx1: int, wy1: int) -> np.ndarray:
        """(wy1 - wy0, wx1 - wx0) uint8 0/1: this part's pixels in that roi window."""
        if self.ys is None:
            ox, oy = self.origin
            cy0, cx0 = max(wy0 - oy, 0), max(wx0 - ox, 0)
            sub = (self.comp[cy0 : wy1 - oy, cx0 : wx1 - ox] == self.label).view(np.uint8)
            if sub.shape == (wy1 - wy0, wx1 - wx0):
                return sub
            m = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)  # the window reaches out of comp
            m[cy0 + oy - wy0 : cy0 + oy - wy0 + sub.shape[0], cx0 + ox - wx0 : cx0 + ox - wx0 + sub.shape[1]] = sub
            return m
        m = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
        m[self.ys - wy0, self.xs - wx0] = 1
        return m


def _long_axis(a: float, c: float, b: float, ratio2: float) -> tuple[float, float]:
    """stages/_kernels.long_axis (the same floats): the long axis (vx, vy), not normalised,
    of second moments [[a, b], [b, c]], or (0, 0) unless l1 > ratio2 * l2."""
    h = 0.5 * (a + c)
    q = math.sqrt(0.25 * (a - c) * (a - c) + b * b)
    l1, l2 = h + q, max(h - q, 0.0)
    if not l1 > ratio2 * l2:
        return 0.0, 0.0
    return (l1 - c, b) if a >= c else (b, l1 - a)


def _torso_numpy(cls: np.ndarray, tr: "Track2D") -> tuple[int, float, float]:
    """§3 step 2 on roi classes ``cls``: (count, mean column, mean row) of the shirt
    pixels among every 2nd pixel, in that subsampled grid's px (after the trunk opening
    when configured)."""
    low = np.ascontiguousarray(cls[::2, ::2] == SHIRT).view(np.uint8)
    shirt = low
    if tr._trunk_kernel is not None:
        shirt = cv2.morphologyEx(low, cv2.MORPH_OPEN, tr._trunk_kernel)
        if not shirt.any():
            shirt = low
    n = cv2.countNonZero(shirt)
    if not n:
        return 0, 0.0, 0.0
    mu, mv = cv2.mean(tr._grid[: shirt.shape[0], : shirt.shape[1]], mask=shirt)[:2]
    return n, mu, mv


def _element_spans(element: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """A structuring element (an ellipse: one run of columns per row) as the column
    offsets from its centre of each row's run, (lo, hi) int64 (len(element),); an empty
    row gets lo > hi. The kernels test a row with one prefix-sum lookup."""
    r = len(element) // 2
    lo = np.ones(len(element), np.int64)
    hi = np.zeros(len(element), np.int64)
    for i, row in enumerate(element):
        on = np.flatnonzero(row)
        if on.size:
            if on.size != on[-1] - on[0] + 1:
                raise ValueError(f"{name}: expected one run of columns per row")
            lo[i], hi[i] = on[0] - r, on[-1] - r
    return lo, hi


class _NumpyPixels:
    """The pixel work of one frame's rectangle with numpy and OpenCV (the reference path).

    cls : (h, w) int8 roi classes (COLOR_CLASSES index, -1 = unknown or background).
    """

    __slots__ = ("tr", "cls", "shape", "_masks")

    def __init__(self, tr: "Track2D", cls: np.ndarray) -> None:
        self.tr, self.cls, self.shape = tr, cls, cls.shape
        self._masks: dict[int, np.ndarray] = {}

    def mask(self, klass: int) -> np.ndarray:
        m = self._masks.get(klass)
        if m is None:
            m = self._masks[klass] = self.cls == klass
        return m

    def torso(self) -> tuple[int, float, float]:
        return _torso_numpy(self.cls, self.tr)

    def components(self, klass: int):
        """The 8-connected regions of class ``klass``: (ox, oy, labels, stats, centroids)
        as cv2.connectedComponentsWithStats gives them for the box of the class's pixels at
        roi px (ox, oy) (labels and centroids in box px), or None (no such pixel).
        Labelling costs about 6 ns a pixel with statistics: label that box only."""
        u8 = self.mask(klass).view(np.uint8)
        ox, oy, bw, bh = cv2.boundingRect(u8)
        if bw == 0:
            return None
        _, comp, stats, cents = cv2.connectedComponentsWithStatsWithAlgorithm(
            u8[oy : oy + bh, ox : ox + bw], 8, cv2.CV_32S, cv2.CCL_GRANA
        )
        return ox, oy, comp, stats, cents

    def ring(self, part: _Part, klass: int, win, centre) -> tuple[int, float, float, float]:
        """(count, mean column, mean row, one-sidedness) roi px of the class-``klass``
        pixels in roi window ``win`` that the cuff element's dilation of ``part`` reaches;
        one-sidedness is the mean resultant length of the unit vectors from ``centre``
        (roi px) to those pixels (see Track2DConfig.cuff_min_side)."""
        wx0, wy0, wx1, wy1 = win
        own = part.mask(wx0, wy0, wx1, wy1)
        ring = cv2.dilate(own, self.tr._cuff_kernel)
        ring &= self.mask(klass)[wy0:wy1, wx0:wx1].view(np.uint8)
        n = cv2.countNonZero(ring)
        if n == 0:
            return 0, 0.0, 0.0, 0.0
        mu, mv = cv2.mean(self.tr._grid[wy0:wy1, wx0:wx1], mask=ring)[:2]
        ys, xs = np.nonzero(ring)  # row-major, the kernel's order
        dx, dy = (wx0 + xs) - centre[0], (wy0 + ys) - centre[1]
        d = np.sqrt(dx * dx + dy * dy)
        away = d > 0
        # running sums in pixel order and the same roundings as stages/_kernels.ring_mean,
        # so that both paths compare the same number with cuff_min_side
        ux = float(np.cumsum(dx[away] / d[away])[-1]) if away.any() else 0.0
        uy = float(np.cumsum(dy[away] / d[away])[-1]) if away.any() else 0.0
        side = math.sqrt(ux * ux + uy * uy) * (1.0 / n)
        ratio2 = self.tr.cfg.cuff_axis_ratio ** 2
        py, px = np.nonzero(own)
        if ratio2 > 0 and len(px) >= 2:
            # the part's second moments about its centroid, summed in pixel order as the kernel does
            ex, ey = (wx0 + px) - centre[0], (wy0 + py) - centre[1]
            m = len(px)
            moments = [float(np.cumsum(v)[-1]) / m for v in (ex * ex, ey * ey, ex * ey)]
            vx, vy = _long_axis(*moments, ratio2)
            if ux * vx + uy * vy < 0:
                vx, vy = -vx, -vy
            if vx != 0.0 or vy != 0.0:
                keep = dx * vx + dy * vy >= 0
                k = int(keep.sum())
                if k >= 2:
                    kinv = 1.0 / k
                    return k, float((wx0 + xs[keep]).sum()) * kinv, float((wy0 + ys[keep]).sum()) * kinv, side
        return n, mu, mv, side


class Track2D:
    """The 2DPM stage for one camera: ``open`` once, ``process`` each frame.

    Speed (the work per frame is the seed's; where it is done is ours): the foreground is
    looked for in a *window* around the previous frame's rectangle (resize, background
    subtraction and labelling there only) and in the whole frame at initialisation, after
    a frame without a person, and whenever the rectangle found comes closer to an inner
    edge of the window than the grouping gap of ``background.bounding_rect`` plus the
    opening (``_find_body``). Colour identification and the grouping of §3 steps 2-4 work
    in the rectangle, and each region only inside its bounding box.

    Two implementations of the same decisions (Track2DConfig.kernel): "numba", the
    default, runs a frame in one compiled call (stages/_kernels.track_frame: about 0.4 ms
    a 640x480 view on one core, the frame read from memory; bench/process_speed.py);
    "numpy" is the reference (numpy, OpenCV and Python bookkeeping: about 1.7 ms). Their
    outputs are equal, bit for bit (tests/stages/test_track2d.py). The kernels are compiled once and cached;
    ``open`` loads them (about 0.5 s for the first tracker of a process, see
    stages/_kernels.py for the first compilation).
    """

    def __init__(self) -> None:
        self._open = False

    def open(self, camera_name: str, image_size, lut, background, config: Track2DConfig = Track2DConfig(), *,
             fps: float = 30.0, floor_xy: np.ndarray | None = None) -> "Track2D":
        """camera_name: the view; image_size: ImageSize of the full-resolution frames;
        lut: a colour.ColourLUT; background: a background.BackgroundModel learnt at the
        internal resolution; fps: the session's frame rate, which turns the config's
        speeds into the per-frame gates (``gate_px``, ``max_jump_px``, ``window_px``);
        floor_xy: optional (H, W, 2) world (x, y) m where each internal pixel's ray meets
        the floor (``Camera.floor_points`` of the camera scaled to the internal size),
        for ``config.shadow_reach_m``."""
        from blobmocap.background import GAP_FRAC, OPEN_PX  # noqa: PLC0415

        fps = session_fps(fps, "Track2D.open")
        for name in ("gate_wps", "max_jump_wps", "window_wps"):
            value = getattr(config, name)
            if not (value is None and name == "window_wps") and not (math.isfinite(value) and value > 0):
                raise ValueError(f"config.{name}: expected a finite speed > 0 (image widths per second), got {value!r}")
        self.name = camera_name
        self.cfg = config
        self.fps = fps
        # the gates per frame, internal px: how far a blob (the rectangle) moves in one
        # frame at the configured speed (speed x width first: exact at 320 px and 30 fps)
        w = config.internal_width
        self.gate_px = config.gate_wps * w / self.fps
        self.max_jump_px = config.max_jump_wps * w / self.fps
        self.window_px = None if config.window_wps is None else math.ceil(config.window_wps * w / self.fps - 1e-9)
        self.full_h, self.full_w = int(image_size[0]), int(image_size[1])
        self.scale = config.internal_width / self.full_w  # full → internal
        self.int_w = config.internal_width
        self.int_h = int(round(self.full_h * self.scale))
        if tuple(background.mean.shape[:2]) != (self.int_h, self.int_w):
            raise ValueError(
                f"background: expected a model of the internal size {self.int_w}x{self.int_h}, "
                f"got {background.mean.shape[1]}x{background.mean.shape[0]}"
            )
        reach = config.shadow_reach_m
        if reach is not None and not (math.isfinite(reach) and reach > 0):
            raise ValueError(f"config.shadow_reach_m: expected None or a distance > 0 (m), got {reach!r}")
        self._floor = None
        if floor_xy is not None and reach is not None:
            floor_xy = np.ascontiguousarray(floor_xy, dtype=np.float32)
            if floor_xy.shape != (self.int_h, self.int_w, 2):
                raise ValueError(f"floor_xy: expected ({self.int_h}, {self.int_w}, 2), got {floor_xy.shape}")
            self._floor = floor_xy
        self._reach2 = np.float32(reach * reach if reach is not None else 0.0)
        self._no_near = np.zeros((0, 2), np.float32)
        self.lut = lut
        # the LUT's class order is the colour model's; the tracker works in COLOR_CLASSES
        # order (index -1 → slot 0 of this map stays "unknown")
        self._remap = np.full(len(lut.classes) + 1, -1, np.int8)
        for i, name in enumerate(lut.classes):
            if name in COLOR_CLASSES:
                self._remap[i + 1] = COLOR_CLASSES.index(name)
        self._identity = bool(np.array_equal(self._remap[1:], np.arange(len(lut.classes))))
        self._unshaded = np.isin(self._remap, _UNSHADED_CLASSES)  # per LUT class + 1
        self.bg = background
        self.prev = np.full((len(BLOBS), 2), np.nan)  # internal px
        self.vel = np.zeros((len(BLOBS), 2))
        self.usual_area = np.full(len(BLOBS), np.nan)  # running mean of each blob's pixel count
        k = config.trunk_open_px
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or (k > 0 and k % 2 == 0):
            raise ValueError(f"config.trunk_open_px: expected 0 or an odd int, got {k!r}")
        self._trunk_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 0 else None
        if not (math.isfinite(config.cuff_axis_ratio) and (config.cuff_axis_ratio == 0 or config.cuff_axis_ratio >= 1)):
            raise ValueError(f"config.cuff_axis_ratio: expected 0 (off) or a number >= 1, got {config.cuff_axis_ratio!r}")
        if not (0.0 <= config.cuff_min_side <= 1.0):
            raise ValueError(f"config.cuff_min_side: expected a number in [0, 1], got {config.cuff_min_side!r}")
        r = int(np.ceil(config.cuff_radius_px))
        self._cuff_r = r
        self._cuff_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        # The foreground window (see the class docstring): the rectangle's grouping gap as
        # bounding_rect computes it for the whole frame, and the window's margin.
        self._gap = GAP_FRAC * (self.int_h + self.int_w) / 2.0
        self._edge = self._gap + OPEN_PX  # the rectangle must stay farther than this from an inner edge
        self._margin = None if self.window_px is None else int(np.ceil(self._edge)) + 1 + self.window_px
        # An integer down-scale lets the window be resized alone: INTER_AREA then averages
        # whole blocks, so the resized crop is exactly the crop of the resized frame.
        f = self.full_w // self.int_w
        self._crop_factor = f if f * self.int_w == self.full_w and f * self.int_h == self.full_h else 0
        self._rect: tuple[int, int, int, int] | None = None  # internal px, the last frame's
        # (H, W, 2) float32 (column, row) of each pixel: cv2.mean over a mask gives a centroid
        yy, xx = np.mgrid[0 : self.int_h, 0 : self.int_w]
        self._grid = np.dstack([xx, yy]).astype(np.float32)
        self.windowed = 0  # frames whose foreground came from the window (diagnostics)
        if config.kernel not in ("numba", "numpy"):
            raise ValueError(f"config.kernel: expected 'numba' or 'numpy', got {config.kernel!r}")
        self._numba = config.kernel == "numba"
        if self._numba:
            try:
                from blobmocap.stages import _kernels  # noqa: F401, PLC0415
            except ImportError as exc:  # a big-endian machine, a broken numba install
                warnings.warn(f"Track2D: numba kernels unavailable ({exc}); using the numpy path", RuntimeWarning,
                              stacklevel=2)
                self._numba = False
        if self._numba:
            self._setup_kernels()
        self._open = True
        return self

    def _setup_kernels(self) -> None:
        """The numba path's constants (the background model's and the LUT's arrays, the
        cuff element as one column span per row) and a call of every kernel on a tiny
        input, so that compilation (or loading from numba's cache) happens here and not
        on the first frame."""
        from blobmocap.background import OPEN_PX, SHADOW_CHROMA_TOL, SHADOW_RATIO  # noqa: PLC0415
        from blobmocap.stages import _kernels  # noqa: PLC0415

        bg, lut = self.bg, self.lut
        self._k = _kernels
        table = _kernels.lut_table(lut.table, int(lut.bits))
        # the arguments of find_body after (image, factor, window)
        self._bg_args = (
            _kernels.model_bytes(bg._mean_u8, bg._pre_thr),
            bg._pixels, int(bg.sigma.shape[1]), bool(bg._pre_ok),
            SHADOW_RATIO is not None,
            np.float32(SHADOW_RATIO[0] if SHADOW_RATIO is not None else 0.0),
            np.float32(SHADOW_RATIO[1] if SHADOW_RATIO is not None else 0.0),
            np.float32(SHADOW_CHROMA_TOL * SHADOW_CHROMA_TOL),
            int(OPEN_PX), float(self._gap), table, int(lut.bits), np.ascontiguousarray(self._remap),
            not self._identity,
        )
        # the cuff element and the torso opening's as column spans per row (no opening:
        # no rows)
        self._span_lo, self._span_hi = _element_spans(self._cuff_kernel, "cuff element")
        self._trunk_lo, self._trunk_hi = (
            _element_spans(self._trunk_kernel, "torso opening") if self._trunk_kernel is not None
            else (np.zeros(0, np.int64), np.zeros(0, np.int64))
        )
        cfg = self.cfg
        if cfg.kmeans_iters < 1:
            raise ValueError(f"config.kmeans_iters: expected >= 1, got {cfg.kmeans_iters}")
        params = np.zeros(8)
        params[[_kernels.P_GATE, _kernels.P_JUMP, _kernels.P_MIN_REGION, _kernels.P_N_MIN, _kernels.P_ITERS, _kernels.P_SCALE,
                _kernels.P_CUFF_SIDE, _kernels.P_CUFF_AXIS2]] = (
            self.gate_px, self.max_jump_px, cfg.min_region_px, cfg.n_min, cfg.kmeans_iters, self.scale, cfg.cuff_min_side,
            cfg.cuff_axis_ratio**2)
        self._params = params
        ids = np.zeros(10, np.int64)
        for i, v in ((_kernels.I_SKIN, SKIN), (_kernels.I_SHIRT, SHIRT), (_kernels.I_TROUSERS, TROUSERS),
                     (_kernels.I_SOCKS, SOCKS), (_kernels.I_TORSO, BLOB_INDEX["torso"]), (_kernels.I_HEAD, BLOB_INDEX["head"]),
                     (_kernels.I_LH, BLOB_INDEX["left_hand"]), (_kernels.I_RH, BLOB_INDEX["right_hand"]),
                     (_kernels.I_LF, BLOB_INDEX["left_foot"]), (_kernels.I_RF, BLOB_INDEX["right_foot"])):
            ids[i] = v
        self._ids = ids
        self._no_prior = np.zeros((0, 2))
        # find_body's floor map (a placeholder without one: then ``near`` is always empty)
        self._floor_k = self._floor if self._floor is not None else np.full((1, 1, 2), np.nan, np.float32)
        self._no_rect = np.zeros(4, np.int64)
        self._margin_k = -1 if self._margin is None else int(self._margin)
        # Warm-up: the same argument types as in process (C-contiguous arrays, ints, bools),
        # so that the first frame is not slow. The first call in a process loads the kernels
        # from numba's cache (about 0.3 s) or, the first time ever or where no cache folder
        # is writable, compiles them (about 25 s, once per process). numba warns when it
        # cannot write its cache; the kernels work all the same, so that warning is dropped.
        f = self._crop_factor or 1
        tiny = np.zeros((f, 3 * f), np.uint8)
        nb = len(BLOBS)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*[Cc]ache.*", category=numba_warning())
            _kernels.track_frame(tiny, f, 1, 1, self._no_rect, self._margin_k, self._edge, *self._bg_args,
                                 self._floor_k, self._no_near, self._reach2, self._unshaded,
                                 self._no_prior, np.full((nb, 2), np.nan), np.zeros((nb, 2)), np.full(nb, np.nan),
                                 self._params, self._ids, self._span_lo, self._span_hi, self._trunk_lo,
                                 self._trunk_hi)

    def close(self) -> None:
        self._open = False

    # -- helpers ---------------------------------------------------------------
    def _to_full(self, uv: np.ndarray) -> np.ndarray:
        return (uv + 0.5) / self.scale - 0.5

    def _to_internal(self, uv: np.ndarray) -> np.ndarray:
        return (uv + 0.5) * self.scale - 0.5

    def reset(self) -> None:
        """Forget the tracking state (next frame re-initialises by heuristics)."""
        self.prev[:] = np.nan
        self.vel[:] = 0
        self.usual_area[:] = np.nan
        self._rect = None

    def _empty(self, frame: int, t_us: int, flags: tuple[str, ...]) -> Tracked2D:
        nb = len(BLOBS)
        blobs = Blobs2D(frame, t_us, self.name, np.full((nb, 2), np.nan), np.zeros(nb, np.int64), np.zeros(nb), flags)
        return Tracked2D(blobs, np.full((4, 2), np.nan), np.zeros(4, np.int64), None)

    def _feet_on_floor(self, prior_uv: np.ndarray | None) -> np.ndarray:
        """(K, 2) float32 world (x, y) m: the floor points under the feet as predicted in
        this view (``prior_uv`` where finite, else the tracker's own prediction), round
        which the subject's shadows fall (Track2DConfig.shadow_reach_m); none without
        the view's floor points."""
        if self._floor is None:
            return self._no_near
        out = []
        feet = list(_SOCK_BLOBS)
        priors = self._to_internal(prior_uv[feet]).tolist() if prior_uv is not None else [None] * len(feet)
        for b, q in zip(feet, priors):  # (Python floats: this runs on every frame of every view)
            (pu, pv), (vu, vv) = self.prev[b].tolist(), self.vel[b].tolist()
            u, v = pu + vu, pv + vv
            if q is not None:  # the prior where it is finite, coordinate by coordinate
                u = q[0] if math.isfinite(q[0]) else u
                v = q[1] if math.isfinite(q[1]) else v
            if math.isfinite(u) and math.isfinite(v):
                x, y = int(round(u)), int(round(v))
                if 0 <= x < self.int_w and 0 <= y < self.int_h:
                    fx, fy = self._floor[y, x].tolist()
                    if math.isfinite(fx) and math.isfinite(fy):
                        out.append((fx, fy))
        return np.array(out, np.float32).reshape(-1, 2) if out else self._no_near

    def _not_shadow(self, small: np.ndarray, near: np.ndarray, win) -> np.ndarray | None:
        """The pixels of window ``win`` that the shadow test must keep: of an upper-body
        colour (_UNSHADED_CLASSES), with no floor point within ``shadow_reach_m`` of the
        feet's ``near`` (None: no feet, a shadow anywhere). The numba path decides the
        same in find_body."""
        if len(near) == 0:
            return None
        wx0, wy0, wx1, wy1 = win
        fl = self._floor[wy0:wy1, wx0:wx1]
        far = np.ones(fl.shape[:2], bool)
        for cx, cy in near:
            dx, dy = fl[..., 0] - cx, fl[..., 1] - cy
            far &= ~(dx * dx + dy * dy <= self._reach2)  # NaN (no floor point): far
        cls = self.lut.identify(small)
        return far & self._unshaded[cls.astype(np.intp) + 1]

    def _find_body(self, image: np.ndarray, near: np.ndarray):
        """§3 step 1: (pixels, (ox, oy), rect) — the pixels of a window at (ox, oy) (or
        the whole frame; see _body_in), and the foreground rectangle in internal px
        (None: no person). near: ``_feet_on_floor``."""
        if self._rect is not None and self._margin is not None:
            x0, y0, x1, y1 = self._rect
            m = self._margin
            win = (max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, self.int_w), min(y1 + m, self.int_h))
            if win != (0, 0, self.int_w, self.int_h):
                found = self._body_in(image, win, near)
                if found is not None:
                    self.windowed += 1
                    return found
        return self._body_in(image, None, near)

    def _body_in(self, image: np.ndarray, win, near: np.ndarray):
        """_find_body in window ``win`` (internal px) or the whole frame (None). With a
        window, None when it cannot stand for the whole frame: no foreground in it, or the
        rectangle within ``self._edge`` of an edge of the window that is not the image's
        (a region outside could then join the body). Otherwise the result is the
        whole frame's, unless a region other than the body, larger than it or reaching out
        of the window and back towards it, lies outside the window.

        Returns (pixels, origin, rect): pixels (small, fg), the window's image and
        foreground mask, origin the window's (wx0, wy0). (The numpy path; the numba path
        does the same in stages/_kernels.track_frame.)"""
        from blobmocap.background import bounding_rect, foreground_mask  # noqa: PLC0415

        full = win is None
        wx0, wy0, wx1, wy1 = (0, 0, self.int_w, self.int_h) if full else win
        f = self._crop_factor
        if f:
            src = image if full else image[wy0 * f : wy1 * f, wx0 * f : wx1 * f]
            small = cv2.resize(src, (wx1 - wx0, wy1 - wy0), interpolation=cv2.INTER_AREA)
        else:
            small = cv2.resize(image, (self.int_w, self.int_h), interpolation=cv2.INTER_AREA)
            if not full:
                small = small[wy0:wy1, wx0:wx1]
        keep = self._not_shadow(small, near, (wx0, wy0, wx1, wy1))
        fg = foreground_mask(self.bg, small, window=None if full else win, not_shadow=keep)
        rect = bounding_rect(fg, gap_px=self._gap)
        if rect is None:
            return None if not full else ((small, fg), (0, 0), None)
        x0, y0, x1, y1 = rect[0] + wx0, rect[1] + wy0, rect[2] + wx0, rect[3] + wy0
        if not full:
            e = self._edge
            if (
                (wx0 > 0 and x0 - wx0 <= e)
                or (wy0 > 0 and y0 - wy0 <= e)
                or (wx1 < self.int_w and wx1 - x1 <= e)
                or (wy1 < self.int_h and wy1 - y1 <= e)
            ):
                return None
        return (small, fg), (wx0, wy0), (x0, y0, x1, y1)

    def process(self, frame: int, t_us: int, image: np.ndarray | None, prior_uv: np.ndarray | None = None) -> Tracked2D:
        """Track the blobs in one full-resolution BGR image (None = no frame).

        prior_uv : optional (B, 2) full-resolution px predictions (NaN = none), e.g. the
            previous 3-D blobs projected into this view; they override this view's own
            previous centroids where finite.
        """
        nb = len(BLOBS)
        if image is None:
            self.reset()
            return self._empty(frame, t_us, ("no_frame",))
        if image.shape[:2] != (self.full_h, self.full_w):
            raise ValueError(f"image: expected {(self.full_h, self.full_w)} px, got {image.shape[:2]}")
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"image: expected (H, W, 3) uint8 BGR, got {image.shape} {image.dtype}")
        if prior_uv is not None:
            prior_uv = np.ascontiguousarray(prior_uv, dtype=np.float64)
            if prior_uv.shape != (nb, 2):
                raise ValueError(f"prior_uv: expected ({nb}, 2), got {prior_uv.shape}")
        near = self._feet_on_floor(prior_uv)
        if self._numba:
            return self._process_numba(frame, t_us, image, prior_uv, near)
        pixels, (ox, oy), rect = self._find_body(image, near)
        if rect is None:
            self.reset()
            return self._empty(frame, t_us, ("no_person",))
        self._rect = rect
        x0, y0, x1, y1 = rect  # bounding_rect's x1, y1 are exclusive
        small, fg = pixels
        cls = self.lut.identify(small[y0 - oy : y1 - oy, x0 - ox : x1 - ox])
        if not self._identity:
            cls = self._remap[cls.astype(np.intp) + 1]
        np.copyto(cls, -1, where=~fg[y0 - oy : y1 - oy, x0 - ox : x1 - ox])
        px = _NumpyPixels(self, cls)

        uv = np.full((nb, 2), np.nan)
        count = np.zeros(nb, np.int64)
        flags: list[str] = []

        # (2) low resolution: torso centroid from every 2nd pixel (the seed's rough pass).
        # The long sleeves are shirt too and would pull the centroid towards the arms;
        # an opening wider than a sleeve (but narrower than the trunk) removes them.
        n_shirt, mu, mv = px.torso()
        if n_shirt:
            uv[BLOB_INDEX["torso"]] = (mu * 2 + x0, mv * 2 + y0)
            count[BLOB_INDEX["torso"]] = n_shirt * 4

        # prediction per blob, internal px
        pred = self.prev + self.vel
        if prior_uv is not None:
            pu = self._to_internal(prior_uv)
            pred = np.where(np.isfinite(pu), pu, pred)

        # (3)+(4) skin and sock blobs
        assigned: dict[int, _Part] = {}  # blob → its pixels
        regions: dict[int, list[_Part]] = {}
        for klass, blob_ids in ((SKIN, _SKIN_BLOBS), (SOCKS, _SOCK_BLOBS)):
            regions[klass] = self._group(px.components(klass), blob_ids, pred, (x0, y0, x1, y1), uv, count, assigned, flags)

        # tracking failure checks: implausible jump from the prediction
        step = uv[_LIMB_HEAD] - pred[_LIMB_HEAD]
        jumped = np.sqrt((step * step).sum(axis=1)) > self.max_jump_px  # NaN: not both known
        if jumped.any():
            for b in _LIMB_HEAD[jumped]:
                flags.append(f"jump:{BLOBS[b]}")
                uv[b] = np.nan
                count[b] = 0
                assigned.pop(int(b), None)

        cuffs_uv = np.full((4, 2), np.nan)
        cuffs_count = np.zeros(4, np.int64)
        for k, (b, klass) in enumerate(zip(_CUFF_OF, _CUFF_CLASS)):
            if np.isfinite(uv[b, 0]) and b in assigned:
                cuffs_uv[k], cuffs_count[k] = self._cuff(assigned[b], px, klass, (x0, y0))

        self._update_state(uv, count)

        rel = reliability(count, self.cfg.n_min)
        uv_full = self._to_full(uv)
        blobs = Blobs2D(frame, t_us, self.name, uv_full, count, rel, tuple(flags))
        rect_full = self._rect_full(rect)
        hands = self._candidates(regions[SKIN], px, SHIRT, (x0, y0), exclude=BLOB_INDEX["head"])
        feet = self._candidates(regions[SOCKS], px, TROUSERS, (x0, y0))
        return Tracked2D(blobs, self._to_full(cuffs_uv), cuffs_count, rect_full, hands, feet)

    def _rect_full(self, rect) -> tuple[int, int, int, int]:
        """The rectangle (internal px) in full-resolution px."""
        s = 1 / self.scale
        x0, y0, x1, y1 = rect
        return int(x0 * s), int(y0 * s), math.ceil(x1 * s), math.ceil(y1 * s)

    def _process_numba(self, frame, t_us, image, prior_uv, near) -> Tracked2D:
        """``process`` with stages/_kernels.track_frame: the same decisions as the numpy
        path (_find_body, and the rest of ``process``), in one compiled call."""
        k = self._k
        src = image
        if not self._crop_factor:  # not an integer down-scale: resize the whole frame
            src = cv2.resize(image, (self.int_w, self.int_h), interpolation=cv2.INTER_AREA)
        if not src.flags.c_contiguous:
            src = np.ascontiguousarray(src)
        last = self._no_rect if self._rect is None else np.array(self._rect, np.int64)
        found, windowed, rect, out = k.track_frame(
            src.reshape(src.shape[0], -1), self._crop_factor or 1, self.int_w, self.int_h, last, self._margin_k,
            self._edge, *self._bg_args, self._floor_k, near, self._reach2, self._unshaded,
            self._no_prior if prior_uv is None else prior_uv, self.prev, self.vel,
            self.usual_area, self._params, self._ids, self._span_lo, self._span_hi, self._trunk_lo, self._trunk_hi,
        )
        if not found:
            self.reset()
            return self._empty(frame, t_us, ("no_person",))
        self.windowed += windowed
        self._rect = rect = tuple(rect.tolist())
        uv, count, rel, fl, cuv, ccnt, hands, feet = out
        flags = tuple(
            ("merged:" + "+".join(BLOBS[b] for b in row[1:] if b >= 0)) if row[0] == k.FLAG_MERGED else f"jump:{BLOBS[row[1]]}"
            for row in fl.tolist()
        ) if len(fl) else ()
        blobs = Blobs2D(frame, t_us, self.name, uv, count, rel, flags)
        return Tracked2D(blobs, cuv, ccnt, self._rect_full(rect), Candidates(*hands), Candidates(*feet))

    def _update_state(self, uv: np.ndarray, count: np.ndarray) -> None:
        """Tracking state after a frame: velocity (half the last step plus half the old
        velocity; 0 when lost), previous centroid (NaN when lost) and the running mean of
        each blob's pixel count. (Per blob in floats: six blobs cost less than numpy calls.)"""
        prev, vel, usual = self.prev.tolist(), self.vel.tolist(), self.usual_area.tolist()
        for b, ((u, v), n) in enumerate(zip(uv.tolist(), count.tolist())):
            if math.isfinite(u):
                pu, pv = prev[b]
                vu, vv = vel[b]
                vel[b] = [0.5 * vu + 0.5 * (u - pu if math.isfinite(pu) else 0.0),
                          0.5 * vv + 0.5 * (v - pv if math.isfinite(pv) else 0.0)]
                prev[b] = [u, v]
            else:
                vel[b] = [0.0, 0.0]
                prev[b] = [math.nan, math.nan]
            if n > 0:
                usual[b] = 0.8 * usual[b] + 0.2 * n if math.isfinite(usual[b]) else float(n)
        self.prev, self.vel, self.usual_area = np.array(prev), np.array(vel), np.array(usual)

    def _cuff(self, part: _Part, px, klass: int, origin) -> tuple[np.ndarray, int]:
        """The cuff point of one part: the centroid of the pixels of class ``klass`` within
        ``cuff_radius_px`` of the part, internal px (NaN with fewer than two), and their
        count. Computed on the part's box grown by the radius."""
        if part.cuff is None:
            x0, y0 = origin
            r = self._cuff_r
            bx0, by0, bx1, by1 = part.box
            h, w = px.shape
            win = (max(bx0 - r, 0), max(by0 - r, 0), min(bx1 + r, w), min(by1 + r, h))
            n, mu, mv, side = px.ring(part, klass, win, (part.uv[0] - x0, part.uv[1] - y0))  # roi px
            if n >= 2 and side >= self.cfg.cuff_min_side:
                part.cuff = (np.array([mu + x0, mv + y0]), n)
            else:
                part.cuff = (np.array([np.nan, np.nan]), 0)
        return part.cuff

    def _candidates(self, seen, px, klass: int, origin, exclude: int = -1) -> Candidates:
        """Candidates from the parts ``_group`` saw: the largest four of n_min pixels or
        more (ties in the order seen), with cuff points of class ``klass``."""
        keep = [p for p in seen if p.blob != exclude and p.count >= self.cfg.n_min]
        if not keep:
            return Candidates.empty()
        keep.sort(key=lambda p: -p.count)
        keep = keep[:4]
        n = len(keep)
        uv = np.empty((n, 2))
        cuv = np.empty((n, 2))
        cnt = np.empty(n, np.int64)
        ccnt = np.empty(n, np.int64)
        lab = np.empty(n, np.int64)
        for i, p in enumerate(keep):
            uv[i] = p.uv
            cnt[i] = p.count
            lab[i] = p.blob
            cuv[i], ccnt[i] = self._cuff(p, px, klass, origin)
        return Candidates(self._to_full(uv), cnt, self._to_full(cuv), ccnt, lab)

    def _group(self, components, blob_ids, pred, rect, uv, count, assigned, flags):
        """Assign the connected regions of one colour class to ``blob_ids``.

        components : the class's regions, as ``_NumpyPixels.components`` gives them (None:
            no pixel of the class).

        1. Each tracked blob (finite prediction) claims the nearest region within the
           gate (distance from the region's edge).
        2. A region claimed by several blobs is split by k-means only when it is large
           enough to hold them all (area >= 0.85 x the sum of their usual areas) and the
           split gives each at least 0.6 x its usual area;
           otherwise the nearest claimant keeps it and the others go unclaimed.
        3. Unclaimed blobs take the remaining regions: the nearest one within twice the
           gate when there is a prediction, else by the seed's heuristics.

        Returns every region and k-means share seen (unclaimed regions first), for the
        candidates.
        """
        if components is None:
            return []
        x0, y0, x1, y1 = rect
        ox, oy, comp, stats, cents = components
        # The bookkeeping below is per region and blob (a handful of each): plain floats,
        # the same arithmetic as numpy's, cost less than numpy calls on tiny arrays.
        ex, ey = x0 + ox, y0 + oy
        regs = [
            (i, st[:4], st[4], (c[0] + ex, c[1] + ey))
            for i, (st, c) in enumerate(zip(stats.tolist(), cents.tolist()))
            if i > 0 and st[4] >= self.cfg.min_region_px
        ]
        if not regs:
            return []
        cents = [r[3] for r in regs]
        areas = [float(r[2]) for r in regs]
        radii = [math.sqrt(a / math.pi) for a in areas]
        gate = self.gate_px
        pl = pred.tolist()
        tracked = [math.isfinite(u) and math.isfinite(v) for u, v in pl]
        dists: dict[int, list[float]] = {}

        def dist(b: int) -> list[float]:
            if b not in dists:
                pu, pv = pl[b]
                dists[b] = [max(math.sqrt((cu - pu) ** 2 + (cv - pv) ** 2) - r, 0.0) for (cu, cv), r in zip(cents, radii)]
            return dists[b]

        def centre_dist(j: int, b: int) -> float:
            return math.sqrt((cents[j][0] - pl[b][0]) ** 2 + (cents[j][1] - pl[b][1]) ** 2)

        def region(j: int, blob: int) -> _Part:
            label, (bx, by, bw_, bh_), area, c = regs[j]
            box = (bx + ox, by + oy, bx + ox + bw_, by + oy + bh_)
            return _Part(comp, label, box, area, c, blob, origin=(ox, oy))

        claims: dict[int, list[int]] = {}
        for b in blob_ids:
            if tracked[b]:
                d = dist(b)
                j = min(range(len(d)), key=d.__getitem__)  # the first nearest, as argmin
                if d[j] <= gate:
                    claims.setdefault(j, []).append(b)
        splits: dict[int, list[int]] = {}
        for j, bs in list(claims.items()):
            if len(bs) == 1:
                continue
            usual = [float(self.usual_area[b]) for b in bs]
            if all(math.isfinite(u) for u in usual) and areas[j] >= 0.85 * sum(usual):
                splits[j] = bs
            else:
                keep = min(bs, key=lambda b: dist(b)[j])
                claims[j] = [keep]
                flags.append("merged:" + "+".join(BLOBS[b] for b in bs))
        claimed = {b for bs in claims.values() for b in bs}
        free = [j for j in range(len(regs)) if j not in claims]
        for b in blob_ids:
            if b in claimed or not free or not tracked[b]:
                continue
            d = dist(b)
            j = min(free, key=lambda k: d[k])
            if d[j] <= 2 * gate:
                claims[j] = [b]
                claimed.add(b)
                free.remove(j)
        untracked = [b for b in blob_ids if b not in claimed]
        if untracked and free:
            free.sort(key=lambda j: -areas[j])
            free = free[: len(untracked)]
            heur = _heuristic_labels(untracked, [cents[j] for j in free], rect)
            for b, j in heur.items():
                claims.setdefault(free[j], []).append(b)

        seen: list[_Part] = [region(j, -1) for j in range(len(regs)) if j not in claims]
        for j, bs in claims.items():
            if j not in splits:
                part = region(j, bs[0])
                uv[bs[0]] = part.uv
                count[bs[0]] = part.count
                assigned[bs[0]] = part
                seen.append(part)
                continue
            whole = region(j, -1)
            bx0, by0, bx1, by1 = whole.box
            ys, xs = np.nonzero(comp[by0 - oy : by1 - oy, bx0 - ox : bx1 - ox] == whole.label)
            ys += by0
            xs += bx0
            pts = np.stack([xs + x0, ys + y0], axis=1).astype(np.float64)
            parts = self._split(pts, splits[j], pred)
            # a split must give each blob a plausible share of its usual size
            if parts is not None and any(parts[b].sum() < 0.6 * self.usual_area[b] for b in parts):
                keep = min(splits[j], key=lambda b: centre_dist(j, b))
                parts = {keep: None}
            if parts is None:
                flags.append("merged:" + "+".join(BLOBS[b] for b in splits[j]))
                seen.append(whole)
                continue
            for b, sel in parts.items():
                if sel is None:  # the whole region
                    part = region(j, b)
                    part.uv = pts.mean(axis=0)
                elif not np.any(sel):
                    continue
                else:
                    pys, pxs = ys[sel], xs[sel]
                    box = (int(pxs.min()), int(pys.min()), int(pxs.max()) + 1, int(pys.max()) + 1)
                    part = _Part(None, -1, box, int(sel.sum()), pts[sel].mean(axis=0), b, pys, pxs)
                uv[b] = part.uv
                count[b] = part.count
                assigned[b] = part
                seen.append(part)
        return seen

    def _split(self, pts, bs, pred):
        """k-means of one region's pixels into blobs ``bs``, seeded at their predictions.

        Returns {blob: (N,) bool} or None when the clusters do not separate (both
        centres collapse together), which is a tracking failure for those blobs.
        (Squared distances per coordinate column and centres from bincount sums: the same
        arithmetic as the (N, k, 2) form; it stops when the labels repeat, after which
        every further iteration would repeat too.)
        """
        centres = np.stack([pred[b] for b in bs])
        k = len(bs)
        X, Y = np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])
        lab = None
        for _ in range(self.cfg.kmeans_iters):
            d = [(X - cx) ** 2 + (Y - cy) ** 2 for cx, cy in centres]
            new = (d[1] < d[0]).astype(np.intp) if k == 2 else np.argmin(np.stack(d), axis=0)
            if lab is not None and np.array_equal(new, lab):
                break
            lab = new
            n = np.bincount(lab, minlength=k)
            sx = np.bincount(lab, weights=X, minlength=k)
            sy = np.bincount(lab, weights=Y, minlength=k)
            for c in range(k):
                if n[c]:
                    centres[c] = (sx[c] / n[c], sy[c] / n[c])
        sep = min(math.hypot(*(centres[i] - centres[j])) for i in range(k) for j in range(i + 1, k))
        if sep < 2.0:
            return None
        return {b: lab == c for c, b in enumerate(bs)}


def _heuristic_labels(blobs: list[int], cents: list[np.ndarray], rect) -> dict[int, int]:
    """The seed's labelling (METHOD.md §3 step 4) of regions ``cents`` (internal px).

    Head: the region nearest the top of the rectangle. The subject's left hand (foot):
    the region nearer the rectangle's right side, as for a subject facing the camera.
    Returns {blob: region index}.
    """
    out: dict[int, int] = {}
    left = [i for i in range(len(cents))]
    head = BLOB_INDEX["head"]
    if head in blobs and left:
        j = min(left, key=lambda i: cents[i][1])
        out[head] = j
        left.remove(j)
    sides = [b for b in blobs if b != head]
    if not sides or not left:
        return out
    pairs = {
        BLOB_INDEX["left_hand"]: BLOB_INDEX["right_hand"],
        BLOB_INDEX["left_foot"]: BLOB_INDEX["right_foot"],
    }
    by_x = sorted(left, key=lambda i: cents[i][0])  # image left → right
    for lb, rb in pairs.items():
        want = [b for b in (lb, rb) if b in sides]
        if not want:
            continue
        if len(want) == 2 and len(by_x) >= 2:
            out[rb] = by_x[0]  # subject's right = image left for a subject facing us
            out[lb] = by_x[-1]
        elif len(by_x) >= 1:
            # one blob and one region: the side of the rectangle it is nearer
            x0, _, x1, _ = rect
            j = by_x[0]
            nearer_right = cents[j][0] > (x0 + x1) / 2
            if (want[0] == lb) == nearer_right:
                out[want[0]] = j
    return out
