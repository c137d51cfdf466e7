"""2DPM: 2-D colour-blob tracking in one view (METHOD.md §3, reliability §4.1).

Per frame, at the seed's internal resolution (320x240 by default):

1. background subtraction and the foreground's bounding rectangle;
2. a low-resolution pass (every 2nd pixel) of colour identification in the rectangle:
   the torso (shirt) centroid and a rough body region;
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
than ``max_jump_px`` from the prediction, or two labels on one region that k-means
cannot separate. A failed blob is reported as NaN with reliability 0 and re-labelled by
the heuristics on the next frame it is seen.

Besides the six blobs, the stage reports *cuff points*: the centroid of the sleeve
(shirt) pixels next to each hand and of the trouser pixels next to each foot. They lie
close to the wrists and ankles and are fused in 3-D like blobs (issue 3: use what the
images show beyond the six centroids).
"""

from __future__ import annotations

import math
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
#: Cuff points, in this order; each is next to the blob of the same index in _CUFF_OF.
CUFFS: tuple[str, ...] = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
_CUFF_OF = (BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"], BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"])
_CUFF_CLASS = (SHIRT, SHIRT, TROUSERS, TROUSERS)
_LIMB_HEAD = np.array([*_SKIN_BLOBS, *_SOCK_BLOBS])


@dataclass(frozen=True)
class Track2DConfig:
    """Settings of the 2DPM. Pixel values are at the internal resolution."""

    internal_width: int = 320  # the seed's 320x240
    n_min: int = 6  # least pixels for a blob to exist (eq. 3)
    min_region_px: int = 3  # smaller colour regions are noise
    gate_px: float = 15.0  # search radius around a prediction (a hand moves < 10 px a frame)
    max_jump_px: float = 40.0  # a larger jump from the prediction is a failure
    cuff_radius_px: float = 5.0  # ring around a hand/foot region for its cuff point
    kmeans_iters: int = 6
    #: px per frame the foreground rectangle may grow or move before the search window
    #: around the last one falls back to the whole frame; None: always the whole frame.
    window_px: int | None = 12
    trunk_open_px: int = 0  # opening at the low resolution to drop the sleeves; 0 = off (measured: no gain)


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


class Track2D:
    """The 2DPM stage for one camera: ``open`` once, ``process`` each frame.

    Speed (the work per frame is the seed's; where it is done is ours): the foreground is
    looked for in a *window* around the previous frame's rectangle (resize, background
    subtraction and labelling there only) and in the whole frame at initialisation, after
    a frame without a person, and whenever the rectangle found comes closer to an inner
    edge of the window than the grouping gap of ``background.bounding_rect`` plus the
    opening (``_find_body``). Colour identification and the grouping of §3 steps 2-4 work
    in the rectangle, and each region only inside its bounding box.
    """

    def __init__(self) -> None:
        self._open = False

    def open(self, camera_name: str, image_size, lut, background, config: Track2DConfig = Track2DConfig()) -> "Track2D":
        """camera_name: the view; image_size: ImageSize of the full-resolution frames;
        lut: a colour.ColourLUT; background: a background.BackgroundModel learnt at the
        internal resolution."""
        from blobmocap.background import GAP_FRAC, OPEN_PX  # noqa: PLC0415

        self.name = camera_name
        self.cfg = config
        self.full_h, self.full_w = int(image_size[0]), int(image_size[1])
        self.scale = config.internal_width / self.full_w  # full → internal
        self.int_w = config.internal_width
        self.int_h = int(round(self.full_h * self.scale))
        if tuple(background.mean.shape[:2]) != (self.int_h, self.int_w):
            raise ValueError(
                f"background: expected a model of the internal size {self.int_w}x{self.int_h}, "
                f"got {background.mean.shape[1]}x{background.mean.shape[0]}"
            )
        self.lut = lut
        # the LUT's class order is the colour model's; the tracker works in COLOR_CLASSES
        # order (index -1 → slot 0 of this map stays "unknown")
        self._remap = np.full(len(lut.classes) + 1, -1, np.int8)
        for i, name in enumerate(lut.classes):
            if name in COLOR_CLASSES:
                self._remap[i + 1] = COLOR_CLASSES.index(name)
        self._identity = bool(np.array_equal(self._remap[1:], np.arange(len(lut.classes))))
        self.bg = background
        self.prev = np.full((len(BLOBS), 2), np.nan)  # internal px
        self.vel = np.zeros((len(BLOBS), 2))
        self.usual_area = np.full(len(BLOBS), np.nan)  # running mean of each blob's pixel count
        k = config.trunk_open_px
        self._trunk_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 0 else None
        r = int(np.ceil(config.cuff_radius_px))
        self._cuff_r = r
        self._cuff_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        # The foreground window (see the class docstring): the rectangle's grouping gap as
        # bounding_rect computes it for the whole frame, and the window's margin.
        self._gap = GAP_FRAC * (self.int_h + self.int_w) / 2.0
        self._edge = self._gap + OPEN_PX  # the rectangle must stay farther than this from an inner edge
        self._margin = None if config.window_px is None else int(np.ceil(self._edge)) + 1 + int(config.window_px)
        # An integer down-scale lets the window be resized alone: INTER_AREA then averages
        # whole blocks, so the resized crop is exactly the crop of the resized frame.
        f = self.full_w // self.int_w
        self._crop_factor = f if f * self.int_w == self.full_w and f * self.int_h == self.full_h else 0
        self._rect: tuple[int, int, int, int] | None = None  # internal px, the last frame's
        # (H, W, 2) float32 (column, row) of each pixel: cv2.mean over a mask gives a centroid
        yy, xx = np.mgrid[0 : self.int_h, 0 : self.int_w]
        self._grid = np.dstack([xx, yy]).astype(np.float32)
        self.windowed = 0  # frames whose foreground came from the window (diagnostics)
        self._open = True
        return self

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

    def _find_body(self, image: np.ndarray):
        """§3 step 1: (small, fg, (ox, oy), rect) — the internal-resolution image and
        foreground mask of a window at (ox, oy) (or the whole frame), and the foreground
        rectangle in internal px (None: no person)."""
        if self._rect is not None and self._margin is not None:
            x0, y0, x1, y1 = self._rect
            m = self._margin
            win = (max(x0 - m, 0), max(y0 - m, 0), min(x1 + m, self.int_w), min(y1 + m, self.int_h))
            if win != (0, 0, self.int_w, self.int_h):
                found = self._body_in(image, win)
                if found is not None:
                    self.windowed += 1
                    return found
        return self._body_in(image, None)

    def _body_in(self, image: np.ndarray, win):
        """_find_body in window ``win`` (internal px) or the whole frame (None). With a
        window, None when it cannot stand for the whole frame: no foreground in it, or the
        rectangle within ``self._edge`` of an edge of the window that is not the image's
        (a region outside could then join the body). Otherwise the result is the
        whole frame's, unless a region other than the body, larger than it or reaching out
        of the window and back towards it, lies outside the window."""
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
        fg = foreground_mask(self.bg, small, window=None if full else win)
        rect = bounding_rect(fg, gap_px=self._gap)
        if rect is None:
            return None if not full else (small, fg, (0, 0), None)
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
        return small, fg, (wx0, wy0), (x0, y0, x1, y1)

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
        small, fg, (ox, oy), rect = self._find_body(image)
        if rect is None:
            self.reset()
            return self._empty(frame, t_us, ("no_person",))
        self._rect = rect
        x0, y0, x1, y1 = rect  # bounding_rect's x1, y1 are exclusive
        roi = small[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
        cls = self.lut.identify(roi)
        if not self._identity:
            cls = self._remap[cls.astype(np.intp) + 1]
        np.copyto(cls, -1, where=~fg[y0 - oy : y1 - oy, x0 - ox : x1 - ox])
        shirt_px = cls == SHIRT
        masks = {SHIRT: shirt_px}

        uv = np.full((nb, 2), np.nan)
        count = np.zeros(nb, np.int64)
        flags: list[str] = []

        # (2) low resolution: torso centroid from every 2nd pixel (the seed's rough pass).
        # The long sleeves are shirt too and would pull the centroid towards the arms;
        # an opening wider than a sleeve (but narrower than the trunk) removes them.
        low = np.ascontiguousarray(shirt_px[::2, ::2]).view(np.uint8)
        shirt = low
        if self._trunk_kernel is not None:
            shirt = cv2.morphologyEx(low, cv2.MORPH_OPEN, self._trunk_kernel)
            if not shirt.any():
                shirt = low
        n_shirt = cv2.countNonZero(shirt)
        if n_shirt:
            mu, mv = cv2.mean(self._grid[: shirt.shape[0], : shirt.shape[1]], mask=shirt)[:2]
            uv[BLOB_INDEX["torso"]] = (mu * 2 + x0, mv * 2 + y0)
            count[BLOB_INDEX["torso"]] = n_shirt * 4

        # prediction per blob, internal px
        pred = self.prev + self.vel
        if prior_uv is not None:
            pu = self._to_internal(np.asarray(prior_uv, dtype=np.float64))
            pred = np.where(np.isfinite(pu), pu, pred)

        # (3)+(4) skin and sock blobs
        assigned: dict[int, _Part] = {}  # blob → its pixels
        regions: dict[int, list[_Part]] = {}
        for klass, blob_ids in ((SKIN, _SKIN_BLOBS), (SOCKS, _SOCK_BLOBS)):
            regions[klass] = self._group(cls == klass, blob_ids, pred, (x0, y0, x1, y1), uv, count, assigned, flags)

        # tracking failure checks: implausible jump from the prediction
        step = uv[_LIMB_HEAD] - pred[_LIMB_HEAD]
        jumped = np.sqrt((step * step).sum(axis=1)) > self.cfg.max_jump_px  # NaN: not both known
        if jumped.any():
            for b in _LIMB_HEAD[jumped]:
                flags.append(f"jump:{BLOBS[b]}")
                uv[b] = np.nan
                count[b] = 0
                assigned.pop(int(b), None)

        def cuff_mask(klass: int) -> np.ndarray:
            if klass not in masks:
                masks[klass] = cls == klass
            return masks[klass]

        cuffs_uv = np.full((4, 2), np.nan)
        cuffs_count = np.zeros(4, np.int64)
        for k, (b, klass) in enumerate(zip(_CUFF_OF, _CUFF_CLASS)):
            if np.isfinite(uv[b, 0]) and b in assigned:
                cuffs_uv[k], cuffs_count[k] = self._cuff(assigned[b], cuff_mask(klass), (x0, y0))

        self._update_state(uv, count)

        rel = reliability(count, self.cfg.n_min)
        uv_full = self._to_full(uv)
        blobs = Blobs2D(frame, t_us, self.name, uv_full, count, rel, tuple(flags))
        s = 1 / self.scale
        rect_full = (int(x0 * s), int(y0 * s), math.ceil(x1 * s), math.ceil(y1 * s))
        hands = self._candidates(regions[SKIN], lambda: cuff_mask(SHIRT), (x0, y0), exclude=BLOB_INDEX["head"])
        feet = self._candidates(regions[SOCKS], lambda: cuff_mask(TROUSERS), (x0, y0))
        return Tracked2D(blobs, self._to_full(cuffs_uv), cuffs_count, rect_full, hands, feet)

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

    def _cuff(self, part: _Part, klass_px: np.ndarray, origin) -> tuple[np.ndarray, int]:
        """The cuff point of one part: the centroid of the cuff-class pixels (``klass_px``,
        roi bool) within ``cuff_radius_px`` of the part, internal px (NaN with fewer than
        two), and their count. Computed on the part's box grown by the radius."""
        if part.cuff is None:
            x0, y0 = origin
            r = self._cuff_r
            bx0, by0, bx1, by1 = part.box
            h, w = klass_px.shape
            wx0, wy0, wx1, wy1 = max(bx0 - r, 0), max(by0 - r, 0), min(bx1 + r, w), min(by1 + r, h)
            m = part.mask(wx0, wy0, wx1, wy1)
            ring = cv2.dilate(m, self._cuff_kernel)
            ring &= klass_px[wy0:wy1, wx0:wx1].view(np.uint8)
            n = cv2.countNonZero(ring)
            if n >= 2:
                mu, mv = cv2.mean(self._grid[wy0:wy1, wx0:wx1], mask=ring)[:2]  # roi px
                part.cuff = (np.array([mu + x0, mv + y0]), n)
            else:
                part.cuff = (np.array([np.nan, np.nan]), 0)
        return part.cuff

    def _candidates(self, seen, klass_px, origin, exclude: int = -1) -> Candidates:
        """Candidates from the parts ``_group`` saw: the largest four of n_min pixels or
        more (ties in the order seen); ``klass_px()`` gives the cuff-class pixels."""
        keep = [p for p in seen if p.blob != exclude and p.count >= self.cfg.n_min]
        if not keep:
            return Candidates.empty()
        keep.sort(key=lambda p: -p.count)
        keep = keep[:4]
        px = klass_px()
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
            cuv[i], ccnt[i] = self._cuff(p, px, origin)
        return Candidates(self._to_full(uv), cnt, self._to_full(cuv), ccnt, lab)

    def _group(self, mask, blob_ids, pred, rect, uv, count, assigned, flags):
        """Assign the connected regions of one colour class to ``blob_ids``.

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
        x0, y0, x1, y1 = rect
        # Labelling costs about 6 ns a pixel with statistics: label the box of the class's
        # pixels only (comp is then that box's; _Part boxes are in roi px).
        u8 = mask.view(np.uint8)
        ox, oy, bw, bh = cv2.boundingRect(u8)
        if bw == 0:
            return []
        n, comp, stats, cents = cv2.connectedComponentsWithStatsWithAlgorithm(
            u8[oy : oy + bh, ox : ox + bw], 8, cv2.CV_32S, cv2.CCL_GRANA
        )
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
        gate = self.cfg.gate_px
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
