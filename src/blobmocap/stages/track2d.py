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
   heuristic; the multi-view side resolution (stages/sides.py) fixes that in 3-D.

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


class Track2D:
    """The 2DPM stage for one camera: ``open`` once, ``process`` each frame."""

    def __init__(self) -> None:
        self._open = False

    def open(self, camera_name: str, image_size, lut, background, config: Track2DConfig = Track2DConfig()) -> "Track2D":
        """camera_name: the view; image_size: ImageSize of the full-resolution frames;
        lut: a colour.ColourLUT; background: a background.BackgroundModel learnt at the
        internal resolution."""
        self.name = camera_name
        self.cfg = config
        self.full_h, self.full_w = int(image_size[0]), int(image_size[1])
        self.scale = config.internal_width / self.full_w  # full → internal
        self.int_w = config.internal_width
        self.int_h = int(round(self.full_h * self.scale))
        self.lut = lut
        # the LUT's class order is the colour model's; the tracker works in COLOR_CLASSES
        # order (index -1 → slot 0 of this map stays "unknown")
        self._remap = np.full(len(lut.classes) + 1, -1, np.int8)
        for i, name in enumerate(lut.classes):
            if name in COLOR_CLASSES:
                self._remap[i + 1] = COLOR_CLASSES.index(name)
        self.bg = background
        self.prev = np.full((len(BLOBS), 2), np.nan)  # internal px
        self.vel = np.zeros((len(BLOBS), 2))
        self.usual_area = np.full(len(BLOBS), np.nan)  # running mean of each blob's pixel count
        k = config.trunk_open_px
        self._trunk_kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k)) if k > 0 else None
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

    def process(self, frame: int, t_us: int, image: np.ndarray | None, prior_uv: np.ndarray | None = None) -> Tracked2D:
        """Track the blobs in one full-resolution BGR image (None = no frame).

        prior_uv : optional (B, 2) full-resolution px predictions (NaN = none), e.g. the
            previous 3-D blobs projected into this view; they override this view's own
            previous centroids where finite.
        """
        nb = len(BLOBS)
        empty = Tracked2D(
            Blobs2D(frame, t_us, self.name, np.full((nb, 2), np.nan), np.zeros(nb, np.int64), np.zeros(nb)),
            np.full((4, 2), np.nan),
            np.zeros(4, np.int64),
            None,
        )
        if image is None:
            self.reset()
            return _with_flags(empty, ("no_frame",))
        small = cv2.resize(image, (self.int_w, self.int_h), interpolation=cv2.INTER_AREA)
        from blobmocap.background import bounding_rect, foreground_mask  # noqa: PLC0415

        fg = foreground_mask(self.bg, small)
        rect = bounding_rect(fg)
        if rect is None:
            self.reset()
            return _with_flags(empty, ("no_person",))
        x0, y0, x1, y1 = rect
        roi = small[y0:y1, x0:x1]  # bounding_rect's x1, y1 are exclusive
        cls = self._remap[self.lut.identify(roi).astype(np.int64) + 1]
        cls[~fg[y0:y1, x0:x1]] = -1

        uv = np.full((nb, 2), np.nan)
        count = np.zeros(nb, np.int64)
        flags: list[str] = []

        # (2) low resolution: torso centroid from every 2nd pixel (the seed's rough pass).
        # The long sleeves are shirt too and would pull the centroid towards the arms;
        # an opening wider than a sleeve (but narrower than the trunk) removes them.
        low = cls[::2, ::2]
        shirt = (low == SHIRT).astype(np.uint8)
        if self._trunk_kernel is not None:
            shirt = cv2.morphologyEx(shirt, cv2.MORPH_OPEN, self._trunk_kernel)
        if not shirt.any():
            shirt = (low == SHIRT).astype(np.uint8)
        ys, xs = np.nonzero(shirt)
        if len(xs):
            uv[BLOB_INDEX["torso"]] = (xs.mean() * 2 + x0, ys.mean() * 2 + y0)
            count[BLOB_INDEX["torso"]] = len(xs) * 4

        # prediction per blob, internal px
        pred = self.prev + self.vel
        if prior_uv is not None:
            pu = self._to_internal(np.asarray(prior_uv, dtype=np.float64))
            pred = np.where(np.isfinite(pu), pu, pred)

        # (3)+(4) skin and sock blobs
        labels = np.full(cls.shape, -1, np.int8)  # blob index per roi pixel
        regions: dict[int, list] = {}
        for klass, blob_ids in ((SKIN, _SKIN_BLOBS), (SOCKS, _SOCK_BLOBS)):
            regions[klass] = self._group(cls == klass, blob_ids, pred, (x0, y0, x1, y1), uv, count, labels, flags)

        # tracking failure checks: implausible jump from the prediction
        for b in (*_SKIN_BLOBS, *_SOCK_BLOBS):
            if np.all(np.isfinite(uv[b])) and np.all(np.isfinite(pred[b])):
                if np.linalg.norm(uv[b] - pred[b]) > self.cfg.max_jump_px:
                    flags.append(f"jump:{BLOBS[b]}")
                    uv[b] = np.nan
                    count[b] = 0
                    labels[labels == b] = -1

        cuffs_uv, cuffs_count = self._cuffs(cls, labels, (x0, y0), uv)

        # update tracking state
        found = np.isfinite(uv[:, 0])
        newvel = np.where(found[:, None] & np.isfinite(self.prev), uv - self.prev, 0.0)
        self.vel = np.where(found[:, None], 0.5 * self.vel + 0.5 * newvel, 0.0)
        self.prev = np.where(found[:, None], uv, np.nan)
        seen = count > 0
        self.usual_area = np.where(
            seen, np.where(np.isfinite(self.usual_area), 0.8 * self.usual_area + 0.2 * count, count), self.usual_area
        )

        rel = reliability(count, self.cfg.n_min)
        uv_full = self._to_full(uv)
        blobs = Blobs2D(frame, t_us, self.name, uv_full, count, rel, tuple(flags))
        s = 1 / self.scale
        rect_full = (int(x0 * s), int(y0 * s), int(np.ceil(x1 * s)), int(np.ceil(y1 * s)))
        hands = self._candidates(cls, regions[SKIN], (x0, y0), SHIRT, exclude=BLOB_INDEX["head"])
        feet = self._candidates(cls, regions[SOCKS], (x0, y0), TROUSERS)
        return Tracked2D(blobs, self._to_full(cuffs_uv), cuffs_count, rect_full, hands, feet)

    def _candidates(self, cls, regions, origin, cuff_class, exclude: int = -1) -> Candidates:
        """Candidates from the regions ``_group`` saw: (ys, xs, label) pixel sets."""
        x0, y0 = origin
        keep = [(ys, xs, b) for ys, xs, b in regions if b != exclude and len(xs) >= self.cfg.n_min]
        if not keep:
            return Candidates.empty()
        keep.sort(key=lambda r: -len(r[1]))
        keep = keep[:4]
        r = int(np.ceil(self.cfg.cuff_radius_px))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        uv, cnt, cuv, ccnt, lab = [], [], [], [], []
        for ys, xs, b in keep:
            uv.append((xs.mean() + x0, ys.mean() + y0))
            cnt.append(len(xs))
            lab.append(b)
            # cuff: cuff-class pixels within r of the region (on a small window)
            wy0, wy1 = max(ys.min() - r, 0), min(ys.max() + r + 1, cls.shape[0])
            wx0, wx1 = max(xs.min() - r, 0), min(xs.max() + r + 1, cls.shape[1])
            m = np.zeros((wy1 - wy0, wx1 - wx0), np.uint8)
            m[ys - wy0, xs - wx0] = 1
            ring = cv2.dilate(m, kernel).astype(bool) & (cls[wy0:wy1, wx0:wx1] == cuff_class)
            cy, cx = np.nonzero(ring)
            if len(cx) >= 2:
                cuv.append((cx.mean() + wx0 + x0, cy.mean() + wy0 + y0))
                ccnt.append(len(cx))
            else:
                cuv.append((np.nan, np.nan))
                ccnt.append(0)
        return Candidates(
            self._to_full(np.array(uv, float)), np.array(cnt, np.int64), self._to_full(np.array(cuv, float)),
            np.array(ccnt, np.int64), np.array(lab, np.int64),
        )

    def _group(self, mask, blob_ids, pred, rect, uv, count, labels, flags) -> None:
        """Assign the connected regions of one colour class to ``blob_ids``.

        1. Each tracked blob (finite prediction) claims the nearest region within the
           gate (distance from the region's edge).
        2. A region claimed by several blobs is split by k-means only when it is large
           enough to hold them all (area >= 0.85 x the sum of their usual areas) and the
           split gives each at least 0.6 x its usual area;
           otherwise the nearest claimant keeps it and the others go unclaimed.
        3. Unclaimed blobs take the remaining regions: the nearest one within twice the
           gate when there is a prediction, else by the seed's heuristics.
        """
        x0, y0, x1, y1 = rect
        n, comp, stats, cents = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        regions = [i for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= self.cfg.min_region_px]
        if not regions:
            return []
        cents = cents[regions] + (x0, y0)
        areas = stats[regions, cv2.CC_STAT_AREA].astype(np.float64)
        radii = np.sqrt(areas / np.pi)
        gate = self.cfg.gate_px

        def dist(b: int) -> np.ndarray:
            return np.maximum(np.linalg.norm(cents - pred[b], axis=1) - radii, 0.0)

        claims: dict[int, list[int]] = {}
        for b in blob_ids:
            if np.all(np.isfinite(pred[b])):
                d = dist(b)
                j = int(np.argmin(d))
                if d[j] <= gate:
                    claims.setdefault(j, []).append(b)
        splits: dict[int, list[int]] = {}
        for j, bs in list(claims.items()):
            if len(bs) == 1:
                continue
            usual = [self.usual_area[b] for b in bs]
            if all(np.isfinite(usual)) and areas[j] >= 0.85 * sum(usual):
                splits[j] = bs
            else:
                keep = min(bs, key=lambda b: dist(b)[j])
                claims[j] = [keep]
                flags.append("merged:" + "+".join(BLOBS[b] for b in bs))
        claimed = {b for bs in claims.values() for b in bs}
        free = [j for j in range(len(regions)) if j not in claims]
        for b in blob_ids:
            if b in claimed or not free or not np.all(np.isfinite(pred[b])):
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

        seen: list = []  # (ys, xs, blob or -1) of every region and part, for Candidates
        for j in range(len(regions)):
            if j not in claims:
                ys, xs = np.nonzero(comp == regions[j])
                seen.append((ys, xs, -1))
        for j, bs in claims.items():
            ys, xs = np.nonzero(comp == regions[j])
            pts = np.stack([xs + x0, ys + y0], axis=1).astype(np.float64)
            if j in splits:
                parts = self._split(pts, splits[j], pred)
                # a split must give each blob a plausible share of its usual size
                if parts is not None and any(parts[b].sum() < 0.6 * self.usual_area[b] for b in parts):
                    keep = min(splits[j], key=lambda b: np.linalg.norm(cents[j] - pred[b]))
                    parts = {keep: np.ones(len(pts), bool)}
                if parts is None:
                    flags.append("merged:" + "+".join(BLOBS[b] for b in splits[j]))
                    seen.append((ys, xs, -1))
                    continue
            else:
                parts = {bs[0]: np.ones(len(pts), bool)}
            for b, sel in parts.items():
                if not np.any(sel):
                    continue
                uv[b] = pts[sel].mean(axis=0)
                count[b] = int(sel.sum())
                labels[ys[sel], xs[sel]] = b
                seen.append((ys[sel], xs[sel], b))
        return seen

    def _split(self, pts, bs, pred):
        """k-means of one region's pixels into blobs ``bs``, seeded at their predictions.

        Returns {blob: (N,) bool} or None when the clusters do not separate (both
        centres collapse together), which is a tracking failure for those blobs.
        """
        centres = np.stack([pred[b] for b in bs])
        for _ in range(self.cfg.kmeans_iters):
            d = ((pts[:, None, :] - centres[None]) ** 2).sum(axis=2)
            lab = np.argmin(d, axis=1)
            for k in range(len(bs)):
                if np.any(lab == k):
                    centres[k] = pts[lab == k].mean(axis=0)
        sep = min(np.linalg.norm(centres[i] - centres[j]) for i in range(len(bs)) for j in range(i + 1, len(bs)))
        if sep < 2.0:
            return None
        return {b: lab == k for k, b in enumerate(bs)}

    def _cuffs(self, cls, labels, origin, uv):
        """Cuff points: centroid of sleeve / trouser pixels in a ring around each hand / foot."""
        x0, y0 = origin
        out = np.full((4, 2), np.nan)
        cnt = np.zeros(4, np.int64)
        r = int(np.ceil(self.cfg.cuff_radius_px))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        for k, (b, klass) in enumerate(zip(_CUFF_OF, _CUFF_CLASS)):
            if not np.isfinite(uv[b, 0]):
                continue
            m = (labels == b).astype(np.uint8)
            ring = cv2.dilate(m, kernel).astype(bool) & (cls == klass)
            ys, xs = np.nonzero(ring)
            if len(xs) >= 2:
                out[k] = (xs.mean() + x0, ys.mean() + y0)
                cnt[k] = len(xs)
        return out, cnt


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


def _with_flags(t: Tracked2D, flags: tuple[str, ...]) -> Tracked2D:
    b = t.blobs
    return Tracked2D(Blobs2D(b.frame, b.t_us, b.camera, b.uv, b.count, b.reliability, flags), t.cuffs_uv, t.cuffs_count, t.rect)
