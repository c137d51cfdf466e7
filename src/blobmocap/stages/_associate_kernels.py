"""Numba kernels of the association (stages/associate.py): the candidates' rays, the
projections of the hypotheses, the hypotheses and their greedy support (ray_hypotheses,
support_points), the shared pair and the facing, on padded camera-first arrays, so that a
frame costs a handful of compiled calls instead of some two hundred numpy / OpenCV calls
on arrays of a few numbers (where their per-call overhead is the whole cost). All of the
association's compiled code is in this file: numba's cache only watches a kernel's own
file, so a kernel calling into another module's would not be recompiled when that
module changes.

Layout: a kind's candidates (hands or feet) of every camera, camera first and padded:
``uv``, ``cuff_uv`` (C, K, 2) px (NaN padding), ``ncand`` (C,) the number in each view
(0 for a missing view). The flat rays are in Associate's order: view by view, candidate
by candidate, so hypotheses come in the numpy path's order and ties break alike.

They follow the numpy path of Associate (``AssociateConfig(kernel="numpy")``, the
reference) operation by operation, first-of-equals on ties; the two OpenCV functions
are written out as closed formulas in OpenCV's order of operations:

- ``cv2.undistortPoints`` with the (COUNT | EPS, 50, 1e-10) criterion: the fixed-point
  iteration of the 5-coefficient model, stopping when the reprojection is within 1e-10
  px (tests/stages/test_associate.py checks it against OpenCV);
- ``cv2.projectPoints`` with a zero pose of camera-frame points: x = X (1 / Z), the
  radial and tangential terms, then u = fx xd + cx.

What may differ is the last bit of the geometry (the numpy path's small matrix products
go through BLAS, which fuses multiply-adds and orders sums by shape; numba does not
contract ``a * b + c`` without ``fastmath``), i.e. ~1e-16 m; the tests check that the
two paths make the same decisions with positions within 1e-9 m.

Compilation: compiled on first use and cached in __pycache__ next to this file
(``cache=True``; see ``stages._numba.jit`` for a read-only install); Associate.open calls them once
on a tiny input.
"""

from __future__ import annotations

import math

import numpy as np

from blobmocap.stages._numba import helper as _helper
from blobmocap.stages._numba import jit as _jit


@_helper
def _distort(x, y, dist):
    """OpenCV's 5-coefficient lens model: normalised (x, y) → distorted (xd, yd)."""
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    a1 = 2 * x * y
    a2 = r2 + 2 * x * x
    a3 = r2 + 2 * y * y
    cdist = 1 + k1 * r2 + k2 * r4 + k3 * r6
    return x * cdist + p1 * a1 + p2 * a2, y * cdist + p1 * a3 + p2 * a1


@_helper
def _undistort(u, v, K, dist, max_iter, eps):
    """cv2.undistortPoints of one pixel (u, v) → normalised (x, y): OpenCV's iteration
    x = (x0 - delta(x)) / radial(x) from x0 = K⁻¹ (u, v), until ``max_iter`` iterations
    or the reprojection error is below ``eps`` px."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    k1, k2, p1, p2, k3 = dist[0], dist[1], dist[2], dist[3], dist[4]
    ifx = 1.0 / fx
    ify = 1.0 / fy
    x0 = (u - cx) * ifx
    y0 = (v - cy) * ify
    x, y = x0, y0
    error = np.inf
    for _ in range(max_iter):
        if error < eps:
            break
        r2 = x * x + y * y
        icdist = 1.0 / (1 + ((k3 * r2 + k2) * r2 + k1) * r2)
        if icdist < 0:  # OpenCV: the model folds over here, keep the undistorted guess
            x, y = x0, y0
            break
        delta_x = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        delta_y = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (x0 - delta_x) * icdist
        y = (y0 - delta_y) * icdist
        # the reprojection error of the new estimate
        xd, yd = _distort(x, y, dist)
        error = math.sqrt((xd * fx + cx - u) ** 2 + (yd * fy + cy - v) ** 2)
    return x, y


@_helper
def _project(X0, X1, X2, R, t, K, dist):
    """Camera.project of one world point (cv2.projectPoints of R X + t with a zero
    pose): (u, v) px, NaN behind the camera (z <= 1e-9 m)."""
    xc = R[0, 0] * X0 + R[0, 1] * X1 + R[0, 2] * X2 + t[0]
    yc = R[1, 0] * X0 + R[1, 1] * X1 + R[1, 2] * X2 + t[1]
    zc = R[2, 0] * X0 + R[2, 1] * X1 + R[2, 2] * X2 + t[2]
    if not zc > 1e-9:
        return np.nan, np.nan
    iz = 1.0 / zc
    xd, yd = _distort(xc * iz, yc * iz, dist)
    return xd * K[0, 0] + K[0, 2], yd * K[1, 1] + K[1, 2]


@_jit
def undistort_points(uv, K, dist, max_iter, eps):
    """(N, 2) px → (N, 2) normalised coordinates of one camera, as cv2.undistortPoints
    with the criterion (COUNT | EPS, max_iter, eps); NaN pixels give NaN (tests)."""
    out = np.empty((uv.shape[0], 2))
    for i in range(uv.shape[0]):
        if math.isfinite(uv[i, 0]) and math.isfinite(uv[i, 1]):
            out[i, 0], out[i, 1] = _undistort(uv[i, 0], uv[i, 1], K, dist, max_iter, eps)
        else:
            out[i, 0] = out[i, 1] = np.nan
    return out


@_jit
def project_points(X, R, t, K, dist):
    """(N, 3) world points → (N, 2) px of one camera, as Camera.project (tests)."""
    out = np.empty((X.shape[0], 2))
    for i in range(X.shape[0]):
        out[i, 0], out[i, 1] = _project(X[i, 0], X[i, 1], X[i, 2], R, t, K, dist)
    return out


@_jit
def candidate_rays(uv, cuff_uv, ncand, Ks, dists, Rs, centers, max_iter, eps):
    """The rays of a kind's candidates (Associate._rays): flat, view by view.

    uv, cuff_uv : (C, K, 2) px; ncand (C,); Ks (C, 3, 3), dists (C, 5), Rs (C, 3, 3),
    centers (C, 3) the cameras. Returns view (N,) int64, o, d, cuff_d (N, 3): camera
    centre, unit ray through the centroid and through the cuff point (NaN where the
    pixel is NaN), N = ncand.sum().
    """
    C = ncand.shape[0]
    N = 0
    for c in range(C):
        N += ncand[c]
    view = np.empty(N, np.int64)
    o = np.empty((N, 3))
    d = np.empty((N, 3))
    cuff_d = np.empty((N, 3))
    n = 0
    for c in range(C):
        R = Rs[c]
        for k in range(ncand[c]):
            view[n] = c
            o[n, 0], o[n, 1], o[n, 2] = centers[c, 0], centers[c, 1], centers[c, 2]
            for which in range(2):
                src = uv if which == 0 else cuff_uv
                dst = d if which == 0 else cuff_d
                u, v = src[c, k, 0], src[c, k, 1]
                if not (math.isfinite(u) and math.isfinite(v)):
                    dst[n, 0] = dst[n, 1] = dst[n, 2] = np.nan
                    continue
                x, y = _undistort(u, v, Ks[c], dists[c], max_iter, eps)
                # Rᵀ (x, y, 1): the ray in world, then unit length
                d0 = x * R[0, 0] + y * R[1, 0] + R[2, 0]
                d1 = x * R[0, 1] + y * R[1, 1] + R[2, 1]
                d2 = x * R[0, 2] + y * R[1, 2] + R[2, 2]
                s = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                dst[n, 0], dst[n, 1], dst[n, 2] = d0 / s, d1 / s, d2 / s
            n += 1
    return view, o, d, cuff_d


@_jit
def project_hypotheses(X, Rs, ts, Ks, dists):
    """(H, 3) world points → (C, H, 2) px in every camera (NaN behind it)."""
    C, H = Rs.shape[0], X.shape[0]
    P = np.empty((C, H, 2))
    for c in range(C):
        for h in range(H):
            P[c, h, 0], P[c, h, 1] = _project(X[h, 0], X[h, 1], X[h, 2], Rs[c], ts[c], Ks[c], dists[c])
    return P


@_helper
def _lsq_rows(O, Dr, sel, n):
    """geometry.rays.least_squares_point of the rays sel[:n] of (O, Dr), its reference:
    the compiled copy of its small-input path (rays._least_squares_small: the same normal
    equations, solved by Cramer's rule, in the same order; tests/stages/test_associate.py
    checks them bit for bit). NaN when they do not fix a point."""
    a00 = a01 = a02 = a11 = a12 = a22 = b0 = b1 = b2 = 0.0
    for t in range(n):
        r = sel[t]
        ox, oy, oz = O[r, 0], O[r, 1], O[r, 2]
        dx, dy, dz = Dr[r, 0], Dr[r, 1], Dr[r, 2]
        s = math.sqrt(dx * dx + dy * dy + dz * dz)
        ux, uy, uz = dx / s, dy / s, dz / s
        uo = ux * ox + uy * oy + uz * oz
        a00 += 1.0 - ux * ux
        a11 += 1.0 - uy * uy
        a22 += 1.0 - uz * uz
        a01 -= ux * uy
        a02 -= ux * uz
        a12 -= uy * uz
        b0 += ox - ux * uo
        b1 += oy - uy * uo
        b2 += oz - uz * uo
    out = np.empty(3)
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    fn = np.float64(n)
    if not det > 1e-12 * (fn * fn * fn):  # geometry.rays._PARALLEL_SIN2 · n³ (exact: n <= C)
        out[0] = out[1] = out[2] = np.nan
        return out
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    out[0] = (c00 * b0 + c01 * b1 + c02 * b2) / det
    out[1] = (c01 * b0 + c11 * b1 + c12 * b2) / det
    out[2] = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return out


@_jit
def shared_pair(P, cand_uv, ncand, X, support_px, min_sep, o, d, first_n, exclusive):
    """Associate._shared_pair and the refinement of its two points (Associate._find):
    two points that may share candidates, in place of a single point supported by
    ``first_n`` views.

    P (C, H, 2) px, cand_uv (C, K, 2), ncand (C,), X (H, 3) as for support_points but
    with every camera (a view with no candidates supports nothing); o, d the flat rays;
    exclusive: the two may not share a candidate (the hands).
    Returns (ok, points (2, 3) m, support (2, C) candidate index or -1): ok False when
    no pair explains more candidates, or the refined points are not ``min_sep`` apart.
    """
    C, H = P.shape[0], P.shape[1]
    K = cand_uv.shape[1]
    points = np.full((2, 3), np.nan)
    support = np.full((2, C), -1, np.int64)
    # nearest candidate of each view to each hypothesis (first of equals), as argmin
    kb = np.zeros((C, H), np.int64)
    dk = np.full((C, H), np.inf)
    for c in range(C):
        for h in range(H):
            for k in range(ncand[c]):
                dx = P[c, h, 0] - cand_uv[c, k, 0]
                dy = P[c, h, 1] - cand_uv[c, k, 1]
                dd = math.sqrt(dx * dx + dy * dy)
                if dd < dk[c, h]:  # NaN (behind the camera) never wins: stays inf
                    dk[c, h], kb[c, h] = dd, k
    nsup = np.zeros(H, np.int64)
    resid = np.zeros(H)
    for h in range(H):
        r = 0.0
        for c in range(C):
            if dk[c, h] < support_px:
                nsup[h] += 1
                r = dk[c, h] if c == 0 else r + dk[c, h]
        resid[h] = r
    # every pair (a, b), a before b, of hypotheses with two supporting views
    best_expl, best_views, best_res = -1, -1, np.inf
    best_a = best_b = -1
    for a in range(H):
        if nsup[a] < 2:
            continue
        for b in range(a + 1, H):
            if nsup[b] < 2:
                continue
            if math.sqrt((X[a, 0] - X[b, 0]) ** 2 + (X[a, 1] - X[b, 1]) ** 2 + (X[a, 2] - X[b, 2]) ** 2) < min_sep:
                continue
            own_a = own_b = False
            shares = False
            explained = nsup[a]
            for c in range(C):
                sa, sb = dk[c, a] < support_px, dk[c, b] < support_px
                # the candidate ids differ (a view not supporting one counts as id -1)
                differ = (sa != sb) or (sa and kb[c, a] != kb[c, b])
                if sa and differ:
                    own_a = True
                if sb and differ:
                    own_b = True
                    explained += 1
                if sa and sb and not differ:
                    shares = True
            if not (own_a and own_b and explained > first_n) or (exclusive and shares):
                continue
            # lexicographic: explained, then supporting views, then residual, then order
            views_ab = nsup[a] + nsup[b]
            res = resid[a] + resid[b]
            if (explained > best_expl or (explained == best_expl and views_ab > best_views)
                    or (explained == best_expl and views_ab == best_views and res < best_res)):
                best_expl, best_views, best_res, best_a, best_b = explained, views_ab, res, a, b
    if best_a < 0:  # no pair
        return False, points, support
    rows = np.empty(C, np.int64)
    offset = np.zeros(C + 1, np.int64)
    for c in range(C):
        offset[c + 1] = offset[c] + ncand[c]
    for slot in range(2):
        h, g = (best_a, best_b) if slot == 0 else (best_b, best_a)
        # A shared candidate supports only the point it is nearer to, unless that leaves
        # this point fewer than two views (see Associate._shared_pair).
        nmine = 0
        for c in range(C):
            if dk[c, h] < support_px and not (
                    dk[c, g] < support_px and kb[c, h] == kb[c, g] and dk[c, g] < dk[c, h]):
                nmine += 1
        n = 0
        for c in range(C):
            if dk[c, h] < support_px and (nmine < 2 or not (
                    dk[c, g] < support_px and kb[c, h] == kb[c, g] and dk[c, g] < dk[c, h])):
                support[slot, c] = kb[c, h]
                rows[n] = offset[c] + kb[c, h]
                n += 1
        p = _lsq_rows(o, d, rows, n)
        points[slot, 0], points[slot, 1], points[slot, 2] = p[0], p[1], p[2]
    sep = math.sqrt((points[0, 0] - points[1, 0]) ** 2 + (points[0, 1] - points[1, 1]) ** 2
                    + (points[0, 2] - points[1, 2]) ** 2)
    if not sep >= min_sep:  # NaN: no point
        return False, points, support
    return True, points, support


@_jit
def facing_from(points, support, nfound, ncand, o, cuff_d, grounded):
    """Associate._facing_from: the horizontal unit facing (3,) from the feet found
    (points (2, 3), support (2, C)), foot centre minus its cuff point; NaN if none."""
    C = ncand.shape[0]
    offset = np.zeros(C + 1, np.int64)
    for c in range(C):
        offset[c + 1] = offset[c] + ncand[c]
    rows = np.empty(C, np.int64)
    f0 = f1 = 0.0
    ndirs = 0
    for j in range(nfound):
        if points[j, 2] > grounded:
            continue  # a foot in the air (a kick, a swing) points anywhere
        n = 0
        for c in range(C):
            k = support[j, c]
            if k >= 0 and math.isfinite(cuff_d[offset[c] + k, 0]):
                rows[n] = offset[c] + k
                n += 1
        if n < 2:
            continue
        ankle = _lsq_rows(o, cuff_d, rows, n)
        h0 = points[j, 0] - ankle[0]
        h1 = points[j, 1] - ankle[1]
        hn = math.sqrt(h0 * h0 + h1 * h1)
        if hn > 0.02:
            f0 = h0 / hn if ndirs == 0 else f0 + h0 / hn
            f1 = h1 / hn if ndirs == 0 else f1 + h1 / hn
            ndirs += 1
    out = np.full(3, np.nan)
    if ndirs == 0:
        return out
    fn = math.sqrt(f0 * f0 + f1 * f1)
    if fn < 0.5 * ndirs:
        return out
    out[0], out[1], out[2] = f0 / fn, f1 / fn, 0.0
    return out


#: decide's flag codes (Associate turns them into its flags)
FLAG_NONE, FLAG_INIT, FLAG_INIT_UNSURE, FLAG_FLIP = 0, 1, 2, 3


@_helper
def _dist_to(X, P, r):
    """associate._d(X, P[r]): the distance, inf where the prediction has a NaN."""
    if not (math.isfinite(P[r, 0]) and math.isfinite(P[r, 1]) and math.isfinite(P[r, 2])):
        return np.inf
    return math.sqrt((X[0] - P[r, 0]) ** 2 + (X[1] - P[r, 1]) ** 2 + (X[2] - P[r, 2]) ** 2)


@_jit
def decide(points, nfound, pred, feet, facing, state, track_gate, ambiguous, side_margin, grounded,
           flip_lateral, flip_frames, drift_lateral, drift_frames, flip_cos, flip_sin):
    """Associate._decide and _standing_check: whether points[0] must be the *right*
    one (swap the slots).

    points (2, 3) m, nfound >= 1 of them; pred (2, 3) the pair's predictions (NaN rows:
    unknown; all NaN: none); feet: the pair is the feet (the sideways test and the
    standing check); facing (3,) or NaN; state (2,) int64, the standing check's two
    counts (frames in a row of a clear contradiction; the slight-contradiction score),
    updated in place; flip_frames, drift_frames: the counts that swap the feet (frames:
    Associate.open converts AssociateConfig's seconds at the session's fps). Returns
    (swap, flag code FLAG_*).
    """
    X0 = points[0]
    X1 = points[1]
    face = math.isfinite(facing[0]) and math.isfinite(facing[1]) and math.isfinite(facing[2])
    # the subject's left, up x facing = (-f1, f0, 0)
    l0, l1 = -facing[1], facing[0]
    has_pred = False
    for r in range(2):
        if math.isfinite(pred[r, 0]) and math.isfinite(pred[r, 1]) and math.isfinite(pred[r, 2]):
            has_pred = True
    if has_pred:
        if nfound == 2:
            keep = _dist_to(X0, pred, 0) + _dist_to(X1, pred, 1)
            swap_cost = _dist_to(X0, pred, 1) + _dist_to(X1, pred, 0)
            lo = swap_cost if swap_cost < keep else keep  # Python's min
            if math.isfinite(lo):
                result = swap_cost < keep
                if feet and face and abs(keep - swap_cost) < ambiguous:
                    # feet passing each other: the left foot stays on the subject's left
                    lateral = (X0[0] - X1[0]) * l0 + (X0[1] - X1[1]) * l1
                    if abs(lateral) > side_margin:
                        result = lateral < 0
                if not (feet and face):
                    return result, FLAG_NONE
                # the standing check
                if result:
                    L, R = X1, X0
                else:
                    L, R = X0, X1
                top = R[2] if R[2] > L[2] else L[2]  # Python's max
                if top > grounded:
                    return result, FLAG_NONE  # judge the sides only with both feet on the floor
                dx, dy = L[0] - R[0], L[1] - R[1]
                side = dx * l0 + dy * l1
                # a clear contradiction holds with the facing turned either way by the
                # tolerance too (cos, sin): a facing some 60 degrees off makes wide feet
                # look crossed
                side_p = dx * (l0 * flip_cos - l1 * flip_sin) + dy * (l0 * flip_sin + l1 * flip_cos)
                side_m = dx * (l0 * flip_cos + l1 * flip_sin) + dy * (l1 * flip_cos - l0 * flip_sin)
                worst = side
                best = side
                if side_p > worst:
                    worst = side_p
                if side_m > worst:
                    worst = side_m
                if side_p < best:
                    best = side_p
                if side_m < best:
                    best = side_m
                # a score, as the hands' check: a frame that bears the labels out as
                # clearly takes one off, one that says neither (a facing estimate off by
                # more than the tolerance on one frame) leaves it
                if worst < -flip_lateral:
                    state[0] += 1
                elif best > flip_lateral and state[0] > 0:
                    state[0] -= 1
                if side < -drift_lateral:
                    state[1] += 1
                elif side > drift_lateral and state[1] > 0:
                    state[1] -= 1
                if state[0] >= flip_frames or state[1] >= drift_frames:
                    state[0] = 0
                    state[1] = 0
                    return not result, FLAG_FLIP
                return result, FLAG_NONE
        else:
            d0 = _dist_to(X0, pred, 0)
            d1 = _dist_to(X0, pred, 1)
            lo = d1 if d1 < d0 else d0
            if lo < track_gate:
                return d1 < d0, FLAG_NONE
    # initialisation: from the facing
    if face and nfound == 2:
        return (X0[0] - X1[0]) * l0 + (X0[1] - X1[1]) * l1 < 0, FLAG_INIT
    if nfound == 2:
        return False, FLAG_INIT_UNSURE
    return False, FLAG_NONE


@_jit
def assign(out_uv, out_cnt, cuv, ccnt, points4, uv, count, cuff_uv, cuff_count, points, support, nfound,
           a, b, ca, cb, swap):
    """Write a pair's supporting candidates into the outputs (in place): slot 0 to blob
    ``a`` / cuff ``ca`` and slot 1 to ``b`` / ``cb``, the other way round when ``swap``.

    out_uv (C, B, 2), out_cnt (C, B), cuv (C, 4, 2), ccnt (C, 4), points4 (4, 3); the
    candidates as in candidate_rays, with their counts (C, K); points (2, 3), support
    (2, C) as support_points returns them.
    """
    for slot in range(nfound):
        first = (slot == 0) != swap
        blob = a if first else b
        cuff = ca if first else cb
        for i in range(3):
            points4[cuff, i] = points[slot, i]
        for c in range(support.shape[1]):
            k = support[slot, c]
            if k < 0:
                continue
            out_uv[c, blob, 0], out_uv[c, blob, 1] = uv[c, k, 0], uv[c, k, 1]
            out_cnt[c, blob] = count[c, k]
            cuv[c, cuff, 0], cuv[c, cuff, 1] = cuff_uv[c, k, 0], cuff_uv[c, k, 1]
            ccnt[c, cuff] = cuff_count[c, k]


# -- the hypotheses and their support ---------------------------------------------------
#
# The same float64 operations in the same order as Associate's numpy path
# (AssociateConfig(kernel="numpy")): sums of three products left to right, as numpy's
# reductions over a length-3 axis; first-of-equals argmin. One difference that cannot
# matter in practice: the numpy path's distance between two refined points
# (np.linalg.norm, BLAS ddot) may differ in the last bit from the sum here; it is
# compared with min_sep_m only.


@_jit
def ray_hypotheses(view, o, d, pair_m, pred, torso, reach):
    """Associate._hypotheses: the midpoints of every pair of rays from two views that
    pass within ``pair_m`` (closest points in front of both cameras), in pair order, then
    the finite rows of ``pred`` ((P, 3), P may be 0), minus the points under the floor
    (z < -0.1 m) and, when ``torso`` (3,) is finite, farther than ``reach`` from it.

    view : (N,) int64; o, d : (N, 3) float64 ray origins and unit directions (NaN rows:
    no ray). Returns (H, 3) float64 m.
    """
    n = view.shape[0]
    X = np.empty((n * (n - 1) // 2 + pred.shape[0], 3))
    m = 0
    for i in range(n):
        for j in range(i + 1, n):
            if view[i] == view[j]:
                continue
            w0 = o[i, 0] - o[j, 0]
            w1 = o[i, 1] - o[j, 1]
            w2 = o[i, 2] - o[j, 2]
            b = d[i, 0] * d[j, 0] + d[i, 1] * d[j, 1] + d[i, 2] * d[j, 2]
            den = 1 - b * b
            dwi = d[i, 0] * w0 + d[i, 1] * w1 + d[i, 2] * w2
            dwj = d[j, 0] * w0 + d[j, 1] * w1 + d[j, 2] * w2
            t1 = (b * dwj - dwi) / den
            t2 = (dwj - b * dwi) / den
            p10 = o[i, 0] + t1 * d[i, 0]
            p11 = o[i, 1] + t1 * d[i, 1]
            p12 = o[i, 2] + t1 * d[i, 2]
            p20 = o[j, 0] + t2 * d[j, 0]
            p21 = o[j, 1] + t2 * d[j, 1]
            p22 = o[j, 2] + t2 * d[j, 2]
            gap = math.sqrt((p10 - p20) ** 2 + (p11 - p21) ** 2 + (p12 - p22) ** 2)
            # parallel rays, rays meeting behind a camera and NaN rays (every comparison
            # False) give no hypothesis
            if den >= 1e-9 and t1 > 0 and t2 > 0 and gap < pair_m:
                X[m, 0] = (p10 + p20) / 2
                X[m, 1] = (p11 + p21) / 2
                X[m, 2] = (p12 + p22) / 2
                m += 1
    for i in range(pred.shape[0]):
        if math.isfinite(pred[i, 0]) and math.isfinite(pred[i, 1]) and math.isfinite(pred[i, 2]):
            X[m, 0], X[m, 1], X[m, 2] = pred[i, 0], pred[i, 1], pred[i, 2]
            m += 1
    use_torso = math.isfinite(torso[0]) and math.isfinite(torso[1]) and math.isfinite(torso[2])
    k = 0
    for i in range(m):
        if X[i, 2] < -0.1:
            continue
        if use_torso and math.sqrt((X[i, 0] - torso[0]) ** 2 + (X[i, 1] - torso[1]) ** 2
                                   + (X[i, 2] - torso[2]) ** 2) > reach:
            continue
        X[k, 0], X[k, 1], X[k, 2] = X[i, 0], X[i, 1], X[i, 2]
        k += 1
    out = np.empty((k, 3))
    for i in range(k):
        out[i, 0], out[i, 1], out[i, 2] = X[i, 0], X[i, 1], X[i, 2]
    return out


@_jit
def support_points(P, cand_uv, ncand, X, support_px, min_sep, o, d, rows):
    """Associate._find after the projections: up to two points with their supporting
    candidates.

    P : (V, H, 2) px projections of the H hypotheses X (H, 3) into V views (NaN: behind
    the camera; Associate passes every camera, and a view with ncand 0 supports nothing);
    cand_uv : (V, K, 2) px those views' candidates (ncand (V,) of them each); o, d : the
    rays, rows (V, K) int64 each candidate's row in them. Returns (points (2, 3) m, support (2, V) int64 candidate index or -1, count).
    """
    V, H = P.shape[0], P.shape[1]
    K = cand_uv.shape[1]
    D = np.empty((V, H, K))
    for i in range(V):
        for h in range(H):
            for k in range(K):
                D[i, h, k] = np.inf
                if k < ncand[i]:
                    dx = P[i, h, 0] - cand_uv[i, k, 0]
                    dy = P[i, h, 1] - cand_uv[i, k, 1]
                    dd = math.sqrt(dx * dx + dy * dy)
                    if not math.isnan(dd):
                        D[i, h, k] = dd
    points = np.full((2, 3), np.nan)
    support = np.full((2, V), -1, np.int64)
    kbest = np.empty((V, H), np.int64)
    dk = np.empty((V, H))
    nfound = 0
    for it in range(2):
        for i in range(V):
            for h in range(H):
                best = 0
                for k in range(1, K):
                    if D[i, h, k] < D[i, h, best]:
                        best = k
                kbest[i, h] = best
                dk[i, h] = D[i, h, best]
        top = -1
        h_best = -1
        r_best = np.inf
        for h in range(H):
            ns = 0
            resid = 0.0
            for i in range(V):
                if dk[i, h] < support_px:
                    ns += 1
                    resid = dk[i, h] if i == 0 else resid + dk[i, h]
                elif i == 0:
                    resid = 0.0
                else:
                    resid = resid + 0.0
            if ns < 2:
                continue
            if nfound and math.sqrt((X[h, 0] - points[0, 0]) ** 2 + (X[h, 1] - points[0, 1]) ** 2
                                    + (X[h, 2] - points[0, 2]) ** 2) < min_sep:
                continue
            # most supporting views, then the least summed distance, then the first
            if ns > top or (ns == top and resid < r_best):
                top, h_best, r_best = ns, h, resid
        if h_best < 0:
            break
        n = 0
        for i in range(V):
            if dk[i, h_best] < support_px:
                n += 1
        sel = np.empty(n, np.int64)
        n = 0
        for i in range(V):
            if dk[i, h_best] < support_px:
                sel[n] = rows[i, kbest[i, h_best]]
                n += 1
        Xr = _lsq_rows(o, d, sel, sel.shape[0])
        if nfound and math.sqrt((Xr[0] - points[0, 0]) ** 2 + (Xr[1] - points[0, 1]) ** 2
                                + (Xr[2] - points[0, 2]) ** 2) < min_sep:
            break
        points[nfound, 0], points[nfound, 1], points[nfound, 2] = Xr[0], Xr[1], Xr[2]
        for i in range(V):
            if dk[i, h_best] < support_px:
                k = kbest[i, h_best]
                support[nfound, i] = k
                for h in range(H):
                    D[i, h, k] = np.inf  # used by this point
        nfound += 1
    return points, support, nfound
