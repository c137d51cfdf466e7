"""Tests of the hands' reach beyond their blobs (blobmocap.stages.hand_reach).

Data: four cameras round a hand painted here: a skin capsule from 3 cm above the wrist
(a short sleeve) to the fingertips 18 cm beyond it, with a "blob" at a point 5 cm
beyond the wrist and the cuff 3 cm above it. The reach the views see is the distance
from the blob to the capsule's far end (the fingertips plus the capsule's round cap).
The colour look-up is a stand-in that knows the skin's colour.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from blobmocap.geometry.camera import Camera
from blobmocap.stages.hand_reach import hand_reach

from painted_views import H, W, OneColour, ring_camera  # tests/stages, on sys.path

SKIN_BGR = (120, 160, 220)
CENTRE = np.array([0.3, 0.1, 1.0])
RADIUS = 0.03


def SkinOnly() -> OneColour:  # noqa: N802  (a stand-in look-up, named like a class)
    return OneColour(SKIN_BGR, "skin")


def camera(yaw_deg: float) -> Camera:
    return ring_camera(yaw_deg, CENTRE, 3.0, 0.8)


def paint_capsule(img, cam, a, b, r):
    axis = (b - a) / np.linalg.norm(b - a)
    e1 = np.cross(axis, [0.3, 0.5, 0.8])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    # a capsule: rings along the axis and the two round caps
    pts = []
    for t in np.linspace(0, 1, 8):
        for phi in np.linspace(0, 2 * math.pi, 24, endpoint=False):
            pts.append(a + t * (b - a) + r * (math.cos(phi) * e1 + math.sin(phi) * e2))
    rng = np.random.default_rng(0)
    s = rng.normal(size=(400, 3))
    s = r * s / np.linalg.norm(s, axis=1, keepdims=True)
    pts = np.concatenate([np.array(pts), a + s, b + s])
    uv = cam.project(pts).astype(np.float32)
    cv2.fillConvexPoly(img, cv2.convexHull(uv).astype(np.int32), SKIN_BGR)


CAMS = [camera(y) for y in (10, 100, 190, 280)]


def scene(direction):
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    wrist = CENTRE
    tip = wrist + 0.18 * u
    start = wrist - 0.03 * u
    images = []
    for cam in CAMS:
        img = np.zeros((H, W, 3), np.uint8)
        paint_capsule(img, cam, start, tip - RADIUS * u, RADIUS)
        images.append(img)
    blob, cuff = wrist + 0.05 * u, wrist - 0.03 * u
    return images, blob, cuff, tip


def test_the_reach_is_the_blob_to_fingertips_distance():
    for direction in ([0.0, 0.2, -1.0], [1.0, 0.3, -0.2], [0.2, -1.0, 0.5]):
        images, blob, cuff, tip = scene(direction)
        out = hand_reach(images, CAMS, SkinOnly(), np.stack([blob, blob]), np.stack([cuff, cuff]))
        want = np.linalg.norm(tip - blob)
        assert np.all(np.abs(out - want) < 0.01), (direction, out, want)


def test_no_cuff_no_skin_or_a_region_too_large_gives_nan():
    images, blob, cuff, _ = scene([0.0, 0.2, -1.0])
    out = hand_reach(images, CAMS, SkinOnly(), np.stack([blob, blob]), np.stack([cuff, np.full(3, np.nan)]))
    assert np.isfinite(out[0]) and np.isnan(out[1])
    blank = [np.zeros((H, W, 3), np.uint8) for _ in CAMS]
    assert np.isnan(hand_reach(blank, CAMS, SkinOnly(), np.stack([blob, blob]), np.stack([cuff, cuff]))).all()
    # the hand merged with a face-sized region of skin: no view measures it
    big = [img.copy() for img in images]
    for img, cam in zip(big, CAMS):
        uv = cam.project(blob[None])[0]
        cv2.circle(img, (int(uv[0]), int(uv[1]) - 30), 40, SKIN_BGR, -1)
    assert np.isnan(hand_reach(big, CAMS, SkinOnly(), np.stack([blob, blob]), np.stack([cuff, cuff]))).all()
