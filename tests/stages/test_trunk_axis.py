"""Tests of the trunk's axis from the shirt's silhouette (blobmocap.stages.trunk_axis).

Data: four cameras round a trunk painted here, a solid cylinder of shirt 50 cm long and
32 cm across whose axis leans by a known angle, with a thin "sleeve" of shirt hanging
from one side in each view (the opening must remove it). Each view's region is the
convex hull of the projected cylinder surface. The colour look-up is a stand-in that
knows the shirt's colour (the real table is tested in test_colour.py).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from blobmocap.geometry.camera import Camera
from blobmocap.stages.trunk_axis import trunk_axis, view_axis

from painted_views import H, W, OneColour, ring_camera  # tests/stages, on sys.path

SHIRT_BGR = (185, 80, 40)
CENTRE = np.array([0.3, -0.2, 1.15])


def ShirtOnly() -> OneColour:  # noqa: N802  (the stand-in's old name)
    return OneColour(SHIRT_BGR, "shirt")


def camera(yaw_deg: float) -> Camera:
    return ring_camera(yaw_deg, CENTRE, 4.0, 0.3)


def leaning_axis(forward_deg: float, side_deg: float) -> np.ndarray:
    f, s = math.radians(forward_deg), math.radians(side_deg)
    a = np.array([math.sin(f), math.sin(s), math.cos(f) * math.cos(s)])
    return a / np.linalg.norm(a)


def cylinder_points(axis: np.ndarray, length: float, radius: float, centre: np.ndarray) -> np.ndarray:
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    t = np.linspace(-0.5 * length, 0.5 * length, 21)
    phi = np.linspace(0.0, 2 * math.pi, 48, endpoint=False)
    T, P = np.meshgrid(t, phi, indexing="ij")
    pts = centre + T[..., None] * axis + radius * (np.cos(P)[..., None] * e1 + np.sin(P)[..., None] * e2)
    return pts.reshape(-1, 3)


def painted(cam: Camera, axis: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The view of the leaning trunk and a thin sleeve; and the foreground rectangle."""
    img = np.full((H, W, 3), 128, np.uint8)
    trunk = cam.project(cylinder_points(axis, 0.50, 0.16, CENTRE))
    cv2.fillConvexPoly(img, cv2.convexHull(np.rint(trunk).astype(np.int32)), SHIRT_BGR)
    # a sleeve: a 10 px wide stripe (an arm, 7 cm at 4 m) from the top corner, out and down
    top = cam.project((CENTRE + 0.22 * axis)[None])[0]
    start = (int(top[0] + 20), int(top[1]))  # inside the trunk's edge (24 px out)
    cv2.line(img, start, (start[0] + 90, start[1] + 50), SHIRT_BGR, 10)
    ys, xs = np.nonzero(np.all(img == SHIRT_BGR, axis=-1))
    # the foreground rectangle: the whole body, about 1.7 m tall at this distance
    rect = (int(xs.min()) - 20, int(ys.min()) - 60, int(xs.max()) + 20, int(ys.min()) + 260)
    return img, rect


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(abs(float(a @ b)), 1.0)))


@pytest.mark.parametrize("forward, side", [(0.0, 0.0), (12.0, 0.0), (-8.0, 5.0), (25.0, -10.0)])
def test_axis_is_the_leaning_cylinders(forward, side):
    truth = leaning_axis(forward, side)
    cams = [camera(y) for y in (20.0, 110.0, 200.0, 290.0)]
    views = [painted(c, truth) for c in cams]
    axis = trunk_axis([v[0] for v in views], cams, ShirtOnly(), [v[1] for v in views])
    assert axis[2] > 0  # pointing up
    assert np.linalg.norm(axis) == pytest.approx(1.0)
    assert angle_deg(axis, truth) < 1.5


def test_the_sleeve_is_opened_away():
    """The view's long axis is the trunk's, not pulled towards the sleeve."""
    cam = camera(110.0)
    truth = leaning_axis(0.0, 0.0)
    img, rect = painted(cam, truth)
    u, v, du, dv, elongation = view_axis(img, rect, ShirtOnly())
    # an upright cylinder seen level-ish projects upright: the axis is the image's column
    assert abs(du) < math.sin(math.radians(2.0))
    assert elongation > 1.2
    # without the opening the sleeve turns it
    _, _, du, _, _ = view_axis(img, rect, ShirtOnly(), open_frac=0.0)
    assert abs(du) > math.sin(math.radians(10.0))


def test_no_measurement_gives_nan():
    cams = [camera(y) for y in (20.0, 110.0)]
    truth = leaning_axis(10.0, 0.0)
    img, rect = painted(cams[0], truth)
    grey = np.full((H, W, 3), 128, np.uint8)
    # one view alone fixes a plane, not a line
    assert np.isnan(trunk_axis([img, grey], cams, ShirtOnly(), [rect, rect])).all()
    assert np.isnan(trunk_axis([img, None], cams, ShirtOnly(), [rect, rect])).all()
    assert np.isnan(trunk_axis([img, img], cams, ShirtOnly(), [rect, None])).all()
    assert view_axis(grey, rect, ShirtOnly()) is None
    assert view_axis(img, (10, 10, 12, 12), ShirtOnly()) is None  # a rectangle of nothing
