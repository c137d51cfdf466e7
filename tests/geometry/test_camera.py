"""Property tests of the pinhole + Brown-Conrady camera (blobmocap.geometry.camera).

References: ``cv2.projectPoints`` and an independent numpy implementation of OpenCV's
5-coefficient model written here. Hypothesis runs derandomised (same examples every run).
Tolerances: projection 1e-6 px; undistort -> distort 1e-6 px; point-to-ray 1e-6 m.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from blobmocap.geometry.camera import Camera
from blobmocap.types import ImageSize

PROPERTY = settings(
    max_examples=50,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def _unit(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


@st.composite
def cameras(draw: st.DrawFn, mild: bool = True) -> Camera:
    """A random camera: 320-1920 x 240-1080 px, f 0.8-2.5 times the longer side, any
    orientation, centre within 5 m of the origin.

    ``mild``: distortion small enough to stay monotonic (hence invertible) over the whole
    image (|k1| <= 0.1, |k2| <= 0.02, |p| <= 1e-3, |k3| <= 0.005; the image's normalised
    half-diagonal is at most 0.89). Otherwise three times stronger (projection only).
    """
    width = draw(st.integers(320, 1920))
    height = draw(st.integers(240, 1080))
    f = draw(_unit(0.8, 2.5)) * max(width, height)
    aspect = draw(_unit(0.98, 1.02))
    cx = (width - 1) / 2 + draw(_unit(-20.0, 20.0))
    cy = (height - 1) / 2 + draw(_unit(-20.0, 20.0))
    K = np.array([[f, 0.0, cx], [0.0, f * aspect, cy], [0.0, 0.0, 1.0]])
    scale = 1.0 if mild else 3.0
    dist = scale * np.array(
        [
            draw(_unit(-0.1, 0.1)),
            draw(_unit(-0.02, 0.02)),
            draw(_unit(-1e-3, 1e-3)),
            draw(_unit(-1e-3, 1e-3)),
            draw(_unit(-0.005, 0.005)),
        ]
    )
    rvec = np.array([draw(_unit(-np.pi, np.pi)) for _ in range(3)])
    # cv2.Rodrigues drops rotations below ~1e-5 rad (test_project_honours_tiny_rotations).
    assume(not 0.0 < np.linalg.norm(rvec) < 1e-4)
    center = np.array([draw(_unit(-5.0, 5.0)) for _ in range(3)])
    R = cv2.Rodrigues(rvec)[0]
    return Camera("cam", ImageSize(height, width), K, dist, R, -R @ center)


def _seed() -> st.SearchStrategy[int]:
    return st.integers(0, 2**32 - 1)


def points_in_front(
    cam: Camera, rng: np.random.Generator, n: int = 64, spread: tuple[float, float] = (1.2, 1.2)
) -> np.ndarray:
    """(n, 3) world points, m, 0.3-10 m in front of ``cam`` with |x/z| <= spread[0] and
    |y/z| <= spread[1]."""
    z = rng.uniform(0.3, 10.0, n)
    xy = rng.uniform(-1.0, 1.0, (n, 2)) * np.asarray(spread) * z[:, None]
    xyz_cam = np.column_stack([xy, z])
    return (xyz_cam - cam.t) @ cam.R  # R^T (x_cam - t) per row


def points_in_view(cam: Camera, rng: np.random.Generator, n: int = 64) -> np.ndarray:
    """(n, 3) world points in front of ``cam`` within the image's field of view (inside
    the range where mild distortion is monotonic, so undistortion is unique)."""
    h, w = cam.size
    return points_in_front(cam, rng, n, spread=(0.5 * w / cam.K[0, 0], 0.5 * h / cam.K[1, 1]))


def reference_project(cam: Camera, xyz_world: np.ndarray) -> np.ndarray:
    """Independent numpy pinhole + Brown-Conrady (OpenCV's k1, k2, p1, p2, k3) model.

    xyz_world : (N, 3) m. Returns (N, 2) px; no masking (callers pass points in front).
    """
    k1, k2, p1, p2, k3 = cam.dist
    xyz = xyz_world @ cam.R.T + cam.t
    x = xyz[:, 0] / xyz[:, 2]
    y = xyz[:, 1] / xyz[:, 2]
    r2 = x * x + y * y
    radial = 1.0 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    return np.column_stack([fx * xd + cx, fy * yd + cy])


def simple_camera(f: float = 600.0, R: np.ndarray | None = None) -> Camera:
    """640x480, focal ``f`` px, principal point at the image centre, no distortion, at the
    world origin with rotation ``R`` (identity by default)."""
    K = np.array([[f, 0.0, 319.5], [0.0, f, 239.5], [0.0, 0.0, 1.0]])
    return Camera("c", ImageSize(480, 640), K, np.zeros(5), np.eye(3) if R is None else R, np.zeros(3))


def _normalised_to_world(cam: Camera, xy: np.ndarray, depth: float = 1.0) -> np.ndarray:
    """(N, 2) normalised image coordinates -> (N, 3) world points at ``depth`` m."""
    xyz_cam = np.column_stack([xy * depth, np.full(len(xy), depth)])
    return (xyz_cam - cam.t) @ cam.R


# --------------------------------------------------------------------------- projection


@PROPERTY
@given(cam=cameras(mild=False), seed=_seed())
def test_project_matches_cv2_project_points(cam: Camera, seed: int) -> None:
    xyz = points_in_front(cam, np.random.default_rng(seed))
    ref, _ = cv2.projectPoints(xyz[:, None, :], cam.rvec, cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(xyz), ref.reshape(-1, 2), rtol=1e-9, atol=1e-6)


@PROPERTY
@given(cam=cameras(mild=False), seed=_seed())
def test_project_matches_independent_numpy_model(cam: Camera, seed: int) -> None:
    xyz = points_in_front(cam, np.random.default_rng(seed))
    np.testing.assert_allclose(cam.project(xyz), reference_project(cam, xyz), rtol=1e-9, atol=1e-6)


def test_project_principal_point_and_single_point() -> None:
    cam = simple_camera(f=500.0)
    # A (3,) point is one point; the optical axis lands on the principal point.
    np.testing.assert_allclose(cam.project(np.array([0.0, 0.0, 2.0])), [[319.5, 239.5]], atol=1e-12)
    np.testing.assert_allclose(cam.project(np.array([[1.0, -0.5, 2.0]])), [[569.5, 114.5]], atol=1e-9)


def test_project_honours_tiny_rotations() -> None:
    R = cv2.Rodrigues(np.array([0.0, 0.0, 1e-6]))[0]  # vector -> matrix is accurate
    cam = simple_camera(R=R)
    xyz = np.array([[1.0, 0.5, 4.0]])  # rotating it by 1e-6 rad moves it ~1.7e-4 px
    np.testing.assert_allclose(cam.project(xyz), reference_project(cam, xyz), rtol=0, atol=1e-6)


# --------------------------------------------------------------------------- undistortion


@PROPERTY
@given(cam=cameras(mild=True), seed=_seed())
def test_undistort_then_distort_round_trip(cam: Camera, seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = cam.size
    uv = np.column_stack([rng.uniform(-0.5, w - 0.5, 64), rng.uniform(-0.5, h - 0.5, 64)])
    xy = cam.undistort(uv)
    assert np.all(np.isfinite(xy))
    again = cam.project(_normalised_to_world(cam, xy, depth=rng.uniform(0.5, 8.0)))
    np.testing.assert_allclose(again, uv, rtol=0, atol=1e-6)


@PROPERTY
@given(cam=cameras(mild=True), seed=_seed())
def test_undistort_pixels_without_distortion_is_identity(cam: Camera, seed: int) -> None:
    plain = Camera(cam.name, cam.size, cam.K, np.zeros(5), cam.R, cam.t)
    uv = np.random.default_rng(seed).uniform(0.0, 300.0, (16, 2))
    np.testing.assert_allclose(plain.undistort_pixels(uv), uv, atol=1e-9)


# --------------------------------------------------------------------------- rays


@PROPERTY
@given(cam=cameras(mild=True), seed=_seed())
def test_world_point_lies_on_ray_through_its_projection(cam: Camera, seed: int) -> None:
    xyz = points_in_view(cam, np.random.default_rng(seed))
    uv = cam.project(xyz)
    keep = cam.in_image(uv)
    assert np.count_nonzero(keep) >= 16
    origins, dirs = cam.rays(uv[keep])
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(origins, np.broadcast_to(cam.center, origins.shape), atol=1e-12)
    offset = xyz[keep] - origins
    along = np.sum(offset * dirs, axis=1)
    assert np.all(along > 0), "the point must be in front along the ray"
    distance = np.linalg.norm(offset - along[:, None] * dirs, axis=1)
    assert np.max(distance, initial=0.0) < 1e-6


def test_floor_points_project_back_to_their_pixels() -> None:
    """Camera.floor_points: each pixel's floor point (z = 0) projects back onto it; rays
    level with or above the horizon have none."""
    from blobmocap.geometry.camera import look_at

    R, t = look_at(np.array([2.5, -3.0, 1.6]), np.array([0.0, 0.0, 1.0]))
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    cam = Camera("c", ImageSize(240, 320), K, np.array([-0.05, 0.01, 0, 0, 0]), R, t)
    fl = cam.floor_points()
    assert fl.shape == (240, 320, 2) and fl.dtype == np.float32
    seen = np.all(np.isfinite(fl), axis=2)
    assert seen[-1].all() and not seen[0].any()  # the bottom row sees the floor, the top row the wall
    vv, uu = np.nonzero(seen)
    pick = np.random.default_rng(0).choice(len(vv), 200, replace=False)
    xyz = np.column_stack([fl[vv[pick], uu[pick]].astype(np.float64), np.zeros(200)])
    uv = cam.project(xyz)
    near = np.hypot(xyz[:, 0] - 2.5, xyz[:, 1] + 3.0) < 30  # float32 rounding grows with range
    np.testing.assert_allclose(uv[near], np.column_stack([uu[pick], vv[pick]])[near], atol=0.05)


# --------------------------------------------------------------------------- NaN and behind


@PROPERTY
@given(cam=cameras(mild=True), seed=_seed())
def test_nan_in_gives_nan_out(cam: Camera, seed: int) -> None:
    rng = np.random.default_rng(seed)
    xyz = points_in_view(cam, rng, n=8)
    xyz[[1, 4], rng.integers(0, 3, 2)] = np.nan
    uv = cam.project(xyz)
    nan_rows = np.zeros(8, bool)
    nan_rows[[1, 4]] = True
    assert np.all(np.isnan(uv[nan_rows])) and np.all(np.isfinite(uv[~nan_rows]))

    h, w = cam.size
    pix = np.column_stack([rng.uniform(0, w - 1, 8), rng.uniform(0, h - 1, 8)])
    pix[[1, 4], [0, 1]] = np.nan
    xy = cam.undistort(pix)
    assert np.all(np.isnan(xy[nan_rows])) and np.all(np.isfinite(xy[~nan_rows]))
    _, dirs = cam.rays(pix)
    assert np.all(np.isnan(dirs[nan_rows])) and np.all(np.isfinite(dirs[~nan_rows]))


@PROPERTY
@given(cam=cameras(mild=True), seed=_seed())
def test_points_behind_camera_give_nan(cam: Camera, seed: int) -> None:
    rng = np.random.default_rng(seed)
    front = points_in_front(cam, rng, n=16)
    # Mirror through the camera centre: z_cam -> -z_cam, strictly behind.
    behind = 2.0 * cam.center - front
    on_plane = front.copy()
    on_plane_cam = cam.to_cam(on_plane)
    on_plane_cam[:, 2] = 0.0  # exactly in the camera's z = 0 plane
    on_plane = (on_plane_cam - cam.t) @ cam.R
    uv = cam.project(np.concatenate([front, behind, on_plane]))
    assert np.all(np.isfinite(uv[:16]))
    assert np.all(np.isnan(uv[16:]))


# --------------------------------------------------------------------------- scaled


@PROPERTY
@given(cam=cameras(mild=False), seed=_seed(), factor=st.sampled_from([0.5, 0.25, 2.0]))
def test_scaled_follows_pixel_centre_convention(cam: Camera, seed: int, factor: float) -> None:
    xyz = points_in_front(cam, np.random.default_rng(seed))
    small = cam.scaled(factor)
    expected = factor * (cam.project(xyz) + 0.5) - 0.5
    np.testing.assert_allclose(small.project(xyz), expected, rtol=1e-9, atol=1e-6)
    h, w = cam.size
    assert small.size == ImageSize(round(h * factor), round(w * factor))


def test_scaled_half_maps_pixel_corners() -> None:
    # Pixel centres are at integers, so the image's top-left corner (-0.5, -0.5) is a
    # fixed point of every scaling, u' = 0.5 (u + 0.5) - 0.5, and pixel (1, 1) of the
    # full image (centre of the 2x2 block 0..1) is at 0.25 in the half image.
    cam = simple_camera()
    half = cam.scaled(0.5)
    np.testing.assert_allclose(half.K, [[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    assert half.size == ImageSize(240, 320)
    depth = 3.0
    uv_full = np.array([[-0.5, -0.5], [1.0, 1.0], [639.5, 479.5]])
    xy = (uv_full - [319.5, 239.5]) / 600.0
    xyz = np.column_stack([xy * depth, np.full(3, depth)])
    np.testing.assert_allclose(cam.project(xyz), uv_full, atol=1e-9)
    np.testing.assert_allclose(half.project(xyz), [[-0.5, -0.5], [0.25, 0.25], [319.5, 239.5]], atol=1e-9)


# --------------------------------------------------------------------------- bad shapes


@pytest.fixture
def cam() -> Camera:
    return simple_camera()


@pytest.mark.parametrize(
    ("method", "arg", "arrived"),
    [
        ("project", np.zeros((5, 2)), "(5, 2)"),
        ("project", np.zeros((2, 5, 3)), "(2, 5, 3)"),
        ("project", np.zeros(4), "(4,)"),
        ("to_cam", np.zeros((3, 4)), "(3, 4)"),
        ("undistort", np.zeros((3, 3)), "(3, 3)"),
        ("rays", np.zeros((4, 1)), "(4, 1)"),
        ("in_image", np.zeros((2, 2, 2)), "(2, 2, 2)"),
    ],
)
def test_bad_point_shapes_raise_value_error_naming_the_shape(
    cam: Camera, method: str, arg: np.ndarray, arrived: str
) -> None:
    with pytest.raises(ValueError) as info:
        getattr(cam, method)(arg)
    assert arrived in str(info.value)
    assert "expected" in str(info.value)


@pytest.mark.parametrize(
    ("field", "value", "arrived"),
    [
        ("K", np.eye(4), "(4, 4)"),
        ("R", np.eye(2), "(2, 2)"),
        ("t", np.zeros(2), "(2,)"),
        ("dist", np.zeros(8), "(8,)"),
    ],
)
def test_bad_camera_shapes_raise_value_error_naming_the_shape(field: str, value: np.ndarray, arrived: str) -> None:
    fields = {"K": np.eye(3), "dist": np.zeros(5), "R": np.eye(3), "t": np.zeros(3)}
    fields[field] = value
    with pytest.raises(ValueError) as info:
        Camera("c", ImageSize(480, 640), **fields)
    assert arrived in str(info.value) and field in str(info.value)


def test_camera_rejects_non_finite_and_non_rotation() -> None:
    K = np.eye(3)
    K[0, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        Camera("c", ImageSize(480, 640), K, np.zeros(5), np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="rotation"):
        Camera("c", ImageSize(480, 640), np.eye(3), np.zeros(5), 2.0 * np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="positive"):
        Camera("c", ImageSize(0, 640), np.eye(3), np.zeros(5), np.eye(3), np.zeros(3))
