"""The studio renderer: ray-cast capsules over a pre-rendered room, per camera.

Every body pixel is shaded (Lambert with an overhead key light, a fill light and
ambient), so intensity varies across every surface as real cloth does (eq. 1 of
METHOD.md §2.1 exists for that). The subject casts soft contact shadows on the
floor. The optics are mildly blurred and the sensor adds Gaussian noise. Rays come
from the camera's distorted pixels, so lens distortion is exact, not a warp.

Cost: only the pixels inside each primitive's projected bounding box are ray-cast.
"""

from __future__ import annotations

from dataclasses import dataclass

import zlib

import cv2
import numpy as np

from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera
from blobmocap.studio.room import RoomView, render_room
from blobmocap.studio.subject import Capsules

_KEY_LIGHT = np.array([0.35, 0.25, 0.90]) / np.linalg.norm([0.35, 0.25, 0.90])
_FILL_LIGHT = np.array([-0.5, -0.6, 0.3]) / np.linalg.norm([-0.5, -0.6, 0.3])


@dataclass(frozen=True)
class Rendered:
    """One rendered view.

    image : (H, W, 3) uint8 BGR.
    cls : (H, W) int8 colour class index of the visible body surface, -1 = room.
    blob : (H, W) int8 blob index of the visible body surface, -1 = none.
    """

    image: np.ndarray
    cls: np.ndarray
    blob: np.ndarray


def ray_capsule(o, d, a, b, r):
    """Distance along unit rays d (N, 3) from o (3,) to a capsule a-b of radius r.

    Returns t (N,) (inf on a miss) and the capsule-axis parameter h in [0, 1] (N,).
    Closed form of ray/cylinder plus the two end spheres.
    """
    ba = b - a
    oa = o - a
    baba = ba @ ba
    bard = d @ ba
    baoa = oa @ ba
    rdoa = d @ oa
    oaoa = oa @ oa
    t = np.full(d.shape[0], np.inf)
    if baba > 1e-12:
        A = baba - bard * bard
        B = baba * rdoa - baoa * bard
        C = baba * oaoa - baoa * baoa - r * r * baba
        disc = B * B - A * C
        hit = (disc >= 0) & (A > 1e-12)
        with np.errstate(invalid="ignore", divide="ignore"):
            tc = (-B - np.sqrt(np.where(hit, disc, 0))) / np.where(A > 1e-12, A, 1)
        y = baoa + tc * bard
        body = hit & (y > 0) & (y < baba) & (tc > 0)
        t = np.where(body, tc, t)
    # end caps (spheres at a and b)
    for c in (a, b):
        oc = o - c
        Bs = d @ oc
        Cs = oc @ oc - r * r
        disc = Bs * Bs - Cs
        ok = disc >= 0
        ts = -Bs - np.sqrt(np.where(ok, disc, 0))
        t = np.where(ok & (ts > 0) & (ts < t), ts, t)
    p = o + d * np.where(np.isfinite(t), t, 0)[:, None]
    h = np.clip(((p - a) @ ba) / baba, 0, 1) if baba > 1e-12 else np.zeros(d.shape[0])
    return t, h


class StudioRenderer:
    """Renders the clothed subject for one camera (the room is rendered once at init)."""

    def __init__(
        self,
        cam: Camera,
        colors_rgb: dict[str, tuple[int, int, int]],
        *,
        seed: int = 0,
        noise_sigma: float = 2.5,
        blur_sigma: float = 0.6,
        room_style=None,
    ) -> None:
        self.cam = cam
        self.room: RoomView = render_room(cam, seed=seed, style=room_style)
        self.albedo_bgr = np.array([colors_rgb[c][::-1] for c in COLOR_CLASSES], np.float32)
        self.noise_sigma = noise_sigma
        self.blur_sigma = blur_sigma
        self._rng = np.random.default_rng([seed, zlib.crc32(cam.name.encode())])
        h, w = cam.size
        # A bank of noise frames, picked and shifted at random per frame: Gaussian noise
        # of a fresh (H, W, 3) draw costs more than the rest of a frame.
        self._noise = (self._rng.standard_normal((4, h + 64, w + 64, 3)) * noise_sigma).astype(np.float32)
        self._centre = cam.center

    def background(self) -> np.ndarray:
        """The empty room with sensor noise, (H, W, 3) uint8 BGR."""
        return self._finish(self.room.image.copy())

    def _finish(self, img: np.ndarray) -> np.ndarray:
        if self.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), self.blur_sigma)
        h, w = self.cam.size
        k = self._rng.integers(len(self._noise))
        dy, dx = self._rng.integers(0, 64, size=2)
        img += self._noise[k, dy : dy + h, dx : dx + w]
        np.clip(img, 0, 255, out=img)
        return img.astype(np.uint8)

    def _bbox(self, a: np.ndarray, b: np.ndarray, r: float) -> tuple[int, int, int, int] | None:
        """Pixel bounding box (u0, v0, u1, v1) of a capsule, or None when off-screen."""
        pts = np.stack([a, b, (a + b) / 2])
        z = self.cam.to_cam(pts)[:, 2]
        if np.all(z < 0.05):
            return None
        uv = self.cam.project(pts)
        if np.any(~np.isfinite(uv)):
            return None  # partly behind the camera: the studio never does this
        f = self.cam.K[0, 0]
        rad = f * r / max(z.min(), 0.05) * 1.25 + 3
        h, w = self.cam.size
        u0 = int(max(np.floor(uv[:, 0].min() - rad), 0))
        u1 = int(min(np.ceil(uv[:, 0].max() + rad), w - 1))
        v0 = int(max(np.floor(uv[:, 1].min() - rad), 0))
        v1 = int(min(np.ceil(uv[:, 1].max() + rad), h - 1))
        if u1 < u0 or v1 < v0:
            return None
        return u0, v0, u1, v1

    def render(self, caps: Capsules, shadow_points: np.ndarray | None = None) -> Rendered:
        """Render one frame. ``shadow_points`` (K, 3) m: points casting contact shadows."""
        h, w = self.cam.size
        img = self.room.image.copy()
        if shadow_points is not None and len(shadow_points):
            self._shadows(img, shadow_points)
        depth = np.full((h, w), np.inf, np.float32)
        cls = np.full((h, w), -1, np.int8)
        blob = np.full((h, w), -1, np.int8)
        shade = np.zeros((h, w), np.float32)
        o = self._centre
        for i in range(len(caps.radius)):
            a, b, r = caps.a[i], caps.b[i], caps.radius[i]
            box = self._bbox(a, b, r)
            if box is None:
                continue
            u0, v0, u1, v1 = box
            d = self.room.dirs[v0 : v1 + 1, u0 : u1 + 1].reshape(-1, 3).astype(np.float64)
            t, hh = ray_capsule(o, d, a, b, r)
            dsub = depth[v0 : v1 + 1, u0 : u1 + 1].reshape(-1)
            win = t < dsub
            if not np.any(win):
                continue
            idx = np.nonzero(win)[0]
            p = o + d[idx] * t[idx, None]
            n = p - (a + hh[idx, None] * (b - a))
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-12
            lam = 0.30 + 0.62 * np.clip(n @ _KEY_LIGHT, 0, None) + 0.18 * np.clip(n @ _FILL_LIGHT, 0, None)
            # faces turned from the camera darken a little (cheap occlusion / rim falloff)
            lam *= 0.85 + 0.15 * np.clip(-(n * d[idx]).sum(axis=1), 0, 1)
            rows, cols = np.divmod(idx, u1 - u0 + 1)
            rows += v0
            cols += u0
            depth[rows, cols] = t[idx]
            cls[rows, cols] = caps.cls[i]
            blob[rows, cols] = caps.blob[i]
            shade[rows, cols] = lam
        m = cls >= 0
        img[m] = self.albedo_bgr[cls[m]] * shade[m, None]
        return Rendered(self._finish(img), cls, blob)

    def _shadows(self, img: np.ndarray, pts: np.ndarray) -> None:
        """Darken the floor under the body: a soft blob under each point near the ground,
        wider and fainter the higher the point (a cheap stand-in for ambient occlusion)."""
        hgt, wid = self.cam.size
        for p in pts:
            height = max(float(p[2]), 0.0)
            if height > 0.7:
                continue
            sigma = 0.06 + 0.25 * height
            strength = 0.45 * np.exp(-height / 0.35)
            r = 2.5 * sigma
            corners = np.array([[p[0] + dx, p[1] + dy, 0.0] for dx in (-r, r) for dy in (-r, r)])
            uv = self.cam.project(corners)
            if not np.all(np.isfinite(uv)):
                continue
            u0, v0 = np.clip(np.floor(uv.min(axis=0)).astype(int), 0, [wid - 1, hgt - 1])
            u1, v1 = np.clip(np.ceil(uv.max(axis=0)).astype(int), 0, [wid - 1, hgt - 1])
            xy = self.room.floor_xy[v0 : v1 + 1, u0 : u1 + 1]
            d2 = (xy[..., 0] - p[0]) ** 2 + (xy[..., 1] - p[1]) ** 2
            keep = np.nan_to_num(1 - strength * np.exp(-d2 / (2 * sigma**2)), nan=1.0)
            img[v0 : v1 + 1, u0 : u1 + 1] *= keep[..., None].astype(np.float32)
