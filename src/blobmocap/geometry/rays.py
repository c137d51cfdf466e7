"""Ray maths of the 3-D blob reconstruction (METHOD.md §4: eq. 3, view selection, eq. 4).

Pure, vectorised numpy; no cameras, no state: eq. 3 (:func:`reliability`), the distance
between rays for the epipolar test (:func:`ray_ray_closest`, and
:func:`pairwise_ray_closest` for all pairs at once), eq. 4 (:func:`closest_point_on_ray`)
and the symmetric alternative (:func:`least_squares_point`). The 3DPM stage
(:mod:`blobmocap.stages.fuse3d`) builds on them.

Convention:
    A ray (a line, really) is an origin ``o`` (m, world) and a direction ``d`` (any
    non-zero length; normalised inside where it matters). Points on it are ``o + t d``.
    Every function broadcasts over leading axes ``...``; the last axis is x, y, z. NaN in
    a ray makes that ray "absent": the functions below ignore it or answer NaN, as each
    one documents, and never raise for it.
"""

from __future__ import annotations

import math

import numpy as np

#: sin² of the smallest angle between two directions still treated as non-parallel
#: (1e-12 ↔ about 1e-6 rad): below it a pair of rays does not fix a point.
_PARALLEL_SIN2 = 1e-12
_EYE3 = np.eye(3)
_EYE3.flags.writeable = False


def reliability(count: np.ndarray, n_min: float) -> np.ndarray:
    """Reliability R of 2-D blobs from their pixel counts (METHOD.md §4.1, eq. 3).

    **[our choice]** (the seed's formula is lost): ``R = 0`` when ``N_c < N_min``,
    otherwise ``R = 1 - N_min / (N_c + 1)``. R grows with the count, lies in
    ``[0, 1)``, and only the order of R values is used.

    count : (...) int or float, pixels assigned to each blob (NaN counts give R = 0).
    n_min : float > 0, pixels, the least count for a blob to exist.
    Returns (...) float64 R, same shape as ``count``.
    """
    if not np.isfinite(n_min) or n_min <= 0:
        raise ValueError(f"n_min: expected a finite number of pixels > 0, got {n_min!r}")
    n = np.asarray(count, dtype=np.float64)
    ok = n >= n_min  # NaN compares False
    return np.where(ok, 1.0 - n_min / (np.where(ok, n, 0.0) + 1.0), 0.0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def ray_ray_closest(
    o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest approach of two lines ``o1 + t1 d1`` and ``o2 + t2 d2``.

    o1, d1, o2, d2 : (..., 3) float, m (origins) and any-length directions; broadcast
        against each other.
    Returns ``(dist, t1, t2)``, each (...) float64: the distance between the lines (m)
    and the parameters of the two closest points, in units of ``|d1|`` and ``|d2|``.

    Parallel lines (angle below ~1e-6 rad) have no unique closest pair: ``dist`` is the
    distance between the two lines and ``t1``, ``t2`` are NaN. NaN in either ray gives NaN
    out.

    Convention:
        Lines, not half-lines: a negative ``t`` is a point behind that ray's origin; the
        caller decides whether that is acceptable (the 3DPM rejects it).
    """
    o1, d1, o2, d2 = (np.asarray(a, dtype=np.float64) for a in (o1, d1, o2, d2))
    w0 = o1 - o2
    a = _dot(d1, d1)
    b = _dot(d1, d2)
    c = _dot(d2, d2)
    d = _dot(d1, w0)
    e = _dot(d2, w0)
    den = a * c - b * b  # = |d1|² |d2|² sin²(angle)
    with np.errstate(invalid="ignore", divide="ignore"):
        parallel = den <= _PARALLEL_SIN2 * a * c  # NaN compares False
        t1 = (b * e - c * d) / den
        t2 = (a * e - b * d) / den
        # parallel: measure from o1 to its foot on line 2
        s1 = np.where(parallel, 0.0, t1)
        s2 = np.where(parallel, e / c, t2)
    gap = w0 + s1[..., None] * d1 - s2[..., None] * d2
    nan = np.where(parallel, np.nan, 0.0)
    return np.sqrt(_dot(gap, gap)), t1 + nan, t2 + nan


def ray_ray_distance(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Closest distance (m) between lines ``o1 + t d1`` and ``o2 + t d2``.

    Shapes as :func:`ray_ray_closest` (broadcast (..., 3) → (...)); parallel lines give the
    distance between them; NaN in gives NaN out.
    """
    return ray_ray_closest(o1, d1, o2, d2)[0]


def pairwise_ray_closest(O: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ray_ray_closest` between every pair of J rays, in one pass.

    O : (..., J, 3) float, m, origins (e.g. the (C, 3) camera centres, broadcast).
    D : (..., J, 3) float, any-length directions (e.g. (B, C, 3): one ray per blob and view).
    Returns ``(dist, t, sin2)``, each (..., J, J) float64:

    * ``dist[..., a, b]``, m: the distance between lines a and b (symmetric, 0 on the
      diagonal);
    * ``t[..., a, b]``: the parameter along ray a (units of ``|d_a|``) of its point closest
      to line b, so the pair's other parameter is ``t[..., b, a]``; NaN for parallel pairs,
      the diagonal included;
    * ``sin2[..., a, b]``: sin² of the angle between the two rays.

    A ray with NaN gives NaN in its rows and columns.
    """
    O = np.asarray(O, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    if O.ndim < 2 or D.ndim < 2 or O.shape[-1] != 3 or D.shape[-1] != 3 or O.shape[-2] != D.shape[-2]:
        raise ValueError(f"pairwise_ray_closest: O and D expected (..., J, 3) with one J, got {O.shape} and {D.shape}")
    # (Array methods rather than np.* functions, and no errstate: the 3DPM calls this every
    # frame on tiny arrays, where numpy's per-call overhead is the whole cost.)
    n = np.sqrt((D * D).sum(axis=-1))[..., None]
    U = D / n
    M = U @ O.swapaxes(-1, -2)  # u_a · o_b
    P = M.diagonal(0, -2, -1)[..., :, None] - M  # u_a · (o_a - o_b); exactly 0 on the diagonal
    Pt = P.swapaxes(-1, -2)
    G = U @ U.swapaxes(-1, -2)  # cos(angle)
    sin2 = 1.0 - G * G
    parallel = sin2 <= _PARALLEL_SIN2  # the diagonal at least; NaN compares False
    # Unit-ray parameter of a's point closest to b; "+ parallel" keeps the division finite
    # (the diagonal gives exactly 0, other parallel pairs are replaced below).
    T = (G * Pt + P) / -(sin2 + parallel)
    Ta, Tb = T, T.swapaxes(-1, -2)
    if parallel.sum() > parallel.diagonal(0, -2, -1).sum():
        # parallel pairs off the diagonal: measure from o_a to its foot on line b
        Ta = np.where(parallel, 0.0, Ta)
        Tb = np.where(parallel, -Pt, Tb)
    W0 = O[..., :, None, :] - O[..., None, :, :]  # o_a - o_b
    gap = W0 + Ta[..., None] * U[..., :, None, :] - Tb[..., None] * U[..., None, :, :]
    dist = np.sqrt((gap * gap).sum(axis=-1))
    T = T / n  # a new array: Ta / Tb may be views of the old one
    T[parallel] = np.nan
    return dist, T, sin2


def _clean_rays(
    O: np.ndarray, D: np.ndarray, w: np.ndarray | None, name: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit directions U and origins O (..., J, 3) with dropped rays zeroed, and their
    weights (..., J): rays with NaN, a zero direction or a weight that is not > 0 get
    weight 0 (and finite zeros, so that they add nothing)."""
    O = np.asarray(O, dtype=np.float64)
    D = np.asarray(D, dtype=np.float64)
    if O.ndim < 2 or D.ndim < 2 or O.shape[-1] != 3 or D.shape[-1] != 3:
        raise ValueError(f"{name}: O and D expected (..., J, 3), got {O.shape} and {D.shape}")
    n2 = (D * D).sum(axis=-1)
    ok = (n2 > 0) & (n2 < np.inf) & np.isfinite(O).all(axis=-1)  # NaN compares False
    if w is not None:
        w = np.asarray(w, dtype=np.float64)
        ok = ok & (w > 0)
    if not ok.all():
        D = np.where(ok[..., None], D, 0.0)
        O = np.where(ok[..., None], O, 0.0)
        n2 = np.where(ok, n2, 1.0)
    ww = ok.astype(np.float64) if w is None else np.where(ok, w, 0.0)
    return D / np.sqrt(n2)[..., None], np.broadcast_to(O, np.broadcast_shapes(O.shape, D.shape)), ww


def closest_point_on_ray(
    o1: np.ndarray, d1: np.ndarray, O: np.ndarray, D: np.ndarray, w: np.ndarray | None = None
) -> np.ndarray:
    """The point on ray 1 closest to the other rays: METHOD.md §4.2, eq. 4, exactly.

    Minimises over ``t1`` the sum ``Σ_j w_j |M_j (o1 + t1 d1 - O_j)|²`` with
    ``M_j = I - d_j d_jᵀ`` (``d_j`` unit), whose solution is

        t1 = - Σ_j w_j d1ᵀ M_j (o1 - O_j) / Σ_j w_j d1ᵀ M_j d1,      T = o1 + t1 d1.

    The seed's eq. 4 is ``w = 1``. Written literally, with the 3×3 ``M_j``: this is the
    reference implementation (the 3DPM stage computes the same number from its pairwise
    ray results, and its tests compare the two). Ray 1 itself may be among the rows: its
    term is zero (``M_1 d1 = 0``, ``o1 - O_1 = 0``).

    o1, d1 : (..., 3) float, m and any-length direction: the most reliable ray.
    O, D : (..., J, 3) float, m and any-length directions: the other rays.
    w : (..., J) float >= 0, optional weights (0 drops a ray; the 3DPM passes a 0/1
        selection mask).
    Returns (..., 3) float64, m: the point ``T``. Rows of ``O``/``D`` with NaN are ignored;
    NaN where ``o1``/``d1`` has NaN or no remaining ray is non-parallel to ray 1.

    Convention:
        ``T`` always lies on line 1, so its reprojection into view 1 is exact; its error is
        along that ray. It may lie behind ``o1`` (``t1 < 0``); the caller checks.
    """
    o1 = np.asarray(o1, dtype=np.float64)
    d1 = np.asarray(d1, dtype=np.float64)
    if o1.shape[-1:] != (3,) or d1.shape[-1:] != (3,):
        raise ValueError(f"closest_point_on_ray: o1 and d1 expected (..., 3), got {o1.shape} and {d1.shape}")
    U, O, ww = _clean_rays(O, D, w, "closest_point_on_ray")
    with np.errstate(invalid="ignore", divide="ignore"):
        d1 = d1 / np.sqrt(_dot(d1, d1))[..., None]
    M = _EYE3 - U[..., :, None] * U[..., None, :]  # (..., J, 3, 3): M_j = I - d_j d_jᵀ
    d1j = d1[..., None, :]  # (..., 1, 3)
    Md1 = (M @ d1j[..., None])[..., 0]  # (..., J, 3): M_j d1 (M_j symmetric)
    num = (ww * _dot(Md1, o1[..., None, :] - O)).sum(axis=-1)  # Σ w d1ᵀ M_j (o1 - O_j)
    den = (ww * _dot(Md1, d1j)).sum(axis=-1)  # Σ w d1ᵀ M_j d1 = Σ w sin²(angle to ray 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t1 = np.where(den > _PARALLEL_SIN2 * ww.sum(axis=-1), -num / den, np.nan)
    return o1 + t1[..., None] * d1


def least_squares_point(O: np.ndarray, D: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """The point closest to all rays in the weighted least-squares sense (the symmetric
    "midpoint" alternative to eq. 4; **[our choice]**, compared in the benchmark).

    Minimises ``Σ_j w_j |M_j (X - O_j)|²`` with ``M_j = I - d_j d_jᵀ`` (``d_j`` unit), i.e.
    solves ``(Σ w_j M_j) X = Σ w_j M_j O_j``. Unlike eq. 4 no ray is privileged.

    O, D : (..., J, 3) float, m and any-length directions.
    w : (..., J) float >= 0, optional weights (0 drops a ray).
    Returns (..., 3) float64, m. Rows with NaN are ignored; NaN where the remaining rays do
    not fix a point (fewer than two non-parallel rays).

    This is the reference of the compiled copies (stages/_associate_kernels._lsq_rows,
    stages/_fuse_kernels._least_squares; their tests compare them with it). One set of at
    most :data:`SMALL_RAYS` finite rays without weights, as (J, 3) float64 arrays (the
    association's refinements, every frame), is solved with Python floats
    (:func:`_least_squares_small`): there numpy's and LAPACK's per-call costs are the whole
    cost (~60 µs a call against ~5 µs for 2 to 4 rays, one core). The two agree to rounding
    (tests: 1e-9 m); only a ray set at the parallel threshold itself could come out NaN in
    one and not the other.
    """
    if (
        w is None
        and type(O) is np.ndarray
        and type(D) is np.ndarray
        and O.ndim == 2
        and O.shape == D.shape
        and O.shape[1] == 3
        and O.shape[0] <= SMALL_RAYS
        and O.dtype == np.float64
        and D.dtype == np.float64
    ):
        X = _least_squares_small(O.tolist(), D.tolist())
        if X is not None:
            return X
    U, O, ww = _clean_rays(O, D, w, "least_squares_point")
    wU = ww[..., None] * U
    wsum = ww.sum(axis=-1)
    # Σ w M = (Σ w) I - Σ w u uᵀ ;  Σ w M O = Σ w O - Σ w u (u·O)
    A = wsum[..., None, None] * _EYE3 - wU.swapaxes(-1, -2) @ U
    b = (ww[..., None] * O - wU * (U * O).sum(axis=-1)[..., None]).sum(axis=-2)
    # A is symmetric PSD with eigenvalues <= Σw, so det(A) / (Σw)³ bounds the smallest
    # relative eigenvalue from below: two rays at angle θ give sin²θ / 4.
    ok = np.linalg.det(A) > _PARALLEL_SIN2 * wsum**3
    if not ok.all():
        A = np.where(ok[..., None, None], A, _EYE3)
    X = np.linalg.solve(A, b[..., None])[..., 0]
    return np.where(ok[..., None], X, np.nan)


#: Up to this many rays, :func:`least_squares_point` of one unweighted set of finite rays
#: takes :func:`_least_squares_small` (a Python loop: ~1 µs a ray, against ~60 µs a call
#: for the general path).
SMALL_RAYS = 16


def _least_squares_small(O: list, D: list) -> np.ndarray | None:
    """:func:`least_squares_point` of J finite rays, weight 1 each, in Python floats:
    (J, 3) origins and directions as nested lists → (3,) float64 m, NaN when the rays do
    not fix a point; None when a ray is not finite or has a zero (or overflowing)
    direction (the caller then takes the general path, which drops it).

    The same normal equations and the same parallel test (det(A) > 1e-12 J³) as the
    general path, the unit directions bit for bit (d / sqrt(d·d)); the 3 x 3 system solved
    by Cramer's rule. These are the operations, in their order, of the association's
    former private copy (stages/associate.py ``_lsq_point``), kept so that its numpy path
    gives the same numbers as before and stages/_associate_kernels._lsq_rows, the compiled
    copy, stays equal to this reference bit for bit (tests/stages/test_associate.py).
    """
    a00 = a01 = a02 = a11 = a12 = a22 = b0 = b1 = b2 = 0.0
    n = 0
    for (ox, oy, oz), (dx, dy, dz) in zip(O, D):
        s2 = dx * dx + dy * dy + dz * dz
        if not (0.0 < s2 < math.inf and math.isfinite(ox + oy + oz)):
            return None
        s = math.sqrt(s2)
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
        n += 1
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not det > _PARALLEL_SIN2 * float(n) ** 3:
        return np.full(3, np.nan)
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    return np.array([
        (c00 * b0 + c01 * b1 + c02 * b2) / det,
        (c01 * b0 + c11 * b1 + c12 * b2) / det,
        (c02 * b0 + c12 * b1 + c22 * b2) / det,
    ])
