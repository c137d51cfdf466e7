"""Causal smoothing of the per-frame output for live use: the One-Euro filter (issue 12,
deliverable 7). **[our addition]** METHOD.md has no filtering section; §6.3 names
"dynamic or perceptual motion filtering" as the source's future work.

The seed's per-frame pipeline has no memory of the output beyond the trackers'
predictions, so fused blobs and fitted joints jitter by millimetres to centimetres from
frame to frame, which a viewer shows as shaking and an avatar as trembling. A causal
low-pass removes the jitter but delays fast motion; the One-Euro filter (Casiez, Roussel
& Vogel, "1€ Filter: A Simple Speed-based Low-pass Filter for Noisy Input in Interactive
Systems", CHI 2012) trades the two per sample: an exponential low-pass whose cutoff rises
with the signal's speed, so a still subject is smoothed hard and a fast hand is followed
closely. Per element and per sample, with Te the time since the previous sample:

    dx     = (x - x_prev) / Te                      the raw speed (as the authors' code)
    dx_hat = a(Te, d_cutoff) dx + (1 - a) dx_hat_prev
    fc     = min_cutoff + beta |dx_hat|
    x_hat  = a(Te, fc) x + (1 - a) x_hat_prev,      a(Te, fc) = 1 / (1 + tau / Te),
                                                    tau = 1 / (2 pi fc)

At a constant speed v the output trails the input by ``tau = 1/(2 pi fc)`` seconds, i.e.
by ``v / (2 pi (min_cutoff + beta v))`` units, which never exceeds ``1 / (2 pi beta)``
however fast the motion; that is how ``beta`` is chosen (:data:`POSITION_DEFAULT`,
:data:`ANGLE_DEFAULT`).

Time comes from the capture timestamps (``t_us``), never from frame counts, so a
dropped frame (a longer Te) is filtered as the same motion sampled less often. A NaN
element ("not seen") outputs NaN and restarts from its next finite value: no smear of an
old position across a gap.

:class:`SmoothBlobs` filters the fused blobs (:class:`~blobmocap.types.Blobs3D`) and
:class:`SmoothPose` the 23 DOFs of a :class:`~blobmocap.types.Pose`, then recomputes the
joints from the filtered DOFs by forward kinematics (filtering joints directly would
stretch the bones). Angles are filtered on their unwrapped values, see
:class:`SmoothPose`. ``bench/jitter.py`` measures jitter and lag; ``docs/filtering.md``
has the figures.
"""

from __future__ import annotations

import math
import numbers
import operator
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from blobmocap.body import ik
from blobmocap.body.model import BodyDims
from blobmocap.conventions import DOFS, LIMBS
from blobmocap.types import Blobs3D, Pose

__all__ = [
    "ANGLE_DEFAULT",
    "POSITION_DEFAULT",
    "OneEuroConfig",
    "OneEuroFilter",
    "SmoothBlobs",
    "SmoothPose",
    "SmoothPoseConfig",
    "filter_sequence",
]

_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class OneEuroConfig:
    """Settings of the One-Euro filter (module docstring).

    min_cutoff_hz : cutoff at rest, Hz (> 0): lower = smoother when still, more lag.
    beta : how fast the cutoff rises with speed, Hz per (unit/s) of the signal (>= 0;
        Hz per m/s for positions, Hz per rad/s for angles). The lag at any speed is at most
        ``1 / (2 pi beta)`` units.
    d_cutoff_hz : cutoff of the low-pass on the speed estimate, Hz (> 0; the authors' 1 Hz).
    """

    min_cutoff_hz: float
    beta: float
    d_cutoff_hz: float = 1.0

    def __post_init__(self) -> None:
        for name, low, strict in (("min_cutoff_hz", 0.0, True), ("beta", 0.0, False), ("d_cutoff_hz", 0.0, True)):
            value = getattr(self, name)
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
            ok = ok and (value > low if strict else value >= low)
            if not ok:
                bound = "> 0" if strict else ">= 0"
                raise ValueError(f"OneEuroConfig.{name}: expected a finite number {bound}, got {value!r}")


#: Defaults for live use at 30 frames/s, positions (m). At rest the cutoff is 1 Hz: the
#: still subject's small frame-to-frame noise falls 6-7x (torso, head, a hand; white noise
#: 4.3x), and one who holds still for a few tenths of a second does not look frozen.
#: beta = 48 caps the lag of any steady motion at 1 / (2 pi 48) = 3.3 mm per coordinate; a
#: hand moving steadily at 2 m/s trails by 2 / (2 pi (1 + 48 * 2)) = 3.3 mm (tau = 1.6
#: ms). The speed's low-pass at 2 Hz, not the authors' 1 Hz: a kick lasts 0.2 s, and at
#: 1 Hz the speed estimate is still rising when it ends (CMU 11_01's kick at 2-4 m/s:
#: 1.35 cm added lag at 1 Hz, 0.84 cm at 2 Hz; at rest 18 % more jitter left). Figures
#: and alternatives: docs/filtering.md (bench/jitter.py).
POSITION_DEFAULT = OneEuroConfig(min_cutoff_hz=1.0, beta=48.0, d_cutoff_hz=2.0)
#: Defaults for angles (rad): an angle turning at w rad/s moves a limb's end or the head
#: by w L m/s with L = 0.5-0.9 m, so beta = 48 Hz per m/s x ~0.7 m = 32 Hz per rad/s gives
#: the joints the positions' trade-off (lag at most 5 mrad, 3.5 mm at 0.7 m).
ANGLE_DEFAULT = OneEuroConfig(min_cutoff_hz=1.0, beta=32.0, d_cutoff_hz=2.0)


def _alpha(te_s: float, cutoff_hz: np.ndarray | float) -> np.ndarray:
    """The exponential smoothing factor 1 / (1 + tau / Te), tau = 1 / (2 pi fc)."""
    r = _TWO_PI * np.asarray(cutoff_hz, dtype=np.float64) * te_s
    return r / (1.0 + r)


def _time(t_us) -> int:
    try:
        return operator.index(t_us)
    except TypeError:
        raise ValueError(f"t_us: expected an integer number of microseconds, got {t_us!r}") from None


class OneEuroFilter:
    """The One-Euro filter on numpy arrays of any shape, every element independently.

    Use ``f = OneEuroFilter(config)``, then ``y = f(x, t_us)`` once per sample:
    x : array of any shape (the same on every call), float, any unit (NaN = not seen).
    t_us : int, capture time in microseconds, strictly increasing.
    Returns y : float64 array of x's shape, the filtered values (NaN where x is NaN).
    """

    def __init__(self, config: OneEuroConfig = POSITION_DEFAULT) -> None:
        if not isinstance(config, OneEuroConfig):
            raise ValueError(f"OneEuroFilter: config expected a OneEuroConfig, got {type(config).__name__}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget every element's history (the next sample starts afresh)."""
        self._t: int | None = None
        self._x_hat: np.ndarray | None = None  # last output; NaN = no state
        self._dx_hat: np.ndarray | None = None  # filtered speed, unit/s
        self._x_raw: np.ndarray | None = None  # last input

    @property
    def value(self) -> np.ndarray | None:
        """The last output (a copy; NaN where an element has no state), or None."""
        return None if self._x_hat is None else self._x_hat.copy()

    def __call__(self, x: np.ndarray, t_us: int) -> np.ndarray:
        x = np.array(x, dtype=np.float64)
        t = _time(t_us)
        if self._x_hat is None:
            self._x_hat = np.full(x.shape, np.nan)
            self._dx_hat = np.zeros(x.shape)
            self._x_raw = np.full(x.shape, np.nan)
        elif x.shape != self._x_hat.shape:
            raise ValueError(f"x: expected shape {self._x_hat.shape} (as on the first call), got {x.shape}")
        if self._t is not None and t <= self._t:
            raise ValueError(f"t_us: expected a time after the previous sample's {self._t} µs, got {t}")
        finite = np.isfinite(x)
        live = finite & np.isfinite(self._x_hat)
        x_hat, dx_hat = x.copy(), np.zeros(x.shape)  # a fresh start, where not live
        if self._t is not None and live.any():
            cfg = self.config
            te = (t - self._t) * 1e-6
            with np.errstate(invalid="ignore"):
                dx = (x - self._x_raw) / te
                a_d = _alpha(te, cfg.d_cutoff_hz)
                # a x + (1 - a) x_prev, written so that a constant stays exactly constant
                d_new = self._dx_hat + a_d * (dx - self._dx_hat)
                a = _alpha(te, cfg.min_cutoff_hz + cfg.beta * np.abs(d_new))
                x_new = self._x_hat + a * (x - self._x_hat)
            x_hat = np.where(live, x_new, x_hat)
            dx_hat = np.where(live, d_new, dx_hat)
        self._t = t
        self._x_hat, self._dx_hat, self._x_raw = x_hat, dx_hat, x  # NaN where x is NaN
        return x_hat.copy()


def filter_sequence(x: np.ndarray, t_us: np.ndarray, config: OneEuroConfig = POSITION_DEFAULT) -> np.ndarray:
    """The One-Euro filter run causally over a recorded sequence (offline use, benches).

    x : (F, ...) float, samples in time order, any unit (NaN = not seen).
    t_us : (F,) int, capture times in µs, strictly increasing.
    Returns (F, ...) float64: row i is what the live filter outputs at sample i.
    """
    x = np.asarray(x, dtype=np.float64)
    t_us = np.asarray(t_us)
    if x.ndim < 1 or t_us.shape != x.shape[:1]:
        raise ValueError(f"t_us: expected shape ({x.shape[0] if x.ndim else '?'},) to match x {x.shape}, got {t_us.shape}")
    f = OneEuroFilter(config)
    return np.stack([f(xi, ti) for xi, ti in zip(x, t_us.tolist(), strict=True)]) if len(x) else x.copy()


# --------------------------------------------------------------------------- stages
class SmoothBlobs:
    """The One-Euro filter on the fused blobs (``Blobs3D.xyz``, m); views and held pass
    through. Use ``stage = SmoothBlobs().open(config)``, then ``stage.process(blobs)``."""

    def __init__(self) -> None:
        self._filter: OneEuroFilter | None = None

    def open(self, config: OneEuroConfig | None = None) -> SmoothBlobs:
        """config : :class:`OneEuroConfig` (None = :data:`POSITION_DEFAULT`). Returns ``self``."""
        config = POSITION_DEFAULT if config is None else config
        if not isinstance(config, OneEuroConfig):
            raise ValueError(f"SmoothBlobs.open: config expected a OneEuroConfig, got {type(config).__name__}")
        self._filter = OneEuroFilter(config)
        return self

    def process(self, blobs: Blobs3D) -> Blobs3D:
        """blobs : :class:`Blobs3D`, ``xyz (B, 3)`` m world (NaN = unseen).
        Returns a :class:`Blobs3D` with ``xyz`` filtered, the rest unchanged."""
        if self._filter is None:
            raise ValueError("SmoothBlobs.process: call open() first")
        xyz = np.asarray(blobs.xyz)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise ValueError(f"blobs.xyz: expected (B, 3), got {xyz.shape}")
        return Blobs3D(blobs.frame, blobs.t_us, self._filter(xyz, blobs.t_us), blobs.views, blobs.held)

    def close(self) -> None:
        """Forget the history (a later ``process`` starts afresh)."""
        if self._filter is not None:
            self._filter.reset()


@dataclass(frozen=True)
class SmoothPoseConfig:
    """Settings of :class:`SmoothPose`: one :class:`OneEuroConfig` for the pelvis position
    (m) and one for the angles (rad)."""

    position: OneEuroConfig = POSITION_DEFAULT
    angle: OneEuroConfig = ANGLE_DEFAULT

    def __post_init__(self) -> None:
        for name in ("position", "angle"):
            value = getattr(self, name)
            if not isinstance(value, OneEuroConfig):
                raise ValueError(f"SmoothPoseConfig.{name}: expected a OneEuroConfig, got {type(value).__name__}")


_N_DOFS = len(DOFS)
_POS = np.array([DOFS.index(n) for n in ("root_x", "root_y", "root_z")])
_ROT = np.array([DOFS.index(n) for n in ("root_rx", "root_ry", "root_rz")])
#: every other DOF is an angle (rad); the angle filter's vector is [rotvec (3), these]
_SCALAR_ANGLES = np.array([i for i in range(_N_DOFS) if i not in set(_POS) | set(_ROT)])
_SLOT = {int(dof): 3 + k for k, dof in enumerate(_SCALAR_ANGLES)}  # DOF index -> angle vector index
_LAT = np.array([_SLOT[DOFS.index(f"{limb}_lat")] for limb, *_ in LIMBS])
_LON = np.array([_SLOT[DOFS.index(f"{limb}_lon")] for limb, *_ in LIMBS])


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles into (-π, π], rad."""
    return -(np.mod(-a + math.pi, _TWO_PI) - math.pi)


def _nearest_angle(a: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The representative of ``a`` (mod 2π) nearest ``ref``; ``a`` where ref is NaN."""
    return np.where(np.isfinite(ref), ref + _wrap(a - ref), a)


def _nearest_rotvec(v: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """The rotation vector equivalent to ``v`` nearest ``ref`` (3,): (θ + 2πk) a for the
    integer k that puts it closest, θ a = v. ``v`` itself where ref is not finite."""
    if not (np.all(np.isfinite(ref)) and np.all(np.isfinite(v))):
        return v
    theta = float(np.linalg.norm(v))
    if theta < 1e-9:  # near the identity the axis is free: take ref's
        n = float(np.linalg.norm(ref))
        if n < 1e-9:
            return v
        axis, theta = ref / n, 0.0
    else:
        axis = v / theta
    k = round((float(axis @ ref) - theta) / _TWO_PI)
    return v if k == 0 else axis * (theta + _TWO_PI * k)


class SmoothPose:
    """The One-Euro filter on a :class:`Pose`'s 23 DOFs, joints recomputed by forward
    kinematics from the filtered DOFs.

    Use ``stage = SmoothPose().open(fk, config)``, then ``stage.process(pose)``.

    Angles (every DOF but the pelvis position, ``conventions.DOFS``) are filtered on
    unwrapped values: each raw angle is taken as the representative (mod 2π) nearest the
    filter's last output, so +3.1 -> -3.1 rad is a step of 0.08 rad, not -6.2. A limb's
    (lat, lon) may also be its twin (π - lat, lon + π) (the same direction), and the root's
    rotation vector θ a may be any (θ + 2πk) a, whichever is nearest. The filter's own
    rotation vector is re-expressed with an angle in [0, π] when it passes π (a subject
    turning round and round never reaches 2π, where the vector's axis is
    ill-conditioned). The output DOFs are the filtered ones in the raw input's branch
    (nearest the pose stage's own values), so they read like unfiltered ones.
    """

    def __init__(self) -> None:
        self._fk: Callable[[np.ndarray], np.ndarray] | None = None
        self.config: SmoothPoseConfig | None = None

    def open(
        self, fk: BodyDims | Callable[[np.ndarray], np.ndarray], config: SmoothPoseConfig | None = None
    ) -> SmoothPose:
        """fk : the subject's :class:`BodyDims` (joints by ``ik.pose_joints``), or a callable
            dofs (23,) -> joints (J, 3) m world: for a pose stage that measures the subject
            as it goes, ``lambda d: ik.pose_joints(d, pose_stage.dims)`` (its current dims).
        config : :class:`SmoothPoseConfig` (None = defaults). Returns ``self``.
        """
        if isinstance(fk, BodyDims):
            dims = fk
            fk = lambda dofs: ik.pose_joints(dofs, dims)  # noqa: E731
        elif not callable(fk):
            raise ValueError(f"SmoothPose.open: fk expected BodyDims or a callable, got {type(fk).__name__}")
        config = SmoothPoseConfig() if config is None else config
        if not isinstance(config, SmoothPoseConfig):
            raise ValueError(f"SmoothPose.open: config expected a SmoothPoseConfig, got {type(config).__name__}")
        self._fk, self.config = fk, config
        self._position = OneEuroFilter(config.position)
        self._angle = OneEuroFilter(config.angle)
        return self

    def close(self) -> None:
        """Forget the history (a later ``process`` starts afresh)."""
        if self._fk is not None:
            self._position.reset()
            self._angle.reset()

    def process(self, pose: Pose) -> Pose:
        """pose : :class:`Pose`, ``dofs (23,)`` in ``conventions.DOFS`` order (m, rad).
        Returns a :class:`Pose` with the filtered ``dofs``, ``joints = fk(dofs) (J, 3)``
        m world; frame, t_us and flags unchanged."""
        if self._fk is None:
            raise ValueError("SmoothPose.process: call open() first")
        dofs = np.asarray(pose.dofs, dtype=np.float64)
        if dofs.shape != (_N_DOFS,):
            raise ValueError(f"pose.dofs: expected ({_N_DOFS},), got {dofs.shape}")
        raw = np.concatenate([dofs[_ROT], dofs[_SCALAR_ANGLES]])  # the angle filter's vector
        if not np.all(np.isfinite(raw[:3])):
            raw[:3] = np.nan  # a rotation vector is one thing: all or nothing
        unwrapped, twin = self._unwrap(raw, self._angle.value)
        filtered = self._angle(unwrapped, pose.t_us)
        self._rechart_rotvec()
        out = np.empty(_N_DOFS)
        out[_POS] = self._position(dofs[_POS], pose.t_us)
        out[_ROT] = _nearest_rotvec(filtered[:3], raw[:3])
        ang = filtered[3:].copy()
        lat, lon = _LAT - 3, _LON - 3
        ang[lat] = np.where(twin, math.pi - ang[lat], ang[lat])  # back to the raw's chart
        ang[lon] = np.where(twin, ang[lon] - math.pi, ang[lon])
        out[_SCALAR_ANGLES] = _nearest_angle(ang, raw[3:])
        return Pose(pose.frame, pose.t_us, out, np.asarray(self._fk(out), dtype=np.float64), pose.flags)

    @staticmethod
    def _unwrap(raw: np.ndarray, prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The raw angle vector in the filter's chart (nearest its last output ``prev``),
        and per limb whether (lat, lon) was taken as its twin (4,) bool."""
        twin = np.zeros(len(_LAT), dtype=bool)
        if prev is None:
            return raw, twin
        u = _nearest_angle(raw, prev)
        u[:3] = _nearest_rotvec(raw[:3], prev[:3])
        lat0, lon0 = prev[_LAT], prev[_LON]
        b_lat, b_lon = _nearest_angle(math.pi - raw[_LAT], lat0), _nearest_angle(raw[_LON] + math.pi, lon0)
        with np.errstate(invalid="ignore"):
            twin = (b_lat - lat0) ** 2 + (b_lon - lon0) ** 2 < (u[_LAT] - lat0) ** 2 + (u[_LON] - lon0) ** 2
        u[_LAT] = np.where(twin, b_lat, u[_LAT])
        u[_LON] = np.where(twin, b_lon, u[_LON])
        return u, twin

    def _rechart_rotvec(self) -> None:
        """Past an angle of π, re-express the filter's rotation vector θ a as (θ - 2π) a
        (the same rotation), its last input likewise, and its speed through the chart
        change's Jacobian (the part along a is kept, the part across scales by 1 - 2π/θ)."""
        f = self._angle
        v = f._x_hat[:3]
        theta = float(np.linalg.norm(v))
        if not (math.isfinite(theta) and theta > math.pi):
            return
        axis = v / theta
        scale = 1.0 - _TWO_PI / theta
        d = f._dx_hat[:3]
        along = axis * float(axis @ d)
        f._x_hat[:3] = v * scale
        f._x_raw[:3] = _nearest_rotvec(f._x_raw[:3], f._x_hat[:3])
        f._dx_hat[:3] = along + (d - along) * scale
