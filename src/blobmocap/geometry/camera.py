"""Pinhole camera with OpenCV's 5-coefficient lens distortion (METHOD.md §2, §4 "Rays").

Convention:
    ``cam_from_world`` extrinsics: ``x_cam = R @ x_world + t`` with ``R`` (3, 3) and ``t``
    (3,) in metres. Camera frame is OpenCV's (x right, y down, z forward). Pixels are
    ``(u, v) = (column, row)`` with OpenCV's pixel-centre convention. Distortion
    coefficients are ``[k1, k2, p1, p2, k3]`` as in ``cv2.projectPoints``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from blobmocap.types import ImageSize


def _as_points(a: np.ndarray, dim: int, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == dim:
        arr = arr[None]
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ValueError(f"{name}: expected (N, {dim}), got {arr.shape}")
    return arr


@dataclass(frozen=True)
class Camera:
    """One calibrated camera.

    name : camera name (also the video file stem in a session folder).
    size : ImageSize(height, width), px.
    K : (3, 3) float64 intrinsic matrix, px.
    dist : (5,) float64 distortion ``[k1, k2, p1, p2, k3]``.
    R : (3, 3) float64 rotation cam_from_world.
    t : (3,) float64 translation cam_from_world, m.
    """

    name: str
    size: ImageSize
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    _rvec: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        R = np.asarray(self.R, dtype=np.float64)
        t = np.asarray(self.t, dtype=np.float64).ravel()
        if K.shape != (3, 3):
            raise ValueError(f"camera {self.name}: K expected (3, 3), got {K.shape}")
        if dist.shape[0] < 5:
            dist = np.concatenate([dist, np.zeros(5 - dist.shape[0])])
        if dist.shape != (5,):
            raise ValueError(f"camera {self.name}: dist expected 4 or 5 values, got {dist.shape}")
        if R.shape == (3,):
            R = cv2.Rodrigues(R)[0]
        if R.shape != (3, 3):
            raise ValueError(f"camera {self.name}: R expected (3, 3) or a Rodrigues (3,), got {R.shape}")
        if t.shape != (3,):
            raise ValueError(f"camera {self.name}: t expected (3,), got {t.shape}")
        for label, arr in (("K", K), ("dist", dist), ("R", R), ("t", t)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"camera {self.name}: {label} contains NaN or inf")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise ValueError(f"camera {self.name}: R is not a rotation matrix")
        size = ImageSize(int(self.size[0]), int(self.size[1]))
        if size.height <= 0 or size.width <= 0:
            raise ValueError(f"camera {self.name}: size must be positive, got {tuple(size)}")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "_rvec", cv2.Rodrigues(R)[0].ravel())

    # -- geometry -------------------------------------------------------------
    @property
    def rvec(self) -> np.ndarray:
        """(3,) Rodrigues vector of ``R``."""
        return self._rvec.copy()

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world, m: ``-R^T t``."""
        return -self.R.T @ self.t

    def to_cam(self, xyz_world: np.ndarray) -> np.ndarray:
        """(N, 3) world points, m → (N, 3) camera-frame points, m."""
        xyz = _as_points(xyz_world, 3, "xyz_world")
        return xyz @ self.R.T + self.t

    def project(self, xyz_world: np.ndarray) -> np.ndarray:
        """Project (N, 3) world points (m) to (N, 2) distorted pixels (px).

        Points behind the camera (z_cam <= 0) and NaN points give NaN.
        """
        xyz = _as_points(xyz_world, 3, "xyz_world")
        out = np.full((xyz.shape[0], 2), np.nan)
        z = xyz @ self.R[2] + self.t[2]
        ok = np.isfinite(z) & (z > 1e-9)
        if np.any(ok):
            # Transform with the exact R here: cv2.Rodrigues rounds tiny rotations to zero.
            xyz_cam = xyz[ok] @ self.R.T + self.t
            zero = np.zeros(3)
            uv, _ = cv2.projectPoints(xyz_cam[:, None, :], zero, zero, self.K, self.dist)
            out[ok] = uv.reshape(-1, 2)
        return out

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels → (N, 2) normalised image coordinates (x/z, y/z).

        NaN in gives NaN out.
        """
        pts = _as_points(uv, 2, "uv")
        out = np.full_like(pts, np.nan)
        ok = np.all(np.isfinite(pts), axis=1)
        if np.any(ok):
            # Iterative undistortion with a tight criterion: the default 5 iterations leave
            # ~0.1 px of error at the corners of a wide lens.
            crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
            xy = cv2.undistortPoints(pts[ok][:, None, :], self.K, self.dist, R=None, P=None, criteria=crit)
            out[ok] = xy.reshape(-1, 2)
        return out

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """(N, 2) distorted pixels → (N, 2) ideal (distortion-free) pixels of the same K."""
        xy = self.undistort(uv)
        return xy @ self.K[:2, :2].T + self.K[:2, 2]

    def rays(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays through (N, 2) distorted pixels: origins (N, 3) m and unit directions (N, 3),
        both in world. NaN pixels give NaN directions."""
        xy = self.undistort(uv)
        d_cam = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        d_world = d_cam @ self.R  # R^T d for each row
        d_world /= np.linalg.norm(d_world, axis=1, keepdims=True)
        origins = np.broadcast_to(self.center, d_world.shape).copy()
        return origins, d_world

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: pixel inside the image (with ``margin`` px kept clear of the border)."""
        pts = _as_points(uv, 2, "uv")
        h, w = self.size
        return (
            (pts[:, 0] >= -0.5 + margin)
            & (pts[:, 0] < w - 0.5 - margin)
            & (pts[:, 1] >= -0.5 + margin)
            & (pts[:, 1] < h - 0.5 - margin)
        )

    def floor_points(self) -> np.ndarray:
        """(H, W, 2) float32 world (x, y), m, where each pixel's ray meets the floor
        (z = 0); NaN where it does not (a ray level with or rising above the horizon)."""
        h, w = self.size
        vv, uu = np.mgrid[0:h, 0:w]
        origins, d = self.rays(np.stack([uu.ravel(), vv.ravel()], axis=1).astype(np.float64))
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -origins[:, 2] / d[:, 2]
        s[~(s > 0)] = np.nan  # the floor behind the camera, or never met
        xy = origins[:, :2] + s[:, None] * d[:, :2]
        return xy.reshape(h, w, 2).astype(np.float32)

    def scaled(self, factor: float) -> "Camera":
        """The same camera for an image resized by ``factor`` (e.g. 0.5 for 640→320).

        Under OpenCV's pixel-centre convention, u' = factor * (u + 0.5) - 0.5.
        """
        K = self.K.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 1] *= factor
        K[0, 2] = factor * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = factor * (K[1, 2] + 0.5) - 0.5
        size = ImageSize(round(self.size.height * factor), round(self.size.width * factor))
        return Camera(self.name, size, K, self.dist, self.R, self.t)


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> tuple[np.ndarray, np.ndarray]:
    """cam_from_world (R, t) of a camera at ``center`` looking at ``target`` (world, m),
    with image "up" towards world ``up``."""
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ center
