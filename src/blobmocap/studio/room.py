"""The studio's empty room: a textured floor and walls, rendered once per camera.

The room is a box (floor z = 0, walls at |x|, |y| = ROOM_HALF, ceiling at ROOM_HEIGHT)
with procedural textures: wooden floor boards, painted walls with a few muted
posters and a door, all lit by a soft overhead light so that intensity varies over
every surface. The renderer reuses the per-pixel rays and floor coordinates computed
here.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from blobmocap.geometry.camera import Camera
from blobmocap.studio.draw import RoomStyle

ROOM_HALF = 4.5
ROOM_HEIGHT = 3.0


@dataclass(frozen=True)
class RoomView:
    """What one camera sees of the empty room.

    image : (H, W, 3) float32 BGR in [0, 255], noise-free.
    dirs : (H, W, 3) float32 unit ray directions in world.
    floor_xy : (H, W, 2) float32 m, world xy where the pixel's ray meets the floor (NaN
        where it meets a wall first).
    """

    image: np.ndarray
    dirs: np.ndarray
    floor_xy: np.ndarray


def _smooth_noise(rng: np.random.Generator, n: int, blur: float) -> np.ndarray:
    """(n, n) float32 tileable-ish value noise in about [-1, 1]."""
    a = rng.standard_normal((n, n)).astype(np.float32)
    a = cv2.GaussianBlur(a, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
    return a / (np.abs(a).max() + 1e-6)


def _sample(tex: np.ndarray, u: np.ndarray, v: np.ndarray, scale: float) -> np.ndarray:
    n = tex.shape[0]
    iu = np.floor(u * scale).astype(np.int64) % n
    iv = np.floor(v * scale).astype(np.int64) % n
    return tex[iv, iu]


def pixel_rays(cam: Camera) -> np.ndarray:
    """(H, W, 3) float32 unit world directions of the rays through every pixel centre."""
    h, w = cam.size
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    _, d = cam.rays(np.stack([uu.ravel(), vv.ravel()], axis=1))
    return d.reshape(h, w, 3).astype(np.float32)


def render_room(cam: Camera, seed: int = 0, style: RoomStyle | None = None) -> RoomView:
    """Render the empty room as ``cam`` sees it (noise-free, float32 BGR).

    style : the room's size, floor and posters (:class:`blobmocap.studio.draw.RoomStyle`);
        None is today's room (its defaults are the values below).
    """
    st = style or RoomStyle()
    half, room_height, tile_m = st.half_m, st.height_m, st.tile_m
    rng = np.random.default_rng(seed + 7919)  # the room is the same for every camera
    fine = _smooth_noise(rng, 256, 1.0)
    coarse = _smooth_noise(rng, 256, 12.0)
    dirs = pixel_rays(cam)
    o = cam.center.astype(np.float64)
    d = dirs.astype(np.float64)
    big = 1e9
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[..., 2] < -1e-9, -o[2] / d[..., 2], big)
        t_ceil = np.where(d[..., 2] > 1e-9, (room_height - o[2]) / d[..., 2], big)
        t_wx = np.where(np.abs(d[..., 0]) > 1e-9, (np.sign(d[..., 0]) * half - o[0]) / d[..., 0], big)
        t_wy = np.where(np.abs(d[..., 1]) > 1e-9, (np.sign(d[..., 1]) * half - o[1]) / d[..., 1], big)
    ts = np.stack([t_floor, t_ceil, t_wx, t_wy])
    surf = np.argmin(ts, axis=0)
    t = np.min(ts, axis=0)
    p = o + d * t[..., None]
    img = np.zeros(d.shape, np.float32)

    # Floor: grey vinyl tiles 0.5 m square, each with its own tone, mottled, dark seams.
    # (A wooden floor is skin-coloured: a hand over it looks like the floor's shadow to
    # background subtraction. Capture rooms use neutral floors; so does the studio.)
    fl = surf == 0
    px, py = p[..., 0][fl], p[..., 1][fl]
    tile = np.floor(px / tile_m) * 31 + np.floor(py / tile_m)
    tone = 1.0 - st.tone + st.tone * np.sin(tile * 12.9898) * np.cos(tile * 78.233)
    grain = 0.07 * _sample(fine, px * 4.0, py * 4.0, 30.0) + 0.05 * _sample(coarse, px, py, 20.0)
    on_seam = (np.abs(px / tile_m - np.round(px / tile_m)) < 0.012) | (np.abs(py / tile_m - np.round(py / tile_m)) < 0.012)
    seam = np.where(on_seam, 0.75, 1.0)
    base = np.array(st.floor_bgr, np.float32)  # neutral grey, BGR
    floor_val = (tone + grain) * seam
    # Soft overhead light: brighter under the middle of the room.
    light = 0.75 + 0.35 * np.exp(-(px**2 + py**2) / (2 * 2.2**2))
    img[fl] = base[None] * (floor_val * light)[:, None]

    # Walls: painted plaster with a vertical light fall-off, posters and a door.
    for sid, (ucoord, axis) in ((2, (1, 0)), (3, (0, 1))):
        m = surf == sid
        along = p[..., ucoord][m] + (half * 3 if sid == 3 else 0.0)
        wall_side = np.sign(p[..., axis][m])
        z = p[..., 2][m]
        shade = 0.7 + 0.25 * (1 - np.abs(z - 1.8) / 1.8) + 0.04 * _sample(coarse, along, z, 30.0)
        colour = np.tile(np.array([[188, 196, 200]], np.float32), (m.sum(), 1))  # off-white
        # Skirting board along the floor.
        colour[z < 0.12] = np.array([70, 75, 80], np.float32)
        # A few muted posters and a door at fixed places on each wall.
        key = (sid * 2 + (wall_side > 0)).astype(np.int64)
        for k, ((u0, u1, z0, z1), c) in enumerate(
            zip(((-3.2, -2.0, 1.2, 2.1), (0.8, 1.6, 1.0, 2.2), (2.5, 3.4, 0.0, 2.1)), st.posters_bgr)
        ):
            sel = (along - 0.7 * key >= u0) & (along - 0.7 * key <= u1) & (z >= z0) & (z <= z1) & ((key + k) % 3 != 0)
            colour[sel] = np.array(c, np.float32)
        img[m] = colour * shade[:, None]

    cl = surf == 1
    img[cl] = np.array([210, 214, 216], np.float32) * 0.8

    floor_xy = np.full(d.shape[:2] + (2,), np.nan, np.float32)
    floor_xy[fl] = np.stack([px, py], axis=1)
    return RoomView(image=np.clip(img, 0, 255), dirs=dirs, floor_xy=floor_xy)
