"""Multi-view association of hands and feet, and left/right in 3-D (our addition to
METHOD.md §3 step 4 and §4.1 (b)).

The seed labels left and right in each image, assuming the subject faces the camera.
With cameras all around, the views from behind get that backwards, and feet passing
or hands crossing swap labels in single views. Here every view only delivers
*candidate* regions (hand candidates: skin regions other than the head; foot
candidates: sock regions); the labels are decided once, in 3-D:

1. Hypotheses: every pair of candidate rays from two different views that pass
   within ``pair_m`` of each other gives a 3-D point; points out of the body's reach
   (too far from the torso blob, below the floor) are dropped.
2. Support: a hypothesis is supported in a view by that view's candidate nearest to
   its projection, if nearer than ``support_px``. The hypothesis with most supporting
   views (then least residual) wins, is refined on its supporters, and removes them;
   then the second one (at least ``min_sep_m`` away). Predicted positions of the
   previous frame also enter as hypotheses, so a hand seen well stays tracked.
3. Left/right: while tracked, the pairing with the smaller distance to the predicted
   positions; at initialisation, from the facing: the subject faces where the feet
   point (foot centre minus its cuff, the trouser hem, in 3-D), and the subject's left
   is ``up x forward`` of that (hands take the same facing; the seed assumes an
   uncrossed pose at initialisation). A standing check swaps the feet when their
   labels contradict the facing for ``flip_frames`` frames in a row.

The stage returns, per view, a Blobs2D whose hand and foot entries are the
supporting candidates (NaN where a view supports neither), so the 3DPM (Fuse3D) fuses
consistent rays with the seed's eq. 4; the cuff points follow their regions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from blobmocap.conventions import BLOB_INDEX
from blobmocap.geometry.camera import Camera
from blobmocap.geometry.rays import least_squares_point, reliability
from blobmocap.stages.track2d import Candidates, Tracked2D
from blobmocap.types import Blobs2D, Blobs3D

LH, RH, LF, RF = (BLOB_INDEX[n] for n in ("left_hand", "right_hand", "left_foot", "right_foot"))
#: Reach of each pair from the torso blob (m, 1.70 m subject), and (cuff index L, R).
_PAIRS = {"hands": (LH, RH, 1.05, (0, 1)), "feet": (LF, RF, 1.25, (2, 3))}


@dataclass(frozen=True)
class AssociateConfig:
    pair_m: float = 0.06  # two rays of one point pass within this (m)
    support_px: float = 10.0  # a candidate within this of a projection supports it (px)
    min_sep_m: float = 0.08  # two hands (feet) are at least this far apart
    track_gate_m: float = 0.35  # a point farther than this from a prediction is not it
    flip_frames: int = 8
    n_min: int = 6


@dataclass(frozen=True)
class Associated:
    """blobs: per view Blobs2D (hands and feet relabelled); cuffs_uv (C, 4, 2) px and
    cuffs_count (C, 4) in track2d.CUFFS order; facing (3,) unit horizontal or NaN."""

    blobs: list[Blobs2D | None]
    cuffs_uv: np.ndarray
    cuffs_count: np.ndarray
    facing: np.ndarray
    flags: tuple[str, ...]


class Associate:
    def open(self, cameras: Sequence[Camera], height_m: float = 1.70, config: AssociateConfig = AssociateConfig()) -> "Associate":
        self.cams = list(cameras)
        self.cfg = config
        self.scale = height_m / 1.70
        self._disagree = 0
        self._facing = np.full(3, np.nan)
        return self

    def close(self) -> None:
        pass

    def process(self, views: Sequence[Tracked2D | None], torso: np.ndarray, pred: np.ndarray | None) -> Associated:
        """views: per camera; torso: (3,) fused torso blob (m, NaN if unknown);
        pred: (B, 3) predicted 3-D blobs for this frame (NaN = unknown) or None."""
        C = len(self.cams)
        flags: list[str] = []
        out_uv = [None if v is None else v.blobs.uv.copy() for v in views]
        out_cnt = [None if v is None else v.blobs.count.copy() for v in views]
        cuv = np.full((C, 4, 2), np.nan)
        ccnt = np.zeros((C, 4), np.int64)
        points: dict[str, tuple] = {}
        for name, (a, b, reach, (ca, cb)) in _PAIRS.items():
            cands = [None if v is None else (v.hands if name == "hands" else v.feet) for v in views]
            for v in range(C):
                if out_uv[v] is not None:
                    out_uv[v][[a, b]] = np.nan
                    out_cnt[v][[a, b]] = 0
            found = self._find(cands, torso, reach * self.scale, None if pred is None else pred[[a, b]])
            points[name] = found
            for slot, (X, support) in enumerate(found):
                blob, cuff = (a, ca) if slot == 0 else (b, cb)
                for v, k in support.items():
                    c = cands[v]
                    out_uv[v][blob] = c.uv[k]
                    out_cnt[v][blob] = c.count[k]
                    cuv[v, cuff] = c.cuff_uv[k]
                    ccnt[v, cuff] = c.cuff_count[k]
        # facing from the feet: foot points minus their cuffs, in 3-D
        facing = self._facing_from(points["feet"], views)
        if np.all(np.isfinite(facing)):
            self._facing = facing
        facing_now = self._facing
        # left / right
        for name, (a, b, _, (ca, cb)) in _PAIRS.items():
            found = points[name]
            if len(found) == 0:
                continue
            swap = self._decide(found, None if pred is None else pred[[a, b]], facing_now, name, flags)
            if swap:
                for v in range(C):
                    if out_uv[v] is None:
                        continue
                    out_uv[v][[a, b]] = out_uv[v][[b, a]]
                    out_cnt[v][[a, b]] = out_cnt[v][[b, a]]
                    cuv[v, [ca, cb]] = cuv[v, [cb, ca]]
                    ccnt[v, [ca, cb]] = ccnt[v, [cb, ca]]
        blobs = []
        for v, t in enumerate(views):
            if t is None:
                blobs.append(None)
                continue
            bl = t.blobs
            blobs.append(Blobs2D(bl.frame, bl.t_us, bl.camera, out_uv[v], out_cnt[v], reliability(out_cnt[v], self.cfg.n_min), bl.flags))
        return Associated(blobs, cuv, ccnt, facing_now.copy(), tuple(flags))

    # -- hypotheses ---------------------------------------------------------------
    def _rays(self, cands):
        """All candidate rays: list of (view, index, origin, dir)."""
        rays = []
        for v, c in enumerate(cands):
            if c is None or len(c.uv) == 0:
                continue
            o, d = self.cams[v].rays(c.uv)
            for k in range(len(c.uv)):
                rays.append((v, k, o[k], d[k]))
        return rays

    def _find(self, cands, torso, reach, pred) -> list[tuple[np.ndarray, dict[int, int]]]:
        """Up to two 3-D points with their supporting candidates {view: index}."""
        rays = self._rays(cands)
        hyps = []
        for i in range(len(rays)):
            vi, _, oi, di = rays[i]
            for j in range(i + 1, len(rays)):
                vj, _, oj, dj = rays[j]
                if vi == vj:
                    continue
                X, dist = _midpoint(oi, di, oj, dj)
                if X is not None and dist < self.cfg.pair_m:
                    hyps.append(X)
        if pred is not None:
            hyps.extend(p for p in pred if np.all(np.isfinite(p)))
        ok = []
        for X in hyps:
            if X[2] < -0.1:
                continue
            if np.all(np.isfinite(torso)) and np.linalg.norm(X - torso) > reach:
                continue
            ok.append(X)
        used: dict[int, set[int]] = {}
        found = []
        for _ in range(2):
            best = None
            for X in ok:
                if found and np.linalg.norm(X - found[0][0]) < self.cfg.min_sep_m:
                    continue
                support, resid = self._support(X, cands, used)
                if len(support) < 2:
                    continue
                key = (len(support), -resid)
                if best is None or key > best[0]:
                    best = (key, X, support)
            if best is None:
                break
            _, X, support = best
            X = self._refine(support, cands)
            if found and np.linalg.norm(X - found[0][0]) < self.cfg.min_sep_m:
                break
            found.append((X, support))
            for v, k in support.items():
                used.setdefault(v, set()).add(k)
        return found

    def _support(self, X, cands, used) -> tuple[dict[int, int], float]:
        support, resid = {}, 0.0
        for v, c in enumerate(cands):
            if c is None or len(c.uv) == 0:
                continue
            p = self.cams[v].project(X[None])[0]
            if not np.all(np.isfinite(p)):
                continue
            d = np.linalg.norm(c.uv - p, axis=1)
            for k in used.get(v, ()):
                d[k] = np.inf
            k = int(np.argmin(d))
            if d[k] < self.cfg.support_px:
                support[v] = k
                resid += d[k]
        return support, resid

    def _refine(self, support, cands) -> np.ndarray:
        O, D = [], []
        for v, k in support.items():
            o, d = self.cams[v].rays(cands[v].uv[k][None])
            O.append(o[0])
            D.append(d[0])
        return least_squares_point(np.array(O), np.array(D))

    def _facing_from(self, feet, views) -> np.ndarray:
        dirs = []
        for X, support in feet:
            O, D = [], []
            for v, k in support.items():
                cu = views[v].feet.cuff_uv[k]
                if np.all(np.isfinite(cu)):
                    o, d = self.cams[v].rays(cu[None])
                    O.append(o[0])
                    D.append(d[0])
            if len(O) < 2:
                continue
            ankle = least_squares_point(np.array(O), np.array(D))
            h = (X - ankle)[:2]
            if np.linalg.norm(h) > 0.02:
                dirs.append(h / np.linalg.norm(h))
        if not dirs:
            return np.full(3, np.nan)
        f = np.sum(dirs, axis=0)
        n = np.linalg.norm(f)
        if n < 0.5 * len(dirs):
            return np.full(3, np.nan)
        return np.array([f[0] / n, f[1] / n, 0.0])

    def _decide(self, found, pred, facing, name, flags) -> bool:
        """True when found[0] must be the *right* one (swap the slots)."""
        if pred is not None and np.any(np.all(np.isfinite(pred), axis=1)):
            P = np.where(np.isfinite(pred), pred, np.inf)
            if len(found) == 2:
                X0, X1 = found[0][0], found[1][0]
                keep = _d(X0, P[0]) + _d(X1, P[1])
                swap = _d(X0, P[1]) + _d(X1, P[0])
                if np.isfinite(min(keep, swap)):
                    result = swap < keep
                    return self._standing_check(found, facing, name, flags, result)
            else:
                X0 = found[0][0]
                d0, d1 = _d(X0, P[0]), _d(X0, P[1])
                if min(d0, d1) < self.cfg.track_gate_m:
                    return d1 < d0
        # initialisation: from the facing
        if np.all(np.isfinite(facing)) and len(found) == 2:
            left = np.cross([0.0, 0.0, 1.0], facing)
            flags.append(f"init:{name}")
            return bool((found[0][0] - found[1][0]) @ left < 0)
        if len(found) == 2:
            flags.append(f"init-unsure:{name}")
        return False

    def _standing_check(self, found, facing, name, flags, swap: bool) -> bool:
        if name != "feet" or not np.all(np.isfinite(facing)):
            return swap
        L, R = (found[1][0], found[0][0]) if swap else (found[0][0], found[1][0])
        left = np.cross([0.0, 0.0, 1.0], facing)
        self._disagree = self._disagree + 1 if (L - R) @ left < -0.03 else 0
        if self._disagree >= self.cfg.flip_frames:
            self._disagree = 0
            flags.append("flip:feet")
            return not swap
        return swap


def _d(a, b) -> float:
    return float(np.linalg.norm(a - b)) if np.all(np.isfinite(b)) else np.inf


def _midpoint(o1, d1, o2, d2):
    """Midpoint of the closest points of two lines and their distance (None if parallel)."""
    w = o1 - o2
    b = d1 @ d2
    den = 1 - b * b
    if den < 1e-9:
        return None, np.inf
    t1 = (b * (d2 @ w) - (d1 @ w)) / den
    t2 = ((d2 @ w) - b * (d1 @ w)) / den
    if t1 <= 0 or t2 <= 0:
        return None, np.inf
    p1, p2 = o1 + t1 * d1, o2 + t2 * d2
    return (p1 + p2) / 2, float(np.linalg.norm(p1 - p2))
