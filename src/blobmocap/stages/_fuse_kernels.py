"""Numba kernel of the 3DPM (stages/fuse3d.py, METHOD.md §4): one frame's view
selection and eq. 4 in one compiled call, instead of some forty numpy calls on arrays of
a few dozen numbers (where numpy's per-call overhead is the whole cost).

``fuse_consensus`` covers Fuse3D's default settings: the "consensus" view selection with
the epipolar test (closest distance and "in front of both cameras"; the best consistent
subset found among the maximal cliques of the agreement graph, ``consensus_pick``, for
any number of cameras up to 64), the "eq4"
integration, fewer than ``min_views`` rays holding the previous position, the jump gate,
the number of rays and the camera bitmask of each fused point; ``method`` "eq4" or
"lsq". Other settings (``selection`` "seed" / "fallback", the pixel test) keep the numpy
path.
The undistortion stays with OpenCV (one cv2.undistortPoints call per camera, in
Fuse3D.process), so the rays start from the same numbers in both paths.

It follows the numpy path of Fuse3D (``Fuse3DConfig(kernel="numpy")``, the reference)
operation by operation: the same formulas of rays.pairwise_ray_closest, the same
first-of-equals argmax on ties, the consensus' pick of the numpy path's enumeration of
every subset in bitmask order (where it has one, C <= 10; the same clique search above
that), and, up to 10 cameras, the subsets' summed reliabilities from the caller (numpy's
own matrix product, so that exact ties are broken alike). What may differ is the last bit of the geometry (numpy's
small matrix products go through BLAS, which fuses multiply-adds and orders sums by the
shape; numba does not contract ``a * b + c`` without ``fastmath``), i.e. ~1e-16 m;
tests/stages/test_fuse3d.py checks the two paths agree within 1e-9 m with the same
views, masks and held flags on random rigs, points, outliers and NaNs.

Compilation: compiled on first use and cached in __pycache__ next to this file
(``cache=True``; see ``stages._numba.jit`` for a read-only install); Fuse3D.open calls it once on a
tiny input so that the first frame is not slow. Speed (one core): about 10 µs for 10
blobs and 4 views, against about 0.3 ms for the numpy path's selection and integration;
about 30 µs for 8 views and 70 µs for 16 (the C² pairwise tests dominate; the clique
search costs about a microsecond per blob).
"""

from __future__ import annotations

import math

import numpy as np

from blobmocap.stages._numba import helper as _helper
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


@_helper
def _popcount(x):
    """The number of set bits of the int64 ``x`` (bit 63 included): the SWAR sum (int64
    arithmetic wraps as uint64 would; the masks clear what ``>>`` shifts in)."""
    x = x - ((x >> 1) & 0x5555555555555555)
    x = (x & 0x3333333333333333) + ((x >> 2) & 0x3333333333333333)
    x = (x + (x >> 4)) & 0x0F0F0F0F0F0F0F0F
    return (x * 0x0101010101010101) >> 56


@_helper
def _clique_score(m, size, r_c, tb_sum, off, has_near, tie_scale):
    """The consensus' score of the consistent subset ``m`` (bitmask, ``size`` views):
    size + ΣR/C, or with ``near`` size + 0.5 ΣR/C + 0.5 / (1 + mean ray offset /
    tie_scale). ΣR/C is ``tb_sum[s]`` where given (s: the index of m among the masks of
    >= 2 bits in increasing order, m - h - 2 with h its highest bit), else the members'
    R summed in camera order, over C; the mean offset the members' ``off`` summed in
    camera order, over size."""
    C = r_c.shape[0]
    if tb_sum.shape[0] > 0:  # (a table only for few cameras: m > 0)
        h = 0
        while m >> (h + 1) != 0:
            h += 1
        frac = tb_sum[m - h - 2]
    else:
        total = 0.0
        for a in range(C):
            if (m >> a) & 1:
                total += r_c[a]
        frac = total / C
    if has_near:
        total = 0.0
        for a in range(C):
            if (m >> a) & 1:
                total += off[a]
        return size + (0.5 * frac + 0.5 / (1.0 + (total / size) / tie_scale))
    return size + frac


@_helper
def _pivot(P, X, adj):
    """Tomita's pivot: the view of P | X with the most neighbours in P (the first of
    equals)."""
    best = 0
    best_n = -1
    PX = P | X
    for a in range(adj.shape[0]):
        if (PX >> a) & 1:
            n = _popcount(P & adj[a])
            if n > best_n:
                best = a
                best_n = n
    return best


@_helper
def _mask_before(a, b):
    """Bitmask ``a`` comes before ``b`` in the enumeration's order (unsigned: bit 63,
    the sign bit of int64, is the highest)."""
    if (a < 0) != (b < 0):
        return b < 0
    return a < b


@_jit
def consensus_pick(adj, r_c, tb_sum, off, has_near, tie_scale):
    """``_consensus_pick`` with its own stack (for tests and callers outside a kernel)."""
    return _consensus_pick(adj, r_c, tb_sum, off, has_near, tie_scale, np.empty((5, adj.shape[0] + 1), np.int64))


@_helper
def _consensus_pick(adj, r_c, tb_sum, off, has_near, tie_scale, stack):
    """The "consensus" view selection of one blob: ``(pick, score)``, the bitmask (int64)
    of the consistent subset of >= 2 views of the highest score and that score (``pick``
    0 and ``score`` -inf where no two views agree). The same pick and score as
    enumerating every subset in bitmask order with first of equals winning (the numpy
    path's ``Fuse3D._select`` for C <= 10; tests/stages/test_fuse3d.py checks it on random
    graphs), without the 2^C loop.

    adj : (C,) int64, the agreement graph: bit e of ``adj[a]`` set where views a != e are
        both candidates and agree both ways (so a subset is consistent exactly when it is
        a clique of it). C <= 64.
    r_c : (C,) float64, R of the candidates (> 0). tb_sum : (S,) float64, ΣR/C of every
        subset of >= 2 views in bitmask order (S = 2^C - C - 1), or empty: summed here
        (see ``_clique_score``). off : (C,) float64, each ray's distance from ``near``;
        has_near, tie_scale : the ``near`` tie-break (``fuse_consensus``). stack : (5, C + 1)
        int64 scratch.

    Why the maximal cliques suffice: adding a view to a consistent subset adds 1 to its
    size and changes the fractional part by more than -0.5 (ΣR/C grows, the ``near``
    term lies in (0, 0.5]), so every consistent subset scores below the maximal cliques
    containing it, and the best subset is a maximal clique; among those of equal score
    the smallest bitmask is the one the enumeration meets first. They are enumerated by
    Bron–Kerbosch with (Tomita) pivoting on bitmasks, iteratively with an explicit stack
    of at most C + 1 frames. Where the fractional part is below 1 for every subset (R < 1
    as eq. 3 gives, with a margin for rounding), a larger clique always wins, so branches
    that cannot reach the largest size found are cut (branch and bound).
    """
    C = adj.shape[0]
    pick = np.int64(0)
    pick_score = -np.inf
    pick_size = 0
    root = np.int64(0)
    r_sum = 0.0
    for a in range(C):
        if adj[a] != 0:
            root |= np.int64(1) << a
            r_sum += r_c[a]
    if root == 0:
        return pick, pick_score
    bound = r_sum / C
    if has_near:
        bound = 0.5 * bound + 0.5
    prune = bound < 1.0 - 1e-9  # then a clique of k views scores below k + 1
    # the stack: R (the clique so far), P (views that extend it), X (views already
    # tried), Q (the views of P still to branch on: P less the pivot's neighbours), |R|
    sR = stack[0]
    sP = stack[1]
    sX = stack[2]
    sQ = stack[3]
    sN = stack[4]
    top = 0
    sR[0] = 0
    sP[0] = root
    sX[0] = 0
    sN[0] = 0
    sQ[0] = root & ~adj[_pivot(root, np.int64(0), adj)]
    while top >= 0:
        q = sQ[top]
        if q == 0:
            top -= 1
            continue
        v = 0
        while not (q >> v) & 1:
            v += 1
        bit = np.int64(1) << v
        sQ[top] = q & ~bit
        P = sP[top]
        X = sX[top]
        sP[top] = P & ~bit
        sX[top] = X | bit
        nR = sR[top] | bit
        nP = P & adj[v]
        nX = X & adj[v]
        size = sN[top] + 1
        if nP == 0:
            if nX == 0 and size >= 2:  # a maximal clique
                if prune and size < pick_size:
                    continue
                score = _clique_score(nR, size, r_c, tb_sum, off, has_near, tie_scale)
                if score > pick_score or (score == pick_score and _mask_before(nR, pick)):
                    pick = nR
                    pick_score = score
                    pick_size = size
            continue
        if prune and size + _popcount(nP) < pick_size:
            continue
        top += 1
        sR[top] = nR
        sP[top] = nP
        sX[top] = nX
        sN[top] = size
        sQ[top] = nP & ~adj[_pivot(nP, nX, adj)]
    if not pick_score > 0:
        return np.int64(0), pick_score
    return pick, pick_score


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
        consensus breaks such ties the same way; or (B, 0) (more than
        Fuse3D's SUBSET_TABLE_MAX_CAMERAS cameras, no table): each clique's R summed in
        camera order here, as the numpy path does then.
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
    adj = np.zeros(C, np.int64)  # the agreement graph: candidates agreeing both ways
    stack = np.empty((5, C + 1), np.int64)  # the clique search's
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
        # The consensus: the consistent subset (every ordered pair agrees) of >= 2 views
        # of the highest score, size + ΣR/C, or with a position ``near`` size + 0.5 ΣR/C
        # + 0.5 / (1 + mean ray distance / tie_scale) (first of equals in bitmask order
        # wins), found among the maximal cliques of the agreement graph (_consensus_pick).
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
        for a in range(C):
            nb = 0
            if r_c[a] > 0:
                for e in range(C):
                    if e != a and r_c[e] > 0 and (agree_bits[a] >> e) & 1 and (agree_bits[e] >> a) & 1:
                        nb |= 1 << e
            adj[a] = nb
        pick, pick_score = _consensus_pick(adj, r_c, subset_sum[b], off, has_near, tie_scale, stack)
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
