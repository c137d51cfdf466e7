"""bench/limb_directions.py's geometry: the limb's direction in an image, from planes of
views, and the middle joint on the IK's circle."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

_spec = importlib.util.spec_from_file_location(
    "limb_directions", Path(__file__).resolve().parents[1] / "bench" / "limb_directions.py"
)
ld = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ld)

SHIRT = 1


def _band(img, start, direction, length, half_width, value=SHIRT):
    """Paint a straight band of class ``value`` from ``start`` along ``direction``."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    rel = np.stack([xx - start[0], yy - start[1]], axis=-1)
    along = rel @ d
    across = np.abs(rel @ np.array([-d[1], d[0]]))
    img[(along >= 0) & (along <= length) & (across <= half_width)] = value


def test_image_direction_follows_the_band_and_not_the_cuff_offset():
    img = np.full((200, 200), -1, np.int8)
    _band(img, (100, 100), (1.0, -2.0), 80, 6)  # the sleeve, up and to the right
    d = np.array([1.0, -2.0]) / np.sqrt(5.0)
    # the cuff point 3 px off the band's axis, the hand below it
    cuff = np.array([100.0, 100.0]) + 3.0 * np.array([-d[1], d[0]])
    e = ld.image_direction(img, SHIRT, cuff, cuff - 20 * d, 6.0, 30.0, 15)
    assert e is not None and np.degrees(np.arccos(e @ d)) < 2.0


def test_image_direction_leaves_out_a_region_joined_to_the_other_limb_or_too_wide():
    img = np.full((200, 200), -1, np.int8)
    _band(img, (100, 100), (0.0, -1.0), 80, 6)
    e = ld.image_direction(img, SHIRT, np.array([100.0, 100.0]), np.array([100.0, 130.0]), 6.0, 30.0, 15,
                           other_uv=np.array([100.0, 80.0]))
    assert e is None  # the "other cuff" lies on the same region
    img[40:100, 60:140] = SHIRT  # the trunk's shirt joined to the sleeve
    assert ld.image_direction(img, SHIRT, np.array([100.0, 100.0]), np.array([100.0, 130.0]), 6.0, 30.0, 15) is None


def test_direction_from_views_recovers_a_line_and_refuses_parallel_planes():
    u = np.array([0.2, -0.3, 0.93])
    u /= np.linalg.norm(u)
    p = np.array([0.1, 0.0, 1.0])  # a point of the line
    planes = []
    for c in ([3.0, 0.0, 2.0], [0.0, 3.0, 2.0], [-3.0, 0.5, 2.0]):
        n = np.cross(p - np.array(c), u)
        planes.append(n / np.linalg.norm(n))
    got = ld.direction_from_views(planes)
    assert got is not None and abs(abs(got @ u) - 1.0) < 1e-9
    assert ld.direction_from_views(planes[:1]) is None
    assert ld.direction_from_views([planes[0], planes[0]]) is None


def test_on_circle_keeps_the_links_and_takes_the_measured_swivel():
    root, end = np.array([0.0, 0.0, 1.4]), np.array([0.0, 0.0, 0.9])
    mid = np.array([0.05, 0.0, 1.15])  # the output's elbow, swivelled forward
    u = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)  # the forearm measured up and to the left
    got = ld.on_circle(root, mid, end, u)
    assert np.isclose(np.linalg.norm(got - root), np.linalg.norm(mid - root))
    assert np.isclose(np.linalg.norm(got - end), np.linalg.norm(mid - end))
    assert got[0] == 0.0 and got[1] > 0  # swung into the measured side
