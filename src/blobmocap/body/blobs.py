"""Where each of the six blobs lies on the body (METHOD.md §3, §5.1).

A blob's position is the centre of the body part it is made of: the torso blob is the
midpoint of pelvis and neck, the head blob the head centre, a hand blob the midpoint of
wrist and hand tip, a foot blob the midpoint of ankle and toe. Ground truth, the studio
and the IK all use this one definition.
"""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOBS, JOINT_INDEX, JOINTS

#: For each blob, the joints whose mean is the blob's centre.
BLOB_JOINTS: dict[str, tuple[str, ...]] = {
    "torso": ("pelvis", "neck"),
    "head": ("head",),
    "left_hand": ("left_wrist", "left_hand_tip"),
    "right_hand": ("right_wrist", "right_hand_tip"),
    "left_foot": ("left_ankle", "left_toe"),
    "right_foot": ("right_ankle", "right_toe"),
}


def blob_centres(joints: np.ndarray) -> np.ndarray:
    """Blob centres from joint positions.

    joints : (..., J, 3) float64, m, in ``conventions.JOINTS`` order.
    Returns (..., B, 3) float64, m, in ``conventions.BLOBS`` order.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim < 2 or joints.shape[-2:] != (len(JOINTS), 3):
        raise ValueError(f"joints: expected (..., {len(JOINTS)}, 3), got {joints.shape}")
    out = [joints[..., [JOINT_INDEX[j] for j in BLOB_JOINTS[b]], :].mean(axis=-2) for b in BLOBS]
    return np.stack(out, axis=-2)
