"""Helpers of the tests that paint one garment colour into synthetic views
(test_trunk_axis, test_shoulder_slice, test_shank_axis, test_hand_reach): a stand-in for
the colour look-up that knows one colour (the real table is tested in test_colour.py),
and a camera on a ring round a point."""

from __future__ import annotations

import math

import numpy as np

from blobmocap.conventions import COLOR_CLASSES
from blobmocap.geometry.camera import Camera, look_at
from blobmocap.types import ImageSize

H, W = 480, 640


class OneColour:
    """The colour look-up's interface: ``name`` (a COLOR_CLASSES entry) where the pixel
    has exactly the colour ``bgr``, unknown elsewhere."""

    def __init__(self, bgr: tuple, name: str):
        self.bgr, self.index = bgr, COLOR_CLASSES.index(name)

    def identify(self, image: np.ndarray) -> np.ndarray:
        out = np.full(image.shape[:2], -1, np.int8)
        out[np.all(image == self.bgr, axis=-1)] = self.index
        return out


def ring_camera(yaw_deg: float, target: np.ndarray, distance: float, rise: float, f_px: float = 600.0) -> Camera:
    """A 640x480 camera ``distance`` m from ``target`` horizontally in the direction
    ``yaw_deg``, ``rise`` m above it, looking at it."""
    a = math.radians(yaw_deg)
    eye = target + np.array([distance * math.cos(a), distance * math.sin(a), rise])
    R, t = look_at(eye, target)
    K = np.array([[f_px, 0, W / 2], [0, f_px, H / 2], [0, 0, 1]])
    return Camera(f"cam{yaw_deg:g}", ImageSize(H, W), K, np.zeros(5), R, t)
