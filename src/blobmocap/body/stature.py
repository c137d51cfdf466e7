"""The subject's stature measured from the session, for sessions whose session.toml
gives no ``[subject] height_m`` (issue 14, deliverable 2).

The fused head blob is the head's centre. Over a session the subject mostly stands
(walking, waving, turning), so a high percentile of the head blob's height is the
standing head-centre height; dividing it by the body model's ratio of head-centre
height to stature (:data:`HEAD_CENTRE_RATIO`, from the "mocap" prior's straight stance)
times :data:`POSTURE` gives the stature. Crouching or bending frames only lower the head,
so they fall below the percentile as long as the subject stands upright for more than
``1 - PERCENTILE/100`` of the frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HEAD_CENTRE_RATIO", "MIN_FRAMES", "PERCENTILE", "POSTURE", "STATURE_RANGE_M", "Stature", "estimate_stature",
           "head_centre_ratio"]

#: The percentile of the head blob's height taken as the standing head-centre height.
PERCENTILE = 95.0
#: A moving subject's highest head frames sit below the straight stance the prior
#: describes (gait's bent knees, a head held forward): in the bundled clips (CMU 11_01,
#: 131_01, 131_02 and the dataset-2 ones) the true head centre's 90th percentile is
#: 0.919-0.936 of the stature against the prior's straight 0.945, i.e. ~2 % lower.
POSTURE = 0.98
#: Plausible statures (m); an estimate outside is clamped (and says so).
STATURE_RANGE_M = (1.40, 2.10)
#: Fewer frames with a seen head than this and there is no estimate.
MIN_FRAMES = 10


def head_centre_ratio(ratios: str = "mocap") -> float:
    """The model's head-centre height above the floor / stature, standing straight
    (computed from the prior's dimensions for 1.70 m; the ratios scale with the height)."""
    from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs  # noqa: PLC0415
    from blobmocap.conventions import JOINT_INDEX  # noqa: PLC0415

    h = 1.70
    dims = BodyDims.from_height(h, ratios=ratios)
    joints = forward_kinematics(standing_dofs(dims), dims)
    return float(joints[JOINT_INDEX["head"], 2]) / h


#: head-centre height / stature of the "mocap" prior standing straight (0.945)
HEAD_CENTRE_RATIO = head_centre_ratio()


@dataclass(frozen=True)
class Stature:
    """stature_m: the estimate (m, clamped to STATURE_RANGE_M); spread_m: the 95th minus
    the 80th percentile of head height (m; small = a steady standing height); frames: the
    frames with a seen head used; clamped: True where the raw estimate was out of range."""

    stature_m: float
    spread_m: float
    frames: int
    clamped: bool


def estimate_stature(head_z: np.ndarray, *, percentile: float = PERCENTILE,
                     min_frames: int = MIN_FRAMES) -> Stature | None:
    """The stature from the head blob's height over frames.

    head_z : (F,) float, m, the fused head blob's z (world z up, floor 0; NaN = not seen).
    Returns None with fewer than ``min_frames`` finite, positive heights.
    """
    z = np.asarray(head_z, dtype=np.float64).ravel()
    z = z[np.isfinite(z) & (z > 0.0)]
    if z.size < min_frames:
        return None
    raw = float(np.percentile(z, percentile)) / (HEAD_CENTRE_RATIO * POSTURE)
    lo, hi = STATURE_RANGE_M
    stature = float(np.clip(raw, lo, hi))
    spread = float(np.percentile(z, 95.0) - np.percentile(z, 80.0))
    return Stature(stature, spread, int(z.size), stature != raw)
