"""Tests of the ray maths of METHOD.md §4 (blobmocap.geometry.rays).

References: a brute-force 1-D minimisation of the eq. 4 objective (scipy's bounded
``minimize_scalar``), ``numpy.linalg.lstsq`` on the stacked projector equations, and the
textbook cross-product formula of the line-line distance. Seeded local RNGs.
Tolerances: exact rays 1e-9 m; against the references 1e-7 (m or ray parameter); the
least-squares point's small-input path against its general path 1e-9 m.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from blobmocap.geometry import rays
from blobmocap.geometry.rays import (
    closest_point_on_ray,
    least_squares_point,
    pairwise_ray_closest,
    ray_ray_closest,
    ray_ray_distance,
    reliability,
)


def _rays_through(X: np.ndarray, J: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """J rays with origins ~3.5 m from X, pointing at X, with random direction lengths."""
    O = X + rng.normal(size=(J, 3)) * 2.0
    O += (O - X) / np.linalg.norm(O - X, axis=1, keepdims=True) * 2.0
    D = (X - O) * rng.uniform(0.3, 3.0, size=(J, 1))
    return O, D


def _eq4_objective(t: float, o1, d1, O, D) -> float:
    d1 = d1 / np.linalg.norm(d1)
    P = o1 + t * d1
    total = 0.0
    for o, d in zip(O, D):
        d = d / np.linalg.norm(d)
        M = np.eye(3) - np.outer(d, d)
        total += float(np.sum((M @ (P - o)) ** 2))
    return total


# --------------------------------------------------------------------------- eq. 3


def test_reliability_formula_and_threshold() -> None:
    count = np.array([0, 19, 20, 99, 1000, np.nan])
    R = reliability(count, 20)
    expected = np.array([0.0, 0.0, 1 - 20 / 21, 1 - 20 / 100, 1 - 20 / 1001, 0.0])
    np.testing.assert_allclose(R, expected, rtol=0, atol=1e-15)
    assert np.all(np.diff(reliability(np.arange(20, 2000), 20)) > 0)  # grows with N_c
    assert np.all((R >= 0) & (R < 1))


def test_reliability_shape_and_bad_n_min() -> None:
    assert reliability(np.full((4, 6), 50), 10).shape == (4, 6)
    for bad in (0, -1, np.nan):
        with pytest.raises(ValueError, match="n_min"):
            reliability(np.ones(3), bad)


# --------------------------------------------------------------------------- ray-ray


def test_ray_ray_distance_known_cases() -> None:
    o = np.zeros(3)
    x = np.array([1.0, 0, 0])
    # skew: the x axis and a y-parallel line 2 m above it
    dist, t1, t2 = ray_ray_closest(o, x, np.array([3.0, -5.0, 2.0]), np.array([0.0, 2.0, 0.0]))
    assert dist == pytest.approx(2.0) and t1 == pytest.approx(3.0) and t2 == pytest.approx(2.5)
    # intersecting
    assert ray_ray_distance(o, x, np.array([1.0, 1.0, 0]), np.array([0.0, -1.0, 0])) == pytest.approx(0.0, abs=1e-15)
    # parallel and anti-parallel: distance between the lines, no closest pair
    for d2 in (np.array([2.0, 0, 0]), np.array([-1.0, 0, 0])):
        dist, t1, t2 = ray_ray_closest(o, x, np.array([5.0, 3.0, 4.0]), d2)
        assert dist == pytest.approx(5.0) and np.isnan(t1) and np.isnan(t2)
    # coincident lines
    assert ray_ray_distance(o, x, np.array([7.0, 0, 0]), -x) == pytest.approx(0.0)


def test_ray_ray_distance_matches_cross_product_formula_and_broadcasts() -> None:
    rng = np.random.default_rng(3)
    o1, d1, o2, d2 = rng.normal(size=(4, 50, 3))
    n = np.cross(d1, d2)
    ref = np.abs(np.sum((o2 - o1) * n, axis=1)) / np.linalg.norm(n, axis=1)
    dist, t1, t2 = ray_ray_closest(o1, d1, o2, d2)
    np.testing.assert_allclose(dist, ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(o1 + t1[:, None] * d1 - o2 - t2[:, None] * d2, axis=1), ref, atol=1e-9)
    # (5, 1, 3) against (1, 4, 3) -> (5, 4)
    dd = ray_ray_distance(o1[:5, None], d1[:5, None], o2[None, :4], d2[None, :4])
    assert dd.shape == (5, 4)
    assert dd[2, 3] == pytest.approx(float(ray_ray_distance(o1[2], d1[2], o2[3], d2[3])))


def test_pairwise_matches_ray_ray_closest() -> None:
    rng = np.random.default_rng(4)
    O = rng.normal(size=(5, 3)) * 3
    D = rng.normal(size=(6, 5, 3))
    D[0, 3] = -2.5 * D[0, 1]  # a parallel pair
    D[1, 2] = np.nan  # an absent ray
    dist, t, sin2 = pairwise_ray_closest(O, D)
    assert dist.shape == t.shape == sin2.shape == (6, 5, 5)
    U = D / np.linalg.norm(D, axis=-1, keepdims=True)
    np.testing.assert_allclose(sin2, np.sum(np.cross(U[:, :, None], U[:, None]) ** 2, axis=-1), atol=1e-12)
    ref_d, ref_t1, ref_t2 = ray_ray_closest(O[None, :, None], D[:, :, None], O[None, None, :], D[:, None, :])
    np.testing.assert_allclose(dist, ref_d, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(t, ref_t1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(t, 1, 2), ref_t2, rtol=1e-9, atol=1e-12)
    assert np.isnan(t[0, 1, 3]) and np.isnan(t[0, 3, 1]) and np.isfinite(dist[0, 1, 3])
    assert np.all(np.isnan(dist[1, 2])) and np.all(np.isnan(dist[1, :, 2]))
    np.testing.assert_array_equal(np.diagonal(dist[0]), 0.0)
    assert np.all(np.isnan(np.diagonal(t, axis1=1, axis2=2)))
    with pytest.raises(ValueError, match="one J"):
        pairwise_ray_closest(O[:4], D)


def test_ray_ray_nan_gives_nan() -> None:
    nan3 = np.full(3, np.nan)
    out = ray_ray_closest(np.zeros(3), nan3, np.ones(3), np.array([0.0, 1, 0]))
    assert all(np.isnan(v) for v in out)


# --------------------------------------------------------------------------- eq. 4


@pytest.mark.parametrize("J", [2, 3, 4, 5, 6])
def test_eq4_recovers_point_from_exact_rays(J: int) -> None:
    rng = np.random.default_rng(J)
    X = rng.uniform(-1, 1, size=3)
    O, D = _rays_through(X, J, rng)
    T = closest_point_on_ray(O[0], D[0], O[1:], D[1:])
    np.testing.assert_allclose(T, X, atol=1e-9)
    # ray 1 among the others changes nothing (its term is zero)
    np.testing.assert_allclose(closest_point_on_ray(O[0], D[0], O, D), X, atol=1e-9)
    np.testing.assert_allclose(least_squares_point(O, D), X, atol=1e-9)


@pytest.mark.parametrize("seed", range(8))
def test_eq4_matches_brute_force_minimisation(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    J = int(rng.integers(2, 7))
    X = rng.uniform(-1, 1, size=3)
    O, D = _rays_through(X, J, rng)
    D = D + rng.normal(scale=0.05, size=D.shape) * np.linalg.norm(D, axis=1, keepdims=True)
    T = closest_point_on_ray(O[0], D[0], O[1:], D[1:])
    d1 = D[0] / np.linalg.norm(D[0])
    t_ours = float((T - O[0]) @ d1)
    # T lies on ray 1
    np.testing.assert_allclose(T, O[0] + t_ours * d1, atol=1e-12)
    res = minimize_scalar(
        _eq4_objective, bounds=(0.0, 20.0), args=(O[0], D[0], O[1:], D[1:]), method="bounded", options={"xatol": 1e-12}
    )
    assert t_ours == pytest.approx(res.x, abs=1e-7)
    assert _eq4_objective(t_ours, O[0], D[0], O[1:], D[1:]) <= res.fun + 1e-12


def test_eq4_weights_are_the_weighted_objective() -> None:
    rng = np.random.default_rng(7)
    X = np.zeros(3)
    O, D = _rays_through(X, 4, rng)
    D = D + rng.normal(scale=0.1, size=D.shape)
    w = np.array([0.5, 2.0, 1.0])
    T = closest_point_on_ray(O[0], D[0], O[1:], D[1:], w)
    d1 = D[0] / np.linalg.norm(D[0])

    def objective(t: float) -> float:
        return sum(wi * _eq4_objective(t, O[0], D[0], O[1 + i : 2 + i], D[1 + i : 2 + i]) for i, wi in enumerate(w))

    res = minimize_scalar(objective, bounds=(0.0, 20.0), method="bounded", options={"xatol": 1e-12})
    assert float((T - O[0]) @ d1) == pytest.approx(res.x, abs=1e-7)


def test_eq4_nan_rows_are_ignored_and_nan_reference_gives_nan() -> None:
    rng = np.random.default_rng(11)
    O, D = _rays_through(np.array([0.2, -0.1, 1.0]), 4, rng)
    D = D + rng.normal(scale=0.05, size=D.shape)
    T = closest_point_on_ray(O[0], D[0], O[1:], D[1:])
    O_nan = np.vstack([O[1:2], np.full((1, 3), np.nan), O[2:]])
    D_nan = np.vstack([D[1:2], np.full((1, 3), np.nan), D[2:]])
    np.testing.assert_allclose(closest_point_on_ray(O[0], D[0], O_nan, D_nan), T, atol=1e-12)
    # a zero weight is the same as a missing ray
    np.testing.assert_allclose(
        closest_point_on_ray(O[0], D[0], O[1:], D[1:], [1.0, 0.0, 1.0]),
        closest_point_on_ray(O[0], D[0], O[[1, 3]], D[[1, 3]]),
        atol=1e-12,
    )
    assert np.all(np.isnan(closest_point_on_ray(O[0], np.full(3, np.nan), O[1:], D[1:])))
    assert np.all(np.isnan(closest_point_on_ray(O[0], D[0], np.full((3, 3), np.nan), D[1:])))


def test_eq4_parallel_rays_give_nan() -> None:
    d = np.array([0.0, 0.0, 1.0])
    T = closest_point_on_ray(np.zeros(3), d, np.array([[1.0, 0, 0], [0, 2.0, 0]]), np.array([d, -2 * d]))
    assert np.all(np.isnan(T))


def test_eq4_batched_matches_loop() -> None:
    rng = np.random.default_rng(5)
    o1, d1 = rng.normal(size=(2, 6, 3))
    O, D = rng.normal(size=(2, 6, 4, 3))
    w = rng.integers(0, 2, size=(6, 4)).astype(float)
    w[:, 0] = 1.0
    batched = closest_point_on_ray(o1, d1, O, D, w)
    for b in range(6):
        np.testing.assert_allclose(batched[b], closest_point_on_ray(o1[b], d1[b], O[b], D[b], w[b]), atol=1e-12)


# --------------------------------------------------------------------------- least squares


@pytest.mark.parametrize("seed", range(5))
def test_least_squares_matches_lstsq(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    J = int(rng.integers(2, 7))
    O, D = _rays_through(rng.uniform(-1, 1, 3), J, rng)
    D = D + rng.normal(scale=0.05, size=D.shape) * np.linalg.norm(D, axis=1, keepdims=True)
    w = rng.uniform(0.2, 2.0, size=J)
    U = D / np.linalg.norm(D, axis=1, keepdims=True)
    M = np.eye(3)[None] - U[:, :, None] * U[:, None, :]
    s = np.sqrt(w)[:, None, None]
    ref, *_ = np.linalg.lstsq((s * M).reshape(-1, 3), (s * (M @ O[:, :, None])).reshape(-1), rcond=None)
    np.testing.assert_allclose(least_squares_point(O, D, w), ref, atol=1e-9)


def test_least_squares_nan_and_degenerate() -> None:
    rng = np.random.default_rng(9)
    O, D = _rays_through(np.zeros(3), 3, rng)
    X = least_squares_point(O, D)
    O2 = np.vstack([O, np.full((1, 3), np.nan)])
    D2 = np.vstack([D, [[1.0, 0, 0]]])
    np.testing.assert_allclose(least_squares_point(O2, D2), X, atol=1e-12)
    assert np.all(np.isnan(least_squares_point(O[:1], D[:1])))  # one ray fixes no point
    d = np.array([1.0, 1.0, 0.0])
    assert np.all(np.isnan(least_squares_point(np.array([[0.0, 0, 0], [0, 0, 1.0]]), np.array([d, 3 * d]))))
    assert np.all(np.isnan(least_squares_point(O, D, np.zeros(3))))
    assert least_squares_point(rng.normal(size=(6, 4, 3)), rng.normal(size=(6, 4, 3))).shape == (6, 3)


def _lstsq_point(O: np.ndarray, D: np.ndarray, w: np.ndarray) -> np.ndarray:
    U = D / np.linalg.norm(D, axis=1, keepdims=True)
    M = np.eye(3)[None] - U[:, :, None] * U[:, None, :]
    s = np.sqrt(w)[:, None, None]
    ref, *_ = np.linalg.lstsq((s * M).reshape(-1, 3), (s * (M @ O[:, :, None])).reshape(-1), rcond=None)
    return ref


@pytest.mark.parametrize("seed", range(20))
def test_least_squares_small_path_matches_the_general_one_and_lstsq(seed: int) -> None:
    """One unweighted set of up to SMALL_RAYS finite rays takes the Python-float path
    (Cramer's rule); weights of one take the general one (LAPACK): they agree to 1e-9 m,
    and both with lstsq; noisy rays, and near-parallel pairs."""
    rng = np.random.default_rng(500 + seed)
    for J in range(2, rays.SMALL_RAYS + 1):
        O, D = _rays_through(rng.uniform(-1, 1, 3), J, rng)
        D = D + rng.normal(scale=0.05, size=D.shape) * np.linalg.norm(D, axis=1, keepdims=True)
        if seed % 4 == 3:  # a pair 1e-3 rad apart (well above the parallel threshold)
            O, D = O[:2].copy(), D[:2].copy()
            side = np.cross(D[0], [0.0, 0.0, 1.0])
            D[1] = D[0] + 1e-3 * np.linalg.norm(D[0]) * side / np.linalg.norm(side)
            O[1] = O[0] + [0.0, 0.0, 0.01]
        small = rays._least_squares_small(O.tolist(), D.tolist())
        assert small is not None
        np.testing.assert_array_equal(least_squares_point(O, D), small)
        general = least_squares_point(O, D, np.ones(len(O)))
        scale = max(1.0, float(np.abs(general).max()))
        np.testing.assert_allclose(small, general, rtol=0, atol=1e-9 * scale)
        np.testing.assert_allclose(small, _lstsq_point(O, D, np.ones(len(O))), rtol=0, atol=1e-7 * scale)


def test_least_squares_small_path_hands_over_what_it_does_not_take() -> None:
    """A NaN or infinite ray, a zero direction, weights, batches, other dtypes and more
    than SMALL_RAYS rays go to the general path: the results are its own (NaN rays
    dropped, not NaN out)."""
    rng = np.random.default_rng(3)
    O, D = _rays_through(np.array([0.2, -0.1, 1.0]), 5, rng)
    for bad in ("nan_o", "inf_d", "zero_d"):
        O2, D2 = O.copy(), D.copy()
        if bad == "nan_o":
            O2[1, 2] = np.nan
        elif bad == "inf_d":
            D2[1, 0] = np.inf
        else:
            D2[1] = 0.0
        assert rays._least_squares_small(O2.tolist(), D2.tolist()) is None
        keep = np.arange(5) != 1
        np.testing.assert_array_equal(least_squares_point(O2, D2), least_squares_point(O2, D2, keep.astype(float)))
        np.testing.assert_allclose(least_squares_point(O2, D2), least_squares_point(O[keep], D[keep]), atol=1e-9)
    many_O, many_D = _rays_through(np.zeros(3), rays.SMALL_RAYS + 1, rng)
    np.testing.assert_array_equal(least_squares_point(many_O, many_D),
                                  least_squares_point(many_O, many_D, np.ones(len(many_O))))
    np.testing.assert_allclose(least_squares_point(O.astype(np.float32), D.astype(np.float32)),
                               least_squares_point(O, D), atol=1e-5)
    # a broadcast origin: the general path
    np.testing.assert_allclose(least_squares_point(O[None], D[None])[0], least_squares_point(O, D), atol=1e-9)
    # no rays at all, one ray: no point (both paths)
    assert np.isnan(least_squares_point(np.zeros((0, 3)), np.zeros((0, 3)))).all()
    assert np.isnan(least_squares_point(O[:1], D[:1])).all()


def test_bad_shapes_raise() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., J, 3\)"):
        least_squares_point(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="o1 and d1"):
        closest_point_on_ray(np.zeros(2), np.zeros(2), np.zeros((3, 3)), np.zeros((3, 3)))
