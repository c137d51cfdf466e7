"""Retarget real motion capture onto our joints (METHOD.md §5.1: body model data).

:func:`retarget` turns a :class:`~blobmocap.body.bvh_read.BvhClip` into a
:class:`Motion`: world positions of ``conventions.JOINTS`` in metres, z up, floor at
z = 0, optionally scaled to a given stature. :func:`load_motion` reads a file and
retargets it in one call.

Method
    1. *Skeleton family* by joint names: CMU MotionBuilder names (``01_01.bvh``), CMU
       3ds Max names (``131_0x.bvh``), CMU ASF bone names (``asfamc_read``), Bandai-Namco
       names, else a generic case-insensitive matcher (``LeftArm``, ``l_forearm``,
       ``UpperArm_L``, ``mixamorig:LeftHand``): wrist / ankle / neck / head by name,
       elbow and shoulder (knee and hip) as the nearest ancestors with a matching name,
       else the nearest ancestors at a non-zero distance.
    2. *Units*: per family (CMU: 1 unit = 1/0.45 inch = 0.056444 m; Bandai: cm), else
       the unit that makes the standing height closest to 1.7 m; ``units=`` overrides.
    3. *Axes*: the up axis is the file axis along which pelvis→head points (Y in every
       BVH seen so far); Y up goes to z up by the proper rotation (x, y, z) → (x, -z, y).
    4. *CMU BVH repair*: the cgspeed CMU BVH conversions drop the length of every ASF
       bone that has several children: ``thorax`` (the neck and both clavicles hang
       from its start, 11.6 cm too low for subject 01) and ``lwrist``/``rwrist`` (the
       finger chains start at the wrist). The thorax is put back
       (:func:`_restore_cmu_thorax`) and the hand direction is taken from the wrist's
       own rotation; 01_01.bvh then agrees with 01_01.amc to 5 mm at every joint.
    5. *Our joints*: pelvis = midpoint of the two hip joints (not the BVH root, which
       lies elsewhere: 7 cm above it in CMU, on the floor in Bandai's ``joint_Root``);
       neck = the BVH (lower) neck joint; head centre and head top from the family's
       head model (below); hand and toe tips from the file where it has usable end
       points, else by extension (below).
    6. *Left/right check*: with left = up × forward, the facing implied by the labels,
       ``(L_hip - R_hip + L_shoulder - R_shoulder) × up``, must agree with the heading
       of the stance foot (ankle → toe). It does on every clip in shared/data (mean
       cosine +0.76 for running to +1.00 for standing; the tests also check the
       walking direction), so the names are the subject's sides. A clip whose mean
       cosine is below -0.3 has mirrored labels: left and right are swapped, with a
       warning and a note.
    7. *Floor*: shift z so that the 2nd percentile over frames of the lower ball of the
       foot (toe joint) sits at ``BALL_HEIGHT`` = 0.025 H (Bandai's own floor gives
       0.025 H; the CMU floors are off by -1 to +2.5 cm). Toe tips that would then lie
       below the floor are turned up about the ball onto it (CMU's rigid toe End Sites
       dip 2–5 cm below the balls in toe-down poses).
    8. *Stature* from segment lengths (ankle height + leg + pelvis→neck + neck→head top,
       see :func:`_stature`), the same for every clip of one skeleton whatever the
       activity; with ``height_m`` everything is scaled about the floor point below the
       pelvis' mean so that the stature equals ``height_m``.

Head model (checked on standing frames; H = stature)
    * CMU: ``Head`` is the top of the neck and the head bone ends 0.09–0.10 m above it
      (its End Site). Head centre = that End Site; head top = one more head-bone
      length beyond it (Head + 2 × head bone). Standing frames: head centre
      0.92–0.93 H, head top 0.97–0.99 H, shoulders 0.80–0.82 H (01_01 frame 1,
      131_02 frame 0; H = 1.76 m for subject 01, 1.69–1.71 m for 131).
    * Bandai and generic: ``Head`` lies in the upper neck (1.38 m, ~0.10 m above the
      shoulder joints) and its End Site has zero length. Head centre = Head + 0.075 H
      and head top = Head + 0.1375 H along neck → head (for Bandai +0.12 m and
      +0.22 m). Standing (bow, frame 0): head centre 0.937 H, head top 0.998 H,
      shoulders 0.80 H, H = 1.634 m.
    The offsets use the skeleton's own size ``H_skel = (thigh + shank) / 0.50``
    (rotation invariant and known before the floor and the head; Drillis–Contini
    give 0.491).

Extensions (fractions of H_skel, Drillis & Contini 1966)
    * Hand tip = wrist + hand direction × 0.108 H. The direction: CMU BVH, the dropped
      wrist bone's (the wrist's rotation applied to the finger chain's rest offset; the
      hand is captured, the fingers are not); CMU ASF, wrist → start of ``lhand``;
      generic, wrist → the farthest point below it (thumbs excluded); otherwise
      (Bandai, whose Hand End Sites have zero offset) the forearm direction carried
      through the wrist's own rotation.
    * Toe tip = the toe joint's End Site if it has length (CMU, ~6.5 cm), else the ball
      of the foot + 0.04 H along the foot direction carried through the toe joint's
      rotation (Bandai).

CMU 01_01's frame 0 is a synthetic T-pose added by the converter: a first frame whose
root rotation is exactly zero and whose rotations are whole degrees, at least 80 %
of them exactly zero, is dropped.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blobmocap.body.bvh_read import BvhClip, read_bvh
from blobmocap.conventions import JOINT_INDEX, JOINTS
from blobmocap.errors import InputError

#: Metres per file unit for ``units=`` names. "cmu" = the CMU "length 0.45" unit.
UNITS_M: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,
}
#: Thigh + shank length as a fraction of stature, used for the skeleton's own size.
LEG_PER_HEIGHT = 0.50
#: Hand length (wrist to finger tip) / stature (Drillis & Contini).
HAND_LENGTH = 0.108
#: Ball of the foot to toe tip / stature (foot length 0.152 H minus heel to ball).
TOE_TIP_LENGTH = 0.04
#: Height of the ball of the foot (toe joint centre) above the floor when standing,
#: / stature (Bandai 0.025 H with its own floor; CMU 0.02-0.04 H, its floors vary).
BALL_HEIGHT = 0.025
#: Percentile of the per-frame lower ball height taken as "standing on the floor".
FLOOR_PERCENTILE = 2.0
#: Bandai/generic head model: head centre and head top above the Head joint / stature.
HEAD_CENTRE_ABOVE_JOINT = 0.075
HEAD_TOP_ABOVE_JOINT = 0.1375

_LIMB_ROLES = ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")
#: While retargeting, the balls of the feet ride along after our joints as two extra
#: points (left, right) of the working array (F, J + 2, 3); they are dropped at the end.
_BALLS = (len(JOINTS), len(JOINTS) + 1)


@dataclass(frozen=True)
class SkeletonMap:
    """How one skeleton family's points map onto our joints.

    Each role names a point of the clip (a joint or ``<joint>_end`` End Site), sides
    as ``(left, right)``. Optional roles are None where the family has no such point.
    """

    family: str
    units_m: float | None
    head_model: str  # "cmu_end_site" or "above_joint"
    shoulder: tuple[str, str]
    elbow: tuple[str, str]
    wrist: tuple[str, str]
    hip: tuple[str, str]
    knee: tuple[str, str]
    ankle: tuple[str, str]
    toe: tuple[str, str]
    neck: str | None
    head: str
    hand_end: tuple[str, str] | None = None
    toe_end: tuple[str, str] | None = None
    head_end: str | None = None
    #: CMU BVH conversions only: the joint at the upper end of the spine whose
    #: following bone (the ASF ``thorax``) the converter dropped; see
    #: :func:`_restore_cmu_thorax`.
    thorax_from: str | None = None
    #: CMU BVH conversions only: joints whose rest OFFSET, turned by the wrist's world
    #: rotation, gives the direction of the (dropped) ASF ``lwrist``/``rwrist`` bone.
    hand_axis_from: tuple[str, str] | None = None


CMU_MOTIONBUILDER = SkeletonMap(
    family="cmu_motionbuilder",
    units_m=UNITS_M["cmu"],
    head_model="cmu_end_site",
    shoulder=("LeftArm", "RightArm"),
    elbow=("LeftForeArm", "RightForeArm"),
    wrist=("LeftHand", "RightHand"),
    hip=("LeftUpLeg", "RightUpLeg"),
    knee=("LeftLeg", "RightLeg"),
    ankle=("LeftFoot", "RightFoot"),
    toe=("LeftToeBase", "RightToeBase"),
    neck="Neck",
    head="Head",
    toe_end=("LeftToeBase_end", "RightToeBase_end"),
    head_end="Head_end",
    thorax_from="Spine1",
    hand_axis_from=("LFingers", "RFingers"),
)
CMU_3DSMAX = SkeletonMap(
    family="cmu_3dsmax",
    units_m=UNITS_M["cmu"],
    head_model="cmu_end_site",
    shoulder=("LeftShoulder", "RightShoulder"),
    elbow=("LeftElbow", "RightElbow"),
    wrist=("LeftWrist", "RightWrist"),
    hip=("LeftHip", "RightHip"),
    knee=("LeftKnee", "RightKnee"),
    ankle=("LeftAnkle", "RightAnkle"),
    toe=("LeftToe", "RightToe"),
    neck="lowerneck",
    head="Head",
    toe_end=("LeftToe_end", "RightToe_end"),
    head_end="Head_end",
    thorax_from="Chest2",
    hand_axis_from=("LFingers", "RFingers"),
)
#: The original CMU ASF bone names, as :mod:`blobmocap.body.asfamc_read` names joints
#: (a joint sits at the start of its bone, like the CMU BVH conversions).
CMU_ASF = SkeletonMap(
    family="cmu_asf",
    units_m=UNITS_M["cmu"],
    head_model="cmu_end_site",
    shoulder=("lhumerus", "rhumerus"),
    elbow=("lradius", "rradius"),
    wrist=("lwrist", "rwrist"),
    hip=("lfemur", "rfemur"),
    knee=("ltibia", "rtibia"),
    ankle=("lfoot", "rfoot"),
    toe=("ltoes", "rtoes"),
    neck="lowerneck",
    head="head",
    hand_end=("lhand", "rhand"),  # the start of lhand = the end of the lwrist bone
    toe_end=("ltoes_end", "rtoes_end"),
    head_end="head_end",
)
BANDAI_NAMCO = SkeletonMap(
    family="bandai_namco",
    units_m=UNITS_M["cm"],
    head_model="above_joint",
    shoulder=("UpperArm_L", "UpperArm_R"),
    elbow=("LowerArm_L", "LowerArm_R"),
    wrist=("Hand_L", "Hand_R"),
    hip=("UpperLeg_L", "UpperLeg_R"),
    knee=("LowerLeg_L", "LowerLeg_R"),
    ankle=("Foot_L", "Foot_R"),
    toe=("Toes_L", "Toes_R"),
    neck="Neck",
    head="Head",
)
KNOWN_SKELETONS: tuple[SkeletonMap, ...] = (CMU_MOTIONBUILDER, CMU_3DSMAX, CMU_ASF, BANDAI_NAMCO)


@dataclass(frozen=True, eq=False)
class Motion:
    """Joint trajectories on our skeleton.

    joints : (F, J, 3) float64, m, world frame (z up, floor z = 0), in
        ``conventions.JOINTS`` order; frame i is at time i / fps.
    fps : frames per second.
    source : where the motion came from (the file path).
    notes : what the retargeter found and decided (family, units, checks).
    """

    joints: np.ndarray
    fps: float
    source: str
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        shape = np.shape(self.joints)
        if len(shape) != 3 or shape[1:] != (len(JOINTS), 3):
            raise ValueError(f"joints: expected (F, {len(JOINTS)}, 3), got {shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps: expected > 0, got {self.fps}")

    @property
    def n_frames(self) -> int:
        """F, the number of frames."""
        return int(self.joints.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, s."""
        return (self.n_frames - 1) / self.fps

    @property
    def t_s(self) -> np.ndarray:
        """(F,) float64, s, the time of each frame (first frame at 0)."""
        return np.arange(self.n_frames) / self.fps

    def joint(self, name: str) -> np.ndarray:
        """(F, 3) float64, m, the trajectory of joint ``name`` (a ``JOINTS`` name)."""
        return self.joints[:, JOINT_INDEX[name]]

    def resample(self, fps: float) -> Motion:
        """The same motion sampled at ``fps`` by linear interpolation in time.

        The new frames are at 0, 1/fps, ... up to the last original frame's time.
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps: expected > 0, got {fps}")
        n_new = int(np.floor(self.duration_s * fps + 1e-9)) + 1
        x = np.arange(n_new) * (self.fps / fps)  # positions in old frame units
        i0 = np.minimum(np.floor(x).astype(np.int64), self.n_frames - 1)
        i1 = np.minimum(i0 + 1, self.n_frames - 1)
        w = (x - i0)[:, None, None]
        joints = (1.0 - w) * self.joints[i0] + w * self.joints[i1]
        note = f"resampled {self.fps:g} -> {fps:g} fps"
        return Motion(joints, float(fps), self.source, (*self.notes, note))

    def window(self, start_s: float, seconds: float) -> Motion:
        """The frames with time in ``[start_s, start_s + seconds)`` (times restart at 0)."""
        if seconds <= 0 or start_s < 0:
            raise ValueError(f"window: expected start_s >= 0, seconds > 0; got {start_s}, {seconds}")
        first = int(np.ceil(start_s * self.fps - 1e-9))
        stop = min(int(np.ceil((start_s + seconds) * self.fps - 1e-9)), self.n_frames)
        if first >= self.n_frames or stop <= first:
            raise ValueError(
                f"window: {start_s} s + {seconds} s is outside the motion "
                f"(0 to {self.duration_s:.3f} s)"
            )
        note = f"window {start_s:g} s + {seconds:g} s (frames {first}..{stop - 1})"
        return Motion(self.joints[first:stop].copy(), self.fps, self.source, (*self.notes, note))


def load_motion(
    path: str | Path, *, height_m: float | None = None, units: str | float | None = None
) -> Motion:
    """Read a motion file and retarget it (``height_m``, ``units``: see :func:`retarget`).

    ``.bvh`` files are read with :func:`~blobmocap.body.bvh_read.read_bvh`; ``.amc``
    files with the ``.asf`` skeleton beside them (``11_01.amc`` → ``11.asf``, or the
    one ``.asf`` in the folder) by :mod:`blobmocap.body.asfamc_read`.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".bvh":
        clip = read_bvh(path)
    elif ext == ".amc":
        from blobmocap.body.asfamc_read import read_amc_with_asf

        clip = read_amc_with_asf(path)
    else:
        raise InputError(
            path, f"unsupported motion file type {ext or '(none)'!r}: expected .bvh or .amc"
        )
    return retarget(clip, height_m=height_m, units=units)


def retarget(
    clip: BvhClip, *, height_m: float | None = None, units: str | float | None = None
) -> Motion:
    """Map a mocap clip onto ``conventions.JOINTS``: metres, world z up, floor at 0.

    Parameters
    ----------
    clip : a parsed clip (:func:`~blobmocap.body.bvh_read.read_bvh`).
    height_m : if given, scale uniformly about the floor so that the stature (the
        upright head-top height, see :func:`_stature`) equals this, in m. None keeps
        the file's size.
    units : file units: ``"m"``, ``"cm"``, ``"mm"``, ``"inch"``, ``"cmu"`` or metres per
        unit as a float. None = from the skeleton family, else from the body's size.

    Returns
    -------
    Motion with ``joints (F, J, 3)`` (CMU 01_01's synthetic T-pose frame dropped) and
    ``notes`` saying what was detected.

    Raises
    ------
    InputError(clip.source, ...) : a joint we need cannot be found, or the units or the
        up axis cannot be told.
    ValueError : a bad ``height_m`` or ``units`` argument.
    """
    if height_m is not None and not (np.isfinite(height_m) and 0.3 < height_m < 3.0):
        raise ValueError(f"height_m: expected a stature in metres (0.3 to 3), got {height_m}")
    metres_per_unit = _units_argument(units)
    skel = match_skeleton(clip)
    notes = [f"skeleton family: {skel.family}"]

    positions, rotations = clip.forward_kinematics()
    if _has_synthetic_tpose(clip):
        positions, rotations = positions[1:], rotations[1:]
        notes.append("dropped frame 0: synthetic T-pose (zero root rotation, whole degrees)")
    if positions.shape[0] == 0:
        raise InputError(clip.source, "no motion frames")

    names = clip.point_names
    idx = {n: i for i, n in enumerate(names)}
    if _restore_cmu_thorax(clip, skel, positions, rotations):
        notes.append(
            f"restored the CMU thorax bone the BVH converter dropped after {skel.thorax_from}"
        )

    def point(name: str) -> np.ndarray:
        return positions[:, idx[name]]

    # Axes: file -> world (z up).
    pelvis_file = 0.5 * (point(skel.hip[0]) + point(skel.hip[1]))
    world_from_file, up_name = _world_from_file(clip, point(skel.head) - pelvis_file)
    positions = positions @ world_from_file.T
    rotations = world_from_file @ rotations
    notes.append(f"up axis: file {up_name}")

    raw = _our_joints_file_units(clip, skel, positions, rotations, idx)  # (F, J + 2, 3)
    # Units, from the family or the body's own size when the family does not say.
    if metres_per_unit is None:
        metres_per_unit = skel.units_m
        unit_note = "from the skeleton family"
        if metres_per_unit is None:
            metres_per_unit = _guess_units(clip.source, _stature(raw))
            unit_note = "from the body's size"
    else:
        unit_note = "given"
    work = raw * metres_per_unit
    notes.append(f"units: {metres_per_unit:.6g} m per file unit ({unit_note})")

    work, side_note = _check_sides(clip.source, work)
    notes.append(side_note)

    # Floor: the balls of the feet (toe joints) stand BALL_HEIGHT * H above z = 0.
    work[..., 2] -= _floor_level(work)
    lifted = _lift_toes(work)
    if lifted:
        notes.append(f"toe tips below the floor turned up about the ball in {lifted} foot-frames")

    stature = _stature(work)
    notes.append(f"stature (upright, from segment lengths): {stature:.3f} m")
    joints = work[:, : len(JOINTS)]
    if height_m is not None:
        scale = height_m / stature
        centre = joints[:, JOINT_INDEX["pelvis"]].mean(axis=0) * np.array([1.0, 1.0, 0.0])
        joints = (joints - centre) * scale + centre
        notes.append(f"scaled x{scale:.4f} about the floor to a stature of {height_m:.3f} m")
    return Motion(np.ascontiguousarray(joints), _snap_fps(clip.fps), clip.source, tuple(notes))


def _snap_fps(fps: float) -> float:
    """The whole frame rate a truncated ``Frame Time`` stands for (``.0083333`` s gives
    120.0005 Hz -> 120 Hz) when within 1e-5 relative; else ``fps`` unchanged."""
    whole = round(fps)
    return float(whole) if whole > 0 and abs(fps - whole) <= 1e-5 * fps else fps


def _units_argument(units: str | float | None) -> float | None:
    """Metres per file unit from the ``units=`` argument (None = detect)."""
    if units is None:
        return None
    if isinstance(units, str):
        if units.lower() not in UNITS_M:
            raise ValueError(
                f"units: expected one of {sorted(UNITS_M)} or metres per unit, got {units!r}"
            )
        return UNITS_M[units.lower()]
    value = float(units)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"units: expected metres per unit > 0, got {units!r}")
    return value


def _guess_units(source: str, stature_file_units: float) -> float:
    """The unit of UNITS_M that makes the stature closest to 1.7 m (log scale)."""
    best = min(UNITS_M.items(), key=lambda kv: abs(np.log(stature_file_units * kv[1] / 1.7)))
    height = stature_file_units * best[1]
    if not 0.8 < height < 2.5:
        raise InputError(
            source,
            f"cannot tell the units: standing height {stature_file_units:.4g} file units; pass units=",
        )
    return best[1]


def _world_from_file(clip: BvhClip, pelvis_to_head: np.ndarray) -> tuple[np.ndarray, str]:
    """(3, 3) proper rotation taking file axes to world (z up), and the file's up axis.

    pelvis_to_head : (F, 3) file axes; its mean picks the up axis.
    """
    mean_dir = pelvis_to_head.mean(axis=0)
    axis = int(np.argmax(np.abs(mean_dir)))
    if mean_dir[axis] <= 0 or abs(mean_dir[axis]) < 0.7 * np.linalg.norm(mean_dir):
        raise InputError(
            clip.source, f"cannot tell the up axis: pelvis->head is {np.round(mean_dir, 3)} on average"
        )
    if axis == 1:  # Y up -> z up: (x, y, z) -> (x, -z, y), det +1
        return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), "Y"
    if axis == 2:
        return np.eye(3), "Z"
    # X up: (x, y, z) -> (y, z, x), a proper rotation taking file x to world z.
    return np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), "X"


def _has_synthetic_tpose(clip: BvhClip) -> bool:
    """True when frame 0 is a converter's T-pose (CMU 01_01): see the module docstring."""
    if clip.n_frames < 2:
        return False
    starts = clip.channel_start
    rot_cols = [
        int(starts[j]) + k
        for j, chans in enumerate(clip.channels)
        for k, c in enumerate(chans)
        if c.endswith("rotation")
    ]
    if not rot_cols:
        return False
    root = int(np.flatnonzero(clip.parents < 0)[0])
    root_cols = [
        int(starts[root]) + k for k, c in enumerate(clip.channels[root]) if c.endswith("rotation")
    ]
    first = clip.motion[0]
    rot = first[rot_cols]
    return bool(
        np.all(first[root_cols] == 0.0)
        and np.all(rot == np.round(rot))
        and np.mean(rot == 0.0) >= 0.8
        and not np.array_equal(clip.motion[1, rot_cols], rot)
    )


def _restore_cmu_thorax(
    clip: BvhClip, skel: SkeletonMap, positions: np.ndarray, rotations: np.ndarray
) -> bool:
    """Put back the thorax bone that the cgspeed CMU BVH conversions drop (in place).

    The original CMU skeleton (ASF) has three spine bones of nearly equal length
    (subject 01: lowerback 2.045, upperback 2.050, thorax 2.064 units, i.e. 11.6 cm);
    the BVH files attach the neck and both clavicles at the *start* of the thorax
    (``Neck``/``lowerneck`` and the collars have zero OFFSET from ``Spine1``/``Chest2``),
    so their upper body is one thorax too short. The thorax keeps its rotation (the
    ``Spine1`` channels), so its end is ``p + R_world @ v`` with the unknown rest vector
    ``v`` taken as the previous spine bone's (``Spine1``'s OFFSET; 0.1 units = 5 mm off
    for subject 01). Everything above is moved by that. Checked against 01_01.amc: the
    corrected BVH joints agree with the ASF/AMC ones to within 1 cm.

    Returns True when a correction was made (the neck joint's OFFSET is zero).
    """
    if skel.thorax_from is None or skel.thorax_from not in clip.joint_names:
        return False
    top = clip.joint_names.index(skel.thorax_from)
    neck = clip.joint_names.index(skel.neck) if skel.neck in clip.joint_names else -1
    if neck < 0 or int(clip.parents[neck]) != top or np.linalg.norm(clip.offsets[neck]) > 0:
        return False
    shift = rotations[:, top] @ clip.offsets[top]  # (F, 3)
    above = _descendants(clip, top)
    ends = [clip.n_joints + e for e, p in enumerate(clip.end_site_parents.tolist()) if p in above]
    points = above + ends
    positions[:, points] += shift[:, None, :]
    return True


def _unit(v: np.ndarray) -> np.ndarray:
    """Rows of ``v (..., 3)`` scaled to unit length (zero rows stay zero)."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)


def _rest_distance(idx: dict[str, int], a: str, b: str, positions: np.ndarray) -> float:
    """Median distance between points ``a`` and ``b`` over frames (file units)."""
    return float(np.median(np.linalg.norm(positions[:, idx[a]] - positions[:, idx[b]], axis=-1)))


def _continuation(clip: BvhClip, joint: str, rotations: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """(F, 3) unit direction of the bone into ``joint`` carried through its own rotation.

    ``R_world[joint] @ offset / |offset|``: the direction the segment after ``joint``
    has when it continues its parent bone at zero local rotation (true for the
    Maya-style Bandai rig, whose bones all lie along local x).
    """
    j = clip.joint_names.index(joint)
    offset = clip.offsets[j]
    if np.linalg.norm(offset) == 0:
        return fallback
    return rotations[:, j] @ (offset / np.linalg.norm(offset))


def _our_joints_file_units(
    clip: BvhClip,
    skel: SkeletonMap,
    positions: np.ndarray,
    rotations: np.ndarray,
    idx: dict[str, int],
) -> np.ndarray:
    """(F, J + 2, 3) our joints, then the two balls of the feet (``_BALLS``), in world
    axes but still in file units and before the floor is found."""
    n_frames = positions.shape[0]
    out = np.empty((n_frames, len(JOINTS) + 2, 3))

    def p(name: str) -> np.ndarray:
        return positions[:, idx[name]]

    def put(name: str, value: np.ndarray) -> None:
        out[:, JOINT_INDEX[name]] = value

    sides = ("left", "right")
    for k, side in enumerate(sides):
        for role in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"):
            put(f"{side}_{role}", p(getattr(skel, role)[k]))
    leg = np.mean(
        [
            _rest_distance(idx, skel.hip[k], skel.knee[k], positions)
            + _rest_distance(idx, skel.knee[k], skel.ankle[k], positions)
            for k in range(2)
        ]
    )
    h_skel = leg / LEG_PER_HEIGHT
    min_len = 0.01 * h_skel  # an end point nearer than this is "no usable end"

    for k, side in enumerate(sides):
        wrist, elbow = p(skel.wrist[k]), p(skel.elbow[k])
        forearm = _unit(wrist - elbow)
        hand_dir = None
        if skel.hand_axis_from is not None and skel.hand_axis_from[k] in clip.joint_names:
            axis = clip.offsets[clip.joint_names.index(skel.hand_axis_from[k])]
            if np.linalg.norm(axis) > 0:
                hand_dir = rotations[:, clip.joint_names.index(skel.wrist[k])] @ _unit(axis)
        if hand_dir is None and skel.hand_end is not None and skel.hand_end[k] in idx:
            if _rest_distance(idx, skel.wrist[k], skel.hand_end[k], positions) > min_len:
                hand_dir = _unit(p(skel.hand_end[k]) - wrist)
        if hand_dir is None:
            hand_dir = _continuation(clip, skel.wrist[k], rotations, forearm)
        put(f"{side}_hand_tip", wrist + hand_dir * HAND_LENGTH * h_skel)

        ball, ankle = p(skel.toe[k]), p(skel.ankle[k])
        out[:, _BALLS[k]] = ball
        tip = None
        if skel.toe_end is not None and skel.toe_end[k] in idx:
            if _rest_distance(idx, skel.toe[k], skel.toe_end[k], positions) > min_len:
                tip = p(skel.toe_end[k])
        if tip is None:
            foot_dir = _continuation(clip, skel.toe[k], rotations, _unit(ball - ankle))
            tip = ball + foot_dir * TOE_TIP_LENGTH * h_skel
        put(f"{side}_toe", tip)

    put("pelvis", 0.5 * (p(skel.hip[0]) + p(skel.hip[1])))
    shoulder_mid = 0.5 * (p(skel.shoulder[0]) + p(skel.shoulder[1]))
    put("neck", p(skel.neck) if skel.neck is not None else shoulder_mid)

    head = p(skel.head)
    head_end_ok = (
        skel.head_model == "cmu_end_site"
        and skel.head_end is not None
        and skel.head_end in idx
        and _rest_distance(idx, skel.head, skel.head_end, positions) > min_len
    )
    if head_end_ok:
        bone = p(skel.head_end) - head
        put("head", head + bone)
        put("head_top", head + 2.0 * bone)
    else:
        parent = int(clip.parents[clip.joint_names.index(skel.head)])
        below = positions[:, parent] if parent >= 0 else out[:, JOINT_INDEX["neck"]]
        up = _unit(head - below)
        flat = ~np.any(up, axis=-1)  # zero-length neck -> use pelvis -> head
        up[flat] = _unit(head - out[:, JOINT_INDEX["pelvis"]])[flat]
        put("head", head + up * HEAD_CENTRE_ABOVE_JOINT * h_skel)
        put("head_top", head + up * HEAD_TOP_ABOVE_JOINT * h_skel)
    return out


def _skeleton_height(joints: np.ndarray) -> float:
    """The skeleton's own size, (thigh + shank) / LEG_PER_HEIGHT (units of ``joints``)."""
    leg = 0.0
    for side in ("left", "right"):
        hip, knee, ankle = (joints[:, JOINT_INDEX[f"{side}_{j}"]] for j in ("hip", "knee", "ankle"))
        leg += np.median(np.linalg.norm(hip - knee, axis=-1))
        leg += np.median(np.linalg.norm(knee - ankle, axis=-1))
    return float(leg / 2.0 / LEG_PER_HEIGHT)


def _floor_level(work: np.ndarray) -> float:
    """z of the floor (units of ``work``): the FLOOR_PERCENTILE over frames of the
    lower ball of the foot, minus BALL_HEIGHT * H_skel.

    The balls are used, not the ankles (their height differs by 4 cm between the
    Bandai and CMU skeletons) nor the toe tips (CMU's toe End Sites dip 2-5 cm below
    the balls in toe-down poses; Bandai's are extrapolated).
    """
    lower_ball = work[:, list(_BALLS), 2].min(axis=1)
    return float(np.percentile(lower_ball, FLOOR_PERCENTILE) - BALL_HEIGHT * _skeleton_height(work))


def _stature(work: np.ndarray) -> float:
    """Standing height from segment lengths, so the same for every clip of a skeleton
    (units of ``work``; no floor needed yet).

    ``ankle height + (thigh + shank) + |pelvis - neck| + |neck - head top|``: the
    ankle height is the FLOOR_PERCENTILE of the lower ankle above the floor, leg
    segments are medians over frames (rigid), the two upper-body distances 90th
    percentiles (they shrink when the spine or neck bends). This is the fully upright
    height; the head top of relaxed standing frames is 0.5-2 % lower (Bandai bow frame
    0: 1.626 m vs 1.634 m; CMU 01_01 frame 1: 1.598 m vs 1.645 m). A percentile of the
    head top itself varies with the activity (Bandai walk 1.608, run 1.553 m) and counts
    the jumps of 01_01, which is why it is not used.
    """
    j = JOINT_INDEX

    def dist(a: str, b: str, q: float = 50.0) -> float:
        return float(np.percentile(np.linalg.norm(work[:, j[a]] - work[:, j[b]], axis=-1), q))

    ankles = work[:, [j["left_ankle"], j["right_ankle"]], 2].min(axis=1)
    ankle_height = np.percentile(ankles, FLOOR_PERCENTILE) - _floor_level(work)
    leg = 0.5 * sum(
        dist(f"{s}_hip", f"{s}_knee") + dist(f"{s}_knee", f"{s}_ankle") for s in ("left", "right")
    )
    upper = dist("pelvis", "neck", 90.0) + dist("neck", "head_top", 90.0)
    return float(ankle_height + leg + upper)


def _lift_toes(work: np.ndarray) -> int:
    """Turn toe tips that lie below z = 0 up about the ball of the foot onto the floor,
    keeping the toe's length and heading, in place; returns how many were moved.

    A real toe bends at the floor; CMU's toe End Sites, rigid on the foot, dip 2-5 cm
    below the floor in toe-down poses (e.g. 131_02's toe stands).
    """
    moved = 0
    for k, side in enumerate(("left", "right")):
        t = JOINT_INDEX[f"{side}_toe"]
        tip, ball = work[:, t], work[:, _BALLS[k]]
        low = (tip[:, 2] < 0.0) & (ball[:, 2] >= 0.0)
        if not low.any():
            continue
        d = tip[low] - ball[low]
        length = np.linalg.norm(d, axis=-1)
        ahead = _unit(d * [1.0, 1.0, 0.0])
        reach = np.sqrt(np.maximum(length**2 - ball[low, 2] ** 2, 0.0))
        new = ball[low] + ahead * reach[:, None]
        new[:, 2] = 0.0
        work[low, t] = new
        moved += int(low.sum())
    return moved


def facing_agreement(joints: np.ndarray) -> np.ndarray:
    """(F,) float64, cosine between the labels' facing and the stance foot's heading.

    joints : (F, J, 3) z-up positions in ``JOINTS`` order (extra points after them are
    ignored). The labels' facing is ``lateral × up`` with
    ``lateral = (L_hip - R_hip) + (L_shoulder - R_shoulder)`` (left = up × forward);
    the stance foot is the one whose toe is lower, its heading the horizontal
    ankle → toe direction. +1 = the labels are right, -1 = left and right swapped.
    """
    j = JOINT_INDEX
    lateral = (
        joints[:, j["left_hip"]] - joints[:, j["right_hip"]]
        + joints[:, j["left_shoulder"]] - joints[:, j["right_shoulder"]]
    )
    facing = _unit(np.cross(lateral, [0.0, 0.0, 1.0]) * [1.0, 1.0, 0.0])
    left_down = joints[:, j["left_toe"], 2] <= joints[:, j["right_toe"], 2]
    foot = np.where(
        left_down[:, None],
        joints[:, j["left_toe"]] - joints[:, j["left_ankle"]],
        joints[:, j["right_toe"]] - joints[:, j["right_ankle"]],
    )
    return np.sum(facing * _unit(foot * [1.0, 1.0, 0.0]), axis=-1)


def _check_sides(source: str, work: np.ndarray) -> tuple[np.ndarray, str]:
    """Swap left and right when the labels contradict the feet (see the module docstring).

    work : (F, J + 2, 3), our joints then the balls (left, right).
    """
    agree = float(np.mean(facing_agreement(work)))
    if agree >= -0.3:
        return work, f"left/right labels agree with the feet (mean cosine {agree:+.2f})"
    mirror = {"left_": "right_", "right_": "left_"}
    swap = [
        JOINT_INDEX[re.sub(r"^(left_|right_)", lambda m: mirror[m.group(0)], n)] for n in JOINTS
    ] + [_BALLS[1], _BALLS[0]]
    message = (
        f"left/right labels contradict the feet (mean cosine {agree:+.2f}): "
        "swapped left and right"
    )
    warnings.warn(f"{source}: {message}", stacklevel=3)
    return work[:, swap].copy(), message


# --------------------------------------------------------------------- name matching

_SIDE_WORDS = {"left": "left", "l": "left", "right": "right", "r": "right"}
_ROLE_WORDS = (
    "hand", "wrist", "arm", "forearm", "elbow", "shoulder", "humerus", "radius", "clavicle",
    "collar", "hip", "femur", "tibia", "leg", "upleg", "knee", "foot", "ankle", "toe", "toes",
    "thigh", "shin", "calf", "fingers", "thumb", "hipjoint", "upperarm", "lowerarm",
)
_FINGER_WORDS = (
    "finger", "thumb", "index", "middle", "ring", "pinky", "little", "carpal",
    "end", "tip", "nub", "site",
)
#: (include, exclude) substrings of a name's role text, per role.
_ELBOW_WORDS = (("forearm", "lowerarm", "elbow", "radius", "ulna"), ())
_SHOULDER_WORDS = (("upperarm", "arm", "shoulder", "humerus"), ("forearm", "lowerarm"))
_KNEE_WORDS = (("knee", "lowerleg", "shin", "calf", "tibia", "leg"), ("upleg", "upperleg", "thigh"))
_HIP_WORDS = (("upleg", "upperleg", "thigh", "femur", "hip"), ("hipjoint",))


def _name_words(name: str) -> tuple[str | None, str]:
    """(side or None, role text): ``"UpperArm_L"`` -> ("left", "upperarm")."""
    base = name.split(":")[-1].split("|")[-1]
    words = [w.lower() for w in re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+", base)]
    side = None
    rest = []
    for w in words:
        if w in _SIDE_WORDS and side is None:
            side = _SIDE_WORDS[w]
            continue
        if side is None and len(w) > 1 and w[0] in "lr" and w[1:] in _ROLE_WORDS:
            side = "left" if w[0] == "l" else "right"
            w = w[1:]
        elif side is None and w.startswith(("left", "right")) and len(w) > 5:
            side = "left" if w.startswith("left") else "right"
            w = w[4:] if side == "left" else w[5:]
        rest.append(w)
    return side, "".join(rest)


def _matches(text: str, include: tuple[str, ...], exclude: tuple[str, ...] = ()) -> bool:
    return any(w in text for w in include) and not any(w in text for w in exclude)


def match_skeleton(clip: BvhClip) -> SkeletonMap:
    """The clip's :class:`SkeletonMap`: a known family by exact names, else generic.

    Raises InputError(clip.source, ...) naming the joints of ours that cannot be found.
    """
    names = set(clip.point_names)
    for skel in KNOWN_SKELETONS:
        required = [getattr(skel, r) for r in _LIMB_ROLES] + [(skel.head,)]
        if all(n in names for pair in required for n in pair):
            return skel
    return generic_skeleton_map(clip)


def generic_skeleton_map(clip: BvhClip) -> SkeletonMap:
    """Map any humanoid skeleton by case-insensitive name patterns and the hierarchy.

    Wrist (``wrist``/``hand``, not a finger), ankle (``ankle``/``foot``), toe, neck and
    head by name, the shallowest match winning; elbow and shoulder (knee and hip) are
    the nearest ancestors whose names match (``forearm``/``lowerarm``/``elbow``/
    ``radius``; ``upperarm``/``arm``/``shoulder``/``humerus``), else the nearest
    ancestors at a non-zero rest distance. Units and head model are the generic ones.
    """
    joint_names = clip.joint_names
    parsed = [_name_words(n) for n in joint_names]
    depth = np.zeros(len(joint_names), dtype=np.int64)
    for j, parent in enumerate(clip.parents.tolist()):
        depth[j] = 0 if parent < 0 else depth[parent] + 1
    missing: list[str] = []

    def shallowest(
        side: str | None, include: tuple[str, ...], exclude: tuple[str, ...] = ()
    ) -> int | None:
        hits = [
            j for j, (s, text) in enumerate(parsed)
            if s == side and _matches(text, include, exclude)
        ]
        return min(hits, key=lambda j: depth[j]) if hits else None

    def ancestor(j: int, include: tuple[str, ...], exclude: tuple[str, ...] = ()) -> int | None:
        """Nearest ancestor matching by name, else nearest at a non-zero distance."""
        chain = []
        a = int(clip.parents[j])
        while a >= 0:
            chain.append(a)
            a = int(clip.parents[a])
        for a in chain:
            if _matches(parsed[a][1], include, exclude):
                return a
        gap = np.linalg.norm(clip.offsets[j])
        for a in chain:
            if gap > 0:
                return a
            gap = np.linalg.norm(clip.offsets[a])
        return None

    def name(j: int | None, ours: str) -> str:
        if j is None:
            missing.append(ours)
            return ""
        return joint_names[j]

    found: dict[str, list[str]] = {r: [] for r in _LIMB_ROLES}
    hand_end: list[str] = []
    toe_end: list[str] = []
    for side in ("left", "right"):
        wrist = shallowest(side, ("wrist", "hand"), _FINGER_WORDS)
        elbow = None if wrist is None else ancestor(wrist, *_ELBOW_WORDS)
        shoulder = None if elbow is None else ancestor(elbow, *_SHOULDER_WORDS)
        ankle = shallowest(side, ("ankle", "foot"), ("toe", *_FINGER_WORDS))
        knee = None if ankle is None else ancestor(ankle, *_KNEE_WORDS)
        hip = None if knee is None else ancestor(knee, *_HIP_WORDS)
        toe = None
        if ankle is not None:
            kids = [j for j in range(len(joint_names)) if int(clip.parents[j]) == ankle]
            named = [j for j in kids if _matches(parsed[j][1], ("toe", "ball"))]
            toe = (named or kids or [None])[0]
        limb = (shoulder, elbow, wrist, hip, knee, ankle, toe)
        for role, j in zip(_LIMB_ROLES, limb, strict=True):
            found[role].append(name(j, f"{side}_{role}"))
        hand_end.append(_farthest_end(clip, wrist, parsed) if wrist is not None else "")
        toe_end.append(_end_site_of(clip, toe) if toe is not None else "")
    neck = shallowest(None, ("neck",))
    head = shallowest(None, ("head",), ("top", "end", "nub", "site"))
    if head is None:
        missing.append("head")
    if missing:
        raise InputError(
            clip.source,
            f"cannot find our joints {', '.join(missing)} in the skeleton "
            f"(joints: {', '.join(joint_names[:40])}{' ...' if len(joint_names) > 40 else ''})",
        )
    return SkeletonMap(
        family="generic",
        units_m=None,
        head_model="above_joint",
        shoulder=tuple(found["shoulder"]),  # type: ignore[arg-type]
        elbow=tuple(found["elbow"]),  # type: ignore[arg-type]
        wrist=tuple(found["wrist"]),  # type: ignore[arg-type]
        hip=tuple(found["hip"]),  # type: ignore[arg-type]
        knee=tuple(found["knee"]),  # type: ignore[arg-type]
        ankle=tuple(found["ankle"]),  # type: ignore[arg-type]
        toe=tuple(found["toe"]),  # type: ignore[arg-type]
        neck=joint_names[neck] if neck is not None else None,
        head=joint_names[head],  # type: ignore[index]
        hand_end=tuple(hand_end),  # type: ignore[arg-type]
        toe_end=tuple(toe_end),  # type: ignore[arg-type]
    )


def _descendants(clip: BvhClip, j: int) -> list[int]:
    out, stack = [], [j]
    while stack:
        a = stack.pop()
        kids = [k for k in range(clip.n_joints) if int(clip.parents[k]) == a]
        out.extend(kids)
        stack.extend(kids)
    return out


def _end_site_of(clip: BvhClip, j: int) -> str:
    """Name of joint ``j``'s first End Site, or its first child joint, or ""."""
    names = clip.end_site_names
    for e, parent in enumerate(clip.end_site_parents.tolist()):
        if parent == j:
            return names[e]
    kids = [k for k in range(clip.n_joints) if int(clip.parents[k]) == j]
    return clip.joint_names[kids[0]] if kids else ""


def _farthest_end(clip: BvhClip, wrist: int, parsed: list[tuple[str | None, str]]) -> str:
    """The point below the wrist (joint or End Site) farthest from it along the chain at
    rest, thumbs excluded; "" if there is none."""
    below = set(_descendants(clip, wrist))

    def chain_length(j: int) -> float:
        length = 0.0
        while j != wrist and j >= 0:
            length += float(np.linalg.norm(clip.offsets[j]))
            j = int(clip.parents[j])
        return length

    candidates: list[tuple[float, str]] = [
        (chain_length(k), clip.joint_names[k]) for k in below if "thumb" not in parsed[k][1]
    ]
    for e, parent in enumerate(clip.end_site_parents.tolist()):
        if (parent == wrist or parent in below) and "thumb" not in parsed[parent][1]:
            length = chain_length(parent) + float(np.linalg.norm(clip.end_site_offsets[e]))
            candidates.append((length, clip.end_site_names[e]))
    best = max(candidates, default=(0.0, ""))
    return best[1] if best[0] > 0 else ""
