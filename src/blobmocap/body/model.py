"""The 14-part, 23-DOF articulated body model and its forward kinematics (METHOD.md §5.1, §5.3).

The model (METHOD.md §5.1) is a rigid torso with a head on a one-DOF neck and four
two-link limbs. Its 23 degrees of freedom are those of ``conventions.DOFS``:

- root (6): the pelvis position in world (m) and the rotation vector of
  ``world_from_body`` (rad);
- per limb (4 x 4): ``lat``, ``lon``, ``swivel``, ``flex`` (rad), described below;
- neck (1): ``neck_pitch`` (rad).

Body frame (``conventions``): origin at the pelvis (the midpoint of the hip joints),
x forward, y to the subject's left, z up along the body axis. In it the torso is rigid:

- hips at ``(0, ±hip_half_width, 0)`` (+ = left),
- shoulders at ``(0, ±shoulder_half_width, shoulder_height)``,
- neck base at ``(0, 0, neck_height)``,
- head centre / top at ``neck + R_y(neck_pitch) @ (0, 0, head_center / head_top)``;
  positive pitch tips the head forward (a nod).

Limb parametrisation (the closed-form split of METHOD.md §5.3, eq. 5). For a limb with
root r (shoulder or hip), middle joint m (elbow or knee), end w (wrist or ankle) and link
lengths L1, L2 (upper arm / forearm, or thigh / shank), all in the body frame:

- ``d = (cos lat cos lon, cos lat sin lon, sin lat)`` is the unit direction r -> w
  (``lat``: latitude from the body's xy-plane, ``lon``: longitude from +x about +z);
- ``flex`` is the elbow/knee flexion, 0 = straight, in [0, pi] for real bodies; the
  interior angle at m is ``pi - flex``, so ``|w - r| = L = sqrt(L1² + L2² + 2 L1 L2 cos flex)``
  (the law of cosines of §5.3);
- ``swivel`` is the characteristic angle Rx'l1 of §5.3: a rotation of the limb plane about
  d, which moves m but not w.

*Convention (swivel).* Each limb has a fixed zero-swivel reference direction ``ref`` in the
body frame (:data:`SWIVEL_REF`): arms ``(-1, 0, -1)/√2`` (down and back: the elbow points
down and back), legs ``(1, 0, 1)/√2`` (forward and up: the knee points forward). With
``e0`` = ``ref`` made perpendicular to d and normalised, the offset direction of m is

    e = cos(swivel) e0 + sin(swivel) σ (d × e0)

with σ = :data:`SWIVEL_SIGN` = +1 left arm, -1 right arm, -1 left leg, +1 right leg. The
sign is mirrored between left and right so that one constant angle gives a mirror-symmetric
posture, and chosen so that a *positive* swivel turns the elbow/knee outward, away from the
midline (it lifts the elbow sideways; it opens the knee) from the neutral pose. ``e0`` is
undefined where d is parallel to ``ref`` (arm pointing down-back at 45°, leg pointing
forward-up at 45°: rare poses); there the secondary reference :data:`SWIVEL_REF_FALLBACK`
is used, and swivel jumps across that pole, as any such chart must somewhere.

The middle joint is then ``m = r + L1 (cos α d + sin α e)`` with α, the angle at the root,
``atan2(L2 sin flex, L1 + L2 cos flex)``, and ``w = r + L d``. The limb plane's normal
``n = d × e`` is the elbow/knee hinge axis.

End points: the hand is rigid with the forearm, ``hand_tip = w + hand · unit(w - m)``. The
foot is rigid with the shank at a right angle, in the leg plane, on the knee's side:
``toe = ankle + foot · (n × s)`` with ``s = unit(ankle - knee)``; ``n × s`` equals ``e``
made perpendicular to the shank whenever the ankle's interior angle is acute (always, for
human proportions). The foot is not tilted: standing, the toe is at the ankle's height.

Segment frames (:func:`segment_rotations`) give each of the 14 parts a rotation
``world_from_segment`` that is the identity in the rest pose :data:`REST_DOFS` (a T-pose,
root at the origin, unrotated); the BVH writer uses them as joint rotations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Final

import numpy as np

from blobmocap.conventions import DOFS, JOINT_INDEX, JOINTS, LIMBS

__all__ = [
    "DOF_INDEX",
    "PARTS",
    "PART_INDEX",
    "REST_DOFS",
    "SWIVEL_REF",
    "SWIVEL_REF_FALLBACK",
    "SWIVEL_SIGN",
    "BodyDims",
    "DRILLIS_RATIOS",
    "MOCAP_RATIOS",
    "forward_kinematics",
    "rotation_matrix",
    "segment_rotations",
    "standing_dofs",
    "swivel_of",
]

DOF_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(DOFS)}
N_DOFS: Final[int] = len(DOFS)
N_JOINTS: Final[int] = len(JOINTS)

#: The 14 parts of METHOD.md §5.1: (name, parent part or None, start joint, end joint).
PARTS: Final[tuple[tuple[str, str | None, str, str], ...]] = (
    ("torso", None, "pelvis", "neck"),
    ("head", "torso", "neck", "head_top"),
    ("left_upper_arm", "torso", "left_shoulder", "left_elbow"),
    ("left_forearm", "left_upper_arm", "left_elbow", "left_wrist"),
    ("left_hand", "left_forearm", "left_wrist", "left_hand_tip"),
    ("right_upper_arm", "torso", "right_shoulder", "right_elbow"),
    ("right_forearm", "right_upper_arm", "right_elbow", "right_wrist"),
    ("right_hand", "right_forearm", "right_wrist", "right_hand_tip"),
    ("left_thigh", "torso", "left_hip", "left_knee"),
    ("left_shank", "left_thigh", "left_knee", "left_ankle"),
    ("left_foot", "left_shank", "left_ankle", "left_toe"),
    ("right_thigh", "torso", "right_hip", "right_knee"),
    ("right_shank", "right_thigh", "right_knee", "right_ankle"),
    ("right_foot", "right_shank", "right_ankle", "right_toe"),
)
PART_INDEX: Final[dict[str, int]] = {p[0]: i for i, p in enumerate(PARTS)}

_SQRT_HALF: Final[float] = math.sqrt(0.5)
#: Zero-swivel reference direction of the elbow/knee offset, body frame (see module doc).
SWIVEL_REF: Final[dict[str, tuple[float, float, float]]] = {
    "left_arm": (-_SQRT_HALF, 0.0, -_SQRT_HALF),
    "right_arm": (-_SQRT_HALF, 0.0, -_SQRT_HALF),
    "left_leg": (_SQRT_HALF, 0.0, _SQRT_HALF),
    "right_leg": (_SQRT_HALF, 0.0, _SQRT_HALF),
}
#: Used instead of SWIVEL_REF where the limb points along SWIVEL_REF (perpendicular to it).
SWIVEL_REF_FALLBACK: Final[dict[str, tuple[float, float, float]]] = {
    "left_arm": (-_SQRT_HALF, 0.0, _SQRT_HALF),
    "right_arm": (-_SQRT_HALF, 0.0, _SQRT_HALF),
    "left_leg": (_SQRT_HALF, 0.0, -_SQRT_HALF),
    "right_leg": (_SQRT_HALF, 0.0, -_SQRT_HALF),
}
#: σ of the module doc: positive swivel turns the elbow/knee away from the midline.
SWIVEL_SIGN: Final[dict[str, float]] = {
    "left_arm": 1.0,
    "right_arm": -1.0,
    "left_leg": -1.0,
    "right_leg": 1.0,
}
# Below this norm of ref projected off d, the fallback reference is used.
_REF_EPS: Final[float] = 1e-6

_LIMB_NAMES: Final[tuple[str, ...]] = tuple(limb[0] for limb in LIMBS)


def _rest_dofs() -> np.ndarray:
    dofs = np.zeros(N_DOFS)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        # T-pose arms, horizontal and straight, elbow pointing straight back
        # (swivel pi/4 lifts it from the down-back reference); legs straight down.
        dofs[DOF_INDEX[f"{side}_arm_lon"]] = sign * math.pi / 2
        dofs[DOF_INDEX[f"{side}_arm_swivel"]] = math.pi / 4
        dofs[DOF_INDEX[f"{side}_leg_lat"]] = -math.pi / 2
    return dofs


#: The rest pose (23,): T-pose at the world origin, unrotated; segment rotations are
#: the identity here. Arms horizontal sideways, elbows pointing back; legs straight down.
REST_DOFS: Final[np.ndarray] = _rest_dofs()
REST_DOFS.flags.writeable = False


#: Anthropometric fractions of stature H for :meth:`BodyDims.from_height` ("drillis").
DRILLIS_RATIOS: Final[dict[str, float]] = {
    "upper_arm": 0.186,
    "forearm": 0.146,
    "hand": 0.108,
    "thigh": 0.245,
    "shank": 0.246,
    "foot": 0.152,
    "ankle_height": 0.039,
    "shoulder_half_width": 0.10,
    "shoulder_height": 0.818 - 0.530,
    "hip_half_width": 0.045,
    "neck_height": 0.818 - 0.530,
    "head_center": 0.935 - 0.818,
    "head_top": 1.0 - 0.818,
}

#: Fractions of stature H measured on real motion-capture skeletons ("mocap"), written by
#: ``bench/body_ratios.py``: every clip of shared/data (CMU subjects 01, 11 and 131, BVH
#: and ASF/AMC; Bandai dataset-1 and -2, one skeleton) retargeted onto our joints at
#: H = 1.70 m and measured by :meth:`BodyDims.from_joints`; the mean over the four
#: skeletons (each counted once) / H. Between skeletons the arm bones, the shoulder
#: breadth and height and the head centre vary by 1.5-4 cm (sd at 1.70 m): the pose
#: stage's ``estimate_dims`` measures the subject where the blobs allow.
MOCAP_RATIOS: Final[dict[str, float]] = {
    "upper_arm": 0.1592,
    "forearm": 0.1174,
    "hand": 0.1033,
    "thigh": 0.2354,
    "shank": 0.2429,
    "foot": 0.1051,
    "ankle_height": 0.0601,
    "shoulder_half_width": 0.0924,
    "shoulder_height": 0.2817,
    "hip_half_width": 0.0431,
    "neck_height": 0.2550,
    "head_center": 0.1516,
    "head_top": 0.2084,
}


@dataclass(frozen=True)
class BodyDims:
    """Link lengths and torso offsets of the body model, all in metres.

    upper_arm, forearm, hand : shoulder->elbow, elbow->wrist, wrist->hand tip.
    thigh, shank, foot : hip->knee, knee->ankle, ankle->toe.
    ankle_height : height of the ankle joint above the floor when standing (not used by
        the kinematics; for standing poses and foot contact).
    shoulder_half_width : |y| of each shoulder in the body frame.
    shoulder_height : z of the shoulders in the body frame (above the pelvis).
    hip_half_width : |y| of each hip joint in the body frame.
    neck_height : z of the neck base in the body frame.
    head_center, head_top : distance from the neck base to the head centre / top of head.
    """

    upper_arm: float
    forearm: float
    hand: float
    thigh: float
    shank: float
    foot: float
    ankle_height: float
    shoulder_half_width: float
    shoulder_height: float
    hip_half_width: float
    neck_height: float
    head_center: float
    head_top: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            minimum_ok = value >= 0.0 if f.name == "ankle_height" else value > 0.0
            if not (math.isfinite(value) and minimum_ok):
                raise ValueError(f"BodyDims.{f.name}: expected a finite length > 0 m, got {value!r}")

    @classmethod
    def from_height(cls, height: float, ratios: str = "drillis") -> BodyDims:
        """Dimensions for a subject of standing height ``height`` (m), from fixed ratios.

        ratios : "drillis" (default) or "mocap", the fractions of H in :data:`DRILLIS_RATIOS`
            (anthropometric segment lengths) or :data:`MOCAP_RATIOS` (joint-centre
            distances of real motion-capture skeletons).

        "drillis": segment lengths as fractions of H from Drillis & Contini (1966) as
        tabulated by Winter, *Biomechanics and Motor Control of Human Movement*, fig. 4.1:
        upper arm 0.186 H, forearm 0.146 H, hand 0.108 H, thigh 0.245 H, shank 0.246 H,
        foot 0.152 H, ankle height 0.039 H. Heights above the floor: shoulder 0.818 H, hip
        joint 0.530 H, head centre ~0.935 H, top of head 1.0 H; so shoulders and neck base
        sit (0.818 - 0.530) H above the pelvis, the head centre 0.117 H and the top 0.182 H
        above the neck base. Joint centres are narrower than skin breadths: shoulder joints
        0.20 H apart, hip joints 0.09 H apart. Standing straight, the model's top of head
        is then exactly H above the floor (0.530 - 0.245 - 0.246 = 0.039).

        "mocap": see :data:`MOCAP_RATIOS`. Mocap skeletons' joint centres are not the
        anthropometric segment ends: their arms are ~15 % shorter (shoulder → wrist
        0.27 H, not 0.33 H), the ankle → toe distance is about 0.11 H (the foot's 0.152 H
        runs from the heel), and the head centre sits higher above a lower neck base.
        """
        if not (math.isfinite(height) and height > 0.0):
            raise ValueError(f"height: expected a finite height > 0 m, got {height!r}")
        table = {"drillis": DRILLIS_RATIOS, "mocap": MOCAP_RATIOS}.get(ratios)
        if table is None:
            raise ValueError(f"ratios: expected 'drillis' or 'mocap', got {ratios!r}")
        h = float(height)
        return cls(**{name: r * h for name, r in table.items()})

    @classmethod
    def from_joints(cls, joints: np.ndarray) -> BodyDims:
        """Subject-specific dimensions from joint positions over frames.

        joints : (F, J, 3) float, m, world, in ``conventions.JOINTS`` order (NaN = missing).

        Each length is the median over frames (NaN ignored) of the matching joint
        distance, left and right pooled (the model is symmetric): e.g. ``upper_arm`` from
        |elbow - shoulder|, ``shoulder_half_width`` from |l_shoulder - r_shoulder| / 2,
        ``shoulder_height`` from |shoulder midpoint - pelvis|, ``neck_height`` from
        |neck - pelvis|, ``head_center`` from |head - neck|. ``ankle_height`` is the median
        over frames of the lower ankle's z (the stance foot's ankle; world z up, floor 0).
        """
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (N_JOINTS, 3) or joints.shape[0] < 1:
            raise ValueError(f"joints: expected (F, {N_JOINTS}, 3) with F >= 1, got {joints.shape}")

        def p(name: str) -> np.ndarray:
            return joints[:, JOINT_INDEX[name]]

        def dist(a: str, b: str) -> np.ndarray:
            return np.linalg.norm(p(a) - p(b), axis=-1)

        def pooled(a: str, b: str) -> np.ndarray:
            return np.concatenate([dist(f"left_{a}", f"left_{b}"), dist(f"right_{a}", f"right_{b}")])

        shoulder_mid = 0.5 * (p("left_shoulder") + p("right_shoulder"))
        samples = {
            "upper_arm": pooled("shoulder", "elbow"),
            "forearm": pooled("elbow", "wrist"),
            "hand": pooled("wrist", "hand_tip"),
            "thigh": pooled("hip", "knee"),
            "shank": pooled("knee", "ankle"),
            "foot": pooled("ankle", "toe"),
            "ankle_height": np.fmin(p("left_ankle")[:, 2], p("right_ankle")[:, 2]),
            "shoulder_half_width": 0.5 * dist("left_shoulder", "right_shoulder"),
            "shoulder_height": np.linalg.norm(shoulder_mid - p("pelvis"), axis=-1),
            "hip_half_width": 0.5 * dist("left_hip", "right_hip"),
            "neck_height": dist("neck", "pelvis"),
            "head_center": dist("head", "neck"),
            "head_top": dist("head_top", "neck"),
        }
        values = {}
        for name, x in samples.items():
            x = x[np.isfinite(x)]
            if x.size == 0:
                raise ValueError(f"joints: no frame gives a finite value for BodyDims.{name}")
            values[name] = float(np.median(x))
        return cls(**values)


def rotation_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (Rodrigues), vectorised.

    rotvec : (..., 3) float, rad (axis times angle).
    Returns (..., 3, 3) float64, ``R @ x`` rotates x by |rotvec| about rotvec's axis.
    """
    v = np.asarray(rotvec, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise ValueError(f"rotvec: expected (..., 3), got {v.shape}")
    theta2 = np.sum(v * v, axis=-1)
    theta = np.sqrt(theta2)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    # sin(t)/t and (1 - cos t)/t², with their Taylor series near 0.
    a = np.where(small, 1.0 - theta2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (np.cross costs ~10x more on small arrays)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def _limb_name(limb: str | int) -> str:
    if isinstance(limb, str):
        if limb not in _LIMB_NAMES:
            raise ValueError(f"limb: expected one of {_LIMB_NAMES}, got {limb!r}")
        return limb
    if isinstance(limb, (int, np.integer)) and 0 <= limb < len(_LIMB_NAMES):
        return _LIMB_NAMES[int(limb)]
    raise ValueError(f"limb: expected a name in {_LIMB_NAMES} or an index 0..3, got {limb!r}")


def _swivel_basis(d: np.ndarray, limb: str) -> tuple[np.ndarray, np.ndarray]:
    """Zero-swivel offset e0 and its +swivel partner σ d × e0, both (..., 3), body frame."""
    ref = np.asarray(SWIVEL_REF[limb])
    alt = np.asarray(SWIVEL_REF_FALLBACK[limb])
    e0 = ref - _dot(d, ref)[..., None] * d
    e0_alt = alt - _dot(d, alt)[..., None] * d
    use_alt = np.linalg.norm(e0, axis=-1, keepdims=True) < _REF_EPS
    e0 = _unit(np.where(use_alt, e0_alt, e0))
    return e0, SWIVEL_SIGN[limb] * _cross(d, e0)


def _direction(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    cl = np.cos(lat)
    return np.stack([cl * np.cos(lon), cl * np.sin(lon), np.sin(lat)], axis=-1)


def _check_dofs(dofs: np.ndarray) -> np.ndarray:
    dofs = np.asarray(dofs, dtype=np.float64)
    if dofs.shape[-1:] != (N_DOFS,):
        raise ValueError(f"dofs: expected (..., {N_DOFS}), got {dofs.shape}")
    return dofs


def _torso_points(dims: BodyDims) -> dict[str, np.ndarray]:
    """Fixed torso points in the body frame, (3,) m each."""
    return {
        "neck": np.array([0.0, 0.0, dims.neck_height]),
        "left_shoulder": np.array([0.0, dims.shoulder_half_width, dims.shoulder_height]),
        "right_shoulder": np.array([0.0, -dims.shoulder_half_width, dims.shoulder_height]),
        "left_hip": np.array([0.0, dims.hip_half_width, 0.0]),
        "right_hip": np.array([0.0, -dims.hip_half_width, 0.0]),
    }


def _fk_body(
    dofs: np.ndarray, dims: BodyDims, *, with_axes: bool = True
) -> tuple[np.ndarray, np.ndarray | None]:
    """FK in the body frame.

    Returns joints (..., J, 3) m in the body frame (pelvis at the origin) and, if
    ``with_axes`` (else None), segment axes (..., 14, 3, 3): per part the columns (bone
    axis, elbow/knee hinge axis n, their cross product), body frame; the torso's are the
    body axes, the head's the neck-pitched body axes.
    """
    lead = dofs.shape[:-1]
    joints = np.zeros(lead + (N_JOINTS, 3))
    axes = np.zeros(lead + (len(PARTS), 3, 3)) if with_axes else None
    for name, xyz in _torso_points(dims).items():
        joints[..., JOINT_INDEX[name], :] = xyz

    pitch = dofs[..., DOF_INDEX["neck_pitch"]]
    c, s = np.cos(pitch), np.sin(pitch)
    head_axes = np.zeros(lead + (3, 3))  # R_y(pitch)
    head_axes[..., 0, 0], head_axes[..., 0, 2] = c, s
    head_axes[..., 1, 1] = 1.0
    head_axes[..., 2, 0], head_axes[..., 2, 2] = -s, c
    up = head_axes[..., :, 2]
    joints[..., JOINT_INDEX["head"], :] = joints[..., JOINT_INDEX["neck"], :] + dims.head_center * up
    joints[..., JOINT_INDEX["head_top"], :] = joints[..., JOINT_INDEX["neck"], :] + dims.head_top * up
    if axes is not None:
        axes[..., PART_INDEX["torso"], :, :] = np.eye(3)
        axes[..., PART_INDEX["head"], :, :] = head_axes

    for limb, root_name, mid_name, end_name in LIMBS:
        side, kind = limb.split("_")
        if kind == "arm":
            l1, l2, l3 = dims.upper_arm, dims.forearm, dims.hand
            tip_name, parts = f"{side}_hand_tip", ("upper_arm", "forearm", "hand")
        else:
            l1, l2, l3 = dims.thigh, dims.shank, dims.foot
            tip_name, parts = f"{side}_toe", ("thigh", "shank", "foot")
        lat, lon, swivel, flex = (
            dofs[..., DOF_INDEX[f"{limb}_{p}"]] for p in ("lat", "lon", "swivel", "flex")
        )

        d = _direction(lat, lon)
        e0, e90 = _swivel_basis(d, limb)
        e = np.cos(swivel)[..., None] * e0 + np.sin(swivel)[..., None] * e90
        n = _cross(d, e)  # hinge axis, unit since d ⊥ e
        reach = np.sqrt(np.maximum(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * np.cos(flex), 0.0))
        alpha = np.arctan2(l2 * np.sin(flex), l1 + l2 * np.cos(flex))
        upper = np.cos(alpha)[..., None] * d + np.sin(alpha)[..., None] * e
        root = joints[..., JOINT_INDEX[root_name], :]
        mid = root + l1 * upper
        end = root + reach[..., None] * d
        lower = (end - mid) / l2
        if kind == "arm":
            tip = end + l3 * lower
        else:
            tip = end + l3 * _cross(n, lower)  # foot at a right angle to the shank
        joints[..., JOINT_INDEX[mid_name], :] = mid
        joints[..., JOINT_INDEX[end_name], :] = end
        joints[..., JOINT_INDEX[tip_name], :] = tip

        if axes is None:
            continue
        for part, bone in zip(parts, (upper, lower, lower), strict=True):
            frame = np.stack([bone, n, _cross(bone, n)], axis=-1)
            axes[..., PART_INDEX[f"{side}_{part}"], :, :] = frame
    return joints, axes


def _root_transform(dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """world_from_body rotation (..., 3, 3) and pelvis position (..., 3), m."""
    return rotation_matrix(dofs[..., 3:6]), dofs[..., 0:3]


def forward_kinematics(dofs: np.ndarray, dims: BodyDims) -> np.ndarray:
    """Joint positions of the body model for the given degrees of freedom.

    dofs : (..., 23) float, in ``conventions.DOFS`` order (m, rad); leading axes
        (frames, samples, ...) are broadcast.
    dims : the subject's link lengths.
    Returns joints : (..., J, 3) float64, m, world frame, in ``conventions.JOINTS`` order.

    Convention: see the module docstring (body frame, lat/lon, swivel reference and
    sign, flexion, foot and hand). Bone lengths equal ``dims`` exactly.
    """
    dofs = _check_dofs(dofs)
    joints_body, _ = _fk_body(dofs, dims, with_axes=False)
    rot, trans = _root_transform(dofs)
    return np.einsum("...ij,...kj->...ki", rot, joints_body) + trans[..., None, :]


_REST_AXES_T: Final[np.ndarray] = np.swapaxes(
    _fk_body(REST_DOFS, BodyDims.from_height(1.0))[1], -1, -2
)  # rest axes don't depend on dims (straight limbs)


def segment_rotations(dofs: np.ndarray, dims: BodyDims) -> np.ndarray:
    """The rotation ``world_from_segment`` of each of the 14 parts.

    dofs : (..., 23) float, ``conventions.DOFS`` order (m, rad).
    Returns (..., 14, 3, 3) float64 in :data:`PARTS` order. Each is the identity in the
    rest pose :data:`REST_DOFS`, and maps a part's rest-pose bone vector (body frame =
    world there) to its current world bone vector: ``joints[end] - joints[start] =
    R @ (rest[end] - rest[start])`` for every part, where ``rest`` is
    ``forward_kinematics(REST_DOFS, dims)``. Torso: ``world_from_body``; head: also the
    neck pitch; limb parts: bone axis and elbow/knee hinge axis; hand and foot are rigid
    with forearm and shank.
    """
    dofs = _check_dofs(dofs)
    _, axes = _fk_body(dofs, dims)
    rot, _ = _root_transform(dofs)
    return rot[..., None, :, :] @ axes @ _REST_AXES_T


def standing_dofs(
    dims: BodyDims,
    *,
    xy: tuple[float, float] = (0.0, 0.0),
    heading: float = 0.0,
    arm_lat: float = -math.radians(80.0),
) -> np.ndarray:
    """A neutral standing pose (23,): legs straight, feet under the hips, arms hanging.

    dims : sets the pelvis height, ``thigh + shank + ankle_height`` above the floor.
    xy : (x, y) of the pelvis in world, m.  heading : rotation about world z, rad
        (0 = facing +x).  arm_lat : latitude of the arms' direction (−π/2 = straight
        down); the default lets the hands hang just clear of the thighs.
    """
    dofs = np.zeros(N_DOFS)
    dofs[0:3] = (xy[0], xy[1], dims.thigh + dims.shank + dims.ankle_height)
    dofs[5] = heading
    for side, sign in (("left", 1.0), ("right", -1.0)):
        dofs[DOF_INDEX[f"{side}_arm_lat"]] = arm_lat
        dofs[DOF_INDEX[f"{side}_arm_lon"]] = sign * math.pi / 2
        dofs[DOF_INDEX[f"{side}_arm_flex"]] = math.radians(10.0)
        dofs[DOF_INDEX[f"{side}_leg_lat"]] = -math.pi / 2
    return dofs


def swivel_of(
    root: np.ndarray,
    mid: np.ndarray,
    end: np.ndarray,
    body_R: np.ndarray,
    limb: str | int,
) -> np.ndarray:
    """The swivel angle that puts the elbow/knee at ``mid`` (inverse of the FK's swivel).

    root, mid, end : (..., 3) float, m, world: shoulder/hip, elbow/knee, wrist/ankle.
    body_R : (..., 3, 3) float, the ``world_from_body`` rotation (broadcast).
    limb : a name of ``conventions.LIMBS`` ("left_arm", ...) or its index.
    Returns (...,) float64, rad in (−π, π]. With the limb's lat/lon taken from
    ``end - root`` and its flex from the triangle, this swivel reproduces ``mid`` exactly
    (the lengths must match the model's for the whole triangle to be reproduced). A
    straight limb (``mid`` on the root-end line) has no defined swivel: any angle
    reproduces it, and 0 is returned.
    """
    name = _limb_name(limb)
    root, mid, end = (np.asarray(x, dtype=np.float64) for x in (root, mid, end))
    body_R = np.asarray(body_R, dtype=np.float64)
    for label, x in (("root", root), ("mid", mid), ("end", end)):
        if x.shape[-1:] != (3,):
            raise ValueError(f"{label}: expected (..., 3), got {x.shape}")
    if body_R.shape[-2:] != (3, 3):
        raise ValueError(f"body_R: expected (..., 3, 3), got {body_R.shape}")

    # Into the body frame: x_body = R^T x_world.
    to_end = np.einsum("...ji,...j->...i", body_R, end - root)
    to_mid = np.einsum("...ji,...j->...i", body_R, mid - root)
    d = _unit(to_end)
    e0, e90 = _swivel_basis(d, name)
    offset = to_mid - _dot(to_mid, d)[..., None] * d
    angle = np.arctan2(_dot(offset, e90), _dot(offset, e0))
    # Relative threshold: rounding noise of a straight limb must not pick a random angle.
    straight = np.linalg.norm(offset, axis=-1) <= 1e-9 * np.linalg.norm(to_mid, axis=-1)
    return np.where(straight, 0.0, angle)
