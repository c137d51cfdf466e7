"""The pose stage: six 3-D blobs → the 23-DOF body pose by analytic IK (METHOD.md §5).

Per frame (the maths is in :mod:`blobmocap.body.ik`, whose docstring has the geometry):

1. *Root* (§5.3). Body axis ∥ head blob - torso blob, tilted back by the lean that the
   neck pitch adds (``neck="length"``: the pitch comes from the blobs' distance, nods
   taken forward; ``neck="axis"``: the seed's pitch 0). Heading (pan, eq. 6): a weighted
   mean of forward cues perpendicular to the body axis: the feet line's normal with the
   left foot on the left (``feet_line_weight``, optionally down-weighted when the feet
   are far apart, as in a stride, where the feet line runs *along* the heading:
   ``feet_line_soft_m``), each foot's ``foot blob - ankle hint`` direction (feet point
   forward, ``toe_weight``) and the previous frame's heading (``heading_memory``, a
   low-pass). Pelvis = torso blob - neck_height/2 along the axis.
2. *Goals*. Without hints a limb reaches for its blob, which is rigid with link 2 (the
   hand blob half a hand beyond the wrist on the forearm's axis; the foot blob half a foot
   off the ankle at a right angle to the shank), solved exactly by
   :func:`~blobmocap.body.ik.solve_limbs`. With a wrist/ankle hint the goal is the wrist
   /ankle itself, fused from hint and blob by :func:`~blobmocap.body.ik.fuse_hints`
   (``hint_weight`` is the hint's share, the cuff's distance up the forearm/shank is
   ``arm_hint_offset_m``/``leg_hint_offset_m``; the leg's uses the previous frame's shank
   direction). A hint alone (blob unseen) is used as the goal.
3. *Limbs*. Swivel = the :class:`~blobmocap.body.ik.SwivelModel`'s characteristic
   angle; with hints it can be pulled towards the swivel the hint measures (the forearm
   direction fixes the elbow, the foot direction the knee's plane), by
   ``hint_swivel_weight``. Flexion from the law of cosines, goals clamped onto the
   reachable shell.
4. *Continuity*. The analytic solution is unique given swivel and heading, so continuity
   comes from theirs: angles are unwrapped to the previous frame's (lat/lon also across
   the pole, (lat, lon) ≡ (π - lat, lon + π)); the rotation vector to the nearest
   equivalent; where the foot blob leaves two solutions (a nearly straight leg) the one
   with the flexion nearest the previous frame's wins; the search starts from the
   previous frame's solution.
5. *Missing data*. A limb with no goal (blob and hint NaN) holds its previous DOFs
   (body frame: it moves with the root); no torso or head blob holds the root and neck;
   before any data a neutral standing pose stands in. ``Pose.flags`` says what was held:
   ``held:root``, ``held:heading``, ``held:<limb>``, ``neutral:<what>``,
   ``clamped:<limb>``, ``hint:<limb>``, ``hint_only:<limb>``, ``unconverged:<limb>``.

Joints are computed from the DOFs by :func:`~blobmocap.body.ik.pose_joints`, the same
maths as ``model.forward_kinematics`` (tested equal) at a tenth of the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from blobmocap.body import ik
from blobmocap.body.model import BodyDims, rotation_matrix, standing_dofs
from blobmocap.conventions import BLOB_INDEX, BLOBS, DOFS
from blobmocap.types import Blobs3D, Pose

__all__ = ["PoseConfig", "PoseStage", "solve_sequence"]

_LEFT_FOOT, _RIGHT_FOOT = BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]
_TORSO, _HEAD = BLOB_INDEX["torso"], BLOB_INDEX["head"]
_LIMB_BLOBS = np.array([BLOB_INDEX[b] for b in ("left_hand", "right_hand", "left_foot", "right_foot")])
_N_HINTS = 4  # left_wrist, right_wrist, left_ankle, right_ankle (conventions.LIMBS order)
_LAT, _LON, _SWIVEL, _FLEX = (ik.limb_dofs_index[:, k] for k in range(4))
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
    neck : "length" (default; pitch from the head-torso distance, [our choice]) or
        "axis" (pitch 0, body axis exactly ∥ head - torso, the seed's).
    max_neck_pitch : rad, the largest pitch "length" reports.
    feet_line_weight : weight of the eq. 6 feet-line cue of the heading.
    feet_line_soft_m : m or None. When set, the feet-line weight is divided by
        ``1 + (|feet line| / feet_line_soft_m)²``: a long feet line is a stride, whose
        line runs along the heading rather than across it.
    toe_weight : weight of each foot's ``foot blob - ankle hint`` direction (hints only),
        scaled by ``min(1, projected length / (foot/2))²`` so that a foot pointing along
        the body axis (toes down) counts little.
    heading_memory : weight of the previous frame's heading (0 = none).

    The heading defaults were chosen on the held-out real clips of
    ``bench/characteristic_angle.py`` (blobs from real joints): eq. 6 alone (soft None,
    memory 0) has median heading errors of 70-90° on walks and runs, where the feet line
    runs along the heading mid-stride; soft 0.3 m + memory 3 brings the mean over clips
    from 32° to 11° (MPJPE 6.6 → 4.6 cm); with exact hints the toe cues (weight 3) give 4.5°
    (MPJPE 2.3 cm).
    hint_weight : in [0, 1], the hint's share of a fused wrist/ankle.
    hint_swivel_weight : in [0, 1], how far the swivel is pulled from the model's towards
        the one the hint measures (0 = the model's, the seed's characteristic angle).
    arm_hint_offset_m, leg_hint_offset_m : m >= 0, how far up the forearm/shank the cuff
        hint lies from the wrist/ankle joint.
    max_iter, tol_rad : the limb solver's secant search (rad).
    """

    height_m: float | None = None
    swivel: ik.SwivelModel | str = "fitted"
    neck: Literal["length", "axis"] = "length"
    max_neck_pitch: float = 1.0
    feet_line_weight: float = 1.0
    feet_line_soft_m: float | None = 0.3
    toe_weight: float = 3.0
    heading_memory: float = 3.0
    hint_weight: float = 0.5
    hint_swivel_weight: float = 0.0
    arm_hint_offset_m: float = 0.0
    leg_hint_offset_m: float = 0.0
    max_iter: int = 8
    tol_rad: float = 1e-9

    def __post_init__(self) -> None:
        if self.height_m is not None and not (math.isfinite(self.height_m) and self.height_m > 0):
            raise ValueError(f"PoseConfig.height_m: expected None or a height > 0 m, got {self.height_m!r}")
        if not isinstance(self.swivel, ik.SwivelModel) and self.swivel not in ("fitted", "constant", "zero"):
            raise ValueError(
                f"PoseConfig.swivel: expected a SwivelModel or 'fitted'/'constant'/'zero', got {self.swivel!r}"
            )
        if self.neck not in ("length", "axis"):
            raise ValueError(f"PoseConfig.neck: expected 'length' or 'axis', got {self.neck!r}")
        for name in (
            "max_neck_pitch",
            "feet_line_weight",
            "toe_weight",
            "heading_memory",
            "arm_hint_offset_m",
            "leg_hint_offset_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"PoseConfig.{name}: expected a finite number >= 0, got {value!r}")
        for name in ("hint_weight", "hint_swivel_weight"):
            value = getattr(self, name)
            if not (0.0 <= value <= 1.0):
                raise ValueError(f"PoseConfig.{name}: expected a number in [0, 1], got {value!r}")
        if self.feet_line_soft_m is not None and not (self.feet_line_soft_m > 0):
            raise ValueError(f"PoseConfig.feet_line_soft_m: expected None or > 0 m, got {self.feet_line_soft_m!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 0:
            raise ValueError(f"PoseConfig.max_iter: expected an int >= 0, got {self.max_iter!r}")
        if not (self.tol_rad > 0):
            raise ValueError(f"PoseConfig.tol_rad: expected > 0, got {self.tol_rad!r}")

    def swivel_model(self) -> ik.SwivelModel:
        """The :class:`SwivelModel` this config names."""
        return self.swivel if isinstance(self.swivel, ik.SwivelModel) else ik.SwivelModel.default(self.swivel)


def _unwrap_to(angle: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The representative of ``angle`` (mod 2π) nearest ``previous``."""
    return previous + ik.wrap(angle - previous)


def _unwrap_lat_lon(lat: np.ndarray, lon: np.ndarray, lat0: np.ndarray, lon0: np.ndarray):
    """(lat, lon) or its twin (π - lat, lon + π), each mod 2π, whichever is nearer (lat0, lon0)."""
    a_lat, a_lon = _unwrap_to(lat, lat0), _unwrap_to(lon, lon0)
    b_lat, b_lon = _unwrap_to(math.pi - lat, lat0), _unwrap_to(lon + math.pi, lon0)
    use_b = (b_lat - lat0) ** 2 + (b_lon - lon0) ** 2 < (a_lat - lat0) ** 2 + (a_lon - lon0) ** 2
    return np.where(use_b, b_lat, a_lat), np.where(use_b, b_lon, a_lon)


def _unwrap_rotvec(v: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """The rotation vector equivalent to ``v`` (angle + 2πk about the same axis) nearest ``previous``."""
    angle = math.sqrt(float(v @ v))
    if angle < 1e-9:
        axis = previous / max(math.sqrt(float(previous @ previous)), 1e-12)
    else:
        axis = v / angle
    k = round((float(axis @ previous) - angle) / _TWO_PI)
    return axis * (angle + _TWO_PI * k) if angle >= 1e-9 or k != 0 else v


class PoseStage:
    """The IK stage: :class:`Blobs3D` (+ optional wrist/ankle hints) → :class:`Pose`.

    Use ``stage = PoseStage().open(dims, config)``, then ``stage.process(blobs, hints)``
    per frame in time order, then ``stage.close()``. Single-threaded; keeps the previous
    frame's pose for continuity and holding. ``last_flags`` repeats the last pose's flags.
    """

    def __init__(self) -> None:
        self.config = PoseConfig()
        self.dims: BodyDims | None = None
        self._swivel = ik.SwivelModel()
        self._reset_state()

    def _reset_state(self) -> None:
        self._dofs: np.ndarray | None = None  # (23,) previous output
        self._x_prev: np.ndarray | None = None  # (3,) previous body x axis, world
        self._limb_ok = np.zeros(4, dtype=bool)  # limbs solved at least once
        self._lower = np.tile([0.0, 0.0, -1.0], (4, 1))  # (4, 3) previous link-2 dirs, body
        self._phi_offset = np.zeros(4)
        self._slope = np.full(4, -1.0)
        self._R = np.eye(3)  # previous world_from_body
        self._pelvis = np.zeros(3)  # previous pelvis, m world
        self._points = self._neutral_points.copy() if self.dims is not None else np.zeros((3, 4, 3))
        self.last_flags: tuple[str, ...] = ()

    # -- stage contract ---------------------------------------------------------
    def open(self, dims: BodyDims | None = None, config: PoseConfig | None = None) -> PoseStage:
        """Take the subject's dimensions (or None: ``config.height_m`` must then be set)
        and the config. Returns ``self``."""
        config = PoseConfig() if config is None else config
        if not isinstance(config, PoseConfig):
            raise ValueError(f"PoseStage.open: config expected a PoseConfig, got {type(config).__name__}")
        if dims is None:
            if config.height_m is None:
                raise ValueError("PoseStage.open: expected BodyDims or PoseConfig.height_m, got neither")
            dims = BodyDims.from_height(config.height_m)
        if not isinstance(dims, BodyDims):
            raise ValueError(f"PoseStage.open: dims expected BodyDims, got {type(dims).__name__}")
        self.config, self.dims = config, dims
        self._swivel = config.swivel_model()
        c = ik.limb_constants(dims)
        self._root, self._l1, self._l2, self._l3 = c["root"], c["l1"], c["l2"], c["l3"]
        is_arm = c["is_arm"]
        # Blob goals: hand blob on the forearm axis, foot blob at a right angle (ik docstring).
        self._blob_along = np.where(is_arm, self._l2 + 0.5 * self._l3, self._l2)
        self._blob_across = np.where(is_arm, 0.0, 0.5 * self._l3)
        self._is_arm = is_arm
        self._neutral = standing_dofs(dims)
        q = self._neutral[ik.limb_dofs_index]
        # (mid, end, tip) of the neutral limbs, (3, 4, 3) m body frame, for limbs never seen.
        self._neutral_points = np.stack(ik.limb_points(q[:, 0], q[:, 1], q[:, 2], q[:, 3], self._root, self._l1, self._l2, self._l3))
        self._reset_state()
        return self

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
        dofs, flags = self.solve(blobs.xyz, hints)
        return Pose(blobs.frame, blobs.t_us, dofs, self.last_joints(), flags)

    def last_joints(self) -> np.ndarray:
        """World joints (J, 3) m of the last solved frame (``forward_kinematics`` of its
        DOFs, assembled from the solver's own points, which is cheaper)."""
        if self._dofs is None:
            raise ValueError("PoseStage.last_joints: no frame solved yet")
        mid, end, tip = self._points
        return ik.assemble_joints(self._R, self._pelvis, float(self._dofs[_NECK]), mid, end, tip, self.dims)

    # -- the work -------------------------------------------------------------------
    def solve(self, xyz: np.ndarray, hints: np.ndarray | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
        """The DOFs (23,) and flags of one frame, from raw arrays (see :meth:`process`)."""
        if self.dims is None:
            raise ValueError("PoseStage.solve: call open() first")
        xyz = np.asarray(xyz, dtype=np.float64)
        if xyz.shape != (len(BLOBS), 3):
            raise ValueError(f"xyz: expected ({len(BLOBS)}, 3), got {xyz.shape}")
        if hints is not None:
            hints = np.asarray(hints, dtype=np.float64)
            if hints.shape != (_N_HINTS, 3):
                raise ValueError(f"hints: expected ({_N_HINTS}, 3), got {hints.shape}")
        flags: list[str] = []
        prev = self._dofs
        dofs = (self._neutral if prev is None else prev).copy()

        R, pelvis = self._solve_root(xyz, hints, dofs, flags)
        self._solve_limbs(xyz, hints, R, pelvis, dofs, flags)
        self._R, self._pelvis = R, pelvis

        self._dofs = dofs
        self.last_flags = tuple(flags)
        return dofs.copy(), self.last_flags

    def _solve_root(
        self, xyz: np.ndarray, hints: np.ndarray | None, dofs: np.ndarray, flags: list[str]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Fill the root and neck DOFs in ``dofs``; return world_from_body (3, 3) and pelvis (3,)."""
        cfg, dims = self.config, self.dims
        torso, head = xyz[_TORSO], xyz[_HEAD]
        v = head - torso
        length = math.sqrt(float(v @ v)) if np.all(np.isfinite(v)) else 0.0
        if length < 1e-6:
            if self._dofs is None:
                # Nothing yet: stand neutrally where the blobs are (or at the origin).
                seen = xyz[np.all(np.isfinite(xyz), axis=1)]
                if np.all(np.isfinite(torso)):
                    xy = torso[:2]
                elif len(seen):
                    xy = seen[:, :2].mean(axis=0)
                else:
                    xy = np.zeros(2)
                dofs[:] = standing_dofs(dims, xy=(float(xy[0]), float(xy[1])))
                flags.append("neutral:root")
                return rotation_matrix(dofs[3:6]), dofs[0:3].copy()
            flags.append("held:root")
            return self._R, self._pelvis

        axis = v / length
        if cfg.neck == "length":
            pitch, beta = ik.neck_from_length(length, dims, cfg.max_neck_pitch)
        else:
            pitch = beta = 0.0

        cues, weights = [], []
        lf, rf = xyz[_LEFT_FOOT], xyz[_RIGHT_FOOT]
        if np.all(np.isfinite(lf)) and np.all(np.isfinite(rf)):
            fwd = ik.feet_line_forward(lf, rf, axis)
            w = cfg.feet_line_weight
            if cfg.feet_line_soft_m is not None:
                f = lf - rf
                span = math.sqrt(max(float(f @ f) - float(f @ axis) ** 2, 0.0))
                w /= 1.0 + (span / cfg.feet_line_soft_m) ** 2
            cues.append(fwd)
            weights.append(w)
        if hints is not None:
            for foot, hint in ((lf, hints[2]), (rf, hints[3])):
                if np.all(np.isfinite(foot)) and np.all(np.isfinite(hint)):
                    toe = foot - hint
                    # A foot pointing along the body axis (toes down in a stride's swing)
                    # says little about the heading: weight by its projection's length.
                    along_axis = float(toe @ axis)
                    flat = math.sqrt(max(float(toe @ toe) - along_axis * along_axis, 0.0)) / (0.5 * dims.foot)
                    cues.append(toe)
                    weights.append(cfg.toe_weight * min(flat, 1.0) ** _TOE_POWER)
        n_current = len(cues)
        if self._x_prev is not None and cfg.heading_memory > 0:
            cues.append(self._x_prev)
            weights.append(cfg.heading_memory)
        forward = None
        if cues:
            forward = ik.heading_axis(axis, np.array(cues), np.array(weights))
        if forward is not None and n_current == 0:
            flags.append("held:heading")
        if forward is None:
            ref = self._x_prev if self._x_prev is not None else np.array([1.0, 0.0, 0.0])
            for candidate in (ref, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])):
                forward = ik.heading_axis(axis, candidate[None], np.ones(1))
                if forward is not None:
                    break
            flags.append("held:heading" if self._x_prev is not None else "neutral:heading")

        R = ik.root_frame(axis, forward, beta)
        pelvis = torso - 0.5 * dims.neck_height * R[:, 2]
        rotvec = ik.rotvec_from_matrix(R)
        if self._dofs is not None:
            rotvec = _unwrap_rotvec(rotvec, self._dofs[3:6])
        dofs[0:3] = pelvis
        dofs[3:6] = rotvec
        dofs[_NECK] = pitch
        self._x_prev = R[:, 0].copy()
        return R, pelvis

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
        blob = (xyz[_LIMB_BLOBS] - pelvis) @ R  # (4, 3) body frame: R^T (x - p)
        blob_ok = np.all(np.isfinite(blob), axis=1)
        if hints is not None:
            hint = (hints - pelvis) @ R
            hint_ok = np.all(np.isfinite(hint), axis=1)
        else:
            hint, hint_ok = None, np.zeros(4, dtype=bool)
        solve = blob_ok | hint_ok
        if not np.any(solve):
            self._hold(~solve, flags)
            return

        goal = np.where(blob_ok[:, None], blob, 0.0)
        along, across = self._blob_along, self._blob_across
        swivel = self._swivel.angle
        lower = self._lower
        # With a leg cuff offset the fused ankle needs the shank direction: the first
        # pass uses the previous frame's, a second pass the one just solved.
        passes = 2 if hint is not None and cfg.leg_hint_offset_m > 0 and np.any(hint_ok & ~self._is_arm) else 1
        for _ in range(passes):
            if hint is not None and np.any(hint_ok):
                goal, along, across, swivel = self._hinted_goals(blob, blob_ok, hint, hint_ok, lower)
            sol = ik.solve_limbs(
                self._root,
                goal,
                self._l1,
                self._l2,
                along,
                across,
                swivel,
                flex_prior=np.where(self._limb_ok, dofs[_FLEX], 0.0),
                phi_offset=np.where(self._limb_ok, self._phi_offset, 0.0),
                slope=self._slope,
                max_iter=cfg.max_iter,
                tol=cfg.tol_rad,
            )
            lower = np.where(solve[:, None], sol.lower, self._lower)
        if hint is not None:
            for i in np.flatnonzero(hint_ok):
                flags.append(("hint:" if blob_ok[i] else "hint_only:") + ik.LIMB_NAMES[i])
        lat, lon, sw = sol.lat, sol.lon, sol.swivel
        if self._dofs is not None:
            lat, lon = _unwrap_lat_lon(lat, lon, dofs[_LAT], dofs[_LON])
            sw = _unwrap_to(sw, dofs[_SWIVEL])
        for k, values in ((_LAT, lat), (_LON, lon), (_SWIVEL, sw), (_FLEX, sol.flex)):
            dofs[k] = np.where(solve, values, dofs[k])
        self._lower = np.where(solve[:, None], sol.lower, self._lower)
        tip = sol.end + self._l3[:, None] * sol.tip_dir
        self._points = np.where(solve[:, None], np.stack([sol.mid, sol.end, tip]), self._points)
        self._phi_offset = np.where(solve, sol.phi_offset, self._phi_offset)
        self._slope = np.where(solve, sol.slope, self._slope)
        self._limb_ok |= solve
        for i in np.flatnonzero(solve & sol.clamped):
            flags.append(f"clamped:{ik.LIMB_NAMES[i]}")
        for i in np.flatnonzero(solve & (sol.residual > 1e-6)):
            flags.append(f"unconverged:{ik.LIMB_NAMES[i]}")
        self._hold(~solve, flags)

    def _hinted_goals(
        self, blob: np.ndarray, blob_ok: np.ndarray, hint: np.ndarray, hint_ok: np.ndarray, lower: np.ndarray
    ):
        """Goals (4, 3), along (4,), across (4,) and the swivel target for a frame with hints.

        blob, hint : (4, 3) m body frame (NaN rows where ``blob_ok`` / ``hint_ok`` are
        False).  lower : (4, 3) unit link-2 directions for the leg cuff offset.
        """
        cfg = self.config
        both = blob_ok & hint_ok
        only = hint_ok & ~blob_ok
        # Finite stand-ins where a row is missing, kept apart (no 0/0); discarded below.
        safe_hint = np.where(hint_ok[:, None], hint, 0.0)
        safe_blob = np.where(blob_ok[:, None], blob, safe_hint + lower)
        safe_hint = np.where(hint_ok[:, None], safe_hint, safe_blob - lower)
        fused, direction = ik.fuse_hints(
            safe_blob,
            safe_hint,
            lower,
            self._l3,
            weight=cfg.hint_weight,
            arm_offset=cfg.arm_hint_offset_m,
            leg_offset=cfg.leg_hint_offset_m,
        )
        offset = np.where(self._is_arm, cfg.arm_hint_offset_m, cfg.leg_hint_offset_m)
        hint_only_goal = safe_hint + offset[:, None] * lower
        goal = np.where(both[:, None], fused, np.where(only[:, None], hint_only_goal, safe_blob))
        along = np.where(hint_ok, self._l2, self._blob_along)  # the goal is the wrist/ankle itself
        across = np.where(hint_ok, 0.0, self._blob_across)
        swivel = self._swivel.angle
        if cfg.hint_swivel_weight > 0 and np.any(both):
            swivel = self._hinted_swivel(goal, direction, both)
        return goal, along, across, swivel

    def _hold(self, held: np.ndarray, flags: list[str]) -> None:
        for i in np.flatnonzero(held):
            flags.append(("held:" if self._limb_ok[i] else "neutral:") + ik.LIMB_NAMES[i])

    def _hinted_swivel(self, goal: np.ndarray, direction: np.ndarray, mask: np.ndarray):
        """A swivel target pulled towards the swivel the hints measure (``mask`` limbs).

        Arms: the hint's forearm direction u puts the elbow at ``wrist - forearm · u``.
        Legs: the foot direction t lies in the leg plane on the knee's side, so the knee's
        offset from the hip → ankle line is along t made perpendicular to it.
        """
        elbow = goal - self._l2[:, None] * direction
        offset = np.where(self._is_arm[:, None], elbow - self._root, direction)
        weight = np.where(mask, self.config.hint_swivel_weight, 0.0)
        model = self._swivel.angle

        def target(d: np.ndarray, basis: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
            base = model(d, basis)
            measured = ik.swivel_angle(d, np.broadcast_to(offset, d.shape), basis)
            return base + weight * ik.wrap(measured - base)

        return target


def solve_sequence(
    xyz: np.ndarray,
    hints: np.ndarray | None,
    dims: BodyDims,
    config: PoseConfig | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Offline IK of a whole sequence (one :class:`PoseStage` run frame by frame).

    xyz : (F, 6, 3) float m world, ``conventions.BLOBS`` order, NaN = unknown.
    hints : (F, 4, 3) float m world or None (wrist/ankle hints, see :meth:`PoseStage.process`).
    Returns dofs (F, 23) float64 (``conventions.DOFS`` order) and joints (F, J, 3) m world.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[1:] != (len(BLOBS), 3):
        raise ValueError(f"xyz: expected (F, {len(BLOBS)}, 3), got {xyz.shape}")
    if hints is not None:
        hints = np.asarray(hints, dtype=np.float64)
        if hints.shape != (xyz.shape[0], _N_HINTS, 3):
            raise ValueError(f"hints: expected ({xyz.shape[0]}, {_N_HINTS}, 3), got {hints.shape}")
    stage = PoseStage().open(dims, config)
    dofs = np.empty((xyz.shape[0], len(DOFS)))
    for i in range(xyz.shape[0]):
        dofs[i], _ = stage.solve(xyz[i], None if hints is None else hints[i])
    stage.close()
    return dofs, ik.pose_joints(dofs, dims)
