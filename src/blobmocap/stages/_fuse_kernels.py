"""Numba kernel of the 3DPM (stages/fuse3d.py, METHOD.md §4): one frame's view
selection and eq. 4 in one compiled call, instead of some forty numpy calls on arrays of
a few dozen numbers (where numpy's per-call overhead is the whole cost).

``fuse_consensus`` covers Fuse3D's default settings: the "consensus" view selection with
the epipolar test (closest distance and "in front of both cameras"), the "eq4"
integration, fewer than ``min_views`` rays holding the previous position, the jump gate,
the number of rays and the camera bitmask of each fused point; ``method`` "eq4" or
"lsq". Other settings (``selection`` "seed" / "fallback", the pixel test) keep the numpy
path.
The undistortion stays with OpenCV (one cv2.undistortPoints call per camera, in
Fuse3D.process), so the rays start from the same numbers in both paths.

It follows the numpy path of Fuse3D (``Fuse3DConfig(kernel="numpy")``, the reference)
operation by operation: the same formulas of rays.pairwise_ray_closest, the same
first-of-equals argmax on ties, the subsets of >= 2 views in the same order (by bitmask),
and the subsets' summed reliabilities from the caller (numpy's own matrix product, so
that exact ties are broken alike). What may differ is the last bit of the geometry (numpy's
small matrix products go through BLAS, which fuses multiply-adds and orders sums by the
shape; numba does not contract ``a * b + c`` without ``fastmath``), i.e. ~1e-16 m;
tests/stages/test_fuse3d.py checks the two paths agree within 1e-9 m with the same
views, masks and held flags on random rigs, points, outliers and NaNs.

Compilation: compiled on first use and cached in __pycache__ next to this file
(``cache=True``; see ``stages._numba.jit`` for a read-only install); Fuse3D.open calls it once on a
tiny input so that the first frame is not slow. Speed (one core): about 10 µs for 10
blobs and 4 views, against about 0.3 ms for the numpy path's selection and integration.
"""

from __future__ import annotations

import math

import numpy as np

from blobmocap.stages._numba import jit as _jit

#: sin² below which two rays are parallel: rays._PARALLEL_SIN2 (repeated here so that
#: this module does not import the geometry package; test_fuse3d checks they agree).
PARALLEL_SIN2 = 1e-12


@_jit
def _least_squares(pick, u, centers):
    """rays.least_squares_point of the rays in bitmask ``pick`` (unit directions ``u``,
    origins ``centers``, weight 1 each): solve (Σ M_j) X = Σ M_j O_j, M_j = I - u_j u_jᵀ;
    NaN where det(A) <= PARALLEL_SIN2 (Σw)³ (fewer than two non-parallel rays)."""
    A = np.zeros((3, 3))
    rhs = np.zeros(3)
    wsum = 0.0
    for c in range(u.shape[0]):
        if not (pick >> c) & 1:
            continue
        wsum += 1.0
        uo = u[c, 0] * centers[c, 0] + u[c, 1] * centers[c, 1] + u[c, 2] * centers[c, 2]
        for i in range(3):
            for k in range(3):
                A[i, k] -= u[c, i] * u[c, k]
            rhs[i] += centers[c, i] - u[c, i] * uo
    for i in range(3):
        A[i, i] += wsum
    det = (A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
           - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
           + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]))
    if not det > PARALLEL_SIN2 * wsum * wsum * wsum:
        return np.nan, np.nan, np.nan
    # Cramer's rule (A is 3 x 3 and well conditioned here)
    inv = 1.0 / det
    X0 = (rhs[0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
          - A[0, 1] * (rhs[1] * A[2, 2] - A[1, 2] * rhs[2])
          + A[0, 2] * (rhs[1] * A[2, 1] - A[1, 1] * rhs[2])) * inv
    X1 = (A[0, 0] * (rhs[1] * A[2, 2] - A[1, 2] * rhs[2])
          - rhs[0] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
          + A[0, 2] * (A[1, 0] * rhs[2] - rhs[1] * A[2, 0])) * inv
    X2 = (A[0, 0] * (A[1, 1] * rhs[2] - rhs[1] * A[2, 1])
          - A[0, 1] * (A[1, 0] * rhs[2] - rhs[1] * A[2, 0])
          + rhs[0] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])) * inv
    return X0, X1, X2


@_jit
def fuse_consensus(xy, r_bc, subset_sum, centers, rot, epipolar_m, use_epipolar, min_views, gate, reach_per_us,
                   t_us, prev_xyz, fix_t_us, lsq, near, tie_scale):
    """Fuse one frame: consensus selection, eq. 4 (or the least-squares point), hold, jump gate.

    xy : (C, B, 2) float64, the undistorted (normalised) centroids of every view (any
        value where the view is no candidate).
    r_bc : (B, C) float64, R of the candidate views (R > 0 and a finite centroid, §4.1 a),
        -1 for the others.
    subset_sum : (B, S) float64, ΣR/C over each subset of >= 2 views (S of them, in the
        order of their bitmasks), i.e. Fuse3D's ``r_bc @ _subset_mean``: computed by the
        caller with numpy so that sums equal in exact arithmetic (tied reliabilities are
        common: R comes from integer pixel counts) round as in the numpy path, and the
        consensus breaks such ties the same way.
    centers : (C, 3) m, camera centres; rot : (C, 3, 3) cam_from_world rotations.
    epipolar_m, use_epipolar : the epipolar distance test (off when use_epipolar is False).
    min_views : int, the least number of rays for a fused point.
    gate, reach_per_us : the jump gate (off when gate is False), max speed in m per µs.
    t_us : int, this frame's time; prev_xyz (B, 3) m: the last output (NaN if never seen);
    fix_t_us (B,) int64: the time of each blob's last fix, updated in place where fused.
    lsq : bool, integrate with rays.least_squares_point (Fuse3DConfig method "lsq")
        instead of eq. 4.
    near : (B, 3) m, where each point is expected (NaN rows: not known), and tie_scale
        (m, Fuse3DConfig.tie_near_m; 0: off): for a point with a finite row the
        consistent subsets of one size are ordered by 0.5 ΣR/C + 0.5 / (1 + m /
        tie_scale), m the mean distance of the subset's rays from it (Fuse3D._tie_break).

    Returns ``(xyz (B, 3), views (B,) int64, held (B,) bool, used (B, C) bool,
    reference (B,) int64 (-1 held), fallback (B,) bool, jump (B,) bool, mask (B,) int64)``,
    as Fuse3D documents them (``mask``: bit c set where camera c's ray was used).
    """
    B = r_bc.shape[0]
    C = r_bc.shape[1]
    nan = np.nan
    xyz_out = np.empty((B, 3))
    views_out = np.zeros(B, np.int64)
    held_out = np.ones(B, np.bool_)
    used_out = np.zeros((B, C), np.bool_)
    ref_out = np.full(B, -1, np.int64)
    fallback_out = np.zeros(B, np.bool_)
    jump_out = np.zeros(B, np.bool_)
    mask_out = np.zeros(B, np.int64)
    # per-blob scratch: rays, their pairwise results, agreement bits
    d = np.empty((C, 3))  # d_world = R^T [x, y, 1] (not unit)
    u = np.empty((C, 3))  # unit d
    n = np.empty(C)
    r_c = np.empty(C)  # R of the candidates, -1 for the others
    M = np.empty((C, C))  # u_a · o_b
    G = np.empty((C, C))  # u_a · u_b
    sin2 = np.empty((C, C))
    T = np.empty((C, C))  # unit-ray parameter of a's point closest to line b
    t = np.empty((C, C))  # T in units of |d_a| (NaN for parallel pairs)
    agree_bits = np.zeros(C, np.int64)
    off = np.zeros(C)  # each ray's distance from the point's expected position (``near``)

    for b in range(B):
        # -- candidates (§4.1 a) and rays (§4 "Rays") --------------------------------
        for c in range(C):
            r_c[c] = r_bc[b, c]
            if r_c[c] > 0:
                x = xy[c, b, 0]
                y = xy[c, b, 1]
                for k in range(3):  # the row vector [x, y, 1] @ R
                    d[c, k] = x * rot[c, 0, k] + y * rot[c, 1, k] + rot[c, 2, k]
            else:
                d[c, 0] = nan
                d[c, 1] = nan
                d[c, 2] = nan
            n[c] = math.sqrt(d[c, 0] * d[c, 0] + d[c, 1] * d[c, 1] + d[c, 2] * d[c, 2])
            for k in range(3):
                u[c, k] = d[c, k] / n[c]

        # -- the epipolar test between every pair of views (rays.pairwise_ray_closest) -
        for a in range(C):
            for e in range(C):
                M[a, e] = u[a, 0] * centers[e, 0] + u[a, 1] * centers[e, 1] + u[a, 2] * centers[e, 2]
                g = u[a, 0] * u[e, 0] + u[a, 1] * u[e, 1] + u[a, 2] * u[e, 2]
                G[a, e] = g
                sin2[a, e] = 1.0 - g * g
        for a in range(C):
            for e in range(C):
                p_ae = M[a, a] - M[a, e]  # u_a · (o_a - o_e)
                p_ea = M[e, e] - M[e, a]
                s = sin2[a, e]
                par = 1.0 if s <= PARALLEL_SIN2 else 0.0  # NaN compares False
                T[a, e] = (G[a, e] * p_ea + p_ae) / -(s + par)
        for a in range(C):
            bits = 0
            for e in range(C):
                s = sin2[a, e]
                parallel = s <= PARALLEL_SIN2
                if parallel:
                    # measure from o_a to its foot on line e
                    ta = 0.0
                    tb = -(M[e, e] - M[e, a])
                    t[a, e] = nan
                else:
                    ta = T[a, e]
                    tb = T[e, a]
                    t[a, e] = T[a, e] / n[a]
                g0 = (centers[a, 0] - centers[e, 0]) + ta * u[a, 0] - tb * u[e, 0]
                g1 = (centers[a, 1] - centers[e, 1]) + ta * u[a, 1] - tb * u[e, 1]
                g2 = (centers[a, 2] - centers[e, 2]) + ta * u[a, 2] - tb * u[e, 2]
                dist = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                if use_epipolar and not dist <= epipolar_m:  # NaN fails
                    continue
                # (t[e, a] is written in a later row: the test on it comes below)
                bits |= 1 << e
            agree_bits[a] = bits
        # both closest points in front of their cameras [our choice]; NaN fails
        for a in range(C):
            bits = agree_bits[a]
            for e in range(C):
                if (bits >> e) & 1 and not (t[a, e] > 0 and t[e, a] > 0):
                    bits &= ~(1 << e)
            agree_bits[a] = bits

        # -- the most reliable candidate, and the consensus (Fuse3D._select) ----------
        best = 0
        for c in range(1, C):
            if r_c[c] > r_c[best]:
                best = c
        # The subsets of >= 2 views in bitmask order; a subset is consistent when every
        # ordered pair of it agrees; its score is size + ΣR/C, or with a position ``near``
        # size + 0.5 ΣR/C + 0.5 / (1 + mean ray distance / tie_scale) (first of equals wins).
        has_near = tie_scale > 0 and math.isfinite(near[b, 0]) and math.isfinite(near[b, 1]) \
            and math.isfinite(near[b, 2])
        if has_near:
            for c in range(C):
                if r_c[c] > 0:
                    w0 = near[b, 0] - centers[c, 0]
                    w1 = near[b, 1] - centers[c, 1]
                    w2 = near[b, 2] - centers[c, 2]
                    along = w0 * u[c, 0] + w1 * u[c, 1] + w2 * u[c, 2]
                    off2 = w0 * w0 + w1 * w1 + w2 * w2 - along * along
                    off[c] = math.sqrt(off2) if off2 > 0 else 0.0
                else:
                    off[c] = 0.0
        pick = 0
        pick_score = -np.inf
        s = -1  # the subset's index in subset_sum
        for m in range(1 << C):
            size = 0
            consistent = True
            for a in range(C):
                if (m >> a) & 1:
                    size += 1
                    if (agree_bits[a] | (1 << a)) & m != m:
                        consistent = False
            if size < 2:
                continue
            s += 1
            if not consistent:
                score = -1.0
            elif has_near:
                total = 0.0
                for a in range(C):
                    if (m >> a) & 1:
                        total += off[a]
                score = size + (0.5 * subset_sum[b, s] + 0.5 / (1.0 + (total / size) / tie_scale))
            else:
                score = size + subset_sum[b, s]
            if score > pick_score:
                pick = m
                pick_score = score
        if not pick_score > 0:
            pick = 0
        # the reference: the most reliable selected ray (view 0 when none is)
        ref = 0
        ref_r = -1.0
        views = 0
        for c in range(C):
            if (pick >> c) & 1:
                views += 1
                if r_c[c] > ref_r:
                    ref = c
                    ref_r = r_c[c]

        if lsq:  # -- the least-squares point of the selected rays --------------------
            X0, X1, X2 = _least_squares(pick, u, centers)
        else:  # -- eq. 4 from the pairwise results (Fuse3D._integrate) -------------
            num = 0.0
            den = 0.0
            for c in range(C):
                if (pick >> c) & 1 and c != ref:
                    num += sin2[ref, c] * t[ref, c]
                    den += sin2[ref, c]
            t1 = num / den  # 0 / 0 = NaN: no point
            X0 = centers[ref, 0] + t1 * d[ref, 0]
            X1 = centers[ref, 1] + t1 * d[ref, 1]
            X2 = centers[ref, 2] + t1 * d[ref, 2]
        fused = views >= min_views and math.isfinite(X0) and math.isfinite(X1) and math.isfinite(X2)
        if not fused:  # hold the previous position (NaN if never seen)
            xyz_out[b, 0] = prev_xyz[b, 0]
            xyz_out[b, 1] = prev_xyz[b, 1]
            xyz_out[b, 2] = prev_xyz[b, 2]
            continue
        if gate:  # Fuse3D._gate_jumps
            reach = (t_us - fix_t_us[b]) * reach_per_us
            s0 = X0 - prev_xyz[b, 0]
            s1 = X1 - prev_xyz[b, 1]
            s2 = X2 - prev_xyz[b, 2]
            step2 = s0 * s0 + s1 * s1 + s2 * s2  # NaN where never fixed
            jump_out[b] = step2 > reach * reach and reach > 0
        xyz_out[b, 0] = X0
        xyz_out[b, 1] = X1
        xyz_out[b, 2] = X2
        fix_t_us[b] = t_us
        views_out[b] = views
        held_out[b] = False
        ref_out[b] = ref
        fallback_out[b] = ref != best
        for c in range(C):
            used_out[b, c] = (pick >> c) & 1 == 1
        mask_out[b] = pick
    return xyz_out, views_out, held_out, used_out, ref_out, fallback_out, jump_out, mask_out
