"""Frozen dataclasses exchanged by the stages (ARCHITECTURE.md "The shape of the system").

Every array documents its shape, dtype and unit. NaN means "not seen".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class ImageSize(NamedTuple):
    """Image size in pixels, height first as numpy shapes are."""

    height: int
    width: int


@dataclass(frozen=True)
class FrameSet:
    """The images of all cameras at one capture instant (the ICM's output).

    images : tuple of C arrays, each (H, W, 3) uint8 BGR; None for a view with no frame.
    """

    frame: int
    t_us: int
    images: tuple[np.ndarray | None, ...]


@dataclass(frozen=True)
class Blobs2D:
    """2-D blobs of one view (the 2DPM's output, METHOD.md §3 and §4.1).

    uv : (B, 2) float64, px in the full-resolution image (NaN = not found).
    count : (B,) int64, pixels assigned to the blob (at the tracking resolution).
    reliability : (B,) float64, R of eq. 3 in [0, 1) (0 = not usable).
    """

    frame: int
    t_us: int
    camera: str
    uv: np.ndarray
    count: np.ndarray
    reliability: np.ndarray
    flags: tuple[str, ...] = ()


@dataclass(frozen=True)
class Blobs3D:
    """Fused 3-D blobs (the 3DPM's output, METHOD.md §4).

    xyz : (B, 3) float64, m, world frame (NaN = never seen).
    views : (B,) int64, number of rays used (0 = held or unseen).
    held : (B,) bool, True where the position was held from the previous frame.
    """

    frame: int
    t_us: int
    xyz: np.ndarray
    views: np.ndarray
    held: np.ndarray


@dataclass(frozen=True)
class Pose:
    """A fitted body pose (the IK's output, METHOD.md §5).

    dofs : (23,) float64, the degrees of freedom in ``conventions.DOFS`` order
        (m and rad).
    joints : (J, 3) float64, m, world, in ``conventions.JOINTS`` order.
    """

    frame: int
    t_us: int
    dofs: np.ndarray
    joints: np.ndarray
    flags: tuple[str, ...] = field(default_factory=tuple)
