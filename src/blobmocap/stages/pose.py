"""The pose stage: six 3-D blobs → the 23-DOF body pose by analytic IK (METHOD.md §5).

Per frame (the maths is in :mod:`blobmocap.body.ik`, whose docstring has the geometry):

1. *Root* (§5.3). Body axis ∥ head blob - torso blob, tilted back by the lean that the
   neck pitch adds (``neck="length"``: the pitch comes from the blobs' distance,
   low-passed over frames, nods taken forward; ``neck="axis"``: the seed's pitch 0;
   ``neck="lean"``: a lean β0 measured over the session, below; offline it can follow
   the head's lasting changes against the trunk axis seen in the images,
   ``lean_window_s``).
   Heading (pan, eq. 6): a weighted mean of forward cues perpendicular to the body axis:
   the feet line's normal with the left foot on the left (``feet_line_weight``,
   down-weighted when the feet are far apart, as in a stride, where the feet line runs
   *along* the heading: ``feet_line_soft_m``), each foot's ``foot blob - ankle hint``
   direction (feet point forward, ``toe_weight``; less as a foot rises above the other in
   its swing, ``toe_lift_m``) and the previous frame's heading
   (``heading_memory_s``, a low-pass). Offline, :meth:`PoseStage.calibrate` can smooth
   those headings over the session with a centred window (``heading_smooth_s``) and
   give each frame its smoothed heading instead, and smooth the direction head -> torso
   blob (``axis_smooth_s``: the torso blob, the shirt's centroid, jitters).
   Pelvis = torso blob - (neck_height - below) along the
   axis, where ``below`` (the torso blob's depth under the neck) is estimated from the data
   (:meth:`PoseStage._torso_below_neck`); neck_height/2 when ``estimate_torso_blob`` is off.
2. *Goals*. Without hints a limb reaches for its blob, which is rigid with link 2 (the
   hand blob half a hand beyond the wrist on the forearm's axis; the foot blob half a foot
   off the ankle at a right angle to the shank), solved exactly by
   :func:`~blobmocap.body.ik.solve_limb`. With a wrist/ankle hint the goal is the wrist
   /ankle itself, fused from hint and blob by :func:`~blobmocap.body.ik.fuse_hint`
   (``hint_weight`` is the hint's share, default 0.5: the two estimates lie on one line
   through the blob and differ only in the distance along it; the cuff's distance up
   the forearm/shank is ``arm_hint_offset_m``/``leg_hint_offset_m``; for legs that
   correction needs the shank direction: the previous frame's, then a second pass with
   this frame's). A hint alone (blob unseen) is used as the goal. With ``hint_gate_m``, a
   cuff whose distance from its blob is that much off the expected (blob distance +
   cuff offset) is dropped (flag ``hint_rejected:<limb>``): e.g. a sleeve ring that
   caught the shirt's body next to a hand held at the hip; with ``leg_hint_other_foot``
   so is an ankle cuff nearer the other foot's blob than its own (the other leg's hem),
   and with ``arm_hint_other_wrist_m`` a wrist cuff at the other arm's wrist (clasped
   hands: the other sleeve).
   A foot seen without its cuff keeps the last cuff's foot direction for
   ``foot_hold_s`` (flag ``foot_held:<leg>``).
3. *Limbs*. Swivel = the :class:`~blobmocap.body.ik.SwivelModel`'s characteristic
   angle; with hints it can be pulled towards the swivel the hint measures (the forearm
   direction fixes the elbow, the foot direction the knee's plane), by
   ``hint_swivel_weight`` (``leg_hint_swivel_weight`` for the legs; default 0: with the
   true blobs of real mocap the hand is not rigid with the forearm and the measured
   swivel did worse than the smooth model; with image blobs a quarter of the way helps
   the elbows, see :data:`IMAGE_SETTINGS`). Flexion from the law of cosines, goals
   clamped onto the reachable shell.
4. *Continuity*. The analytic solution is unique given swivel and heading, so continuity
   comes from theirs: angles are unwrapped to the previous frame's (lat/lon also across
   the pole, (lat, lon) ≡ (π - lat, lon + π)); the rotation vector to the nearest
   equivalent up to 3π/2; where the foot blob leaves two solutions (a nearly straight
   leg) the one with the flexion nearest the previous frame's wins; the search starts
   from the previous frame's solution. (The conventions' lat/lon chart has its pole at
   straight down, where legs hang: there longitude turns fast, continuously.)
5. *Missing data*. A limb with no goal (blob and hint NaN) holds its previous DOFs
   (body frame: it moves with the root); no torso or head blob holds the root and neck;
   before any data a neutral standing pose stands in. ``Pose.flags`` says what was held:
   ``held:root``, ``held:heading``, ``held:<limb>``, ``neutral:<what>``,
   ``clamped:<limb>``, ``hint:<limb>``, ``hint_only:<limb>``, ``unconverged:<limb>``.

The subject (``estimate_dims``, :class:`SubjectEstimate`, :func:`estimate_subject`). The
stage is opened with prior dimensions (``BodyDims.from_height(H, ratios="mocap")`` for
image data) and measures from the data, by robust statistics over frames: the cuffs'
distance up the forearm/shank (|hand blob - cuff| - hand/2), the foot blob's distance
from the ankle, the head's forward lean β0 against the vertical (``neck="lean"``: the
trunk is upright on average, so the body axis is head - torso tilted back by the median
lean; unlike "length", a head-torso distance that shrinks when raised sleeves lift the
shirt's centroid is not read as a nod), and the shoulders' breadth and height and the
arm length from where the wrists reach (:func:`fit_reach_sphere`). Offline, given the
shirt's widths at shoulder level in the views (``calibrate(..., slices)``), the breadth is
measured from those instead (:func:`shoulder_breadth_samples`: the wrists' reach cannot
tell narrow shoulders with splayed arms from broad ones with straight arms; the skeletons
of shared/data put the shoulder joints 10 to 18 cm from the midline), and the reach fits
the shoulders' height and the arm. Online it estimates
over its first ``estimate_s`` seconds (cheap statistics every ``estimate_every_s``,
the arm fit every 4th time; ~2-3 ms on those frames) and then keeps the result;
offline, :meth:`PoseStage.calibrate` runs two passes over the whole session first so
that every frame is solved with the final estimate. The legs: the hips' height and the
leg length trade off against each other on straight-leg frames, so the wrists'-reach kind
of fit does not measure them (``fit_legs``, off); offline, given the shanks' directions
seen in the trousers (``calibrate(..., shanks)``, :mod:`blobmocap.stages.shank_axis`), the
hips' height against the legs' reach is fitted to the knees those put at ankle + shank
(:func:`fit_leg_split`, ``fit_shanks``), and each knee's swivel turns towards its shank
(``shank_swivel_weight``). Where the hand blob sits on the hand comes, offline, from how
far the skin reaches beyond it (``hand_blob_from_reach``); the ankle cuffs' offset from
their height on planted feet (``leg_offset_from_floor``, online too).

Durations are settings in seconds (``*_s``); :meth:`PoseStage.open` turns them into frames
of the session's rate (``fps``): the online and offline paths count frames, since
:meth:`PoseStage.solve` and :meth:`PoseStage.calibrate` see rows, not times.

``Pose.joints`` is ``model.forward_kinematics(dofs)`` (tested equal to 1e-9 m), assembled
from the solver's own points, which is cheaper. The per-frame path works in Python floats
(see ``body/ik.py``); ``process()`` takes ~0.4-0.65 ms on the 2-core development machine
(``bench/ik_replay.py`` prints it).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from blobmocap.body import ik
from blobmocap.body.model import BodyDims, rotation_matrix, standing_dofs
from blobmocap.conventions import BLOB_INDEX, BLOBS, DOFS, JOINT_INDEX
from blobmocap.stages.track2d import frames_of, session_fps
from blobmocap.types import Blobs3D, Pose

__all__ = [
    "IMAGE_SETTINGS",
    "PoseConfig",
    "PoseStage",
    "SubjectEstimate",
    "estimate_spread",
    "estimate_subject",
    "fit_leg_split",
    "hand_blob_from_reach",
    "fit_reach_sphere",
    "fit_shoulder_breadth",
    "head_lean_plan",
    "shoulder_breadth_samples",
    "smooth_directions",
    "smooth_torso_direction",
    "solve_sequence",
]

_LEFT_FOOT, _RIGHT_FOOT = BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]
_TORSO, _HEAD = BLOB_INDEX["torso"], BLOB_INDEX["head"]
_LEFT_WRIST, _RIGHT_WRIST = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
#: Flags of a frame whose wrists are not this frame's (held or neutral root or arms).
_NOT_THIS_FRAME = frozenset(f"{k}:{w}" for k in ("held", "neutral") for w in ("root", "left_arm", "right_arm"))
_LIMB_BLOBS = np.array([BLOB_INDEX[b] for b in ("left_hand", "right_hand", "left_foot", "right_foot")])
_N_HINTS = 4  # left_wrist, right_wrist, left_ankle, right_ankle (conventions.LIMBS order)
_NECK = DOFS.index("neck_pitch")
_TWO_PI = 2.0 * math.pi
_TOE_POWER = 2.0  # see _solve_root: toe cue weight ∝ (projected length / foot/2)²


@dataclass(frozen=True, eq=False)
class PoseConfig:
    """Settings of the pose stage (METHOD.md §5); read once at the edge.

    height_m : m or None, the subject's stature, used by :meth:`PoseStage.open` when it is
        given no :class:`BodyDims` (``BodyDims.from_height``).
    swivel : a :class:`~blobmocap.body.ik.SwivelModel`, or "fitted" (default: the smooth
        model of ``body/swivel_model.json`` when present, else the constant), "constant"
        (that file's fitted constants) or "zero" (all swivels 0).
    neck : "length" (default; pitch from the head-torso distance, [our choice]),
        "axis" (pitch 0, body axis exactly ∥ head - torso, the seed's) or "lean" (the
        axis is head - torso tilted back by the head lean β0 that ``estimate_dims``
        measures, 0 until measured; the pitch follows from β0 and the dims).
    max_neck_pitch : rad, the largest pitch "length" and "lean" report.
    neck_memory_s : s, the memory of the (smoothed) head-torso distance in "length" mode
        (0 = none): the previous frame's value weighs as much as this many seconds of
        frames (0.1: 3 frames at 30 fps) against this frame's one. Near upright the pitch
        is the arccos of that distance, so a centimetre of blob noise would swing it by
        ~0.3 rad.
    feet_line_weight : weight of the eq. 6 feet-line cue of the heading.
    feet_line_soft_m : m or None. When set, the feet-line weight is divided by
        ``1 + (|feet line| / feet_line_soft_m)²``: a long feet line is a stride, whose
        line runs along the heading rather than across it.
    toe_weight : weight of each foot's ``foot blob - ankle hint`` direction (hints only),
        scaled by ``min(1, projected length / (foot/2))²`` so that a foot pointing along
        the body axis (toes down) counts little.
    heading_memory_s : s, the weight of the previous frame's heading, as this many
        seconds of frames (0.1: a weight of 3 at 30 fps; the cues' weights are per frame;
        0 = none).
    toe_lift_m : m or None. A toe cue's weight falls linearly to 0 as its foot rises this
        far above the other foot: a foot in its swing hangs from the ankle, pointing down
        and back (None: no such test).
    heading_smooth_s : s or None. Offline (:meth:`PoseStage.calibrate`), the
        headings of a pass over the session are smoothed by a centred Gaussian of this
        standard deviation, and each frame is then solved with its smoothed heading
        (None: the per-frame cues and ``heading_memory_s`` alone). The cues are noisy from
        frame to frame (toes that swing, a feet line that turns with each stride) and the
        memory, a causal low-pass, lags behind turns; a centred window does neither.
    axis_smooth_s : s or None. Offline, the direction head blob -> torso blob is
        smoothed over the session by a centred Gaussian of this standard deviation and the
        torso blob put back on it at its own distance from the head: the shirt's centroid
        jitters from frame to frame as sleeves and arms move, the head blob far less, and
        the pelvis hangs from the torso blob along that direction.
    lean_window_s : s or None. Offline, given the trunk's axes seen in the
        images (``calibrate(..., trunk_axes)``, :mod:`blobmocap.stages.trunk_axis`), the
        head's lean β0 (``neck="lean"``) may change during the session: by the lasting
        change of the head's lean against the trunk axis, a running median over this
        long each side (:func:`head_lean_plan`). A head thrust forward midway (the
        head moves, the shirt does not) is then not read as the trunk leaning back before
        it. None: β0 is constant.
    lean_deadband_rad : rad, changes under this are taken as the axis's noise and the
        rest shrunk by it (the shirt's axis moves with the arms).

    The durations are converted at :meth:`PoseStage.open` with the session's fps (to the
    nearest whole frame, at least 1, where frames are counted; foot_hold_s may round to 0:
    off). The heading and neck defaults were chosen on the held-out real clips of
    ``bench/characteristic_angle.py`` (blobs made from the real joints, swivel 0, 30 fps):
    eq. 6 alone (soft None, memory 0) has median heading errors of 70-90° on walks and
    runs, where the feet line runs along the heading mid-stride; soft 0.3 m + memory 3
    frames (0.1 s) brings the mean over clips from 32° to 11° (MPJPE 6.6 → 4.6 cm); with
    exact hints the toe cues (weight 3) give 4.5° (MPJPE 2.3 cm). ``neck="length"`` with
    memory 3 frames beat "axis" at 0, 1 and 2 cm of blob noise (e.g. 4.3 vs 4.5 cm MPJPE
    at 1 cm); without the memory it lost at 2 cm.
    hint_weight : in [0, 1], the hint's share of a fused wrist/ankle.
    hint_swivel_weight : in [0, 1], how far the swivel is pulled from the model's towards
        the one the hint measures (0 = the model's, the seed's characteristic angle).
    leg_hint_swivel_weight : in [0, 1] or None (= ``hint_swivel_weight``), the same for
        the legs.
    arm_hint_offset_m, leg_hint_offset_m : m >= 0 or None, how far up the forearm/shank
        the cuff hint lies from the wrist/ankle joint. None: measured from the data when
        ``estimate_dims`` (the leg's = the arm's), else 0.
    hint_gate_m : m or None, drop a cuff hint whose distance from its blob is off the
        expected by more than this (None: keep all).
    foot_hold_s : s. A foot whose cuff is not seen (hidden by the other leg, or
        dropped) keeps, for up to this long, the direction ankle -> foot blob of
        the last frame that had one (world frame: a planted foot does not turn), and its
        ankle is placed from the blob along it (flag ``foot_held:<leg>``); without that
        (0, or later) the foot blob is the goal as the model places it, at a right angle
        to the shank in the leg's plane, which the swivel decides.
    leg_hint_other_foot : with ``hint_gate_m``, also drop an ankle cuff that lies nearer
        the other foot's blob than its own: the other leg's trouser hem, caught where the
        feet pass close (crossing steps). (Not so for the wrists: clasped hands put a
        cuff next to the other hand legitimately.)
    arm_hint_other_wrist_m : m or None. With ``hint_gate_m``, also drop a wrist cuff within
        this of the other arm's wrist as solved the frame before: the other sleeve's cuff,
        caught where the hands are clasped and one hand region is both (the cuff of the
        seen hand's region can be the hidden hand's sleeve). Clasped wrists stay 10 cm and
        more apart.
    estimate_torso_blob : estimate the torso blob's depth below the neck (shirt centroids).
    estimate_dims : measure the subject from the data (module docstring), starting from
        the dims given to :meth:`PoseStage.open`.
    estimate_s, estimate_every_s : s, the online warm-up and how often the estimate is
        refreshed during it.
    trunk_lean_rad : rad, the trunk's mean forward lean assumed by ``neck="lean"``.
    fit_reach : with ``estimate_dims``, fit the shoulders and arm length (else only the
        blob/cuff geometry and the lean are measured).
    fit_sigma_m : m, the prior's standard deviation in that fit (shoulder breadth and
        height, arm length).
    arm_reach_flexion_rad : rad, the elbow's flexion at the arm's straightest in everyday
        motion: the fitted reach is the shoulder-wrist distance there, and the arm's links
        are longer by the law of cosines (0: the reach is the length).
    torso_calib_s, torso_min_s : s, ``estimate_torso_blob``'s spans (the frames with
        both blobs it takes, and over which it blends in, see
        :meth:`PoseStage._torso_below_neck`).
    slice_edge : how far the shoulder-level silhouette reaches beyond each shoulder joint,
        over the stature (0.045: 7.7 cm at 1.70 m), in :func:`shoulder_breadth_samples`.
        The studio's subject: trunk capsules of radius 0.05 x stature round the hip-shoulder
        lines, whose axes lie 0.3-1 cm inside the joints at the slice, 5-7 cm below them
        (its upper arms, radius 0.03 x stature, reach less far). Real adults: the breadth
        across the deltoids exceeds that of the shoulder joints' centres by about 11-15 cm.
    slice_hang_m : m, a frame's slices count when both wrists are at least this far
        below the slice (the arms hang; raised arms widen the slice).
    slice_min_rows : the fewest samples (pairs of views x frames) for a shoulder breadth.
    chest_depth : the shoulder-level cross-section's depth over the stature (0.135: 23 cm
        at 1.70 m), :func:`shoulder_breadth_samples`' trunk thickness (the studio's
        subject, side on, spans 22 cm at 1.70 m).
    max_iter, tol_rad : the limb solver's secant search (rad; 1e-7 rad moves an elbow
        by < 0.1 µm).
    """

    height_m: float | None = None
    swivel: ik.SwivelModel | str = "fitted"
    neck: Literal["length", "axis", "lean"] = "length"
    max_neck_pitch: float = 1.0
    neck_memory_s: float = 0.1
    feet_line_weight: float = 1.0
    feet_line_soft_m: float | None = 0.3
    toe_weight: float = 3.0
    heading_memory_s: float = 0.1
    toe_lift_m: float | None = None
    heading_smooth_s: float | None = None
    axis_smooth_s: float | None = None
    lean_window_s: float | None = None
    lean_deadband_rad: float = 0.14
    hint_weight: float = 0.5
    hint_swivel_weight: float = 0.0
    leg_hint_swivel_weight: float | None = None
    arm_hint_offset_m: float | None = None
    leg_hint_offset_m: float | None = None
    hint_gate_m: float | None = None
    leg_hint_other_foot: bool = False
    arm_hint_other_wrist_m: float | None = None
    foot_hold_s: float = 0.0
    max_iter: int = 8
    estimate_torso_blob: bool = False  # on in the offline runner: image blobs are shirt centroids
    estimate_dims: bool = False
    estimate_s: float = 10.0
    trunk_lean_rad: float = 0.0
    fit_reach: bool = True
    fit_legs: bool = False
    #: with ``estimate_dims`` and the shanks measured (``calibrate(..., shanks)``), fit the
    #: hips' height below the head and the legs' length to the knees those shanks put at
    #: ankle + shank (:func:`fit_leg_split`)
    fit_shanks: bool = False
    #: with ``fit_shanks``, the legs' length too (False: the hips' height only, the legs'
    #: length as given, e.g. by SESSION/subject.toml)
    fit_shank_legs: bool = True
    #: in [0, 1], how far a leg's swivel is pulled from the model's towards the one its
    #: measured shank gives (the knee at ankle + shank · u); 0 = off
    shank_swivel_weight: float = 0.0
    #: with ``estimate_dims`` and the hands' reaches measured (``calibrate(...,
    #: hand_reach)``), the wrist → hand blob distance is the hand's length less the
    #: median reach (:mod:`blobmocap.stages.hand_reach`) instead of half the hand
    hand_blob_from_reach: bool = False
    #: with ``estimate_dims`` and ``leg_hint_offset_m`` None, the ankle cuffs' offset up
    #: the shank is their height on planted feet (the 10th percentile of their heights
    #: above the floor, z = 0) less the ankle's height, instead of the wrist cuffs'
    #: offset: the trousers' hem and the sleeves' are cut apart
    leg_offset_from_floor: bool = False
    #: m or None: the shoulders' half breadth + upper arm + forearm, measured in a T-pose
    #: (SESSION/subject.toml's half_span_m); the arm is then this less the breadth (the
    #: slices' or the dims'), split in the dims' ratio, instead of the reach fit's
    arm_half_span_m: float | None = None
    fit_sigma_m: float = 0.04
    arm_reach_flexion_rad: float = 0.0
    estimate_every_s: float = 0.5
    torso_calib_s: float = 10.0
    torso_min_s: float = 0.5
    slice_edge: float = 0.045
    slice_hang_m: float = 0.25
    slice_min_rows: int = 20
    chest_depth: float = 0.135
    tol_rad: float = 1e-7

    def __post_init__(self) -> None:
        if self.height_m is not None and not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ValueError(f"PoseConfig.height_m: expected None or a height > 0 m, got {self.height_m!r}")
        if not isinstance(self.swivel, ik.SwivelModel) and self.swivel not in ("fitted", "constant", "zero"):
            raise ValueError(
                f"PoseConfig.swivel: expected a SwivelModel or 'fitted'/'constant'/'zero', got {self.swivel!r}"
            )
        if self.neck not in ("length", "axis", "lean"):
            raise ValueError(f"PoseConfig.neck: expected 'length', 'axis' or 'lean', got {self.neck!r}")
        for name in (
            "max_neck_pitch",
            "neck_memory_s",
            "feet_line_weight",
            "toe_weight",
            "heading_memory_s",
            "foot_hold_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PoseConfig.{name}: expected a finite number >= 0, got {value!r}")
        for name in ("arm_hint_offset_m", "leg_hint_offset_m", "hint_gate_m", "arm_hint_other_wrist_m"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PoseConfig.{name}: expected a finite number >= 0, got {value!r}")
        for name in ("hint_weight", "hint_swivel_weight", "leg_hint_swivel_weight", "shank_swivel_weight"):
            value = getattr(self, name)
            if value is None and name == "leg_hint_swivel_weight":
                continue
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"PoseConfig.{name}: expected a number in [0, 1], got {value!r}")
        if not (math.isfinite(self.lean_deadband_rad) and self.lean_deadband_rad >= 0):
            raise ValueError(f"PoseConfig.lean_deadband_rad: expected a finite number >= 0, got {self.lean_deadband_rad!r}")
        for name in ("heading_smooth_s", "axis_smooth_s", "lean_window_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"PoseConfig.{name}: expected None or a duration > 0 s, got {value!r}")
        if self.toe_lift_m is not None and not (math.isfinite(self.toe_lift_m) and self.toe_lift_m > 0):
            raise ValueError(f"PoseConfig.toe_lift_m: expected None or > 0 m, got {self.toe_lift_m!r}")
        if self.feet_line_soft_m is not None and not (self.feet_line_soft_m > 0):
            raise ValueError(f"PoseConfig.feet_line_soft_m: expected None or > 0 m, got {self.feet_line_soft_m!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"PoseConfig.max_iter: expected an int >= 0, got {self.max_iter!r}")
        for name in ("slice_edge", "slice_hang_m", "chest_depth", "arm_reach_flexion_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PoseConfig.{name}: expected a finite number >= 0, got {value!r}")
        for name in ("estimate_s", "estimate_every_s", "torso_calib_s", "torso_min_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"PoseConfig.{name}: expected a duration > 0 s, got {value!r}")
        if isinstance(self.slice_min_rows, bool) or not isinstance(self.slice_min_rows, int) or self.slice_min_rows < 1:
            raise ValueError(f"PoseConfig.slice_min_rows: expected an int >= 1, got {self.slice_min_rows!r}")
        if not (self.tol_rad > 0):
            raise ValueError(f"PoseConfig.tol_rad: expected > 0, got {self.tol_rad!r}")

    @classmethod
    def for_images(cls, **overrides) -> PoseConfig:
        """The settings for blobs and cuffs measured in images (the runners'), see
        :data:`IMAGE_SETTINGS`; ``overrides`` replace any of them."""
        return cls(**{**IMAGE_SETTINGS, **overrides})

    def swivel_model(self) -> ik.SwivelModel:
        """The :class:`SwivelModel` this config names."""
        return self.swivel if isinstance(self.swivel, ik.SwivelModel) else ik.SwivelModel.default(self.swivel)


#: :meth:`PoseConfig.for_images`: what differs from the defaults (which suit blobs at the
#: model's own points, as the tests and ``bench/characteristic_angle.py`` make them) when
#: blobs and cuffs come from images: the torso blob is a shirt's centroid, the subject's
#: dimensions and where blobs and cuffs sit are measured from the session
#: (``estimate_dims``), the body axis is head - torso tilted back by the measured head lean
#: (``neck="lean"``: a blob distance that shrinks when the sleeves lift the shirt's
#: centroid is not a nod), cuffs off their expected distance from the blob are dropped,
#: and the arms' swivel is pulled a quarter of the way to the one the cuff measures.
#: Chosen on the four clips of ``bench/accuracy.py`` and confirmed on six held-out clips
#: (``bench/ik_replay.py``; the figures are in its docstring). ``toe_lift_m`` (a swinging
#: foot's toe cue counts less, half at 4 cm above the other foot) was found on a held-out
#: clip, the Bandai dataset-1 walk, whose heading swung by 40-70 degrees once a stride; on
#: the four clips it changes the MPJPE by under 0.01 cm (0.03 and 0.05 m: +0.04, +0.02).
#: ``arm_reach_flexion_rad`` 0.4 (23 degrees: the links 2 % longer than the reach): the
#: fitted arms came out short, the hanging arms straight where the real ones bend a little
#: (chosen on the four clips, ``bench/ik_replay.py``: 1, 2, 3, 4 % gave 4.56, 4.55, 4.54, 4.55
#: cm against 4.59; held out 4.28, 4.26, 4.26, 4.29 against 4.32). ``heading_smooth_s``
#: 8/30 (8 frames at 30 frames/s): of 3, 4, 5, 6, 7, 8 and 10 frames (``bench/ik_replay.py --set``),
#: 8 gave the lowest MPJPE on the four clips (4.51 -> 4.39 cm; 10: 4.39) and on the held-out
#: ones (4.06 -> 3.92; 10: 3.92); every value from 3 up moved one more 131_02 crossing-step
#: frame over the swap margin (swaps 0.43 -> 0.58 %). ``leg_hint_other_foot`` and
#: ``foot_hold_s`` 0.5 (15 frames) were found on 131_02's crossing steps (an ankle cuff on the other
#: leg's hem; a foot without its cuff placed 8-10 cm off); 12, 20, 30 and unlimited frames
#: give the same figures (the four clips 4.39 -> 4.37 cm, swaps 0.58 -> 0.14 %; held out
#: 3.92 -> 3.92, swaps 0.13 -> 0.20 %). ``axis_smooth_s`` 2/30 (2 frames, 67 ms): 1, 1.5, 2 and 2.5
#: frames gave 4.31, 4.31, 4.31, 4.32 cm on the four clips (from 4.37) and 3.91, 3.90, 3.90,
#: 3.91 held out (from 3.92). ``arm_hint_other_wrist_m`` 0.07 was found on a third camera
#: layout (``bench/accuracy.py --held-out --seed 2``): in the Bandai bow the hands are clasped
#: for 100 frames and the right hand's cuff sat on the left sleeve (the right wrist 12 cm
#: off); on the benchmark renders a fused wrist cuff that close to the other wrist was
#: nearly always the other sleeve's, not its own wrist's. The seed-0 and seed-1 four clips
#: do not change; their held-out sets go 3.90 -> 3.90 and 4.26 -> 4.25.
#: ``lean_window_s`` 1 (30 frames each side) with ``lean_deadband_rad`` 0.14 (8 degrees),
#: the values set before measuring: CMU 131_02's head thrust (the four clips 4.26 -> 3.98
#: cm at seed 0); deadbands of 0.2 and 0.25 give 4.01 and 4.05 there, the held-out sets
#: within 0.03 cm either way (docs/accuracy-notes.md, "The head's lean changing during a session").
#: ``fit_shanks``, ``shank_swivel_weight`` 0.5, ``hand_blob_from_reach`` and
#: ``leg_offset_from_floor``: measurements in place of the prior, chosen on the randomised
#: draws and checked on two more sets of them, the four clips and the held-out ones
#: (docs/accuracy-notes.md, "The knees, the wrists and the ankles measured").
IMAGE_SETTINGS: dict = {
    "estimate_torso_blob": True,
    "estimate_dims": True,
    "neck": "lean",
    "hint_gate_m": 0.04,
    "leg_hint_other_foot": True,
    "arm_hint_other_wrist_m": 0.07,
    "foot_hold_s": 0.5,
    "hint_swivel_weight": 0.25,
    "leg_hint_swivel_weight": 0.0,
    "toe_lift_m": 0.08,
    "arm_reach_flexion_rad": 0.4,
    "heading_smooth_s": 8 / 30,
    "axis_smooth_s": 2 / 30,
    "lean_window_s": 1.0,
    "fit_shanks": True,
    "hand_blob_from_reach": True,
    "leg_offset_from_floor": True,
    "shank_swivel_weight": 0.5,
}


@dataclass(frozen=True)
class SubjectEstimate:
    """The subject as the pose stage sees it: its dimensions and where blobs and cuffs sit.

    dims : the :class:`BodyDims` the IK uses.
    hand_blob_m : m, wrist → hand blob centre (along the hand; the model's hand/2).
    foot_blob_m : m, ankle → foot blob centre (at a right angle to the shank; foot/2 in
        the model, but the visible sock's centroid lies further towards the toes where
        the trousers cover the heel).
    arm_hint_offset_m, leg_hint_offset_m : m, how far up the forearm / shank the cuff
        hints lie from the wrist / ankle.
    torso_below_neck_m : m or None, the torso blob's depth below the neck base
        (None: the stage's own ``_torso_below_neck``).
    shoulder_half_width_m : m or None, the shoulders' half breadth measured in the images
        (:func:`fit_shoulder_breadth`); None: fitted from the wrists' reach, or the prior's.
    frames : frames the estimate rests on (0 = the prior alone).
    spread : see the field's comment.
    """

    dims: BodyDims
    hand_blob_m: float
    foot_blob_m: float
    arm_hint_offset_m: float
    leg_hint_offset_m: float
    torso_below_neck_m: float | None = None
    head_lean_rad: float | None = None
    frames: int = 0
    shoulder_half_width_m: float | None = None
    #: how sure each measured quantity is: a jackknife standard error over contiguous
    #: blocks of the session (:func:`estimate_spread`; m, rad for ``head_lean_rad``), by
    #: BodyDims field name and ``foot_blob_m``, ``arm_hint_offset_m``, ``head_lean_rad``;
    #: None before :meth:`PoseStage.calibrate`
    spread: dict | None = None

    @classmethod
    def from_prior(cls, dims: BodyDims, config: PoseConfig) -> SubjectEstimate:
        """The estimate before any data: the model's blob centres, the config's cuff offsets
        (0 where None: hints are taken as the joints themselves)."""
        arm = config.arm_hint_offset_m or 0.0
        leg = config.leg_hint_offset_m if config.leg_hint_offset_m is not None else arm
        return cls(dims, 0.5 * dims.hand, 0.5 * dims.foot, arm, leg)


def _unwrap_to(angle: float, previous: float) -> float:
    """The representative of ``angle`` (mod 2π) nearest ``previous``."""
    return previous + ik._wrap1(angle - previous)


def _unwrap_lat_lon(lat: float, lon: float, lat0: float, lon0: float) -> tuple[float, float]:
    """(lat, lon) or its twin (π - lat, lon + π), each mod 2π, whichever is nearer (lat0, lon0)."""
    a_lat, a_lon = _unwrap_to(lat, lat0), _unwrap_to(lon, lon0)
    b_lat, b_lon = _unwrap_to(math.pi - lat, lat0), _unwrap_to(lon + math.pi, lon0)
    if (b_lat - lat0) ** 2 + (b_lon - lon0) ** 2 < (a_lat - lat0) ** 2 + (a_lon - lon0) ** 2:
        return b_lat, b_lon
    return a_lat, a_lon


def _unwrap_rotvec(v: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The rotation vector equivalent to ``v`` nearest ``previous``, of angle <= 3π/2.

    v : (3,) rad with angle θ in [0, π] (``ik.rotvec_from_matrix``). The candidates are
    θ a and (θ - 2π) a about the same axis a, so a turn continues smoothly through π
    (facing backwards). Past 3π/2 the vector restarts from the canonical one: near 2π
    (≡ 0) a rotation vector's axis is ill-conditioned and cannot stay continuous through
    whole turns about a tilting axis.
    """
    angle = math.sqrt(float(v @ v))
    if angle < 0.5 * math.pi:
        return v
    other = v * ((angle - _TWO_PI) / angle)
    if float((other - previous) @ (other - previous)) < float((v - previous) @ (v - previous)):
        return other
    return v


class PoseStage:
    """The IK stage: :class:`Blobs3D` (+ optional wrist/ankle hints) → :class:`Pose`.

    Use ``stage = PoseStage().open(dims, config, fps=...)``, then ``stage.process(blobs,
    hints)`` per frame in time order, then ``stage.close()``. Single-threaded; keeps the
    previous frame's pose for continuity and holding. ``last_flags`` repeats the last
    pose's flags.

    The config's durations at the session's frame rate ``fps`` (set by :meth:`open`):
    ``neck_memory``, ``heading_memory`` (weights, in frames), ``heading_smooth_frames``,
    ``axis_smooth_frames`` (Gaussian sigmas, frames, or None), ``lean_window_frames``
    (or None), ``foot_hold_frames``, ``estimate_frames``, ``estimate_every``,
    ``torso_calib_frames``, ``torso_min_frames`` (whole frames).
    """

    def __init__(self) -> None:
        self.config = PoseConfig()
        self.dims: BodyDims | None = None
        self.prior_dims: BodyDims | None = None
        self._swivel = ik.SwivelModel()
        self._set_fps(30.0)
        self._reset_state()

    def _set_fps(self, fps: float) -> None:
        """The config's durations in frames of ``fps`` (see the class docstring)."""
        cfg = self.config
        self.fps = fps
        self.neck_memory, self.heading_memory = cfg.neck_memory_s * fps, cfg.heading_memory_s * fps
        self.heading_smooth_frames = None if cfg.heading_smooth_s is None else cfg.heading_smooth_s * fps
        self.axis_smooth_frames = None if cfg.axis_smooth_s is None else cfg.axis_smooth_s * fps
        self.lean_window_frames = None if cfg.lean_window_s is None else frames_of(cfg.lean_window_s, fps)
        self.foot_hold_frames = frames_of(cfg.foot_hold_s, fps, least=0)
        self.estimate_frames, self.estimate_every = frames_of(cfg.estimate_s, fps), frames_of(cfg.estimate_every_s, fps)
        self.torso_calib_frames = frames_of(cfg.torso_calib_s, fps)
        self.torso_min_frames = frames_of(cfg.torso_min_s, fps)

    def _reset_state(self) -> None:
        self._dofs: np.ndarray | None = None  # (23,) previous output
        self._x_prev: tuple | None = None  # previous body x axis, world
        self._neck_length: float | None = None  # previous (smoothed) torso-head distance, m
        # Per limb (conventions.LIMBS order): solved at least once; previous link-2
        # direction (body frame); search warm starts; (mid, end, tip) body frame, m.
        self._limb_ok = [False] * 4
        self._lower = [(0.0, 0.0, -1.0)] * 4
        self._phi_offset = [0.0] * 4
        self._slope = [-1.0] * 4
        self._points = list(self._neutral_points) if self.dims is not None else [((0.0,) * 3,) * 3] * 4
        self._R = np.eye(3)  # previous world_from_body
        self._pelvis = np.zeros(3)  # previous pelvis, m world
        self._lengths: list[float] = []  # head-torso blob distances for _torso_below_neck
        self._below: float | None = None
        self.last_flags: tuple[str, ...] = ()
        self._headings: list | None = None  # calibrate's heading pass: each frame's own forward, world
        self._forward_now: np.ndarray | None = None
        self._foot_world = [(0.0, 0.0, 0.0)] * 2  # last hinted ankle -> foot blob, world
        self._foot_age = [10**9, 10**9]  # frames since (foot_hold_frames)
        self._wrist_world: list[tuple | None] = [None, None]  # each arm's last solved wrist, m world

    # -- stage contract ---------------------------------------------------------
    def open(self, dims: BodyDims | None = None, config: PoseConfig | None = None, *, fps: float = 30.0) -> PoseStage:
        """Take the subject's dimensions (or None: ``config.height_m`` must then be set),
        the config and the session's frame rate ``fps`` (frames per second: the config's
        durations are counted in its frames). Returns ``self``."""
        fps = session_fps(fps, "PoseStage.open")
        config = PoseConfig() if config is None else config
        if not isinstance(config, PoseConfig):
            raise ValueError(f"PoseStage.open: config expected a PoseConfig, got {type(config).__name__}")
        if dims is None:
            if config.height_m is None:
                raise ValueError("PoseStage.open: expected BodyDims or PoseConfig.height_m, got neither")
            dims = BodyDims.from_height(config.height_m)
        if not isinstance(dims, BodyDims):
            raise ValueError(f"PoseStage.open: dims expected BodyDims, got {type(dims).__name__}")
        self.config, self.prior_dims = config, dims
        self._set_fps(fps)
        self._heading_plan: np.ndarray | None = None  # (F, 3) calibrate's smoothed headings
        self._lean_plan: np.ndarray | None = None  # (F, 1) rad, calibrate's head-lean changes
        self._torso_plan: np.ndarray | None = None  # (F, 3) calibrate's smoothed torso blobs
        self._shank_plan: np.ndarray | None = None  # (F, 2, 4) calibrate's measured shanks
        self._pass_frame: int | None = None  # the row calibrate's passes are solving
        self._hand_blob: float | None = None  # m, calibrate's wrist -> hand blob from the reaches
        self._shank_now: list | None = None  # this frame's two shanks (world unit or None)
        self._swivel = config.swivel_model()
        self._estimate = SubjectEstimate.from_prior(dims, config)
        self._set_estimate(self._estimate)
        self._reset_state()
        self._reset_estimation()
        return self

    def _set_estimate(self, est: SubjectEstimate) -> None:
        """Take the subject's dimensions and blob/cuff geometry (per-limb constants as floats:
        the per-frame path works in floats)."""
        dims = est.dims
        old = self.dims
        self.dims, self._estimate = dims, est
        c = ik.limb_constants(dims)
        self._root = [tuple(r) for r in c["root"].tolist()]
        self._l1, self._l2, self._l3 = c["l1"].tolist(), c["l2"].tolist(), c["l3"].tolist()
        # Blob goals: hand blob on the forearm axis, foot blob at a right angle (ik docstring),
        # at the measured distances from the wrist/ankle.
        self._tip_blob = [est.hand_blob_m] * 2 + [est.foot_blob_m] * 2
        self._blob_along = [l2 + est.hand_blob_m for l2 in self._l2[:2]] + self._l2[2:]
        self._blob_across = [0.0, 0.0, est.foot_blob_m, est.foot_blob_m]
        self._hint_offset = [est.arm_hint_offset_m] * 2 + [est.leg_hint_offset_m] * 2
        self._hint_weight = [self.config.hint_weight] * 4
        sw_arm = self.config.hint_swivel_weight
        sw_leg = sw_arm if self.config.leg_hint_swivel_weight is None else self.config.leg_hint_swivel_weight
        self._swivel_weight = [sw_arm] * 2 + [sw_leg] * 2
        # |blob - cuff| expected for a cuff hint on the limb (the gate's reference).
        self._hint_span = [est.hand_blob_m + est.arm_hint_offset_m] * 2 + [
            math.hypot(est.foot_blob_m, est.leg_hint_offset_m)
        ] * 2
        if old is not None and old == dims:
            return
        self._neutral = standing_dofs(dims)
        q = self._neutral[ik.limb_dofs_index]
        mid, end, tip = ik.limb_points(q[:, 0], q[:, 1], q[:, 2], q[:, 3], c["root"], c["l1"], c["l2"], c["l3"])
        # (mid, end, tip) of the neutral limbs, m body frame, for limbs never seen.
        self._neutral_points = [tuple(map(tuple, p)) for p in np.stack([mid, end, tip], axis=1).tolist()]

    def _reset_estimation(self) -> None:
        self._samples: dict[str, list] = {"hand": [], "foot": [], "lean": [], "reach": [], "shank": [], "ankle_cuff_z": []}
        self._est_frames = 0
        self._est_limit: int | None = None
        self._reach_every = 4 * self.estimate_every  # online arm fits (0 = none)
        self._collect_only = False
        self._est_frozen = not self.config.estimate_dims

    @property
    def headings(self) -> np.ndarray | None:
        """(F, 3) unit world headings of :meth:`calibrate`'s smoothed heading pass (NaN
        rows where none), or None (no calibrate, or ``heading_smooth_s`` None)."""
        return None if self._heading_plan is None else self._heading_plan.copy()

    @property
    def estimate(self) -> SubjectEstimate:
        """The subject estimate in use (:class:`SubjectEstimate`)."""
        return self._estimate

    def calibrate(
        self,
        xyz: np.ndarray,
        hints: np.ndarray | None = None,
        slices: np.ndarray | None = None,
        trunk_axes: np.ndarray | None = None,
        shanks: np.ndarray | None = None,
        hand_reach: np.ndarray | None = None,
    ) -> SubjectEstimate:
        """A first pass over a whole session: estimate the subject from all its frames.

        xyz : (F, 6, 3) m world blobs; hints : (F, 4, 3) or None (as :meth:`process`).
        slices : (F, V, 4) or None, per frame and view the shirt's width at shoulder level
            (:func:`blobmocap.stages.shoulder_slice.shoulder_slice` rows ``(ex, ey, width_m,
            z_m)``, NaN where not measured): the shoulders' breadth is then measured
            (:func:`shoulder_breadth_samples`, on the frames whose arms hang in pass 1)
            instead of fitted from the wrists' reach, which then fits the shoulders' height
            and the arm's length only.
        trunk_axes : (F, 3) or None, per frame the trunk's axis from the shirt's silhouette
            (:func:`blobmocap.stages.trunk_axis.trunk_axis`, NaN rows where not measured):
            with ``lean_window_s`` and the smoothed headings, the head's lean β0 then
            follows its lasting changes against the trunk (:func:`head_lean_plan`).
        shanks : (F, 2, 4) or None, per frame the left and right shank directions from the
            trousers (:func:`blobmocap.stages.shank_axis.shank_axis` rows ``(ux, uy, uz,
            score)``, world, NaN where not measured): with ``fit_shanks`` the hips' height
            and the legs' length are fitted to the knees they give (:func:`fit_leg_split`),
            and with ``shank_swivel_weight`` every frame's knees turn towards them.
        hand_reach : (F, 2) m or None, per frame how far each hand's skin reaches beyond
            its blob (:func:`blobmocap.stages.hand_reach.hand_reach`, NaN where not
            measured): with ``hand_blob_from_reach`` the wrist → blob distance is the
            hand's length less their median (:func:`hand_blob_from_reach`).
        The stage then starts afresh (no previous pose) with the estimate fixed, so that
        every frame, the first included, is solved with it (offline runs; online, the
        stage estimates over its first ``estimate_s`` seconds instead). With
        ``heading_smooth_s``, a third pass records each frame's heading and smooths
        it over time; :meth:`process` then gives frame ``blobs.frame`` (the row of ``xyz``)
        its smoothed heading.
        Returns the estimate. Needs ``estimate_dims``; otherwise the prior is kept.
        """
        xyz, hints = _sequence_arrays(xyz, hints)
        if self.dims is None:
            raise ValueError("PoseStage.calibrate: call open() first")
        if slices is not None:
            slices = np.asarray(slices, dtype=np.float64)
            if slices.ndim != 3 or slices.shape[0] != xyz.shape[0] or slices.shape[2] != 4:
                raise ValueError(f"slices: expected ({xyz.shape[0]}, V, 4), got {slices.shape}")
        self._hand_blob = None
        if hand_reach is not None:
            hand_reach = np.asarray(hand_reach, dtype=np.float64)
            if hand_reach.shape != (xyz.shape[0], 2):
                raise ValueError(f"hand_reach: expected ({xyz.shape[0]}, 2), got {hand_reach.shape}")
            if self.config.hand_blob_from_reach and self.config.estimate_dims:
                self._hand_blob = hand_blob_from_reach(hand_reach, self.prior_dims)
        self._shank_plan = None
        if shanks is not None:
            shanks = np.asarray(shanks, dtype=np.float64)
            if shanks.shape != (xyz.shape[0], 2, 4):
                raise ValueError(f"shanks: expected ({xyz.shape[0]}, 2, 4), got {shanks.shape}")
            self._shank_plan = shanks
        if trunk_axes is not None:
            trunk_axes = np.asarray(trunk_axes, dtype=np.float64)
            if trunk_axes.shape != (xyz.shape[0], 3):
                raise ValueError(f"trunk_axes: expected ({xyz.shape[0]}, 3), got {trunk_axes.shape}")
        self._torso_plan = None
        if self.axis_smooth_frames is not None:
            self._torso_plan = smooth_torso_direction(xyz, self.axis_smooth_frames)
            xyz = xyz.copy()
            xyz[:, _TORSO] = np.where(np.isfinite(self._torso_plan), self._torso_plan, xyz[:, _TORSO])
        if self.config.estimate_dims:
            # Pass 1: cuff offsets, blob distances and the head's lean (prior dimensions),
            # and the wrists' heights, which say when the arms hang below the slices.
            self._reset_state()
            self._reset_estimation()
            self._est_limit = xyz.shape[0] + 1  # no warm-up limit: every frame counts
            self._reach_every = 0  # no arm fit yet
            wrists = self._run(xyz, hints, record=slices is not None)
            first = estimate_subject({**self._samples, "reach": [], "shank": []}, self._prior_estimate(), self.config)
            below = self._below if first.torso_below_neck_m is None else first.torso_below_neck_m
            first = dataclasses.replace(first, torso_below_neck_m=below)
            if slices is not None:
                samples = shoulder_breadth_samples(slices, wrists, self.prior_dims, self.config)
                shw = fit_shoulder_breadth(samples, self.prior_dims, self.config)
                first = dataclasses.replace(first, shoulder_half_width_m=shw)
            # Pass 2: with those fixed, where the wrists reach → the arms' dimensions.
            self._set_estimate(first)
            self._reset_state()
            self._samples["reach"] = []
            self._samples["shank"] = []
            self._collect_only, self._est_frozen = True, False
            self._run(xyz, hints)
            self._collect_only = False
            final = estimate_subject(self._samples, first, self.config)
            spread = estimate_spread(self._samples, first, self.config)
            if self._hand_blob is not None:
                spread["hand_blob_m"] = _jackknife(
                    hand_reach.reshape(-1), lambda x: hand_blob_from_reach(x, self.prior_dims) or math.nan
                )
            if slices is not None and final.shoulder_half_width_m is not None:
                spread["shoulder_half_width"] = _jackknife(
                    samples, lambda x: fit_shoulder_breadth(x, self.prior_dims, self.config) or math.nan
                )
            self._set_estimate(dataclasses.replace(final, spread=spread))
            self._est_frozen = True
        self._heading_plan = None
        if self.heading_smooth_frames is not None:
            # Pass 3: the headings with the final estimate, smoothed over time.
            self._reset_state()
            self._headings = []
            self._run(xyz, hints)
            self._heading_plan = smooth_directions(np.array(self._headings), self.heading_smooth_frames)
        self._lean_plan = None
        if trunk_axes is not None and self.lean_window_frames is not None and self._heading_plan is not None:
            plan = head_lean_plan(
                xyz, self._heading_plan, trunk_axes, self.lean_window_frames, self.config.lean_deadband_rad
            )
            self._lean_plan = plan[:, None]  # one column, read per frame like the other plans
        # (the passes above solve the rows with the smoothed torso, given no frame index)
        self._reset_state()
        return self._estimate

    def _run(self, xyz: np.ndarray, hints: np.ndarray | None, record: bool = False) -> np.ndarray | None:
        """Solve every frame; with ``record``, (F, 2) the wrists' world heights per frame
        (NaN where the root or an arm was held or neutral: not this frame's)."""
        out = np.full((xyz.shape[0], 2), np.nan) if record else None
        for f in range(xyz.shape[0]):
            self._pass_frame = f  # the shanks' row (the other plans are not the passes')
            _, flags = self.solve(xyz[f], None if hints is None else hints[f])
            if out is not None and not any(fl in _NOT_THIS_FRAME for fl in flags):
                out[f] = self.last_joints()[[_LEFT_WRIST, _RIGHT_WRIST], 2]
        self._pass_frame = None
        return out

    def _prior_estimate(self) -> SubjectEstimate:
        est = SubjectEstimate.from_prior(self.prior_dims, self.config)
        if self._hand_blob is not None:  # measured by calibrate from the hands' reach
            est = dataclasses.replace(est, hand_blob_m=self._hand_blob)
        return est

    def _collect(self, rows: list, hint_rows: list | None) -> None:
        """Per-frame samples for :func:`estimate_subject` (world floats)."""
        if hint_rows is None:
            return
        hand, foot = self._samples["hand"], self._samples["foot"]
        for k in range(4):
            b, h = rows[_LIMB_BLOBS[k]], hint_rows[k]
            if k >= 2 and _finite(h):
                self._samples["ankle_cuff_z"].append(h[2])
            if _finite(b) and _finite(h):
                dist = math.sqrt((b[0] - h[0]) ** 2 + (b[1] - h[1]) ** 2 + (b[2] - h[2]) ** 2)
                (hand if k < 2 else foot).append(dist)

    def _update_estimate(self, with_reach: bool) -> None:
        """Online: the estimates from the samples so far (the arms only ``with_reach``)."""
        samples = self._samples if with_reach else {**self._samples, "reach": []}
        self._set_estimate(estimate_subject(samples, self._prior_estimate(), self.config))

    def close(self) -> None:
        """Forget the previous pose (a later ``open`` starts afresh)."""
        self._reset_state()

    def process(self, blobs: Blobs3D, hints: np.ndarray | None = None) -> Pose:
        """Fit one frame.

        blobs : :class:`Blobs3D`, ``xyz (6, 3)`` m world, ``conventions.BLOBS`` order
            (NaN = unknown).
        hints : (4, 3) float m world or None: left_wrist, right_wrist, left_ankle,
            right_ankle estimates from the cuffs (NaN rows = none).
        Returns :class:`Pose`: ``dofs (23,)``, ``joints (J, 3)`` m world, ``flags``.
        """
        if self.dims is None:
            raise ValueError("PoseStage.process: call open() first")
        dofs, flags = self.solve(blobs.xyz, hints, frame=blobs.frame)
        return Pose(blobs.frame, blobs.t_us, dofs, self.last_joints(), flags)

    def last_joints(self) -> np.ndarray:
        """World joints (J, 3) m of the last solved frame (``forward_kinematics`` of its
        DOFs, assembled from the solver's own points, which is cheaper)."""
        if self._dofs is None:
            raise ValueError("PoseStage.last_joints: no frame solved yet")
        mid, end, tip = (np.array(p) for p in zip(*self._points, strict=True))
        return ik.assemble_joints(self._R, self._pelvis, float(self._dofs[_NECK]), mid, end, tip, self.dims)

    # -- the work -------------------------------------------------------------------
    # One frame is a few 3-vectors: the per-frame path works in Python floats, which on
    # arrays this small are several times faster than numpy calls (ik.py, "one-frame").
    def solve(
        self, xyz: np.ndarray, hints: np.ndarray | None = None, frame: int | None = None
    ) -> tuple[np.ndarray, tuple[str, ...]]:
        """The DOFs (23,) and flags of one frame, from raw arrays (see :meth:`process`);
        ``frame``: the row of :meth:`calibrate`'s arrays, for its smoothed heading."""
        if self.dims is None:
            raise ValueError("PoseStage.solve: call open() first")
        xyz = np.asarray(xyz, dtype=np.float64)
        if xyz.shape != (len(BLOBS), 3):
            raise ValueError(f"xyz: expected ({len(BLOBS)}, 3), got {xyz.shape}")
        torso = _plan_row(self._torso_plan, frame)
        if torso is not None:
            xyz = xyz.copy()
            xyz[_TORSO] = torso
        if hints is not None:
            hints = np.asarray(hints, dtype=np.float64)
            if hints.shape != (_N_HINTS, 3):
                raise ValueError(f"hints: expected ({_N_HINTS}, 3), got {hints.shape}")
        flags: list[str] = []
        dofs = (self._neutral if self._dofs is None else self._dofs).copy()
        rows = xyz.tolist()
        hint_rows = hints.tolist() if hints is not None else None
        if not self._est_frozen and not self._collect_only:
            self._collect(rows, hint_rows)
            self._est_frames += 1
            n, limit, every = self._est_frames, self._est_limit or self.estimate_frames, self.estimate_every
            if n >= limit or n % every == 0:
                self._update_estimate(with_reach=n >= limit or (self._reach_every > 0 and n % self._reach_every == 0))
            if n >= limit:
                self._est_frozen = True

        self._forward_now = None
        self._shank_now = self._shanks_at(frame if frame is not None else self._pass_frame)
        R, pelvis = self._solve_root(rows, hint_rows, dofs, flags, frame)
        if self._headings is not None:  # calibrate's heading pass: one row per frame
            self._headings.append(np.full(3, np.nan) if self._forward_now is None else self._forward_now)
        self._solve_limbs(xyz, hints, R, pelvis, dofs, flags)
        self._R, self._pelvis = R, pelvis

        self._dofs = dofs
        self.last_flags = tuple(flags)
        return dofs.copy(), self.last_flags

    def _shanks_at(self, frame: int | None) -> list | None:
        """The two measured shank directions (world unit tuples, None where not measured)
        of row ``frame`` of calibrate's ``shanks``, or None."""
        if self._shank_plan is None or frame is None or not 0 <= frame < len(self._shank_plan):
            return None
        rows = self._shank_plan[frame]
        out = [tuple(r[:3].tolist()) if np.all(np.isfinite(r[:3])) else None for r in rows]
        return out if any(o is not None for o in out) else None

    def _solve_root(
        self, rows: list, hint_rows: list | None, dofs: np.ndarray, flags: list[str], frame: int | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fill the root and neck DOFs in ``dofs``; return world_from_body (3, 3) and pelvis (3,).

        rows : the 6 blob rows as lists of floats; hint_rows : the 4 hint rows or None.
        """
        cfg, dims = self.config, self.dims
        torso, head = rows[_TORSO], rows[_HEAD]
        v = (head[0] - torso[0], head[1] - torso[1], head[2] - torso[2])
        length = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        if not (math.isfinite(length) and length > 1e-6):
            if self._dofs is not None:
                flags.append("held:root")
                return self._R, self._pelvis
            # Nothing yet: stand neutrally where the blobs are (or at the origin).
            seen = [r for r in rows if _finite(r)]
            xy = torso[:2] if _finite(torso) else (np.mean(seen, axis=0)[:2] if seen else (0.0, 0.0))
            dofs[:] = standing_dofs(dims, xy=(float(xy[0]), float(xy[1])))
            flags.append("neutral:root")
            return rotation_matrix(dofs[3:6]), dofs[0:3].copy()

        axis = (v[0] / length, v[1] / length, v[2] / length)
        below = self._torso_below_neck(length)
        if self._estimate.torso_below_neck_m is not None:
            below = self._estimate.torso_below_neck_m
        if cfg.neck == "length":
            if self._neck_length is not None and self.neck_memory > 0:
                # Low-pass the distance: near upright the pitch is arccos-sensitive to it.
                smoothed = (self.neck_memory * self._neck_length + length) / (self.neck_memory + 1.0)
            else:
                smoothed = length
            self._neck_length = smoothed
            pitch, beta = ik.neck_from_length(smoothed, dims, cfg.max_neck_pitch, below)
        elif cfg.neck == "lean":
            beta = self._estimate.head_lean_rad or 0.0
            change = _plan_row(self._lean_plan, frame)
            if change is not None:
                beta += float(change[0])
            # The head's offset (hc sin p, b + hc cos p) from the torso blob at the angle beta
            # from the body axis: hc sin(p - beta) = b sin(beta).
            hc = dims.head_center
            pitch = beta + math.asin(min(max(below * math.sin(beta) / hc, -1.0), 1.0))
            pitch = min(max(pitch, -cfg.max_neck_pitch), cfg.max_neck_pitch)
        else:
            pitch = beta = 0.0
        if not self._est_frozen and not self._collect_only and self._x_prev is not None:
            xp = self._x_prev
            hn = math.hypot(xp[0], xp[1])
            if hn > 0.5:
                self._samples["lean"].append(math.atan2((v[0] * xp[0] + v[1] * xp[1]) / hn, v[2]))

        cues, weights = [], []
        lf, rf = rows[_LEFT_FOOT], rows[_RIGHT_FOOT]
        if _finite(lf) and _finite(rf):
            w = cfg.feet_line_weight
            if cfg.feet_line_soft_m is not None:
                f = (lf[0] - rf[0], lf[1] - rf[1], lf[2] - rf[2])
                along_axis = f[0] * axis[0] + f[1] * axis[1] + f[2] * axis[2]
                span = math.sqrt(max(f[0] * f[0] + f[1] * f[1] + f[2] * f[2] - along_axis * along_axis, 0.0))
                w /= 1.0 + (span / cfg.feet_line_soft_m) ** 2
            cues.append(ik.feet_line_forward(lf, rf, axis))
            weights.append(w)
        if hint_rows is not None:
            # the lower foot's height: a foot well above it is in its swing, where it hangs
            # from the ankle and points down and back, not where the body faces
            low = min(lf[2], rf[2]) if _finite(lf) and _finite(rf) else math.nan
            for foot, hint, other in ((lf, hint_rows[2], rf), (rf, hint_rows[3], lf)):
                if _finite(foot) and _finite(hint):
                    toe = (foot[0] - hint[0], foot[1] - hint[1], foot[2] - hint[2])
                    if self._cuff_off(2, foot, hint, other):
                        continue  # the cuff is not where a cuff on this shank would be
                    # A foot pointing along the body axis (toes down in a stride's swing)
                    # says little about the heading: weight by its projection's length.
                    along_axis = toe[0] * axis[0] + toe[1] * axis[1] + toe[2] * axis[2]
                    flat = math.sqrt(max(toe[0] ** 2 + toe[1] ** 2 + toe[2] ** 2 - along_axis**2, 0.0))
                    w = cfg.toe_weight * min(flat / (0.5 * dims.foot), 1.0) ** _TOE_POWER
                    if cfg.toe_lift_m is not None and foot[2] - low > 0:  # NaN low: no test
                        w *= max(1.0 - (foot[2] - low) / cfg.toe_lift_m, 0.0)
                    cues.append(toe)
                    weights.append(w)
        n_current = len(cues)
        if self._x_prev is not None and self.heading_memory > 0:
            cues.append(self._x_prev)
            weights.append(self.heading_memory)
        forward = ik.heading_axis(axis, cues, weights) if cues else None
        if forward is not None and n_current:
            self._forward_now = forward  # this frame's own heading (calibrate's heading pass)
        planned = _plan_row(self._heading_plan, frame)
        if planned is not None:
            smoothed = ik.heading_axis(axis, [planned], [1.0])
            forward = smoothed if smoothed is not None else forward
        if forward is not None and n_current == 0:
            flags.append("held:heading")
        if forward is None:
            ref = self._x_prev if self._x_prev is not None else (1.0, 0.0, 0.0)
            for candidate in (ref, (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
                forward = ik.heading_axis(axis, [candidate], [1.0])
                if forward is not None:
                    break
            flags.append("held:heading" if self._x_prev is not None else "neutral:heading")

        R = ik.root_frame(axis, forward, beta)
        z = R[:, 2].tolist()
        up = dims.neck_height - below  # pelvis → torso blob along the body axis
        pelvis = np.array([torso[0] - up * z[0], torso[1] - up * z[1], torso[2] - up * z[2]])
        rotvec = ik.rotvec_from_matrix(R)
        if self._dofs is not None:
            rotvec = _unwrap_rotvec(rotvec, self._dofs[3:6])
        dofs[0:3] = pelvis
        dofs[3:6] = rotvec
        dofs[_NECK] = pitch
        self._x_prev = tuple(R[:, 0].tolist())
        return R, pelvis

    def _torso_below_neck(self, length: float) -> float:
        """How far below the neck base the torso blob sits (m), estimated from the data.

        The torso blob is the centroid of the visible shirt, not the pelvis-neck midpoint:
        where it lies depends on the clothes (how far the trousers come up, the sleeves).
        When the subject is upright, |head - torso blob| = head_center + below; nodding
        only shortens it. So the upright distance is a high percentile (the 90th) of the
        distances seen so far (the first ``torso_calib_frames`` frames with both blobs:
        ``torso_calib_s``), and ``below`` follows, blended from nh/2 over the first
        ``torso_min_frames`` (``torso_min_s``).
        """
        cfg, dims = self.config, self.dims
        nh = dims.neck_height
        if not cfg.estimate_torso_blob:
            return 0.5 * nh
        if len(self._lengths) < self.torso_calib_frames:
            self._lengths.append(length)
            # Blend in the estimate as evidence accumulates, so that it never jumps.
            upright = float(np.percentile(self._lengths, 90))
            estimate = min(max(upright - dims.head_center, 0.15 * nh), 0.85 * nh)
            w = min(len(self._lengths) / self.torso_min_frames, 1.0)
            self._below = (1.0 - w) * 0.5 * nh + w * estimate
        return self._below

    def _solve_limbs(
        self,
        xyz: np.ndarray,
        hints: np.ndarray | None,
        R: np.ndarray,
        pelvis: np.ndarray,
        dofs: np.ndarray,
        flags: list[str],
    ) -> None:
        """Fill the 16 limb DOFs in ``dofs`` (body frame, so R and pelvis matter)."""
        cfg = self.config
        blobs = ((xyz[_LIMB_BLOBS] - pelvis) @ R).tolist()  # body frame: R^T (x - p)
        R_rows, R_cols = R.tolist(), R.T.tolist()  # world <-> body frame in Python floats
        p = pelvis.tolist()
        hint_rows = ((hints - pelvis) @ R).tolist() if hints is not None else [None] * 4
        previous = dofs[ik.limb_dofs_index].tolist() if self._dofs is not None else None
        for i in range(4):
            blob, hint = blobs[i], hint_rows[i]
            blob_ok = _finite(blob)
            hint_ok = hint is not None and _finite(hint)
            if hint_ok and blob_ok and (
                self._cuff_off(i, blob, hint, blobs[i ^ 1]) or self._cuff_at_other_wrist(i, hint, R_cols, p)
            ):
                # the blob alone serves (e.g. a sleeve ring that caught the shirt's body)
                hint_ok = False
                flags.append(f"hint_rejected:{ik.LIMB_NAMES[i]}")
            name = ik.LIMB_NAMES[i]
            if i >= 2 and not (hint_ok and blob_ok):
                self._foot_age[i - 2] += 1  # frames since the last cuff's foot direction
            if not (blob_ok or hint_ok):
                flags.append(("held:" if self._limb_ok[i] else "neutral:") + name)
                continue
            warm = self._limb_ok[i]
            lower = self._lower[i]
            passes = 2 if hint_ok and blob_ok and i >= 2 and self._hint_offset[i] > 0 else 1
            shank = None  # this leg's measured shank direction, body frame
            if i >= 2 and self._shank_now is not None and self._shank_now[i - 2] is not None:
                shank = tuple(ik._vdot(col, self._shank_now[i - 2]) for col in R_cols)  # R^T u
                lower, passes = ik._vscale(shank, -1.0), 1  # knee -> ankle, for the cuff's offset
            held_foot = None
            if i >= 2 and blob_ok and not hint_ok and self._foot_age[i - 2] <= self.foot_hold_frames:
                w = self._foot_world[i - 2]
                held_foot = tuple(ik._vdot(col, w) for col in R_cols)  # body frame: R^T w
                flags.append(f"foot_held:{name}")
            for _ in range(passes):
                if hint_ok:
                    goal, along, across, target = self._hinted_goal(i, blob if blob_ok else None, hint, lower, shank)
                elif held_foot is not None:
                    goal = ik._vadd(blob, held_foot, -self._tip_blob[i])
                    along, across, target = self._l2[i], 0.0, self._swivel.angle1
                else:
                    goal, along, across, target = blob, self._blob_along[i], self._blob_across[i], self._swivel.angle1
                limb = ik.solve_limb(
                    i,
                    self._root[i],
                    goal,
                    self._l1[i],
                    self._l2[i],
                    along,
                    across,
                    target,
                    flex_prior=previous[i][3] if warm else 0.0,
                    phi_offset=self._phi_offset[i] if warm else 0.0,
                    slope=self._slope[i],
                    max_iter=cfg.max_iter,
                    tol=cfg.tol_rad,
                )
                lower = limb.lower
            if i >= 2 and hint_ok and blob_ok and self.foot_hold_frames > 0:
                d = ik._vadd(blob, limb.end, -1.0)
                n = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
                if n > 1e-6:
                    self._foot_world[i - 2] = tuple(ik._vdot(row, d) / n for row in R_rows)  # world: R d
                    self._foot_age[i - 2] = 0
            if hint_ok and not self._est_frozen and self.config.fit_reach:
                self._samples["reach"].append((i, goal[0], goal[1], goal[2]))
            if shank is not None and hint_ok and not self._est_frozen and self.config.fit_shanks:
                self._samples["shank"].append((i, *goal, *shank))
            lat, lon, sw = limb.lat, limb.lon, limb.swivel
            if previous is not None:
                lat, lon = _unwrap_lat_lon(lat, lon, previous[i][0], previous[i][1])
                sw = _unwrap_to(sw, previous[i][2])
            dofs[ik.limb_dofs_index[i]] = (lat, lon, sw, limb.flex)
            tip = ik._vadd(limb.end, limb.tip_dir, self._l3[i])
            self._points[i] = (limb.mid, limb.end, tip)
            if i < 2:  # the wrist in the world, pelvis + R end, for _cuff_at_other_wrist
                self._wrist_world[i] = tuple(p[k] + ik._vdot(row, limb.end) for k, row in enumerate(R_rows))
            self._lower[i] = limb.lower
            self._phi_offset[i], self._slope[i] = limb.phi_offset, limb.slope
            self._limb_ok[i] = True
            if hint_ok:
                flags.append(("hint:" if blob_ok else "hint_only:") + name)
            if limb.clamped:
                flags.append(f"clamped:{name}")
            if limb.residual > 1e-6:
                flags.append(f"unconverged:{name}")

    def _cuff_off(self, i: int, blob: list, hint: list, other: list) -> bool:
        """Whether limb ``i``'s cuff ``hint`` is not on its limb (``hint_gate_m``): its
        distance from the blob is that far off the expected, or (``leg_hint_other_foot``,
        legs) it lies nearer the other foot's blob ``other`` than its own: the other leg's
        hem, where the feet pass close. Any common frame (distances only)."""
        cfg = self.config
        if cfg.hint_gate_m is None:
            return False
        span = math.sqrt((blob[0] - hint[0]) ** 2 + (blob[1] - hint[1]) ** 2 + (blob[2] - hint[2]) ** 2)
        if abs(span - self._hint_span[i]) > cfg.hint_gate_m:
            return True
        if cfg.leg_hint_other_foot and i >= 2 and _finite(other):
            return math.sqrt((other[0] - hint[0]) ** 2 + (other[1] - hint[1]) ** 2 + (other[2] - hint[2]) ** 2) < span
        return False

    def _cuff_at_other_wrist(self, i: int, hint: list, R_cols: list, pelvis: list) -> bool:
        """Whether arm ``i``'s cuff ``hint`` (body frame) lies within
        ``arm_hint_other_wrist_m`` of the other arm's wrist as last solved (world, moved
        into this frame's body frame: ``R_cols`` are world_from_body's columns, ``pelvis``
        m world): the other sleeve's cuff."""
        cfg = self.config
        other = self._wrist_world[i ^ 1] if i < 2 else None
        if cfg.hint_gate_m is None or cfg.arm_hint_other_wrist_m is None or other is None:
            return False
        rel = (other[0] - pelvis[0], other[1] - pelvis[1], other[2] - pelvis[2])
        o = tuple(ik._vdot(col, rel) for col in R_cols)  # body frame: R^T (w - p)
        d2 = (o[0] - hint[0]) ** 2 + (o[1] - hint[1]) ** 2 + (o[2] - hint[2]) ** 2
        return d2 < cfg.arm_hint_other_wrist_m**2

    def _hinted_goal(self, i: int, blob: list | None, hint: list, lower: tuple, shank: tuple | None = None):
        """Goal, along, across and swivel target of limb ``i`` with a hint (body frame).

        blob : the hand/foot blob or None (unseen: the hint alone is the goal).
        lower : the link-2 direction for the cuff offset (previous frame's or this one's).
        shank : a leg's measured shank direction (ankle → knee, unit) or None.
        """
        offset = self._hint_offset[i]
        if blob is None:
            goal, direction = ik._vadd(hint, lower, offset), None
        else:
            goal, direction = ik.fuse_hint(
                i, blob, hint, lower, 2.0 * self._tip_blob[i], weight=self._hint_weight[i], offset=offset
            )
        target = self._swivel.angle1
        if shank is not None and self.config.shank_swivel_weight > 0:
            target = self._hinted_swivel(i, goal, None, shank)
        elif direction is not None and self._swivel_weight[i] > 0:
            target = self._hinted_swivel(i, goal, direction)
        return goal, self._l2[i], 0.0, target

    def _hinted_swivel(self, i: int, goal: tuple, direction: tuple | None, shank: tuple | None = None):
        """A swivel target pulled towards the swivel the hint measures.

        Arms: the hint's forearm direction u puts the elbow at ``wrist - forearm · u``.
        Legs: the foot direction t lies in the leg plane on the knee's side, so the knee's
        offset from the hip → ankle line is along t made perpendicular to it; a measured
        shank u puts the knee at ``ankle + shank · u`` (``shank_swivel_weight``).
        """
        weight = self._swivel_weight[i]
        if shank is not None:
            knee = ik._vadd(goal, shank, self._l2[i])
            offset, weight = ik._vadd(knee, self._root[i], -1.0), self.config.shank_swivel_weight
        elif i < 2:
            elbow = ik._vadd(goal, direction, -self._l2[i])
            offset = ik._vadd(elbow, self._root[i], -1.0)
        else:
            offset = direction
        model = self._swivel.angle1

        def target(limb: int, d: tuple, e0: tuple, e90: tuple) -> float:
            base = model(limb, d, e0, e90)
            measured = math.atan2(ik._vdot(offset, e90), ik._vdot(offset, e0))
            return base + weight * ik._wrap1(measured - base)

        return target


def _sequence_arrays(xyz, hints) -> tuple[np.ndarray, np.ndarray | None]:
    """A session's blobs (F, 6, 3) and hints (F, 4, 3) or None as float64 arrays,
    checked (ValueError on a wrong shape)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[1:] != (len(BLOBS), 3):
        raise ValueError(f"xyz: expected (F, {len(BLOBS)}, 3), got {xyz.shape}")
    if hints is not None:
        hints = np.asarray(hints, dtype=np.float64)
        if hints.shape != (xyz.shape[0], _N_HINTS, 3):
            raise ValueError(f"hints: expected ({xyz.shape[0]}, {_N_HINTS}, 3), got {hints.shape}")
    return xyz, hints


def _finite(row) -> bool:
    """All three coordinates finite (rows are lists of floats)."""
    return math.isfinite(row[0]) and math.isfinite(row[1]) and math.isfinite(row[2])


#: Fewest samples for an estimate to replace its prior.
_MIN_SAMPLES = 15


def fit_reach_sphere(
    points: np.ndarray,
    centre: np.ndarray,
    radius: float,
    free: tuple[int, ...],
    sigma: np.ndarray,
    *,
    shell: float = 0.03,
    inside_weight: float = 0.02,
    scale: float = 0.02,
    iters: int = 30,
) -> tuple[np.ndarray, float]:
    """Where a limb's root sits and how long the limb is, from where its end has been.

    points : (N, 3) m, the wrist (ankle) positions of the frames, in the frame of the
        root's prior ``centre`` (3,) m. The end lies within L1 + L2 of the root, on that
        sphere when the limb is straight, which real limbs often are (arms hanging, the
        stance leg: the 90th percentile of |end - root| is 0.95-1.0 of L1 + L2 on every
        walk, wave and bow of shared/data; runs 0.8-0.9).
    radius : m, the prior L1 + L2.  free : indices of the centre's coordinates to fit.
    sigma : (len(free) + 1,) m, the prior's standard deviations (centre coords, radius).
    shell : m. Least squares of |end - root| - radius over the ends on the shell: points
        more than ``shell`` inside the current sphere (bent limbs, which say nothing about
        the shell) weigh ``inside_weight``, the others 1 (re-weighted each iteration).
    scale : m, the typical residual, relating the data term to the prior's.
    Returns centre (3,) and radius: a Gauss-Newton MAP fit with the prior as a Gaussian.
    """
    p = np.asarray(points, dtype=np.float64)
    c = np.array(centre, dtype=np.float64)
    idx = list(free)
    x0 = np.array([c[i] for i in idx] + [radius])
    x = x0.copy()
    prior = (scale / np.asarray(sigma, dtype=np.float64)) ** 2
    for _ in range(iters):
        c[idx] = x[:-1]
        d = p - c
        n = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
        res = n - x[-1]
        w = np.where(res > -shell, 1.0, inside_weight)
        jac = np.hstack([-(d / n[:, None])[:, idx], -np.ones((len(p), 1))])
        wsum = w.sum()
        h = (jac * w[:, None]).T @ jac / wsum + np.diag(prior)
        g = (jac * w[:, None]).T @ res / wsum + prior * (x - x0)
        step = np.linalg.solve(h, -g)
        x = x + step
        if np.max(np.abs(step)) < 1e-7:
            break
    c[idx] = x[:-1]
    return c, float(x[-1])


def fit_leg_split(rows: np.ndarray, dims: BodyDims, config: PoseConfig, iters: int = 20) -> tuple[float, float]:
    """Where the hips sit below the head and how long the legs are, from measured shanks.

    rows : (N, 7) ``(limb, ax, ay, az, ux, uy, uz)``: a leg (2 left, 3 right), its ankle
        goal (m) and its measured shank direction (unit, ankle → knee), in the body frame
        relative to the pelvis the samples were solved with (``dims``'s).
    With ``hip(up) = (0, ±hip_half_width, up)`` (the pelvis raised by ``up``) and the legs
    scaled by ``k``, the triangle hip-knee-ankle of sides ``k thigh``, ``k shank`` and
    ``D = |hip(up) - ankle|`` puts the shank at an angle β from the ankle → hip line,
    towards the front (knees bend forwards); the measured shank's angle from that line,
    *signed*, in the plane of the line and the body's forward axis, should match it. (The
    signed angle in that plane, not the knee's distance from the hip: a measured direction's
    noise, lateral or not, lengthens ``|ankle + shank u - hip|`` on average, which read
    as bent knees on straight legs, and its lateral part says nothing of the bend.) A leg
    the model cannot stretch as far as D continues to negative angles, so that the fit
    sees which way to go. Straight legs fix only ``up - (k - 1)(thigh + shank)``, the hip's
    height against the legs' reach, which is what the knees' bend follows; bent knees
    separate the two only to second order (a hip 5 cm higher on legs 6 % longer changes
    the residuals by millimetres), so a change of both together is split by the priors.
    Priors of sd ``config.fit_sigma_m`` on ``up`` and on ``(k - 1)(thigh + shank)``;
    residuals (the angle times the shank: the knee's displacement, m) weigh as in
    :func:`fit_reach_sphere` (the session as one observation of 2 cm), with Huber weights
    beyond 4 cm (a shank measured on the other leg's trousers). (A prior tying the two
    through the measured stature did worse: the ankle's height and the head's above the
    neck are the prior's too, and skeletons differ there.)
    Returns ``(up, k)``, m and a ratio, clamped to ±0.15 neck_height and 0.85-1.15.
    """
    rows = np.asarray(rows, dtype=np.float64)
    ankle, u = rows[:, 1:4].copy(), rows[:, 4:7].copy()
    right = rows[:, 0] == 3
    ankle[right, 1] *= -1.0  # the right leg mirrored onto the left
    u[right, 1] *= -1.0
    l1, l2 = dims.thigh, dims.shank
    l0 = l1 + l2
    hip = np.array([0.0, dims.hip_half_width, 0.0])
    scale, huber = 0.02, 0.04
    # the legs held at their length: a prior a thousand times tighter
    sig = np.array([config.fit_sigma_m, config.fit_sigma_m if config.fit_shank_legs else 1e-3 * config.fit_sigma_m])
    forward = np.array([1.0, 0.0, 0.0])

    def residuals(x):
        up, k = x
        to_hip = hip + np.array([0.0, 0.0, up]) - ankle
        dist = np.maximum(np.linalg.norm(to_hip, axis=1), 1e-9)
        d = to_hip / dist[:, None]
        f = forward - d[:, :1] * d  # the forward axis made perpendicular to the line
        f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-9)
        measured = np.arctan2(np.sum(u * f, axis=1), np.sum(u * d, axis=1))
        a, b = k * l1, k * l2
        c = (b * b + dist * dist - a * a) / (2.0 * b * dist)  # cos of the angle at the ankle
        # arccos, continued past a straight leg (c > 1) as the same square root, negative
        model = np.where(c <= 1.0, np.arccos(np.clip(c, -1.0, 1.0)), -np.sqrt(2.0 * np.maximum(c - 1.0, 0.0)))
        return (measured - model) * l2, np.array([up, (k - 1.0) * l0]) / sig

    x = np.array([0.0, 1.0])
    for _ in range(iters):
        r, p = residuals(x)
        w = np.where(np.abs(r) <= huber, 1.0, huber / np.maximum(np.abs(r), 1e-12))
        jr, jp = np.empty((len(r), 2)), np.empty((2, 2))
        for j, h in enumerate((1e-5, 1e-5)):
            dx = np.zeros(2)
            dx[j] = h
            r1, p1 = residuals(x + dx)
            jr[:, j], jp[:, j] = (r1 - r) / h, (p1 - p) / h
        # data: the weighted mean square over scale²; priors: (x / sigma)² each
        a = (jr * w[:, None]).T @ jr / (w.sum() * scale**2) + jp.T @ jp
        g = (jr * w[:, None]).T @ r / (w.sum() * scale**2) + jp.T @ p
        step = np.linalg.solve(a, -g)
        x = x + step
        if np.max(np.abs(step)) < 1e-7:
            break
    up = min(max(float(x[0]), -0.15 * dims.neck_height), 0.15 * dims.neck_height)
    return up, min(max(float(x[1]), 0.85), 1.15)


def hand_blob_from_reach(reach: np.ndarray, dims: BodyDims) -> float | None:
    """The wrist → hand blob distance (m): the hand's length (``dims.hand``, wrist to
    fingertips: among the steadiest proportions, about ±5 % between adults) less the
    median of how far the skin reaches beyond the blob (m, any shape, NaN = not measured;
    both hands pooled: the model is symmetric), clamped to 0.1-0.7 of the hand; None with
    fewer than 15 measurements."""
    reach = np.asarray(reach, dtype=np.float64).reshape(-1)
    reach = reach[np.isfinite(reach)]
    if reach.size < _MIN_SAMPLES:
        return None
    return min(max(dims.hand - float(np.median(reach)), 0.1 * dims.hand), 0.7 * dims.hand)


def _stature(dims: BodyDims) -> float:
    """The standing height of ``dims``: the head centre's standing height over its ratio
    to the stature (H for ``BodyDims.from_height(H)``, within 1 % for its other ratios)."""
    return (dims.ankle_height + dims.shank + dims.thigh + dims.neck_height + dims.head_center) / ik._standing_head_ratio()


def shoulder_breadth_samples(slices: np.ndarray, wrist_z: np.ndarray, prior: BodyDims, config: PoseConfig) -> np.ndarray:
    """Samples (N,) m of the shoulders' half breadth from shoulder-level silhouette widths.

    slices : (F, V, 4) rows ``(ex, ey, width_m, z_m)`` (stages/shoulder_slice.py), NaN
        where not measured.  wrist_z : (F, 2) m, the wrists' heights (NaN = unknown).
    The cross-section at the slice is modelled as an ellipse: half width A across the body
    (to the silhouette's outer edge), half depth B. Seen along a direction at angle θ to
    its lateral axis it spans 2 sqrt(A² cos²θ + B² sin²θ), so two views whose image rows
    are perpendicular give h1² + h2² = A² + B² (h the half widths), whatever the body's
    heading (which the IK's pass over the session need not have right: feet crossing a
    stride turn it by tens of degrees). A sample is A less the silhouette's reach beyond
    the joint (``config.slice_edge``), for each such pair of views (rows within 15 degrees
    of perpendicular) of each frame whose two wrists hang ``config.slice_hang_m`` below the
    slice (raised arms widen it). B = ``config.chest_depth`` / 2 and the reach are times
    the stature of ``prior``.

    Why an ellipse: the studio's subject (the Bandai walks, all four camera layouts of
    ``bench/accuracy.py``) spans 36 cm front on, 22 side on and 31 at 45° (median widths
    by the angle between the image rows and the true shoulder line), as an ellipse of those
    axes does (30.6). The "stadium" used before (the shoulder line thickened by B, spanning
    2 (L |cos θ| + B)) predicts 32.4 at 45°, so the breadth it gave depended on where the
    cameras stand: its half breadth was 1 cm over the truth with cameras at the room's
    corners (``--seed 0``), 2 cm over with cameras facing the walls (``--seed 1``).
    """
    slices = np.asarray(slices, dtype=np.float64)
    stature = _stature(prior)
    depth = 0.5 * config.chest_depth * stature
    edge = config.slice_edge * stature
    top = np.max(np.asarray(wrist_z, dtype=np.float64), axis=1)
    out = []
    n_views = slices.shape[1]
    for i in range(n_views):
        for j in range(i + 1, n_views):
            a, b = slices[:, i], slices[:, j]
            across = np.abs(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])
            ok = np.isfinite(a[:, 2]) & np.isfinite(b[:, 2]) & (across <= math.sin(math.radians(15)))
            ok &= top <= a[:, 3] - config.slice_hang_m  # NaN wrists: False
            sum_sq = (0.5 * a[ok, 2]) ** 2 + (0.5 * b[ok, 2]) ** 2
            out.append(np.sqrt(np.maximum(sum_sq - depth * depth, 0.0)) - edge)
    return np.concatenate(out) if out else np.empty(0)


def fit_shoulder_breadth(samples: np.ndarray, prior: BodyDims, config: PoseConfig) -> float | None:
    """The shoulders' half breadth (m): the median of :func:`shoulder_breadth_samples`
    (a hand or elbow that widens a row moves the median little), clamped to 0.5-1.5 x the
    prior's; None with fewer than ``config.slice_min_rows`` samples."""
    samples = np.asarray(samples, dtype=np.float64)
    samples = samples[np.isfinite(samples)]
    if samples.size < config.slice_min_rows:
        return None
    half = float(np.median(samples))
    return min(max(half, 0.5 * prior.shoulder_half_width), 1.5 * prior.shoulder_half_width)


def estimate_subject(samples: dict[str, list], prior: SubjectEstimate, config: PoseConfig) -> SubjectEstimate:
    """The subject's blob/cuff geometry, head lean and arm dimensions from per-frame samples.

    samples : what :class:`PoseStage` collects per frame: ``"hand"`` the distances
        |hand blob - wrist cuff| (m) of both arms, ``"foot"`` |foot blob - ankle cuff| of
        both legs (left and right pooled: the model is symmetric), ``"lean"`` the forward
        lean (rad) of head blob - torso blob from the world vertical, ``"reach"`` rows
        (limb, x, y, z) of the wrist/ankle goals, m body frame relative to the pelvis.
    prior : the estimate without data (:meth:`SubjectEstimate.from_prior`); its dims are
        the prior of the fit.
    Returns a :class:`SubjectEstimate`; a quantity with fewer than 15 samples keeps its
    prior.

    * Cuff offsets (unless fixed in the config). The cuff lies on the forearm behind the
      wrist and the hand blob beyond it, so median |hand - cuff| = hand_blob_m + offset,
      with ``hand_blob_m`` the prior's (hand/2) or the one measured from the hands'
      reach (``hand_blob_from_reach``): offset = median |hand - cuff| - hand_blob_m.
      The ankle cuff: with ``leg_offset_from_floor``, its height on planted feet (the
      10th percentile of ``ankle_cuff_z``, the cuffs' heights above the floor) less the
      ankle's; otherwise the wrist's offset (the same ring, so the same metres at the
      same camera distance; but hems and sleeves are cut apart).
    * Foot blob: with the cuff ``offset`` up the shank and the blob at a right angle to
      it, |foot - cuff|² = foot_blob² + offset².
    * Head lean ``β0`` (``neck="lean"``): the body axis is head - torso tilted back by β0,
      the head's forward offset from the trunk (a forward head, a shirt centroid off the
      spine). Over a session the trunk is on average upright (median trunk lean on the
      walks, waves and gestures of shared/data -2° to +4°): β0 = median forward lean of
      head - torso from the vertical - ``config.trunk_lean_rad``.
    * Arms (``config.fit_reach``): :func:`fit_reach_sphere` of the wrist goals about the
      shoulder, fitting the shoulders' breadth and height and the arm's length
      (upper arm + forearm, split in the prior's ratio), prior sd ``config.fit_sigma_m``.
    """
    d = prior.dims
    hand = np.asarray(samples.get("hand", ()), dtype=np.float64)
    foot = np.asarray(samples.get("foot", ()), dtype=np.float64)
    arm_off, leg_off = prior.arm_hint_offset_m, prior.leg_hint_offset_m
    if config.arm_hint_offset_m is None and hand.size >= _MIN_SAMPLES:
        arm_off = min(max(float(np.median(hand)) - prior.hand_blob_m, 0.0), 0.5 * d.forearm)
    cuff_z = np.asarray(samples.get("ankle_cuff_z", ()), dtype=np.float64)
    if config.leg_hint_offset_m is None and config.leg_offset_from_floor and cuff_z.size >= _MIN_SAMPLES:
        leg_off = min(max(float(np.percentile(cuff_z, 10)) - d.ankle_height, 0.0), 0.5 * d.shank)
    elif config.leg_hint_offset_m is None:
        leg_off = arm_off
    foot_blob = prior.foot_blob_m
    if foot.size >= _MIN_SAMPLES:
        f2 = float(np.median(foot)) ** 2 - leg_off**2
        foot_blob = min(max(math.sqrt(max(f2, 0.0)), 0.25 * d.foot), d.foot)
    lean = np.asarray(samples.get("lean", ()), dtype=np.float64)
    head_lean = prior.head_lean_rad
    if lean.size >= _MIN_SAMPLES:
        head_lean = float(np.median(lean)) - config.trunk_lean_rad
    reach = np.asarray(samples.get("reach", ()), dtype=np.float64).reshape(-1, 4)
    arms = reach[reach[:, 0] < 2]
    measured = prior.shoulder_half_width_m  # from the images, when calibrate had slices
    dims = d if measured is None else dataclasses.replace(d, shoulder_half_width=measured)
    if config.fit_reach and len(arms) >= 2 * _MIN_SAMPLES:
        pts = arms[:, 1:].copy()
        pts[arms[:, 0] == 1, 1] *= -1.0  # the right arm mirrored onto the left
        arm0 = d.upper_arm + d.forearm
        s = config.fit_sigma_m
        # a measured breadth is kept: the reach then fits the shoulders' height and the arm
        free = (1, 2) if measured is None else (2,)
        c, arm = fit_reach_sphere(
            pts, np.array([0.0, dims.shoulder_half_width, d.shoulder_height]), arm0, free, np.full(len(free) + 1, s)
        )
        # the reach is the arm at its straightest usual flexion, a little short of its length
        a, b, cos_f = d.upper_arm, d.forearm, math.cos(config.arm_reach_flexion_rad)
        arm *= (a + b) / math.sqrt(a * a + b * b + 2.0 * a * b * cos_f)
        k = min(max(arm / arm0, 0.7), 1.3)
        dims = dataclasses.replace(
            d,
            upper_arm=d.upper_arm * k,
            forearm=d.forearm * k,
            shoulder_half_width=min(max(float(c[1]), 0.3 * d.shoulder_half_width), 2.0 * d.shoulder_half_width),
            shoulder_height=min(max(float(c[2]), 0.5 * d.neck_height), 1.3 * d.neck_height),
        )
    if config.arm_half_span_m is not None:
        # a T-pose's span is breadth + arm: what the measured breadth leaves is the arm
        k = min(max((config.arm_half_span_m - dims.shoulder_half_width) / (d.upper_arm + d.forearm), 0.7), 1.3)
        dims = dataclasses.replace(dims, upper_arm=d.upper_arm * k, forearm=d.forearm * k)
    legs = reach[reach[:, 0] >= 2]
    if config.fit_legs and len(legs) >= 2 * _MIN_SAMPLES:
        pts = legs[:, 1:].copy()
        pts[legs[:, 0] == 3, 1] *= -1.0  # the right leg mirrored onto the left
        leg0 = d.thigh + d.shank
        s = config.fit_sigma_m
        # the hips' height (body z, i.e. how far below the head the pelvis sits) and the
        # leg's length; the hips' breadth stays the prior's
        c, leg = fit_reach_sphere(pts, np.array([0.0, d.hip_half_width, 0.0]), leg0, (2,), np.full(2, s))
        k = min(max(leg / leg0, 0.8), 1.2)
        up = min(max(float(c[2]), -0.15 * d.neck_height), 0.15 * d.neck_height)
        dims = dataclasses.replace(
            dims, thigh=d.thigh * k, shank=d.shank * k, neck_height=d.neck_height - up,
            shoulder_height=dims.shoulder_height - up,
        )
    shanks = np.asarray(samples.get("shank", ()), dtype=np.float64).reshape(-1, 7)
    if config.fit_shanks and len(shanks) >= 2 * _MIN_SAMPLES:
        up, k = fit_leg_split(shanks, d, config)
        dims = dataclasses.replace(
            dims, thigh=d.thigh * k, shank=d.shank * k, neck_height=dims.neck_height - up,
            shoulder_height=dims.shoulder_height - up,
        )
    n = int(max(hand.size, foot.size, lean.size) // 2)
    return SubjectEstimate(
        dims, prior.hand_blob_m, foot_blob, arm_off, leg_off, prior.torso_below_neck_m, head_lean, n, measured
    )


#: Contiguous blocks of a session's samples in :func:`estimate_spread`'s jackknife.
JACKKNIFE_BLOCKS = 5


def _jackknife(values, fit, blocks: int = JACKKNIFE_BLOCKS) -> float:
    """The jackknife standard error of ``fit(values)`` (values in frame order): refitted
    with each of ``blocks`` contiguous blocks left out. NaN with too few values."""
    values = np.asarray(values)
    n = len(values)
    if n < blocks:
        return math.nan
    reps = np.array([fit(np.concatenate([values[: n * b // blocks], values[n * (b + 1) // blocks:]]))
                     for b in range(blocks)], dtype=np.float64)
    return float(math.sqrt((blocks - 1) / blocks * np.sum((reps - reps.mean()) ** 2)))


def estimate_spread(samples: dict[str, list], prior: SubjectEstimate, config: PoseConfig,
                    blocks: int = JACKKNIFE_BLOCKS) -> dict[str, float]:
    """How sure :func:`estimate_subject`'s answer is: the jackknife standard error of each
    of its quantities over ``blocks`` contiguous blocks of every sample list (the samples
    are in frame order, so a block is a stretch of the session: a quantity that only one
    stretch measures, or that drifts, shows a large spread). Returns {BodyDims field:
    m, "foot_blob_m": m, "arm_hint_offset_m": m, "head_lean_rad": rad}; a quantity the
    samples do not measure (its prior's) has a spread of 0."""
    def drop(b: int) -> dict[str, list]:
        out = {}
        for k, v in samples.items():
            n = len(v)
            out[k] = list(v[: n * b // blocks]) + list(v[n * (b + 1) // blocks:])
        return out

    reps = [estimate_subject(drop(b), prior, config) for b in range(blocks)]

    def se(vals) -> float:
        vals = np.array(vals, dtype=np.float64)
        if np.all(vals == vals[0]):
            return 0.0  # not measured (the prior's), or measured the same from every block
        return float(math.sqrt((blocks - 1) / blocks * np.sum((vals - vals.mean()) ** 2)))

    out = {f.name: se([getattr(r.dims, f.name) for r in reps]) for f in dataclasses.fields(BodyDims)}
    out["foot_blob_m"] = se([r.foot_blob_m for r in reps])
    out["arm_hint_offset_m"] = se([r.arm_hint_offset_m for r in reps])
    out["head_lean_rad"] = se([r.head_lean_rad or 0.0 for r in reps])
    return out


def _plan_row(plan: np.ndarray | None, frame: int | None) -> np.ndarray | None:
    """Row ``frame`` of one of :meth:`PoseStage.calibrate`'s per-frame plans (smoothed
    headings, torso blobs, head-lean changes), or None: no plan, no frame index, outside it, or NaN there."""
    if plan is None or frame is None or not 0 <= frame < len(plan):
        return None
    row = plan[frame]
    return row if math.isfinite(row[0]) else None


def smooth_directions(directions: np.ndarray, sigma_frames: float, min_support: float = 0.1) -> np.ndarray:
    """Unit directions (F, 3) averaged over time by a centred Gaussian (``sigma_frames``).

    NaN rows (no direction that frame) are left out of the average (a normalised
    convolution); a frame whose window holds less than ``min_support`` of a full window's
    weight is NaN. Returns (F, 3) unit vectors or NaN rows.
    """
    from scipy.ndimage import gaussian_filter1d  # noqa: PLC0415

    x = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    ok = np.all(np.isfinite(x), axis=1)
    if not ok.any():
        return np.full_like(x, np.nan)
    total = gaussian_filter1d(np.where(ok[:, None], x, 0.0), sigma_frames, axis=0, mode="nearest")
    support = gaussian_filter1d(ok.astype(np.float64), sigma_frames, mode="nearest")
    norm = np.linalg.norm(total, axis=1)
    good = (support >= min_support) & (norm > 1e-9 * np.maximum(support, 1e-300))
    out = np.full_like(x, np.nan)
    out[good] = total[good] / norm[good, None]
    return out


def head_lean_plan(
    xyz: np.ndarray, headings: np.ndarray, axes: np.ndarray, window: int, deadband_rad: float
) -> np.ndarray:
    """Per-frame changes (F,) rad of the head's forward lean from the trunk
    (``PoseStage.lean_window_frames``: ``lean_window_s`` at the session's fps): what
    :meth:`PoseStage.calibrate` adds to β0 on each frame.

    xyz : (F, 6, 3) m world blobs (the torso blob as calibrate smoothed it).
    headings : (F, 3) each frame's forward direction (calibrate's smoothed headings).
    axes : (F, 3) unit trunk axes from the shirt's silhouette
        (:func:`blobmocap.stages.trunk_axis.trunk_axis`), NaN rows where not measured.
    The head's lean against the trunk is the forward lean of head - torso blob less that
    of the trunk axis. Its running median over ``window`` frames each side (at least 5
    measured), less its median over the session, is how far the head leans more or less
    than on average; that change, shrunk towards 0 by ``deadband_rad`` (the silhouette's
    axis moves several degrees with the arms), is the result. The session's average
    stays the β0 that assumes the trunk upright on average: the axis's absolute value,
    biased by the arms, is never used. All zeros with fewer than 10 measured frames.
    """
    F = xyz.shape[0]
    out = np.zeros(F)
    v = xyz[:, _HEAD] - xyz[:, _TORSO]
    h = np.array(headings, dtype=np.float64)
    h[:, 2] = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        h /= np.linalg.norm(h, axis=1, keepdims=True)
    head = np.arctan2((v * h).sum(axis=1), v[:, 2])
    trunk = np.arctan2((axes * h).sum(axis=1), axes[:, 2])
    offset = head - trunk
    ok = np.isfinite(offset)
    if ok.sum() < 10:
        return out
    base = float(np.median(offset[ok]))
    for f in range(F):
        near = offset[max(0, f - window) : f + window + 1]
        near = near[np.isfinite(near)]
        if near.size < 5:
            continue
        change = float(np.median(near)) - base
        out[f] = math.copysign(max(abs(change) - deadband_rad, 0.0), change)
    return out


def smooth_torso_direction(xyz: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Torso blobs (F, 3) on the smoothed direction from the head blob (``sigma_frames``:
    ``axis_smooth_s`` x fps).

    xyz : (F, 6, 3) m world blobs. The unit direction head -> torso of each frame with
    both blobs is averaged over time (:func:`smooth_directions`) and the torso blob put at
    its own distance from the head along the average. NaN rows where a frame has no torso
    or head blob (or no average).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    v = xyz[:, _TORSO] - xyz[:, _HEAD]
    length = np.linalg.norm(v, axis=1)
    ok = np.all(np.isfinite(v), axis=1) & (length > 1e-6)
    unit = np.full_like(v, np.nan)
    unit[ok] = v[ok] / length[ok, None]
    out = np.full_like(v, np.nan)
    smoothed = smooth_directions(unit, sigma_frames)
    good = ok & np.all(np.isfinite(smoothed), axis=1)
    out[good] = xyz[good, _HEAD] + smoothed[good] * length[good, None]
    return out


def solve_sequence(
    xyz: np.ndarray,
    hints: np.ndarray | None,
    dims: BodyDims,
    config: PoseConfig | None = None,
    *,
    fps: float = 30.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Offline IK of a whole sequence (one :class:`PoseStage` run frame by frame).

    xyz : (F, 6, 3) float m world, ``conventions.BLOBS`` order, NaN = unknown.
    hints : (F, 4, 3) float m world or None (wrist/ankle hints, see :meth:`PoseStage.process`).
    fps : the sequence's frame rate (the config's durations are counted in its frames).
    Returns dofs (F, 23) float64 (``conventions.DOFS`` order) and joints (F, J, 3) m world.
    """
    xyz, hints = _sequence_arrays(xyz, hints)
    stage = PoseStage().open(dims, config, fps=fps)
    dofs = np.empty((xyz.shape[0], len(DOFS)))
    for i in range(xyz.shape[0]):
        dofs[i], _ = stage.solve(xyz[i], None if hints is None else hints[i])
    stage.close()
    return dofs, ik.pose_joints(dofs, dims)
