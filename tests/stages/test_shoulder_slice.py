"""Tests of the shoulder-level slice (blobmocap.stages.shoulder_slice).

Data: a camera 3 m in front of the subject, level with the slice, and a frame painted
here: a band of shirt colour across the row through the slice's point Q, of a known
number of pixels. The colour look-up is a stand-in that knows the shirt's colour (the
real table is tested in test_colour.py); the width must be that many pixels at Q's
depth, exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from blobmocap.geometry.camera import Camera
from blobmocap.stages.shoulder_slice import SLICE_BELOW_HEAD, shoulder_slice

from painted_views import H, W, OneColour, ring_camera  # tests/stages, on sys.path

SHIRT_BGR = (185, 80, 40)
HEAD = np.array([0.1, 0.2, 1.60])
TORSO = np.array([0.1, 0.2, 1.25])
STATURE = 1.70


def ShirtOnly() -> OneColour:  # noqa: N802  (the stand-in's old name)
    return OneColour(SHIRT_BGR, "shirt")


def camera(yaw_deg: float = 0.0) -> Camera:
    """A camera 3 m from Q, level with it, looking at it from the direction ``yaw_deg``."""
    q = np.array([TORSO[0], TORSO[1], HEAD[2] - SLICE_BELOW_HEAD * STATURE])
    return ring_camera(yaw_deg, q, 3.0, 0.0, f_px=500.0)


def painted(cam: Camera, left_px: int, right_px: int) -> np.ndarray:
    """A grey frame with shirt on Q's row from ``left_px`` left of Q to ``right_px`` right."""
    q = np.array([TORSO[0], TORSO[1], HEAD[2] - SLICE_BELOW_HEAD * STATURE])
    u, v = np.rint(cam.project(q[None])[0]).astype(int)
    img = np.full((H, W, 3), 128, np.uint8)
    img[v, max(u - left_px, 0) : u + right_px + 1] = SHIRT_BGR
    return img


@pytest.mark.parametrize("yaw", [0.0, 70.0, -135.0])
def test_width_is_the_shirt_run_at_q_depth(yaw):
    cam = camera(yaw)
    img = painted(cam, 40, 35)  # 76 px
    out = shoulder_slice([img], [cam], ShirtOnly(), HEAD, TORSO, STATURE)
    ex, ey, width, z = out[0]
    assert width == pytest.approx(76 * 3.0 / 500.0, rel=1e-9)
    assert z == pytest.approx(HEAD[2] - SLICE_BELOW_HEAD * STATURE)
    # the image rows' direction in the world: perpendicular to the line of sight
    a = np.radians(yaw)
    assert abs(ex * np.cos(a) + ey * np.sin(a)) < 1e-9 and np.hypot(ex, ey) == pytest.approx(1.0)
    # a second view of the same frame is measured on its own
    two = shoulder_slice([img, painted(cam, 10, 10)], [cam, cam], ShirtOnly(), HEAD, TORSO, STATURE)
    assert two[0, 2] == pytest.approx(width) and two[1, 2] == pytest.approx(21 * 3.0 / 500.0)


def test_no_measurement_gives_nan_rows():
    cam = camera()
    ok = painted(cam, 40, 35)
    off_q = np.full((H, W, 3), 128, np.uint8)  # no shirt at Q
    border = painted(cam, W, 35)  # the run reaches the image's left edge
    out = shoulder_slice([ok, off_q, border, None], [cam] * 4, ShirtOnly(), HEAD, TORSO, STATURE)
    assert np.isfinite(out[0]).all()
    assert np.isnan(out[1:]).all()
    no_head = shoulder_slice([ok], [cam], ShirtOnly(), np.full(3, np.nan), TORSO, STATURE)
    assert np.isnan(no_head).all()
    behind = shoulder_slice([ok], [cam], ShirtOnly(), HEAD + np.array([6.0, 0, 0]), TORSO + np.array([6.0, 0, 0]), STATURE)
    assert np.isnan(behind).all()  # Q behind the camera


def test_a_seam_between_arm_and_trunk_is_bridged_and_a_wide_gap_is_not():
    """Where an upper arm lies over the trunk, the shading at its contour leaves a pixel
    or two that are not shirt: the run goes on across them, the arm counted in (the
    soccer kick's slices came out 8-9 cm narrow for it). A gap wider than BRIDGE_M (the
    arm held away from the trunk) still ends the run."""
    cam = camera()
    m_per_px = 3.0 / 500.0  # at Q's depth
    img = painted(cam, 40, 35)  # 76 px of shirt
    q = np.array([TORSO[0], TORSO[1], HEAD[2] - SLICE_BELOW_HEAD * STATURE])
    u, v = np.rint(cam.project(q[None])[0]).astype(int)
    img[v, u - 25 : u - 23] = (20, 20, 20)  # a 2 px (1.2 cm) seam left of Q
    img[v, u + 20 : u + 26] = (128, 128, 128)  # a 6 px (3.6 cm) gap right of Q
    out = shoulder_slice([img], [cam], ShirtOnly(), HEAD, TORSO, STATURE)
    assert out[0, 2] == pytest.approx((40 + 20) * m_per_px, rel=1e-9)  # seam bridged, gap not
    # without the bridge, the seam ends the run: the width the kick's slices had
    plain = shoulder_slice([img], [cam], ShirtOnly(), HEAD, TORSO, STATURE, bridge_m=0.0)
    assert plain[0, 2] == pytest.approx((23 + 20) * m_per_px, rel=1e-9)
