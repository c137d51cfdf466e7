"""A calibration pose at the start of a clip: the subject stands still with the arms out
(a T-pose, or an A-pose with the arms lowered), as commercial systems ask before a take
(issue 14, deliverable 2: ``blobmocap subject``).

The shared clips hold no such pose, so it is made from the clip's first frame: that frame
is held for ``hold_s`` with both arms straight and out to the sides (``drop_rad`` below
the horizontal: 0 for a T, 0.5-1.0 for an A), the elbows solved with the clip's own
upper-arm and forearm lengths (``hand_poses``' two-link IK), then the arms blend back
into the clip's frame 0 over ``ramp_s`` while the body still holds it, and the clip plays
from there. The legs and trunk are the clip's first frame: a real standing posture, not the
model's straight one.
"""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import JOINT_INDEX
from blobmocap.studio.hand_poses import _solve_elbow, body_frame

_J = JOINT_INDEX

__all__ = ["with_calibration_pose"]


def _arms_out(frame: np.ndarray, drop_rad: float, w: float) -> np.ndarray:
    """One frame (J, 3) with each arm moved a fraction ``w`` of the way to straight out
    sideways, ``drop_rad`` below the horizontal (the hand along the arm)."""
    out = frame.copy()
    _, left, up = (v[0] for v in body_frame(frame[None]))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        S = frame[_J[f"{side}_shoulder"]]
        E0, W0, T0 = (frame[_J[f"{side}_{j}"]] for j in ("elbow", "wrist", "hand_tip"))
        l1, l2, l3 = (float(np.linalg.norm(b - a)) for a, b in ((S, E0), (E0, W0), (W0, T0)))
        d = np.cos(drop_rad) * sign * left - np.sin(drop_rad) * up  # unit: out and down
        goal = S + (l1 + l2) * d
        Wt = (1 - w) * W0 + w * goal
        E, W = _solve_elbow(S, Wt, l1, l2, -up)  # an arm nearly straight: the elbow below it
        tip0 = (T0 - W0) / max(l3, 1e-9)
        tip = (1 - w) * tip0 + w * d
        out[_J[f"{side}_elbow"]], out[_J[f"{side}_wrist"]] = E, W
        out[_J[f"{side}_hand_tip"]] = W + l3 * tip / np.linalg.norm(tip)
    return out


def with_calibration_pose(joints: np.ndarray, fps: float, *, hold_s: float = 1.5, drop_rad: float = 0.0,
                          ramp_s: float = 0.3) -> np.ndarray:
    """``joints`` (F, J, 3) m with a calibration pose before it: frame 0 held ``hold_s``
    seconds with the arms out (``drop_rad`` below the horizontal), the arms back to the
    clip's over ``ramp_s``, then the clip. Returns (H + R + F, J, 3) m."""
    joints = np.asarray(joints, dtype=np.float64)
    first = joints[0]
    n_hold, n_ramp = round(hold_s * fps), round(ramp_s * fps)
    held = [_arms_out(first, drop_rad, 1.0)] * n_hold
    ramp = [_arms_out(first, drop_rad, 0.5 + 0.5 * np.cos(np.pi * (k + 1) / (n_ramp + 1))) for k in range(n_ramp)]
    return np.concatenate([np.array(held + ramp).reshape(-1, *first.shape), joints], axis=0)
