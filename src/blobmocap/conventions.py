"""Conventions used everywhere in blobmocap, written down once (ARCHITECTURE.md).

Units
    SI: metres, seconds, radians. Pixels in px. Capture time as int64 microseconds
    (``t_us``) plus a frame sequence number.
World frame
    Right-handed, z up, floor at z = 0 (ROS REP-103 style). The synthetic studio's
    capture volume is centred on the world origin.
Camera frame
    OpenCV: x right, y down, z forward. Extrinsics are ``cam_from_world``:
    ``x_cam = R @ x_world + t``.
Pixels
    ``(u, v) = (column, row)``, OpenCV's pixel-centre convention (pixel (0, 0) covers
    u in [-0.5, 0.5)).
Images
    ``(H, W, 3) uint8`` in BGR order, as OpenCV delivers them. Sizes are
    ``ImageSize(height, width)`` in code; the anipose TOML stores ``[width, height]``,
    converted at the file boundary only.
Axis order
    Camera first, then blob (or joint), then coordinate: ``uv (C, B, 2)``. NaN means
    "not seen".
Left / right
    Always the *subject's* left and right.
Body frame (torso)
    x forward (the way the subject faces), y to the subject's left, z up along the
    body axis (pelvis towards neck). Same handedness as the world frame.
"""

from __future__ import annotations

from typing import Final

import numpy as np

#: The six colour blobs tracked in every view (METHOD.md §3), in this order.
BLOBS: Final[tuple[str, ...]] = (
    "torso",
    "head",
    "left_hand",
    "right_hand",
    "left_foot",
    "right_foot",
)
BLOB_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(BLOBS)}
#: Short labels drawn on overlays (METHOD.md Fig. 2).
BLOB_LABELS: Final[dict[str, str]] = {
    "torso": "T",
    "head": "H",
    "left_hand": "LH",
    "right_hand": "RH",
    "left_foot": "LF",
    "right_foot": "RF",
}

#: Clothing / colour classes (METHOD.md §2).
COLOR_CLASSES: Final[tuple[str, ...]] = ("skin", "shirt", "trousers", "socks")
#: Which colour class each blob is made of.
BLOB_CLASS: Final[dict[str, str]] = {
    "torso": "shirt",
    "head": "skin",
    "left_hand": "skin",
    "right_hand": "skin",
    "left_foot": "socks",
    "right_foot": "socks",
}

#: Joint positions reported by the body model and in ground truth, in this order.
#: ``pelvis`` is the midpoint of the two hip joints (the model's root); ``neck`` is the
#: base of the neck between the shoulders; ``head`` is the centre of the head;
#: ``*_hand_tip`` and ``*_toe`` are the end points of hand and foot.
JOINTS: Final[tuple[str, ...]] = (
    "pelvis",
    "neck",
    "head",
    "head_top",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "left_hand_tip",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
    "right_hand_tip",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
)
JOINT_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(JOINTS)}

#: The 12 limb joints over which MPJPE is reported (issue 3).
LIMB_JOINTS: Final[tuple[str, ...]] = tuple(
    f"{side}_{j}"
    for side in ("left", "right")
    for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")
)

#: The four limbs of the 23-DOF model: (name, root joint, middle joint, end joint).
LIMBS: Final[tuple[tuple[str, str, str, str], ...]] = (
    ("left_arm", "left_shoulder", "left_elbow", "left_wrist"),
    ("right_arm", "right_shoulder", "right_elbow", "right_wrist"),
    ("left_leg", "left_hip", "left_knee", "left_ankle"),
    ("right_leg", "right_hip", "right_knee", "right_ankle"),
)

#: The 23 degrees of freedom of METHOD.md §5.1, in this order. Root: translation of
#: the pelvis in world (m) and the torso's rotation as a rotation vector (rad). Each
#: limb: ``lat``/``lon`` = direction from the limb root (shoulder/hip) to the limb end
#: (wrist/ankle) in the body frame (latitude from the body's xy-plane, longitude from
#: +x about +z), ``swivel`` = the characteristic angle (rotation of the limb plane about
#: that line), ``flex`` = elbow/knee flexion (0 = straight). Neck: pitch of the head.
DOFS: Final[tuple[str, ...]] = (
    "root_x", "root_y", "root_z", "root_rx", "root_ry", "root_rz",
    *(f"{limb}_{p}" for limb, *_ in LIMBS for p in ("lat", "lon", "swivel", "flex")),
    "neck_pitch",
)
assert len(DOFS) == 23  # noqa: S101 - module invariant, not input validation

#: Default frame rate of synthetic sessions and of the seed (METHOD.md §1).
DEFAULT_FPS: Final[float] = 30.0
#: The seed's internal processing resolution (METHOD.md §1), as ImageSize-ordered (H, W).
SEED_INTERNAL_SIZE: Final[tuple[int, int]] = (240, 320)

US_PER_S: Final[int] = 1_000_000


def time_us(frame: int | np.ndarray, fps: float) -> np.ndarray | int:
    """Capture time in µs of frame number(s) ``frame`` at ``fps`` frames per second."""
    t = np.rint(np.asarray(frame, dtype=np.float64) * (US_PER_S / fps)).astype(np.int64)
    return int(t) if t.ndim == 0 else t


def xyz_columns(names: tuple[str, ...] | list[str]) -> list[str]:
    """CSV column names ``<name>_x, <name>_y, <name>_z`` for each name, in order."""
    return [f"{n}_{a}" for n in names for a in "xyz"]
