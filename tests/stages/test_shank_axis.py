"""Tests of the shanks' directions from the trousers (blobmocap.stages.shank_axis).

Data: four cameras round two legs painted here, each a solid trouser-coloured cylinder
(6 cm radius) from a cuff point at the ankle up to the knee along a known direction,
with the thigh above it (another cylinder, bent at the knee). The colour look-up is a
stand-in that knows the trousers' colour (the real table is tested in test_colour.py).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from blobmocap.geometry.camera import Camera
from blobmocap.stages.shank_axis import cap_directions, shank_axis

from painted_views import H, W, OneColour, ring_camera  # tests/stages, on sys.path

TROUSERS_BGR = (60, 60, 60)
CENTRE = np.array([0.2, 0.1, 0.5])


def TrousersOnly() -> OneColour:  # noqa: N802  (a stand-in look-up, named like a class)
    return OneColour(TROUSERS_BGR, "trousers")


def camera(yaw_deg: float) -> Camera:
    return ring_camera(yaw_deg, CENTRE, 3.5, 1.5)


def paint_tube(img: np.ndarray, cam: Camera, a: np.ndarray, b: np.ndarray, radius: float) -> None:
    """The convex hull of a cylinder a -> b of ``radius`` in ``cam``, filled."""
    axis = (b - a) / np.linalg.norm(b - a)
    e1 = np.cross(axis, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phi = np.linspace(0.0, 2 * math.pi, 36, endpoint=False)
    ring = radius * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    pts = np.concatenate([a + ring, b + ring])
    uv = cam.project(pts).astype(np.float32)
    cv2.fillConvexPoly(img, cv2.convexHull(uv).astype(np.int32), TROUSERS_BGR)


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def legs_scene(shanks: list[np.ndarray], cuffs: list[np.ndarray], cams: list[Camera]) -> list[np.ndarray]:
    images = []
    for cam in cams:
        img = np.zeros((H, W, 3), np.uint8)
        for u, c in zip(shanks, cuffs):
            knee = c + 0.42 * u
            hip = knee + 0.44 * unit([0.0, 0.0, 1.0] - 0.3 * u * [1, 1, 0])
            paint_tube(img, cam, c, knee, 0.06)
            paint_tube(img, cam, knee, hip, 0.08)
        images.append(img)
    return images


CAMS = [camera(y) for y in (20, 110, 200, 290)]
CUFFS = [np.array([0.2, 0.22, 0.14]), np.array([0.2, -0.02, 0.14])]


@pytest.mark.parametrize(
    "left, right",
    [
        (unit([0.0, 0.0, 1.0]), unit([0.0, 0.0, 1.0])),  # standing
        (unit([0.5, 0.0, 1.0]), unit([-0.2, 0.05, 1.0])),  # a crouch and a leg behind
        (unit([-0.9, 0.1, 1.0]), unit([0.15, -0.1, 1.0])),  # a swing leg, 40 degrees back
    ],
)
def test_shank_directions_are_found_within_a_few_degrees(left, right):
    images = legs_scene([left, right], CUFFS, CAMS)
    out = shank_axis(images, CAMS, TrousersOnly(), np.stack(CUFFS), np.full((2, 3), np.nan), 0.25)
    for got, want in zip(out, (left, right)):
        assert np.isfinite(got).all()
        angle = math.degrees(math.acos(min(1.0, float(np.dot(got[:3], want)))))
        assert angle < 5.0, angle
        assert 0.35 <= got[3] <= 1.0


def test_an_unseen_cuff_or_no_trousers_gives_nan():
    images = legs_scene([unit([0, 0, 1])], CUFFS[:1], CAMS)
    cuffs = np.stack([CUFFS[0], np.full(3, np.nan)])
    out = shank_axis(images, CAMS, TrousersOnly(), cuffs, np.full((2, 3), np.nan), 0.25)
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()
    blank = [np.zeros((H, W, 3), np.uint8) for _ in CAMS]
    out = shank_axis(blank, CAMS, TrousersOnly(), np.stack(CUFFS), np.full((2, 3), np.nan), 0.25)
    assert np.isnan(out).all()
    # one camera alone cannot fix a direction
    out = shank_axis(images[:1] + [None] * 3, CAMS, TrousersOnly(), np.stack(CUFFS), np.full((2, 3), np.nan), 0.25)
    assert np.isnan(out).all()


def test_cap_directions_cover_the_cap_evenly():
    g = unit([0.2, -0.1, 1.0])
    dirs = cap_directions(g, math.radians(30), math.radians(3))
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0)
    angles = np.degrees(np.arccos(np.clip(dirs @ g, -1, 1)))
    assert angles.max() <= 30.0 + 1e-9 and np.allclose(dirs[0], g)
    # every direction of the cap has a grid direction within about the step
    rng = np.random.default_rng(0)
    probe = rng.normal(size=(200, 3)) * 0.2 + g
    probe /= np.linalg.norm(probe, axis=1, keepdims=True)
    probe = probe[np.degrees(np.arccos(np.clip(probe @ g, -1, 1))) < 28]
    nearest = np.degrees(np.arccos(np.clip(np.max(probe @ dirs.T, axis=1), -1, 1)))
    assert nearest.max() < 3.0
