"""The subject measured from a calibration pose (issue 14, deliverable 2; METHOD.md §5.2
asks for the link lengths "from a height or from the data").

``blobmocap subject SESSION`` perceives the session's first seconds and hands the fused
blobs and cuffs to :func:`find_calibration_pose` and :func:`measure_subject`:

* **The pose.** A frame qualifies when both hands are far out to the sides (the hands'
  horizontal distance over :data:`MIN_SPAN` of the stature the head blob implies), level
  with each other, symmetric about the head, and each hand at most :data:`MAX_DROP_RAD`
  below the shoulders' height (a T: about 0; an A: 30-60 degrees down). A run of such
  frames in which the head, hands and feet stay within :data:`STILL_M` of where they are
  for at least ``hold_s`` (1 s) is the pose; the whole still run is used.
* **Stature.** Standing still and straight, the head blob is the head centre at the
  prior's straight-stance ratio :data:`~blobmocap.body.stature.HEAD_CENTRE_RATIO` of the
  stature (no gait posture factor: the subject stands straight).
* **Arms.** The shoulders are put where the prior (of that stature) has them below the
  head blob and either side of the hands' midpoint; each arm, straight, reaches from its
  shoulder to the hand blob less half a hand (the blob is the hand's centroid, on the
  forearm's axis): upper arm + forearm, split in the prior's ratio. A shoulder breadth
  wider than the prior's by d makes the arms d too long: the span measures breadth + arm.
* **Legs.** The hips hang the prior's head centre + neck height below the head blob; the
  ankles lie the wrist cuffs' offset (|hand blob - wrist cuff| - hand/2, the same ring
  round the trouser hem) below the ankle cuffs, or at the foot blobs' height without
  cuffs; each straight leg runs from its hip to its ankle (the ankles' spread included):
  thigh + shank, split in the prior's ratio. What is measured is head-to-ankle; the split
  between trunk and legs is the prior's.

Without a pose only the stature is measured, from the head blob over the frames given
(:func:`blobmocap.body.stature.estimate_stature`). Each value comes with its spread, the
jackknife standard error over five contiguous stretches of its frames (how steady it is;
the assumptions above are not in it, they are named in ``source``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass

import numpy as np

from blobmocap.body.model import BodyDims
from blobmocap.body.stature import HEAD_CENTRE_RATIO, estimate_stature
from blobmocap.conventions import BLOB_INDEX

__all__ = ["HOLD_S", "MAX_DROP_RAD", "MIN_SPAN", "STILL_M", "CalibrationPose", "Measured", "find_calibration_pose",
           "measure_subject"]

#: The hands' horizontal distance in a calibration pose, at least this fraction of the
#: stature (a T-pose's hand blobs are ~0.84 H apart, an A-pose's at 45 degrees ~0.65 H, arms
#: hanging ~0.3 H).
MIN_SPAN = 0.5
#: How far below the shoulders' height a hand may point (rad; 65 degrees: an A-pose's 30-60
#: degrees with a margin) and above it (rad: a T held slightly high).
MAX_DROP_RAD = math.radians(65.0)
MAX_RISE_RAD = math.radians(20.0)
#: A T-pose's arms point less than this below the horizontal (rad); otherwise an A-pose.
T_DROP_RAD = math.radians(20.0)
#: The hands level with each other and their midpoint above the head: within this
#: fraction of the stature.
SYMMETRY = 0.10
#: Still: every blob within this of its median over the pose (m).
STILL_M = 0.04
#: How long the pose must be held (s).
HOLD_S = 1.0
#: Contiguous stretches of the jackknife.
BLOCKS = 5

_T, _H, _LH, _RH, _LF, _RF = (BLOB_INDEX[n] for n in ("torso", "head", "left_hand", "right_hand", "left_foot",
                                                      "right_foot"))


@dataclass(frozen=True)
class Measured:
    """One measured quantity: value (m), spread (m, the jackknife standard error) and what
    it was measured from."""

    value: float
    spread: float
    source: str


@dataclass(frozen=True)
class CalibrationPose:
    """Frames [start, stop) of a held calibration pose; kind "T" or "A"; drop_rad the
    arms' median angle below the horizontal."""

    kind: str
    start: int
    stop: int
    drop_rad: float


def _prior(stature: float) -> BodyDims:
    return BodyDims.from_height(stature, ratios="mocap")


def _arm_geometry(xyz: np.ndarray) -> dict[str, np.ndarray]:
    """Per frame: the stature the head implies, the hands' midline and lateral axis, the
    shoulders (prior of that stature) and each arm's angle below the horizontal."""
    head, lh, rh = xyz[:, _H], xyz[:, _LH], xyz[:, _RH]
    H = head[:, 2] / HEAD_CENTRE_RATIO
    p = _prior(1.0)  # ratios: lengths per metre of stature
    e = (lh - rh)[:, :2]
    span = np.linalg.norm(e, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = e / span[:, None]
    mid = 0.5 * (lh + rh)[:, :2]
    zs = head[:, 2] - (p.head_center + p.neck_height - p.shoulder_height) * H
    shoulders, drops = [], []
    for hand, sign in ((lh, 1.0), (rh, -1.0)):
        S = np.concatenate([mid + sign * p.shoulder_half_width * H[:, None] * e, zs[:, None]], axis=1)
        lateral = np.linalg.norm(hand[:, :2] - S[:, :2], axis=1)
        shoulders.append(S)
        drops.append(np.arctan2(zs - hand[:, 2], lateral))
    return {"H": H, "span": span, "mid": mid, "shoulders": shoulders, "drops": drops}


def _qualifies(xyz: np.ndarray, g: dict) -> np.ndarray:
    """(F,) bool: the frame shows arms out to the sides (see the module docstring)."""
    H = g["H"]
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(xyz[:, [_H, _LH, _RH]]), axis=(1, 2)) & (H > 0.5)
        ok &= g["span"] > MIN_SPAN * H
        ok &= np.abs(xyz[:, _LH, 2] - xyz[:, _RH, 2]) < SYMMETRY * H
        ok &= np.linalg.norm(g["mid"] - xyz[:, _H, :2], axis=1) < SYMMETRY * H
        for d in g["drops"]:
            ok &= (d < MAX_DROP_RAD) & (d > -MAX_RISE_RAD)
    return ok


def _still(xyz: np.ndarray, i: int, j: int) -> bool:
    """Frames [i, j): head, hands and (where seen) feet within STILL_M of their medians."""
    w = xyz[i:j, [_H, _LH, _RH, _LF, _RF]]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a foot never seen in the stretch: no test for it
        med = np.nanmedian(w, axis=0)
    dev = np.linalg.norm(w - med, axis=2)
    return bool(np.all(dev[:, :3] <= STILL_M)) and bool(np.all(np.nan_to_num(dev[:, 3:]) <= STILL_M))


def find_calibration_pose(xyz: np.ndarray, fps: float, *, hold_s: float = HOLD_S) -> CalibrationPose | None:
    """The first held calibration pose in ``xyz`` (F, 6, 3) m world blobs (NaN = unseen),
    at ``fps`` frames/s; None when no run of ``hold_s`` seconds qualifies."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[1:] != (6, 3):
        raise ValueError(f"xyz: expected (F, 6, 3), got {xyz.shape}")
    need = max(2, round(hold_s * fps))
    g = _arm_geometry(xyz)
    ok = _qualifies(xyz, g)
    f, n = 0, len(xyz)
    while f < n:
        if not ok[f]:
            f += 1
            continue
        end = f
        while end < n and ok[end]:
            end += 1
        # the longest still stretch from each start in this run, first one long enough
        for i in range(f, end - need + 1):
            if not _still(xyz, i, i + need):
                continue
            j = i + need
            while j < end and _still(xyz, i, j + 1):
                j += 1
            drop = float(np.median(np.concatenate([d[i:j] for d in g["drops"]])))
            return CalibrationPose("T" if drop < T_DROP_RAD else "A", i, j, drop)
        f = end
    return None


def _jackknife(values: np.ndarray, blocks: int = BLOCKS) -> float:
    """The jackknife standard error of the median of ``values`` (in frame order) over
    ``blocks`` contiguous stretches; 0 with fewer values than blocks."""
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    n = len(v)
    if n < blocks:
        return 0.0
    reps = np.array([np.median(np.concatenate([v[: n * b // blocks], v[n * (b + 1) // blocks:]])) for b in range(blocks)])
    return float(math.sqrt((blocks - 1) / blocks * np.sum((reps - reps.mean()) ** 2)))


def _measured(per_frame: np.ndarray, source: str, scale: float = 1.0) -> Measured | None:
    v = np.asarray(per_frame, dtype=np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return Measured(float(np.median(v)) * scale, _jackknife(v) * scale, source)


def measure_subject(xyz: np.ndarray, hints: np.ndarray | None, fps: float, pose: CalibrationPose | None,
                    ) -> dict[str, Measured]:
    """What the frames measure of the subject (see the module docstring).

    xyz : (F, 6, 3) m world blobs; hints : (F, 4, 3) m or None, the wrist and ankle cuffs
    (left_wrist, right_wrist, left_ankle, right_ankle; NaN = none); pose : from
    :func:`find_calibration_pose`, or None (the stature alone, from all the frames).
    Returns {name: Measured}: ``stature_m`` always when the head is seen on enough frames;
    with a pose also ``upper_arm_m``, ``forearm_m``, ``arm_m`` (upper arm + forearm),
    ``half_span_m`` (the shoulders' half breadth + the arm), ``hand_span_m`` (hand blob to
    hand blob), ``thigh_m``, ``shank_m``, ``leg_m``, ``head_to_ankle_m``.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    out: dict[str, Measured] = {}
    if pose is None:
        st = estimate_stature(xyz[:, _H, 2])
        if st is not None:
            z = xyz[:, _H, 2]
            z = z[np.isfinite(z) & (z > 0)]
            n = len(z)
            reps = [estimate_stature(np.concatenate([z[: n * b // BLOCKS], z[n * (b + 1) // BLOCKS:]]))
                    for b in range(BLOCKS)]
            vals = np.array([r.stature_m for r in reps if r is not None])
            sd = float(math.sqrt((len(vals) - 1) / len(vals) * np.sum((vals - vals.mean()) ** 2))) if len(vals) > 1 else 0.0
            out["stature_m"] = Measured(st.stature_m, sd, f"head blob, {len(xyz) / fps:.1f} s (no calibration pose)")
        return out
    x = xyz[pose.start:pose.stop]
    h = None if hints is None else np.asarray(hints, dtype=np.float64)[pose.start:pose.stop]
    tag = f"{pose.kind}-pose, {pose.start / fps:.2f}-{pose.stop / fps:.2f} s"
    head_z = x[:, _H, 2]
    st = _measured(head_z / HEAD_CENTRE_RATIO, f"head blob, {tag} (straight stance)")
    if st is None:
        return out
    out["stature_m"] = st
    p = _prior(st.value)
    hb = 0.5 * p.hand
    g = _arm_geometry(x)
    # the stature per frame gave those shoulders; put them where the measured stature's are
    arms = []
    for hand, S in ((x[:, _LH], g["shoulders"][0]), (x[:, _RH], g["shoulders"][1])):
        arms.append(np.linalg.norm(hand - S, axis=1) - hb)
    arm = _measured(0.5 * (arms[0] + arms[1]), f"hands, {tag}: shoulder (prior breadth) to hand blob - hand/2")
    if arm is not None:
        out["arm_m"] = arm
        out["upper_arm_m"], out["forearm_m"] = _split(arm, p.upper_arm, p.forearm)
        # what the span measures: the shoulders' half breadth + the arm (exact for a T; an A's
        # arms lean in, so a breadth d off moves it by d (1 - cos drop) less)
        out["half_span_m"] = Measured(arm.value + p.shoulder_half_width, arm.spread,
                                      f"hands, {tag}: midline to hand blob - hand/2")
    span = _measured(np.linalg.norm(x[:, _LH] - x[:, _RH], axis=1), f"hand blobs, {tag}")
    if span is not None:
        out["hand_span_m"] = span
    # ankles: the ankle cuffs less the cuff's offset up the shank, or the foot blobs
    ankles = x[:, [_LF, _RF]].copy()
    src = "foot blobs"
    if h is not None:
        hand_cuff = np.concatenate([np.linalg.norm(x[:, _LH] - h[:, 0], axis=1),
                                    np.linalg.norm(x[:, _RH] - h[:, 1], axis=1)])
        hand_cuff = hand_cuff[np.isfinite(hand_cuff)]
        cuffs = h[:, 2:4]
        if hand_cuff.size >= 5 and np.isfinite(cuffs[..., 2]).sum() >= 5:
            offset = max(float(np.median(hand_cuff)) - hb, 0.0)
            ankles = cuffs.copy()
            ankles[..., 2] -= offset
            src = "ankle cuffs"
    hip_z = head_z - (p.head_center + p.neck_height)
    spread_xy = np.linalg.norm(ankles[:, 0, :2] - ankles[:, 1, :2], axis=1)
    out_xy = np.maximum(0.5 * spread_xy - p.hip_half_width, 0.0)
    legs = [np.hypot(hip_z - ankles[:, s, 2], out_xy) for s in (0, 1)]
    h2a = _measured(head_z - 0.5 * (ankles[:, 0, 2] + ankles[:, 1, 2]), f"head blob to {src}, {tag}")
    if h2a is not None:
        out["head_to_ankle_m"] = h2a
    leg = _measured(0.5 * (legs[0] + legs[1]), f"head blob to {src}, {tag}: hips the prior's head centre + neck "
                                              f"below the head")
    if leg is not None:
        out["leg_m"] = leg
        out["thigh_m"], out["shank_m"] = _split(leg, p.thigh, p.shank)
    return out


def _split(whole: Measured, upper: float, lower: float) -> tuple[Measured, Measured]:
    """A two-link limb's measured length split in the prior's ratio of its links (the
    blobs see only the limb's ends)."""
    k = upper / (upper + lower)
    return tuple(dataclasses.replace(whole, value=whole.value * f, spread=whole.spread * f,
                                     source=whole.source + ", split in the prior's ratio") for f in (k, 1 - k))
