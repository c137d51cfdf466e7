"""Hand poses the studio's clips lack: a hand held at the face, one hand crossing in
front of the other, clasped hands (issue 14, deliverable 3).

The shared mocap holds no boxing guard, phone call or clap, so these poses are made by
editing a real clip's arms: the clip's trunk, head and legs are kept; for each edited
arm the wrist is put at a target given in the subject's body frame (about the head or
the pelvis), the hand points along a given direction, and the elbow is solved with the
clip's own upper-arm and forearm lengths (two-link inverse kinematics, the elbow on the
side of a hint direction: down and out, as a real elbow hangs). Each pose blends in
from the clip's arm over ``ramp_s`` seconds and back out, so a hand is seen apart from
the face before it gets there, as it is in real motion.

Targets are in metres for a 1.70 m subject and scale with the clip's stature (the
distance from the floor to the head top at the first frame over 1.70 m x 0.99).

``truth_hand_classes`` classifies a truth frame (hand at the face, hands together, one
hand before the other in some camera) for the benchmark's separate rows.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Final, Sequence

import numpy as np

from blobmocap.conventions import JOINT_INDEX

_J = JOINT_INDEX
_UP = np.array([0.0, 0.0, 1.0])

#: A hand blob centre within this of the head centre is "at the face" (m, 1.70 m subject):
#: the head sphere's radius (0.105) plus the hand capsule's (0.037) is 0.142 m, touching.
AT_FACE_M: Final[float] = 0.15
#: Two hand blob centres within this of each other are "together" (m, 1.70 m subject):
#: two hand capsules (radius 0.037, 0.11 long) side by side, touching, are 0.074 apart;
#: 0.12 leaves a finger's gap.
TOGETHER_M: Final[float] = 0.12
#: One hand "before the other" in a camera: the hand centres' images are within this of
#: each other (as a fraction of the hand's own image diameter, 2 x 0.037 m): their skin
#: regions overlap.
OCCLUDE_OVERLAP: Final[float] = 1.0


def body_frame(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame (forward, left, up) unit vectors (F, 3) each from the hips: left is
    right hip → left hip made horizontal, forward = left x up (x forward, y left, z up)."""
    left = joints[:, _J["left_hip"]] - joints[:, _J["right_hip"]]
    left[:, 2] = 0.0
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    up = np.broadcast_to(_UP, left.shape).copy()
    fwd = np.cross(left, up)
    return fwd, left, up


def _solve_elbow(S: np.ndarray, W: np.ndarray, l1: float, l2: float, hint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two-link IK: (elbow, wrist) with |S-E| = l1, |E-W| = l2, the wrist at W or, out of
    reach, as near it as the arm gets; the elbow on the side of ``hint`` (a direction)."""
    d = W - S
    n0 = float(np.linalg.norm(d))
    u = d / n0
    # out of reach, or nearer the shoulder than the folded arm gets: as near as it goes
    n = min(max(n0, abs(l1 - l2) * 1.001 + 1e-6), 0.999 * (l1 + l2))
    d = u * n
    a = (l1 * l1 - l2 * l2 + n * n) / (2 * n)  # along u from S to the elbow's circle centre
    r = np.sqrt(max(l1 * l1 - a * a, 0.0))
    h = hint - np.dot(hint, u) * u
    hn = float(np.linalg.norm(h))
    if hn < 1e-9:  # hint along the arm: any perpendicular
        h = np.cross(u, _UP if abs(u[2]) < 0.9 else np.array([1.0, 0.0, 0.0]))
        hn = float(np.linalg.norm(h))
    E = S + a * u + r * h / hn
    return E, S + d


@dataclass(frozen=True)
class ArmTarget:
    """Where one arm's hand goes, per frame: ``wrist(t_s, fwd, left, up, joints_f)`` →
    the wrist (3,) m; ``tip(...)`` → the hand's direction (3,) unit; ``elbow_hint`` in
    body coordinates (forward, left, up) (the left arm's; mirrored for the right)."""

    side: str
    wrist: Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]
    tip: Callable[[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float], np.ndarray]
    elbow_hint: tuple[float, float, float] = (0.0, 0.5, -1.0)


def _stature(joints: np.ndarray) -> float:
    return float(joints[0, _J["head_top"], 2] / 0.99)


def _ramp(t: float, start: float, stop: float, ramp_s: float) -> float:
    """0 before start, smoothly up to 1 over ramp_s, 1 until stop - ramp_s, down to 0 at stop."""
    if t <= start or t >= stop:
        return 0.0
    x = min((t - start) / ramp_s, (stop - t) / ramp_s, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def edit_arms(joints: np.ndarray, fps: float, targets: Sequence[ArmTarget], *, start_s: float = 0.0,
              stop_s: float | None = None, ramp_s: float = 0.3) -> np.ndarray:
    """The clip ``joints`` (F, J, 3) m with the arms of ``targets`` moved to them between
    ``start_s`` and ``stop_s`` (default: the clip's end), blended over ``ramp_s``."""
    out = np.array(joints, dtype=np.float64, copy=True)
    n = len(out)
    stop_s = n / fps + ramp_s if stop_s is None else stop_s
    scale = _stature(out) / 1.70
    fwd, left, up = body_frame(out)
    for f in range(n):
        t = f / fps
        w = _ramp(t, start_s, stop_s, ramp_s)
        if w == 0.0:
            continue
        for tg in targets:
            s = tg.side
            S = out[f, _J[f"{s}_shoulder"]]
            E0, W0, T0 = (out[f, _J[f"{s}_{j}"]] for j in ("elbow", "wrist", "hand_tip"))
            l1, l2, l3 = np.linalg.norm(E0 - S), np.linalg.norm(W0 - E0), np.linalg.norm(T0 - W0)
            goal = tg.wrist(t, fwd[f], left[f], up[f], out[f], scale)
            Wt = (1 - w) * W0 + w * goal
            d0 = (T0 - W0) / max(l3, 1e-9)
            dt = tg.tip(t, fwd[f], left[f], up[f], out[f], scale)
            dt = (1 - w) * d0 + w * dt
            dt /= np.linalg.norm(dt)
            mirror = 1.0 if s == "left" else -1.0
            hf, hl, hu = tg.elbow_hint
            hint = hf * fwd[f] + mirror * hl * left[f] + hu * up[f]
            E, W = _solve_elbow(S, Wt, l1, l2, hint)
            out[f, _J[f"{s}_elbow"]] = E
            out[f, _J[f"{s}_wrist"]] = W
            out[f, _J[f"{s}_hand_tip"]] = W + l3 * dt
    return out


# -- the poses ----------------------------------------------------------------------
def _head(j):
    return j[_J["head"]]


def _pelvis(j):
    return j[_J["pelvis"]]


def guard(joints: np.ndarray, fps: float, *, punch_s: float | None = 1.0, **kw) -> np.ndarray:
    """A boxing guard: the right fist at the chin, beside the face (its blob centre 0.14 m
    from the head's, the two skin surfaces touching), the left fist forward at chin
    height; from ``punch_s`` the left jabs out and back (0.4 s)."""
    def right_w(t, fw, le, u, j, s):
        return _head(j) + s * (0.10 * fw - 0.05 * le - 0.12 * u)

    def left_w(t, fw, le, u, j, s):
        out = 0.28
        if punch_s is not None and punch_s <= t <= punch_s + 0.4:
            out += 0.25 * np.sin(np.pi * (t - punch_s) / 0.4)
        return _head(j) + s * (out * fw + 0.08 * le - 0.14 * u)

    def up_fwd(t, fw, le, u, j, s):
        return u + 0.3 * fw

    return edit_arms(joints, fps, [ArmTarget("right", right_w, up_fwd, (-0.3, 0.6, -1.0)),
                                   ArmTarget("left", left_w, lambda *a: a[1], (-0.3, 0.6, -1.0))], **kw)


def phone(joints: np.ndarray, fps: float, side: str = "right", **kw) -> np.ndarray:
    """A phone call: one hand held at the ear, the hand pointing up along the side of the
    head (its blob centre 0.14 m from the head's)."""
    m = 1.0 if side == "left" else -1.0

    def wrist(t, fw, le, u, j, s):
        return _head(j) + s * (0.02 * fw + m * 0.13 * le - 0.08 * u)

    def tip(t, fw, le, u, j, s):
        return u + 0.2 * fw

    return edit_arms(joints, fps, [ArmTarget(side, wrist, tip, (0.2, 0.7, -1.0))], **kw)


def crossing(joints: np.ndarray, fps: float, *, period_s: float = 1.6, **kw) -> np.ndarray:
    """The hands swap sides in front of the chest and back, the left 0.30 m in front of
    the trunk, the right 0.18 m: where they pass, one is before the other on every line
    of sight from the front and the back."""
    def arm(sign: float, depth: float):
        def wrist(t, fw, le, u, j, s):
            x = np.cos(2 * np.pi * t / period_s)  # +1: on its own side, -1: crossed
            return _pelvis(j) + s * (depth * fw + sign * 0.22 * x * le + 0.32 * u)
        return wrist

    def tip(t, fw, le, u, j, s):
        return fw

    return edit_arms(joints, fps, [ArmTarget("left", arm(1.0, 0.30), tip, (0.0, 0.6, -1.0)),
                                   ArmTarget("right", arm(-1.0, 0.18), tip, (0.0, 0.6, -1.0))], **kw)


def clasp(joints: np.ndarray, fps: float, **kw) -> np.ndarray:
    """Hands clasped in front of the belly: the hand blobs 0.08 m apart, touching."""
    def arm(sign: float):
        def wrist(t, fw, le, u, j, s):
            return _pelvis(j) + s * (0.22 * fw + sign * 0.04 * le + 0.12 * u)
        return wrist

    def tip(sign: float):
        def f(t, fw, le, u, j, s):
            return fw - sign * 0.5 * le
        return f

    return edit_arms(joints, fps, [ArmTarget("left", arm(1.0), tip(1.0), (0.0, 0.6, -1.0)),
                                   ArmTarget("right", arm(-1.0), tip(-1.0), (0.0, 0.6, -1.0))], **kw)


POSES: Final[dict[str, Callable[..., np.ndarray]]] = {"guard": guard, "phone": phone, "crossing": crossing, "clasp": clasp}


# -- classification of truth frames -------------------------------------------------
def truth_hand_classes(truth_blobs: np.ndarray, cameras: Sequence | None = None, height_m: float = 1.70,
                       hand_radius_m: float = 0.037) -> dict[str, np.ndarray]:
    """Per truth frame, which hand situation it is: ``{"at_face", "together", "occluded"}``
    → (F,) bool. truth_blobs (F, B, 3) m in ``conventions.BLOBS`` order.

    at_face: a hand blob centre within AT_FACE_M of the head centre; together: the hand
    centres within TOGETHER_M; occluded: in some camera of ``cameras`` the hand centres'
    images are nearer than OCCLUDE_OVERLAP x the nearer hand's image diameter (their skin
    regions overlap: one hand before the other on that line of sight). Distances scale
    with ``height_m``."""
    from blobmocap.conventions import BLOB_INDEX  # noqa: PLC0415

    tb = np.asarray(truth_blobs, dtype=np.float64)
    s = height_m / 1.70
    head, lh, rh = tb[:, BLOB_INDEX["head"]], tb[:, BLOB_INDEX["left_hand"]], tb[:, BLOB_INDEX["right_hand"]]
    at_face = (np.linalg.norm(lh - head, axis=1) < AT_FACE_M * s) | (np.linalg.norm(rh - head, axis=1) < AT_FACE_M * s)
    together = np.linalg.norm(lh - rh, axis=1) < TOGETHER_M * s
    occluded = np.zeros(len(tb), dtype=bool)
    for cam in cameras or ():
        ul, ur = cam.project(lh), cam.project(rh)
        # image diameter of a hand at the nearer hand's depth: f x 2r / depth
        dl = (lh @ cam.R.T + cam.t)[:, 2]
        dr = (rh @ cam.R.T + cam.t)[:, 2]
        diam = cam.K[0, 0] * 2 * hand_radius_m * s / np.minimum(dl, dr)
        occluded |= np.linalg.norm(ul - ur, axis=1) < OCCLUDE_OVERLAP * diam
    return {"at_face": at_face, "together": together, "occluded": occluded & ~together}
