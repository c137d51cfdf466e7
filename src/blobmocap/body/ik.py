"""Analytic whole-body inverse kinematics from six blobs (METHOD.md §5.2, §5.3, eqs. 5-6).

Pure maths, no state: the pose stage (``stages/pose.py``) strings these together per
frame and keeps the memory (previous heading, held limbs, angle unwrapping).

Body (§5.3)
    The body axis is parallel to ``head blob - torso blob``. Our model has a neck pitch
    p (DOF ``neck_pitch``), so that vector is ``(hc sin p, 0, nh/2 + hc cos p)`` in the
    body frame (torso blob = pelvis-neck midpoint, nh = ``neck_height``, hc =
    ``head_center``): :func:`neck_from_length` recovers p >= 0 from its *length* and the
    lean β it adds, and the body axis z is ``head - torso`` tilted back by β about the
    body's y axis (**[our choice]**; ``neck="axis"`` in the stage is the seed's p = 0).
    The pelvis is ``torso blob - nh/2 z``.

Heading (pan, eq. 6)
    Cues, all projected onto the plane perpendicular to the body axis (rather than the
    horizontal: the same when upright, and exact for any lean when the feet are mirror
    images, **[our choice]**), each a unit "forward" vector with a weight, are summed
    (:func:`heading_axis`): the feet line of eq. 6, turned so that the left foot is on
    the left (:func:`feet_line_forward`); the foot directions ``foot blob - ankle hint``
    (feet point forward); the previous frame's heading. Root rotation: z = body axis, x =
    the heading made orthogonal to z, y = z × x (:func:`root_frame`).

Limbs (eq. 5 split)
    A limb (root r = shoulder/hip, middle m = elbow/knee, end w = wrist/ankle, links L1,
    L2) has the DOFs lat/lon (direction d of r → w in the body frame), flex (law of
    cosines) and swivel, the characteristic angle Rx'l1, which :class:`SwivelModel`
    supplies as a function of d (the seed's constant, or the smooth "pole" model fit on
    real mocap by ``bench/characteristic_angle.py``, §6.1). One routine,
    :func:`solve_limb`, serves both kinds of goal:

    * goal = the wrist/ankle itself (hints): closed form (one evaluation);
    * goal = the hand/foot *blob* (no hints): the blob centre is rigid with link 2 (hand
      blob on the forearm's axis, ``hand/2`` beyond the wrist; foot blob ``foot/2`` off
      the ankle at a right angle to the shank, in the limb plane), so r, m and the blob
      form a triangle with known sides L1 and ``L2' = |m - blob|``. The middle joint lies
      on that triangle's circle about the r → blob line; a 1-D secant search on the
      circle's angle finds the point whose swivel about the *r → w* line equals the
      model's (2-4 evaluations per frame with the previous frame's warm start). Exact,
      unlike fixed-point "wrist = blob - hand/2 · forearm" passes, which converge
      linearly (about ×0.3 per pass). Two caveats, both handled and documented at
      :func:`solve_limb`: a nearly straight leg has two solutions for one foot blob (the
      previous frame's flexion chooses), and near the swivel chart's pole (arm ±45°
      down-back/forward-up) a *constant* swivel can have two.

    Goals out of reach are clamped onto the reachable shell (``[|L1 - L2|, L1 + L2]``
    for a wrist/ankle goal, **[our choice]**, §5.3; from folded to straight for a blob).

Hints (:func:`fuse_hint`) and the per-frame code work on Python floats: one frame is a
few 3-vectors, on which numpy's per-call cost dominates (measured ~3x slower here).
Batch functions (:func:`pose_joints`, :func:`limb_points`, :func:`middle_joint`,
:func:`swivel_angle`, :meth:`SwivelModel.angle`) are vectorised.

Swivel convention: ``model.py`` (reference directions, mirrored sign). Arrays of the four
limbs are stacked in ``conventions.LIMBS`` order on the second-last axis: ``(..., 4, 3)``.
"""

from __future__ import annotations

import functools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Final, NamedTuple

import numpy as np

from blobmocap.body.model import (
    DOF_INDEX,
    SWIVEL_REF,
    SWIVEL_REF_FALLBACK,
    SWIVEL_SIGN,
    BodyDims,
    rotation_matrix,
)
from blobmocap.conventions import BLOB_INDEX, JOINT_INDEX, JOINTS, LIMBS

__all__ = [
    "LIMB_NAMES",
    "SWIVEL_MODEL_PATH",
    "Limb",
    "LimbSolution",
    "SwivelModel",
    "assemble_joints",
    "body_frame_from_joints",
    "estimate_dims",
    "estimate_height",
    "feet_line_forward",
    "fuse_hint",
    "heading_axis",
    "limb_constants",
    "limb_dofs_index",
    "limb_points",
    "monomial_exponents",
    "middle_joint",
    "neck_from_length",
    "pose_joints",
    "rotvec_from_matrix",
    "root_frame",
    "solve_limb",
    "solve_limbs",
    "swivel_angle",
    "swivel_basis",
    "swivel_basis1",
    "wrap",
]

LIMB_NAMES: Final[tuple[str, ...]] = tuple(limb[0] for limb in LIMBS)
_REF: Final[np.ndarray] = np.array([SWIVEL_REF[n] for n in LIMB_NAMES])  # (4, 3)
_ALT: Final[np.ndarray] = np.array([SWIVEL_REF_FALLBACK[n] for n in LIMB_NAMES])  # (4, 3)
_SIGN: Final[np.ndarray] = np.array([SWIVEL_SIGN[n] for n in LIMB_NAMES])  # (4,)
#: +1 for left limbs, -1 for right ones: the mirror that maps a right limb onto a left one.
_SIDE: Final[np.ndarray] = np.array([1.0 if n.startswith("left") else -1.0 for n in LIMB_NAMES])
_IS_ARM: Final[np.ndarray] = np.array([n.endswith("arm") for n in LIMB_NAMES])
#: (4, 3) the mirror y → -y for right limbs (identity for left ones).
_MIRROR: Final[np.ndarray] = np.stack([np.ones(4), _SIDE, np.ones(4)], axis=-1)
# Same threshold as model.py's swivel chart (must match, so the fallback switches alike).
_REF_EPS: Final[float] = 1e-6
# Offsets of the middle joint from the r -> w line shorter than this (relative to L1) are
# "straight": the swivel is then undefined and the model's value is reported.
_STRAIGHT_EPS: Final[float] = 1e-9

#: Where the fitted swivel model lives (written by ``bench/characteristic_angle.py``).
SWIVEL_MODEL_PATH: Final[Path] = Path(__file__).with_name("swivel_model.json")
_FORMAT: Final[str] = "blobmocap.swivel_model/1"

#: For each limb, the indices of its (lat, lon, swivel, flex) in ``conventions.DOFS``.
limb_dofs_index: Final[np.ndarray] = np.array(
    [[DOF_INDEX[f"{n}_{p}"] for p in ("lat", "lon", "swivel", "flex")] for n in LIMB_NAMES]
)  # (4, 4)


# --------------------------------------------------------------------------- small maths
def wrap(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped into [-π, π), rad, elementwise."""
    return np.mod(np.asarray(angle, dtype=np.float64) + math.pi, 2.0 * math.pi) - math.pi


_I1: Final[np.ndarray] = np.array([1, 2, 0])
_I2: Final[np.ndarray] = np.array([2, 0, 1])


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.vecdot(a, b)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b over the last axis (``take`` is the fastest form for small stacks)."""
    return a.take(_I1, axis=-1) * b.take(_I2, axis=-1) - a.take(_I2, axis=-1) * b.take(_I1, axis=-1)


def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(_dot(v, v))


def _unit(v: np.ndarray) -> np.ndarray:
    return v / _norm(v)[..., None]


def _check_last(name: str, x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-len(shape) :] != shape:
        raise ValueError(f"{name}: expected (..., {', '.join(map(str, shape))}), got {x.shape}")
    return x


# ---------------------------------------------------------------- one-frame 3-vectors
# One frame's root and limbs are a handful of 3-vectors: on them, plain Python floats are
# several times faster than numpy, whose cost is per call (~1-3 µs), not per element.
# The per-frame solvers below therefore use these; batch functions use numpy.
Vec3 = tuple[float, float, float]


def _v(x: np.ndarray | Vec3) -> Vec3:
    a, b, c = (float(t) for t in x)
    return a, b, c


def _vdot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _vcross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _vperp(a: Vec3, axis: Vec3) -> Vec3:
    k = _vdot(a, axis)
    return (a[0] - k * axis[0], a[1] - k * axis[1], a[2] - k * axis[2])


def _vnorm(a: Vec3) -> float:
    return math.sqrt(_vdot(a, a))


def _vadd(a: Vec3, b: Vec3, k: float = 1.0) -> Vec3:
    """a + k b."""
    return (a[0] + k * b[0], a[1] + k * b[1], a[2] + k * b[2])


def _vscale(a: Vec3, k: float) -> Vec3:
    return (a[0] * k, a[1] * k, a[2] * k)


def _vlin(p: float, a: Vec3, q: float, b: Vec3) -> Vec3:
    """p a + q b."""
    return (p * a[0] + q * b[0], p * a[1] + q * b[1], p * a[2] + q * b[2])


def _wrap1(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


# ----------------------------------------------------------------------- swivel chart
def swivel_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The zero-swivel direction e0 and its +swivel partner e90 of each limb.

    d : (..., 4, 3) float, unit directions root → end in the body frame, limbs in
        ``conventions.LIMBS`` order.
    Returns e0, e90 : (..., 4, 3), unit, perpendicular to d, body frame.

    Convention: ``model.py`` (``e0`` = the limb's reference made perpendicular to d, its
    fallback near the pole; ``e90 = σ d × e0``). Equal to the model's chart bit for bit
    in the choice of fallback.
    """
    e0 = _REF - _dot(d, _REF)[..., None] * d
    n = _norm(e0)
    near_pole = n < _REF_EPS
    if near_pole.any():  # rare: only then pay for the fallback
        e0_alt = _ALT - _dot(d, _ALT)[..., None] * d
        e0 = np.where(near_pole[..., None], e0_alt, e0)
        n = _norm(e0)
    e0 = e0 / n[..., None]
    return e0, _SIGN[:, None] * _cross(d, e0)


_REF_T: Final[tuple[Vec3, ...]] = tuple(tuple(map(float, r)) for r in _REF)  # type: ignore[misc]
_ALT_T: Final[tuple[Vec3, ...]] = tuple(tuple(map(float, r)) for r in _ALT)  # type: ignore[misc]
_SIGN_T: Final[tuple[float, ...]] = tuple(map(float, _SIGN))
_SIDE_T: Final[tuple[float, ...]] = tuple(map(float, _SIDE))
_IS_ARM_T: Final[tuple[bool, ...]] = tuple(map(bool, _IS_ARM))


def swivel_basis1(limb: int, d: Vec3) -> tuple[Vec3, Vec3]:
    """:func:`swivel_basis` of one limb (index in ``conventions.LIMBS``), floats."""
    ref = _REF_T[limb]
    e0 = _vperp(ref, d)
    n = _vnorm(e0)
    if n < _REF_EPS:
        e0 = _vperp(_ALT_T[limb], d)
        n = _vnorm(e0)
    e0 = (e0[0] / n, e0[1] / n, e0[2] / n)
    return e0, _vscale(_vcross(d, e0), _SIGN_T[limb])


def swivel_angle(
    d: np.ndarray, offset: np.ndarray, basis: tuple[np.ndarray, np.ndarray] | None = None
) -> np.ndarray:
    """The swivel of a middle-joint offset direction, rad in (-π, π].

    d : (..., 4, 3) unit root → end directions, body frame.
    offset : (..., 4, 3) any vector whose part perpendicular to d points from the r → w
        line to the middle joint (e.g. ``m - r``), body frame.
    basis : optional ``swivel_basis(d)``, when the caller has it already.
    Returns (..., 4) float64; 0 where the offset is (numerically) parallel to d.
    """
    e0, e90 = swivel_basis(d) if basis is None else basis
    x, y = _dot(offset, e0), _dot(offset, e90)
    straight = np.hypot(x, y) <= _STRAIGHT_EPS * _norm(offset)
    return np.where(straight, 0.0, np.arctan2(y, x))


def _direction(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    cl = np.cos(lat)
    return np.stack([cl * np.cos(lon), cl * np.sin(lon), np.sin(lat)], axis=-1)


def _lat_lon(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])), np.arctan2(d[..., 1], d[..., 0])


# ------------------------------------------------------------------------ swivel model
def monomial_exponents(degree: int) -> np.ndarray:
    """(K, 3) int exponents of the monomials x^a y^b z^c with a + b + c <= degree.

    Ordered by total degree, so a lower degree's list is a prefix of a higher one's.
    """
    rows = [(a, b, t - a - b) for t in range(degree + 1) for a in range(t, -1, -1) for b in range(t - a, -1, -1)]
    return np.array(rows, dtype=np.int64).reshape(-1, 3)


def _features(d_mirrored: np.ndarray, exponents: np.ndarray) -> np.ndarray:
    """(..., K) monomials of the (mirrored) unit direction."""
    return np.prod(d_mirrored[..., None, :] ** exponents, axis=-1)


@dataclass(frozen=True, eq=False)
class SwivelModel:
    """The characteristic angle (swivel) as a function of the limb direction (§5.3, §6.1).

    kind : "constant" (the seed's: one angle per limb) or "pole" (a smooth function of the
        direction, below).
    constant : (4,) float, rad, per limb in ``conventions.LIMBS`` order; the angle of
        kind "constant", and the fall-back of kind "pole" where its pole vector is parallel
        to the limb.
    exponents : (K, 3) int, monomials of the pole model (kind "pole" only).
    coef_arm, coef_leg : (K, 3) float, pole-model coefficients (kind "pole" only).

    Kind "pole" **[our choice]**: a *pole vector* ``p(d) = Σ_k c_k φ_k(d)`` (polynomial in
    the unit direction d, body frame) says where the elbow/knee prefers to point; the
    swivel is the angle of ``p`` made perpendicular to d in the swivel chart. A right limb
    uses the left limb's function mirrored (y → -y on d and p), so one fit serves both
    sides and the model is mirror-symmetric like the chart. Unlike a constant angle, the
    pole vector has no singularity at the chart's reference direction.
    """

    kind: str = "constant"
    constant: np.ndarray = field(default_factory=lambda: np.zeros(4))
    exponents: np.ndarray | None = None
    coef_arm: np.ndarray | None = None
    coef_leg: np.ndarray | None = None
    description: str = ""

    def __post_init__(self) -> None:
        const = np.asarray(self.constant, dtype=np.float64)
        if const.shape != (4,) or not np.all(np.isfinite(const)):
            raise ValueError(f"SwivelModel.constant: expected 4 finite angles (rad), got {self.constant!r}")
        object.__setattr__(self, "constant", const)
        object.__setattr__(self, "_const_t", tuple(map(float, const)))
        if self.kind == "constant":
            return
        if self.kind != "pole":
            raise ValueError(f"SwivelModel.kind: expected 'constant' or 'pole', got {self.kind!r}")
        if self.exponents is None or self.coef_arm is None or self.coef_leg is None:
            raise ValueError("SwivelModel: kind 'pole' needs exponents, coef_arm and coef_leg")
        exps = np.asarray(self.exponents, dtype=np.int64)
        if exps.ndim != 2 or exps.shape[1] != 3:
            raise ValueError(f"SwivelModel.exponents: expected (K, 3), got {exps.shape}")
        for name in ("coef_arm", "coef_leg"):
            c = np.asarray(getattr(self, name), dtype=np.float64)
            if c.shape != (exps.shape[0], 3) or not np.all(np.isfinite(c)):
                raise ValueError(f"SwivelModel.{name}: expected finite ({exps.shape[0]}, 3), got {c.shape}")
            object.__setattr__(self, name, c)
        object.__setattr__(self, "exponents", exps)
        # (4, K, 3) coefficients per limb slot, for one matmul in angle().
        object.__setattr__(
            self, "_coef4", np.stack([self.coef_arm if arm else self.coef_leg for arm in _IS_ARM])
        )
        # The same as (a, b, c, c0, c1, c2) rows of floats per kind, for angle1(); the
        # rows whose coefficients are all zero (padding) are dropped.
        rows = {}
        for kind, coef in (("arm", self.coef_arm), ("leg", self.coef_leg)):
            rows[kind] = tuple(
                (int(a), int(b), int(c), float(x), float(y), float(z))
                for (a, b, c), (x, y, z) in zip(exps, coef, strict=True)
                if x != 0.0 or y != 0.0 or z != 0.0
            )
        object.__setattr__(self, "_rows", tuple(rows["arm" if arm else "leg"] for arm in _IS_ARM))
        object.__setattr__(self, "_degree", int(exps.max(initial=0)))


    # -- constructors ---------------------------------------------------------------
    @classmethod
    def constant_angles(cls, arm: float = 0.0, leg: float = 0.0) -> SwivelModel:
        """One angle for both arms and one for both legs (rad), the seed's model."""
        return cls("constant", np.array([arm, arm, leg, leg], dtype=np.float64))

    @classmethod
    def from_dict(cls, data: dict) -> SwivelModel:
        """From the JSON layout written by :meth:`to_dict`."""
        if data.get("format") != _FORMAT:
            raise ValueError(f"swivel model: expected format {_FORMAT!r}, got {data.get('format')!r}")
        constant = np.array([data["constant"][n] for n in LIMB_NAMES], dtype=np.float64)
        if data["kind"] == "constant":
            return cls("constant", constant, description=data.get("description", ""))
        return cls(
            "pole",
            constant,
            exponents=np.array(data["exponents"], dtype=np.int64),
            coef_arm=np.array(data["coef"]["arm"], dtype=np.float64),
            coef_leg=np.array(data["coef"]["leg"], dtype=np.float64),
            description=data.get("description", ""),
        )

    @classmethod
    def load(cls, path: str | Path = SWIVEL_MODEL_PATH) -> SwivelModel:
        """Read a model written by :meth:`save`."""
        with open(path, encoding="utf-8") as fh:
            return cls.from_dict(json.load(fh))

    @classmethod
    def default(cls, kind: str = "fitted") -> SwivelModel:
        """The default model of the IK.

        kind : "fitted" (the pole model of ``swivel_model.json`` when that file exists,
            else the constant), "constant" (the fitted constants of that file, else zeros),
            or "zero" (all swivels 0: elbows down-back, knees forward).
        """
        if kind not in ("fitted", "constant", "zero"):
            raise ValueError(f"SwivelModel.default: kind expected 'fitted', 'constant' or 'zero', got {kind!r}")
        if kind == "zero" or not SWIVEL_MODEL_PATH.is_file():
            return cls()
        model = cls.load(SWIVEL_MODEL_PATH)
        return model if kind == "fitted" else cls("constant", model.constant, description=model.description)

    def to_dict(self) -> dict:
        """A JSON-ready dict (angles in rad)."""
        out: dict = {
            "format": _FORMAT,
            "kind": self.kind,
            "description": self.description,
            "constant": {n: float(a) for n, a in zip(LIMB_NAMES, self.constant, strict=True)},
        }
        if self.kind == "pole":
            out["exponents"] = self.exponents.tolist()
            out["coef"] = {"arm": self.coef_arm.tolist(), "leg": self.coef_leg.tolist()}
        return out

    def save(self, path: str | Path) -> None:
        """Write the model as JSON (coefficients only)."""
        text = json.dumps(self.to_dict(), indent=1)
        # One line per innermost list (a monomial or a coefficient row), for reading.
        text = re.sub(r"\[\s+([^\[\]]*?)\s+\]", lambda m: "[" + " ".join(m.group(1).split()) + "]", text)
        Path(path).write_text(text + "\n", encoding="utf-8")

    # -- evaluation -------------------------------------------------------------------
    def pole(self, d: np.ndarray) -> np.ndarray:
        """The pole vectors p(d) (kind "pole"), (..., 4, 3) body frame, for d (..., 4, 3)."""
        phi = _features(d * _MIRROR, self.exponents)  # (..., 4, K)
        return (phi[..., None, :] @ self._coef4)[..., 0, :] * _MIRROR

    def angle(self, d: np.ndarray, basis: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The model's swivel for unit limb directions ``d (..., 4, 3)`` (body frame).

        basis : optional ``swivel_basis(d)``, when the caller has it already.
        Returns (..., 4) float64, rad.
        """
        d = np.asarray(d, dtype=np.float64)
        if self.kind == "constant":
            return self.constant + np.zeros(d.shape[:-1])
        p = self.pole(d)
        e0, e90 = swivel_basis(d) if basis is None else basis
        x, y = _dot(p, e0), _dot(p, e90)
        # A pole (nearly) along the limb says nothing: fall back on the constant there.
        weak = np.hypot(x, y) < 1e-6
        return np.where(weak, self.constant, np.arctan2(y, x))

    def angle1(self, limb: int, d: Vec3, e0: Vec3, e90: Vec3) -> float:
        """:meth:`angle` of one limb (index), floats; ``e0, e90 = swivel_basis1(limb, d)``."""
        if self.kind == "constant":
            return self._const_t[limb]
        m = _SIDE_T[limb]
        x, y, z = d[0], m * d[1], d[2]
        px, py, pz = [1.0, x], [1.0, y], [1.0, z]
        for _ in range(self._degree - 1):
            px.append(px[-1] * x)
            py.append(py[-1] * y)
            pz.append(pz[-1] * z)
        p0 = p1 = p2 = 0.0
        for a, b, c, c0, c1, c2 in self._rows[limb]:
            f = px[a] * py[b] * pz[c]
            p0 += f * c0
            p1 += f * c1
            p2 += f * c2
        p = (p0, m * p1, p2)
        u, v = _vdot(p, e0), _vdot(p, e90)
        if math.hypot(u, v) < 1e-6:
            return self._const_t[limb]
        return math.atan2(v, u)


# -------------------------------------------------------------------------- the limbs
@functools.lru_cache(maxsize=16)
def limb_constants(dims: BodyDims) -> dict[str, np.ndarray]:
    """Per-limb constants of the solver, (4,) or (4, 3), body frame, m.

    ``root`` (4, 3): shoulders and hips; ``l1``, ``l2``, ``l3`` (4,): upper link, lower
    link, hand/foot; ``is_arm`` (4,) bool. Cached per ``dims``: do not modify them.
    """
    sw, sh, hw = dims.shoulder_half_width, dims.shoulder_height, dims.hip_half_width
    out = {
        "root": np.array([[0.0, sw, sh], [0.0, -sw, sh], [0.0, hw, 0.0], [0.0, -hw, 0.0]]),
        "l1": np.array([dims.upper_arm, dims.upper_arm, dims.thigh, dims.thigh]),
        "l2": np.array([dims.forearm, dims.forearm, dims.shank, dims.shank]),
        "l3": np.array([dims.hand, dims.hand, dims.foot, dims.foot]),
        "is_arm": _IS_ARM.copy(),
    }
    for value in out.values():
        value.flags.writeable = False
    return out


def limb_points(
    lat: np.ndarray,
    lon: np.ndarray,
    swivel: np.ndarray,
    flex: np.ndarray,
    root: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    l3: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """FK of the four limbs from their DOFs (the same maths as ``model.forward_kinematics``).

    lat, lon, swivel, flex : (..., 4) rad.  root : (4, 3) or (..., 4, 3) m body frame.
    l1, l2, l3 : (4,) m.
    Returns mid, end, tip : (..., 4, 3) m body frame: elbow/knee, wrist/ankle, hand tip/toe.
    """
    d = _direction(lat, lon)
    e0, e90 = swivel_basis(d)
    e = np.cos(swivel)[..., None] * e0 + np.sin(swivel)[..., None] * e90
    reach = np.sqrt(np.maximum(l1 * l1 + l2 * l2 + 2.0 * l1 * l2 * np.cos(flex), 0.0))
    alpha = np.arctan2(l2 * np.sin(flex), l1 + l2 * np.cos(flex))
    mid = root + l1[..., None] * (np.cos(alpha)[..., None] * d + np.sin(alpha)[..., None] * e)
    end = root + reach[..., None] * d
    lower = (end - mid) / l2[..., None]
    foot_dir = _cross(_cross(d, e), lower)  # n × s: at a right angle to the shank
    tip = end + l3[..., None] * np.where(_IS_ARM[:, None], lower, foot_dir)
    return mid, end, tip


def _joint_indices() -> tuple[np.ndarray, np.ndarray]:
    """JOINTS indices of (root, mid, end, tip) per limb (4, 4), and of neck, head, head_top."""
    rows = []
    for limb, root_name, mid_name, end_name in LIMBS:
        side, kind = limb.split("_")
        tip_name = f"{side}_hand_tip" if kind == "arm" else f"{side}_toe"
        rows.append([JOINT_INDEX[n] for n in (root_name, mid_name, end_name, tip_name)])
    return np.array(rows).T.copy(), np.array([JOINT_INDEX[n] for n in ("neck", "head", "head_top")])


_LIMB_JOINTS, _HEAD_JOINTS = _joint_indices()  # (4 kinds, 4 limbs), (3,)


def assemble_joints(
    R: np.ndarray,
    pelvis: np.ndarray,
    neck_pitch: float,
    mid: np.ndarray,
    end: np.ndarray,
    tip: np.ndarray,
    dims: BodyDims,
) -> np.ndarray:
    """World joints (J, 3) m of one frame from its root and body-frame limb points.

    R : (3, 3) world_from_body.  pelvis : (3,) m world.  neck_pitch : rad.
    mid, end, tip : (4, 3) m body frame, as :func:`limb_points` or :class:`LimbSolution`.
    """
    c = limb_constants(dims)
    body = np.empty((len(JOINTS), 3))
    body[JOINT_INDEX["pelvis"]] = 0.0
    sp, cp = math.sin(neck_pitch), math.cos(neck_pitch)
    for k, length in zip(_HEAD_JOINTS, (0.0, dims.head_center, dims.head_top), strict=True):
        body[k] = (length * sp, 0.0, dims.neck_height + length * cp)
    body[_LIMB_JOINTS[0]] = c["root"]
    body[_LIMB_JOINTS[1]] = mid
    body[_LIMB_JOINTS[2]] = end
    body[_LIMB_JOINTS[3]] = tip
    return body @ R.T + pelvis


def pose_joints(dofs: np.ndarray, dims: BodyDims) -> np.ndarray:
    """Joint positions of the model, like ``model.forward_kinematics`` but ~3× faster.

    dofs : (..., 23) float, ``conventions.DOFS`` order.
    Returns (..., J, 3) float64, m, world, ``conventions.JOINTS`` order. Agrees with
    ``forward_kinematics`` to rounding (tested); used per frame by the pose stage.
    """
    dofs = _check_last("dofs", dofs, (23,))
    c = limb_constants(dims)
    q = dofs[..., limb_dofs_index]  # (..., 4, 4)
    mid, end, tip = limb_points(q[..., 0], q[..., 1], q[..., 2], q[..., 3], c["root"], c["l1"], c["l2"], c["l3"])
    lead = dofs.shape[:-1]
    body = np.zeros(lead + (len(JOINTS), 3))
    pitch = dofs[..., DOF_INDEX["neck_pitch"], None]
    sp, cp = np.sin(pitch), np.cos(pitch)
    lengths = np.array([0.0, dims.head_center, dims.head_top])
    head = np.zeros(lead + (3, 3))
    head[..., 0] = lengths * sp
    head[..., 2] = dims.neck_height + lengths * cp
    body[..., _HEAD_JOINTS, :] = head
    body[..., _LIMB_JOINTS[0], :] = c["root"]
    body[..., _LIMB_JOINTS[1], :] = mid
    body[..., _LIMB_JOINTS[2], :] = end
    body[..., _LIMB_JOINTS[3], :] = tip
    rot = rotation_matrix(dofs[..., 3:6])
    return body @ np.swapaxes(rot, -1, -2) + dofs[..., None, 0:3]


def middle_joint(
    root: np.ndarray, end: np.ndarray, l1: np.ndarray, l2: np.ndarray, swivel: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Where a given swivel puts the elbow/knee for a given root and end (analytic IK).

    root, end : (..., 4, 3) m, body frame (any frame whose axes are the body's).
    l1, l2 : (..., 4) or (4,) m.  swivel : (..., 4) rad.
    Returns mid (..., 4, 3) m and clamped (..., 4) bool: the end was out of reach (the
    distance is clamped onto ``[|l1 - l2|, l1 + l2]``).
    """
    v = end - root
    length = _norm(v)
    d = v / np.where(length > 0, length, 1.0)[..., None]
    lo, hi = np.abs(l1 - l2), l1 + l2
    lc = np.clip(length, lo, hi)
    cos_a = np.clip((l1 * l1 + lc * lc - l2 * l2) / (2.0 * l1 * lc), -1.0, 1.0)
    sin_a = np.sqrt(1.0 - cos_a * cos_a)
    e0, e90 = swivel_basis(d)
    e = np.cos(swivel)[..., None] * e0 + np.sin(swivel)[..., None] * e90
    mid = root + l1[..., None] * (cos_a[..., None] * d + sin_a[..., None] * e)
    return mid, (length < lo) | (length > hi)


class Limb(NamedTuple):
    """One solved limb, body frame (floats; see :class:`LimbSolution` for the fields)."""

    lat: float
    lon: float
    swivel: float
    flex: float
    mid: Vec3
    end: Vec3
    lower: Vec3
    tip_dir: Vec3
    clamped: bool
    residual: float
    phi_offset: float
    slope: float


@dataclass(frozen=True)
class LimbSolution:
    """The solved limbs of one frame (or of a stack), body frame.

    lat, lon, swivel, flex : (..., 4) rad, the limb DOFs (``model.py`` convention).
    mid, end : (..., 4, 3) m, elbow/knee and wrist/ankle.
    lower : (..., 4, 3) unit link-2 direction (mid → end).
    tip_dir : (..., 4, 3) unit direction end → hand tip / toe (the forearm's for arms, at
        a right angle to the shank in the limb plane for legs, as ``model.py``).
    clamped : (..., 4) bool, the goal was moved onto the reachable shell.
    residual : (..., 4) rad, |model swivel - solved swivel| at the end (0 when converged).
    phi_offset : (..., 4) rad, the solution's angle on the circle about the root → goal
        line minus the model's swivel there (a warm start for the next frame).
    slope : (..., 4), the last secant slope of the search (a warm start too).
    """

    lat: np.ndarray
    lon: np.ndarray
    swivel: np.ndarray
    flex: np.ndarray
    mid: np.ndarray
    end: np.ndarray
    lower: np.ndarray
    tip_dir: np.ndarray
    clamped: np.ndarray
    residual: np.ndarray
    phi_offset: np.ndarray
    slope: np.ndarray


#: ``swivel(limb, d, e0, e90) -> rad``: the target swivel of limb ``limb`` (index) for the
#: unit direction d and its ``swivel_basis1``, e.g. :meth:`SwivelModel.angle1`.
SwivelTarget = Callable[[int, Vec3, Vec3, Vec3], float]


def solve_limb(
    limb: int,
    root: Vec3,
    goal: Vec3,
    l1: float,
    l2: float,
    along: float,
    across: float,
    swivel: SwivelTarget,
    *,
    flex_prior: float = 0.0,
    phi_offset: float = 0.0,
    slope: float = -1.0,
    max_iter: int = 8,
    tol: float = 1e-9,
) -> Limb:
    """Analytic IK of one limb for a goal rigid with link 2 (§5.3), in floats.

    limb : index in ``conventions.LIMBS`` (sets the swivel chart).
    root, goal : (x, y, z) m, shoulder/hip and the point to reach, body frame. The goal
        sits at ``end + (along - l2) s + across (n × s)`` with s the unit link-2 direction
        and n the hinge axis: ``along = l2, across = 0`` makes it the wrist/ankle itself,
        ``along = l2 + hand/2, across = 0`` the hand blob, ``along = l2, across = foot/2``
        the foot blob.
    l1, l2, along, across : m.
    swivel : the target swivel (see :data:`SwivelTarget`).
    flex_prior : rad; where two solutions exist (below) the one whose flexion is nearer
        wins. Pass the previous frame's flexion for continuity; 0 prefers the straighter.
    phi_offset, slope : warm start: the previous frame's :attr:`Limb.phi_offset` and
        :attr:`Limb.slope` (defaults: cold start).
    max_iter, tol : the secant search (rad). A goal that *is* the end converges at once.
    Returns :class:`Limb`.

    Method. The middle joint lies on the circle of the triangle (root, mid, goal) with
    sides l1 and ``L2' = hypot(along, across)`` about the root → goal line; the search
    finds the angle φ on it whose swivel about the root → *end* line equals the model's
    (a secant on the residual, slope ≈ -1). Goals out of reach are clamped onto the
    reachable shell ``[hypot(l1 - along, across), l1 + L2']`` (fully folded to straight;
    ``[|l1 - l2|, l1 + l2]`` for a wrist/ankle goal); a goal at the root points the limb
    down the body axis.

    Two solutions: ``|goal - root|² = l1² + L2'² + 2 l1 L2' cos(κ - γ)`` with κ the
    flexion and γ = atan(across/along), so κ = γ ± δ. With the goal off link 2's axis (a
    foot blob, γ ≈ 0.3 rad) a nearly straight leg (κ < 2γ) has two: κ and 2γ - κ put the
    foot's centre in the same place with the same swivel. ``flex_prior`` chooses. Arms
    (``across = 0``) have one.
    """
    sig = _SIGN_T[limb]
    l2e = math.hypot(along, across)
    cg, sg = along / l2e, across / l2e
    gamma = math.atan2(sg, cg)

    v = (goal[0] - root[0], goal[1] - root[1], goal[2] - root[2])
    dist = _vnorm(v)
    dp = _vscale(v, 1.0 / dist) if dist > 1e-12 else (0.0, 0.0, -1.0)
    # The reachable shell: from the knee folded (κ = π) to the triangle straight (κ = γ).
    lo, hi = math.hypot(l1 - along, across), l1 + l2e
    lc = min(max(dist, lo), hi)
    clamped = dist < lo - 1e-12 or dist > hi + 1e-12
    cos_a = min(max((l1 * l1 + lc * lc - l2e * l2e) / (2.0 * l1 * lc), -1.0), 1.0)
    sin_a = math.sqrt(1.0 - cos_a * cos_a)
    goal_c = _vadd(root, dp, lc)
    e0p, e90p = swivel_basis1(limb, dp)
    target_p = swivel(limb, dp, e0p, e90p)
    # Choose the branch up front: κ = γ - δ where that is a real flexion nearer the prior.
    delta = math.acos(min(max((lc * lc - l1 * l1 - l2e * l2e) / (2.0 * l1 * l2e), -1.0), 1.0))
    k_minus, k_plus = gamma - delta, min(gamma + delta, math.pi)
    branch = -1.0 if k_minus >= 0.0 and abs(k_minus - flex_prior) < abs(k_plus - flex_prior) else 1.0
    # mid = base + cos φ ring0 + sin φ ring90; the hinge n = dp × e' = σ (cos φ e90' -
    # sin φ e0'); link 2 is the mid → goal direction w turned by -γ about ±n.
    base = _vadd(root, dp, l1 * cos_a)
    ring0, ring90 = _vscale(e0p, l1 * sin_a), _vscale(e90p, l1 * sin_a)
    turn = branch * sig * sg
    straight_tol = _STRAIGHT_EPS * l1

    def evaluate(phi: float) -> tuple:
        c, s_ = math.cos(phi), math.sin(phi)
        mid = _vadd(base, _vlin(c, ring0, s_, ring90))
        w = _vscale((goal_c[0] - mid[0], goal_c[1] - mid[1], goal_c[2] - mid[2]), 1.0 / l2e)
        nw = _vcross(_vlin(c, e90p, -s_, e0p), w)
        s = _vlin(cg, w, -turn, nw)
        end = _vadd(mid, s, l2)
        d = (end[0] - root[0], end[1] - root[1], end[2] - root[2])
        d = _vscale(d, 1.0 / _vnorm(d))
        e0, e90 = swivel_basis1(limb, d)
        off = (mid[0] - root[0], mid[1] - root[1], mid[2] - root[2])
        x, y = _vdot(off, e0), _vdot(off, e90)
        target = swivel(limb, d, e0, e90)
        sw = target if math.hypot(x, y) <= straight_tol else math.atan2(y, x)
        return (mid, end, s, d, sw, e0, e90, off), _wrap1(target - sw)

    phi = target_p + phi_offset
    state, res = evaluate(phi)
    # Secant on g(φ) = target - swivel; a slope that is flat or of the wrong sign falls
    # back on the first-order -1.
    slope = slope if slope < -0.2 else -1.0
    for _ in range(max_iter):
        if abs(res) <= tol:
            break
        step = -res / slope
        res_old = res
        phi += step
        state, res = evaluate(phi)
        if abs(step) > 1e-12:
            new = (res - res_old) / step
            if new < -0.2:
                slope = new

    mid, end, s, d, sw, e0, e90, off = state
    lat = math.atan2(d[2], math.hypot(d[0], d[1]))
    lon = math.atan2(d[1], d[0])
    flex = math.atan2(_vnorm(_vcross(off, s)), _vdot(off, s))
    e = _vlin(math.cos(sw), e0, math.sin(sw), e90)
    tip_dir = s if _IS_ARM_T[limb] else _vcross(_vcross(d, e), s)
    return Limb(lat, lon, sw, flex, mid, end, s, tip_dir, clamped, abs(res), _wrap1(phi - target_p), slope)


def solve_limbs(
    root: np.ndarray,
    goal: np.ndarray,
    l1: np.ndarray,
    l2: np.ndarray,
    along: np.ndarray,
    across: np.ndarray,
    swivel: SwivelModel,
    *,
    flex_prior: np.ndarray | float = 0.0,
    max_iter: int = 8,
    tol: float = 1e-9,
) -> LimbSolution:
    """:func:`solve_limb` over stacks of the four limbs (a loop; for tests and batches).

    root : (4, 3) or (..., 4, 3) m body frame.  goal : (..., 4, 3) m body frame, finite.
    l1, l2, along, across : (4,) m.  swivel : a :class:`SwivelModel`.
    flex_prior : (..., 4) rad or a scalar.
    Returns :class:`LimbSolution` with arrays of the goal's leading shape.
    """
    goal = np.asarray(goal, dtype=np.float64)
    if goal.shape[-2:] != (4, 3):
        raise ValueError(f"goal: expected (..., 4, 3), got {goal.shape}")
    lead = goal.shape[:-2]
    root = np.broadcast_to(np.asarray(root, dtype=np.float64), goal.shape)
    prior = np.broadcast_to(np.asarray(flex_prior, dtype=np.float64), goal.shape[:-1])
    consts = [np.broadcast_to(np.asarray(x, dtype=np.float64), (4,)).tolist() for x in (l1, l2, along, across)]
    out = []
    for idx in np.ndindex(*lead):
        r, g, p = root[idx].tolist(), goal[idx].tolist(), prior[idx].tolist()
        for i in range(4):
            out.append(
                solve_limb(
                    i, tuple(r[i]), tuple(g[i]), consts[0][i], consts[1][i], consts[2][i], consts[3][i],
                    swivel.angle1, flex_prior=p[i], max_iter=max_iter, tol=tol,
                )
            )
    fields = list(zip(*out, strict=True)) if out else [[] for _ in Limb._fields]
    arrays = {}
    for name, values in zip(Limb._fields, fields, strict=True):
        a = np.array(values)
        arrays[name] = a.reshape(lead + (4,) + a.shape[1:])
    return LimbSolution(**arrays)


def fuse_hint(
    limb: int,
    blob: Vec3,
    hint: Vec3,
    lower: Vec3,
    tip_length: float,
    *,
    weight: float,
    offset: float,
) -> tuple[Vec3, Vec3]:
    """A wrist/ankle goal from a hand/foot blob and a cuff hint (any common frame).

    limb : index in ``conventions.LIMBS`` (arms 0, 1; legs 2, 3).
    blob : m, the hand/foot blob centre.  hint : m, the wrist/ankle hint.
    lower : unit link-2 direction (elbow → wrist, knee → ankle), e.g. the previous
        frame's; used for the legs' cuff offset only.
    tip_length : m, hand or foot length.
    weight : in [0, 1], the hint's share of the fused position.
    offset : m, how far up the forearm/shank (towards the elbow/knee) the hint lies from
        the joint (the cuff's distance; 0 = the hint is the joint).
    Returns the fused wrist/ankle (m) and a direction: for an arm the forearm direction
    ``unit(blob - hint)``, for a leg the foot direction ``unit(blob - ankle from hint)``.

    Arms: the hint lies on the forearm's axis behind the wrist and the hand blob beyond
    it, so ``u = unit(hand - hint)`` is the forearm direction whatever the cuff's distance;
    from the blob the wrist is ``hand - hand/2 · u``, from the hint ``hint + offset · u``.
    Legs: the ankle from the hint is ``hint + offset · lower``, the foot direction
    ``t = unit(foot - that)`` and the ankle from the blob ``foot - foot/2 · t``. Both
    estimates lie on one line through the blob, so the fusion only sets the distance
    along it; with exact hints both are exact, whatever the weight.
    """
    if _IS_ARM_T[limb]:
        u = _vadd(blob, hint, -1.0)
        u = _vscale(u, 1.0 / _vnorm(u))
        from_hint = _vadd(hint, u, offset)
    else:
        from_hint = _vadd(hint, lower, offset)
        u = _vadd(blob, from_hint, -1.0)
        u = _vscale(u, 1.0 / _vnorm(u))
    from_blob = _vadd(blob, u, -0.5 * tip_length)
    return _vlin(1.0 - weight, from_blob, weight, from_hint), u


# ---------------------------------------------------------------------- body and root
def neck_from_length(
    length: float, dims: BodyDims, max_pitch: float = math.pi / 2, below_neck: float | None = None
) -> tuple[float, float]:
    """Neck pitch and trunk lean from the torso-blob → head-blob distance.

    length : m, ``|head blob - torso blob|``.
    Returns pitch, rad in [0, max_pitch], and beta, rad: in the body frame the vector
    torso → head is ``(hc sin p, 0, nh/2 + hc cos p)``, so its length fixes p (a nod is
    taken as forward, p >= 0: the length cannot tell a nod from looking up), and
    beta = ``atan2(hc sin p, nh/2 + hc cos p)`` is its angle from the body axis.
    Lengths at or above the upright ``nh/2 + hc`` give p = 0.
    below_neck : m, how far below the neck base the torso blob lies on the body axis
        (default nh/2, the pelvis-neck midpoint; the pose stage estimates it from the data,
        since the visible shirt's centroid depends on the clothes).
    """
    nh, hc = dims.neck_height, dims.head_center
    b = 0.5 * nh if below_neck is None else below_neck
    cos_p = (length * length - b * b - hc * hc) / (2.0 * b * hc)
    pitch = min(math.acos(min(max(cos_p, -1.0), 1.0)), max_pitch)
    beta = math.atan2(hc * math.sin(pitch), b + hc * math.cos(pitch))
    return pitch, beta


def feet_line_forward(left_foot: np.ndarray, right_foot: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The facing direction implied by the feet line (eq. 6), perpendicular to ``axis``.

    left_foot, right_foot : (3,) m world, the foot blobs.  axis : (3,) unit body axis
    (world). Returns (3,) unit forward vector ``y × axis``, where y is the feet line (left
    minus right, so that the left foot is on the left) made perpendicular to the axis;
    NaN where the feet coincide in that plane. With axis = world z this is eq. 6's
    pan = atan2(Δy, Δx) (the feet line's direction) turned by -90°: the body faces
    perpendicular to the feet line.
    """
    a = _v(axis)
    f = _vperp(_v(np.asarray(left_foot) - np.asarray(right_foot)), a)
    n = _vnorm(f)
    if not n > 1e-9:
        return np.full(3, np.nan)
    return np.array(_vcross((f[0] / n, f[1] / n, f[2] / n), a))


def heading_axis(axis: np.ndarray | Vec3, cues, weights) -> np.ndarray | None:
    """The weighted mean heading of several cues, perpendicular to the body axis.

    axis : (3,) unit body axis, world.  cues : K forward directions (3,), world (any
    length; non-finite rows ignored; an array (K, 3) or a list).  weights : K weights >= 0.
    Returns (3,) unit x axis of the body, or None if no usable cue (all NaN, zero weight,
    or along the axis). Each cue is projected off the axis and normalised before
    weighting, so the weights alone say how much each counts.
    """
    a = _v(axis)
    sx = sy = sz = 0.0
    for cue, w in zip(cues, weights, strict=True):
        c = _vperp(_v(cue), a)
        n = _vnorm(c)
        if not (math.isfinite(n) and n > 1e-6 and w > 0):
            continue
        sx, sy, sz = sx + w * c[0] / n, sy + w * c[1] / n, sz + w * c[2] / n
    total = math.sqrt(sx * sx + sy * sy + sz * sz)
    if total < 1e-9:
        return None
    return np.array([sx / total, sy / total, sz / total])


def root_frame(axis: np.ndarray, forward: np.ndarray, beta: float = 0.0) -> np.ndarray:
    """``world_from_body`` (3, 3): z along ``axis`` tilted back by ``beta`` about y.

    axis : (3,) unit, torso → head direction (world).  forward : (3,) unit, perpendicular
    to ``axis`` (from :func:`heading_axis`).  beta : rad, from :func:`neck_from_length`.
    Columns x (forward), y (left) = axis × forward, z: the head blob direction is
    ``cos β z + sin β x``.
    """
    a, f = _v(axis), _v(forward)
    y = _vcross(a, f)
    n = _vnorm(y)
    y = (y[0] / n, y[1] / n, y[2] / n)
    w = _vcross(y, a)
    cb, sb = math.cos(beta), math.sin(beta)
    z = (cb * a[0] - sb * w[0], cb * a[1] - sb * w[1], cb * a[2] - sb * w[2])
    x = _vcross(y, z)
    return np.array([[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]])


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) rad, angle in [0, π], of a rotation matrix (3, 3).

    Via the unit quaternion (Shepperd's method, stable at every angle).
    """
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    tr = m00 + m11 + m22
    if tr >= max(m00, m11, m22):
        w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        x, y, z = (m21 - m12) / (4 * w), (m02 - m20) / (4 * w), (m10 - m01) / (4 * w)
    elif m00 >= m11 and m00 >= m22:
        x = 0.5 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w, y, z = (m21 - m12) / (4 * x), (m01 + m10) / (4 * x), (m02 + m20) / (4 * x)
    elif m11 >= m22:
        y = 0.5 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        w, x, z = (m02 - m20) / (4 * y), (m01 + m10) / (4 * y), (m12 + m21) / (4 * y)
    else:
        z = 0.5 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
        w, x, y = (m10 - m01) / (4 * z), (m02 + m20) / (4 * z), (m12 + m21) / (4 * z)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])  # first order near the identity
    angle = 2.0 * math.atan2(s, w)
    return np.array([x, y, z]) * (angle / s)


def body_frame_from_joints(joints: np.ndarray) -> np.ndarray:
    """``world_from_body`` of real joint data, (..., 3, 3).

    joints : (..., J, 3) m, ``conventions.JOINTS`` order. z = pelvis → neck, y = the mean
    of the left-minus-right hip and shoulder vectors made perpendicular to z, x = y × z.
    """
    joints = _check_last("joints", joints, (len(JOINTS), 3))

    def p(name: str) -> np.ndarray:
        return joints[..., JOINT_INDEX[name], :]

    z = _unit(p("neck") - p("pelvis"))
    y = (p("left_hip") - p("right_hip")) + (p("left_shoulder") - p("right_shoulder"))
    y = _unit(y - _dot(y, z)[..., None] * z)
    return np.stack([_cross(y, z), y, z], axis=-1)


# ------------------------------------------------------------------------- dimensions
def _standing_head_ratio() -> float:
    """Head-centre height of the standing model / stature (0.935 for from_height)."""
    d = BodyDims.from_height(1.0)
    return d.ankle_height + d.shank + d.thigh + d.neck_height + d.head_center


def estimate_height(xyz: np.ndarray, *, method: str = "head_height", percentile: float = 95.0) -> float:
    """Stature (m) from blob trajectories.

    xyz : (F, 6, 3) m world (z up, floor at 0), ``conventions.BLOBS`` order, NaN allowed.
    method : "head_height" (default): the ``percentile``-th percentile of the head blob's
        height over frames, divided by the standing head-centre ratio of
        :meth:`BodyDims.from_height` (0.935: the head centre sits half a head below the
        top of the head). Needs the subject to stand upright in some 5 % of frames and
        the floor at z = 0. "torso_head": the median torso-blob → head-blob distance
        divided by its model value ``neck_height/2 + head_center`` = 0.261 H; works
        crouched or lying, but the spine's bend makes it less exact.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if xyz.ndim != 3 or xyz.shape[1:] != (6, 3):
        raise ValueError(f"xyz: expected (F, 6, 3), got {xyz.shape}")
    head, torso = xyz[:, BLOB_INDEX["head"]], xyz[:, BLOB_INDEX["torso"]]
    if method == "head_height":
        z = head[:, 2][np.isfinite(head[:, 2])]
        if z.size == 0:
            raise ValueError("xyz: no frame has a finite head blob")
        return float(np.percentile(z, percentile) / _standing_head_ratio())
    if method == "torso_head":
        dist = np.linalg.norm(head - torso, axis=-1)
        dist = dist[np.isfinite(dist)]
        if dist.size == 0:
            raise ValueError("xyz: no frame has finite head and torso blobs")
        unit = BodyDims.from_height(1.0)
        return float(np.median(dist) / (0.5 * unit.neck_height + unit.head_center))
    raise ValueError(f"method: expected 'head_height' or 'torso_head', got {method!r}")


def estimate_dims(xyz: np.ndarray, *, method: str = "head_height", percentile: float = 95.0) -> BodyDims:
    """:meth:`BodyDims.from_height` of :func:`estimate_height` (same arguments)."""
    return BodyDims.from_height(estimate_height(xyz, method=method, percentile=percentile))
