"""Camera placement for the synthetic studio: N calibrated cameras around the volume.

Realistic for a small room: 640x480 sensors, focal lengths of ordinary webcams
(f ≈ 560–620 px, a 55–60° horizontal field of view), mild barrel distortion, the
principal point a few pixels off centre, mounted 1.9–2.5 m high about 3.3–3.8 m from
the centre of the capture volume and aimed at its middle.
"""

from __future__ import annotations

import numpy as np

from blobmocap.geometry.camera import Camera, look_at
from blobmocap.types import ImageSize

STUDIO_IMAGE_SIZE = ImageSize(480, 640)


def studio_cameras(n: int, seed: int = 0, size: ImageSize = STUDIO_IMAGE_SIZE) -> list[Camera]:
    """``n`` cameras evenly spread in azimuth around the origin, jittered by ``seed``."""
    if n < 1:
        raise ValueError(f"camera count must be positive, got {n}")
    rng = np.random.default_rng(seed)
    cams = []
    h, w = size
    az0 = rng.uniform(0, 2 * np.pi)
    for i in range(n):
        az = az0 + 2 * np.pi * i / n + rng.uniform(-0.15, 0.15)
        radius = rng.uniform(3.3, 3.8)
        height = rng.uniform(1.9, 2.5)
        centre = np.array([radius * np.cos(az), radius * np.sin(az), height])
        target = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(0.85, 1.05)])
        R, t = look_at(centre, target)
        f = rng.uniform(560, 620) * (w / 640)
        K = np.array(
            [[f, 0, (w - 1) / 2 + rng.uniform(-6, 6)], [0, f * rng.uniform(0.998, 1.002), (h - 1) / 2 + rng.uniform(-5, 5)], [0, 0, 1]]
        )
        dist = np.array([rng.uniform(-0.12, -0.04), rng.uniform(0.0, 0.04), rng.uniform(-5e-4, 5e-4), rng.uniform(-5e-4, 5e-4), 0.0])
        cams.append(Camera(f"cam{i}", size, K, dist, R, t))
    return cams


def drawn_cameras(rig, seed: int = 0, size: ImageSize = STUDIO_IMAGE_SIZE) -> list[Camera]:
    """Cameras of a :class:`blobmocap.studio.draw.RigDraw` (placement given; lens,
    aim jitter and distortion drawn from ``seed`` as in :func:`studio_cameras`).

    The focal length is today's 560-620 px, shortened where a camera is close: a
    2.1 m tall volume 1 m nearer than the centre must still fit the image height.
    """
    if rig.n < 1:
        raise ValueError(f"camera count must be positive, got {rig.n}")
    rng = np.random.default_rng([seed, 104729])
    h, w = size
    cams = []
    for i, (az, radius, height) in enumerate(zip(rig.azimuth, rig.distance_m, rig.height_m)):
        centre = np.array([radius * np.cos(az), radius * np.sin(az), height])
        target = np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(0.85, 1.05)])
        R, t = look_at(centre, target)
        f_fit = (h / 2) * (radius - 1.0) / 1.2
        f = min(rng.uniform(560, 620) * (w / 640), f_fit)
        K = np.array(
            [[f, 0, (w - 1) / 2 + rng.uniform(-6, 6)], [0, f * rng.uniform(0.998, 1.002), (h - 1) / 2 + rng.uniform(-5, 5)], [0, 0, 1]]
        )
        dist = np.array([rng.uniform(-0.12, -0.04), rng.uniform(0.0, 0.04), rng.uniform(-5e-4, 5e-4), rng.uniform(-5e-4, 5e-4), 0.0])
        cams.append(Camera(f"cam{i}", size, K, dist, R, t))
    return cams
