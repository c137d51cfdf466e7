"""Shared test fixtures (ARCHITECTURE.md rule 8: seeded, deterministic, small).

Real third-party data lives in ``../shared/data`` beside the clone (each folder has a
SOURCE.md); tests that need it take the ``shared_data`` fixture and skip without it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from blobmocap.calib.rig import Rig
from blobmocap.geometry.camera import Camera, look_at
from blobmocap.types import ImageSize

#: The repository root: the parent of ``tests/``.
REPO_ROOT = Path(__file__).resolve().parent.parent


def find_shared_data() -> Path | None:
    """The shared real-data folder, or None.

    ``$BLOBMOCAP_SHARED`` wins when set (either the ``shared`` folder or its ``data``
    sub-folder); otherwise ``<repo root>/../shared/data``.
    """
    candidates = []
    env = os.environ.get("BLOBMOCAP_SHARED")
    if env:
        candidates += [Path(env) / "data", Path(env)]
    candidates.append(REPO_ROOT.parent / "shared" / "data")
    for path in candidates:
        if path.is_dir():
            return path.resolve()
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of ``shared/data`` (the real third-party data); skips the test when absent."""
    path = find_shared_data()
    if path is None:
        pytest.skip(
            "shared data not found: real third-party data lives in ../shared/data beside "
            "the clone (or set BLOBMOCAP_SHARED)"
        )
    return path


def make_rig4() -> Rig:
    """4 cameras, 640x480, on a circle of radius 3.5 m at 2.2 m height, 90° apart (from
    45°), all looking at (0, 0, 1) m; f ≈ 600 px, mild and slightly different distortion."""
    size = ImageSize(height=480, width=640)
    target = np.array([0.0, 0.0, 1.0])
    cameras = []
    for i in range(4):
        angle = np.deg2rad(45.0 + 90.0 * i)
        center = np.array([3.5 * np.cos(angle), 3.5 * np.sin(angle), 2.2])
        R, t = look_at(center, target)
        f = 600.0 + 4.0 * i
        K = np.array([[f, 0.0, 319.5 + i], [0.0, f * 1.001, 239.5 - i], [0.0, 0.0, 1.0]])
        dist = np.array([-0.08 + 0.01 * i, 0.02, 4e-4, -3e-4, -0.002 * i])
        cameras.append(Camera(f"cam_{i}", size, K, dist, R, t))
    return Rig(tuple(cameras))


@pytest.fixture
def rig4() -> Rig:
    """A synthetic 4-camera 640x480 rig around the capture volume (see :func:`make_rig4`)."""
    return make_rig4()
