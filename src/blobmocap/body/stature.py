"""The subject's stature measured from the session, for sessions whose session.toml
gives no ``[subject] height_m`` (issue 14, deliverable 2).

The fused head blob is the head's centre. Over a session the subject mostly stands
(walking, waving, turning), so a high percentile of the head blob's height is the
standing head-centre height; dividing it by the body model's ratio of head-centre
height to stature (:data:`HEAD_CENTRE_RATIO`, from the "mocap" prior's straight stance)
gives the stature. Crouching or bending frames only lower the head, so they fall below
the percentile as long as the subject stands upright for more than
``1 - PERCENTILE/100`` of the frames.

A walking subject's head is lowest in double support, the legs spread: given the ankles
(the fused ankle cuffs), each frame's head height is first raised by what the spread
costs two straight legs of the current estimate's length, L - sqrt(L² - (s/2)²) with s
the ankles' horizontal distance (a few fixed-point rounds; L from the prior's leg ratio).
That is measured per frame, where the 0.98 "posture" factor it replaces was one number
fitted to the bundled clips' gait.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from blobmocap.body.model import MOCAP_RATIOS

__all__ = ["HEAD_CENTRE_RATIO", "LEG_RATIO", "MIN_FRAMES", "PERCENTILE", "STATURE_RANGE_M", "Stature",
           "estimate_stature", "head_centre_ratio"]

#: The percentile of the head blob's height taken as the standing head-centre height.
PERCENTILE = 95.0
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
#: hip -> ankle (thigh + shank) / stature of the "mocap" prior, the straight leg of the
#: stride correction
LEG_RATIO = MOCAP_RATIOS["thigh"] + MOCAP_RATIOS["shank"]
#: fixed-point rounds of the stride correction (its change is ~1 mm after two)
_ROUNDS = 3


@dataclass(frozen=True)
class Stature:
    """stature_m: the estimate (m, clamped to STATURE_RANGE_M); spread_m: the 95th minus
    the 80th percentile of head height (m; small = a steady standing height); frames: the
    frames with a seen head used; clamped: True where the raw estimate was out of range."""

    stature_m: float
    spread_m: float
    frames: int
    clamped: bool


def estimate_stature(head_z: np.ndarray, ankles: np.ndarray | None = None, *, percentile: float = PERCENTILE,
                     min_frames: int = MIN_FRAMES) -> Stature | None:
    """The stature from the head blob's height over frames.

    head_z : (F,) float, m, the fused head blob's z (world z up, floor 0; NaN = not seen).
    ankles : (F, 2, 3) float or None, m, the left and right ankle points (the fused ankle
        cuffs; NaN = not seen): frames with both get the stride correction (module doc).
    Returns None with fewer than ``min_frames`` finite, positive heights.
    """
    z = np.asarray(head_z, dtype=np.float64).ravel()
    half = np.zeros_like(z)
    if ankles is not None:
        a = np.asarray(ankles, dtype=np.float64)
        if a.shape != (z.size, 2, 3):
            raise ValueError(f"ankles: expected ({z.size}, 2, 3), got {a.shape}")
        half = 0.5 * np.linalg.norm(a[:, 0, :2] - a[:, 1, :2], axis=1)
        half = np.where(np.isfinite(half), half, 0.0)
    ok = np.isfinite(z) & (z > 0.0)
    z, half = z[ok], half[ok]
    if z.size < min_frames:
        return None
    raw = float(np.percentile(z, percentile)) / HEAD_CENTRE_RATIO
    for _ in range(_ROUNDS if np.any(half > 0) else 0):
        leg = LEG_RATIO * raw
        lift = leg - np.sqrt(np.maximum(leg * leg - half * half, 0.0))
        raw = float(np.percentile(z + lift, percentile)) / HEAD_CENTRE_RATIO
    lo, hi = STATURE_RANGE_M
    stature = float(np.clip(raw, lo, hi))
    spread = float(np.percentile(z, 95.0) - np.percentile(z, 80.0))
    return Stature(stature, spread, int(z.size), stature != raw)
