"""The maths of the virtual ball that the avatar kicks (METHOD.md §6.2): one time step of a
ball under gravity, bouncing on the floor and off the walls of the capture area, and
struck by moving limbs, with a swept test so that a fast foot cannot pass through it.

Pure numpy, no state; the scene stage (:mod:`blobmocap.stages.scene`) holds the ball and
the limbs' last positions and calls :func:`step` once per frame.

Model (**[our choice]**; the seed only says that "collision is judged by the distance
between the foot and the ball; on a collision the ball bounces back"):

- The ball is a point mass with a radius: no spin, no air drag. Its mass does not enter
  the maths (gravity and an infinitely heavy limb are both independent of it).
- Floor (z = 0) and walls (an axis-aligned box [xmin, xmax] x [ymin, ymax], no ceiling):
  the normal velocity is reflected with a restitution e; at the floor a Coulomb impulse
  also slows the tangential velocity (at most ``mu (1 + e) |v_n|``, never reversing it);
  the walls are frictionless. A bounce that leaves less than ``rest_speed_mps`` of
  normal speed ends the bouncing (a hop of 0.13 mm at 0.05 m/s) and the ball rolls.
- Rolling: a ball on the floor decelerates at ``rolling_resistance * g`` against its
  horizontal velocity until it stops (rolling resistance as a dimensionless coefficient,
  as for wheels; spin is not modelled, so there is no slip-to-roll transition).
- Limbs are capsules (a segment with a radius; a hand may be a segment of zero length, a
  sphere) whose two end points move linearly in time during the step, from their pose at
  the start to their pose at the end: the limb's velocity is the step's mean (see
  :mod:`blobmocap.stages.scene` for what that costs a kick at 30 frames/s). A limb is
  infinitely heavy (a leg against a 0.43 kg ball): at contact the ball's velocity *relative to the limb's contact point* is
  reflected along the contact normal with restitution ``e_kick`` and its tangential part
  slowed by Coulomb friction, so the limb's velocity is passed on: a ball at rest struck
  head-on by a foot at v leaves at (1 + e_kick) v. A contact leaves at least
  ``rest_speed_mps`` of relative normal speed, so a foot pushing the ball along (against
  its rolling resistance) is a dribble of separate touches, not an infinite series of
  ever closer ones.

Integration is event-driven, so it is exact between events and does not depend on the
frame rate: within a step the ball's path is a parabola (in flight) or a straight
decelerating line (rolling); the first event among floor, walls, the rolling ball
stopping and the limbs is found, the ball is moved to it, the event is resolved, and the
search goes on from there, for at most ``max_events`` collisions per step (the rest of a
step that hits the cap moves the ball without limbs and keeps it inside the box). Floor
and wall events are roots of quadratics. The limb test (:func:`sweep_capsule`) is a
swept test: the gap between ball and capsule, ``d(t) = |c(t) - segment(t)| - (r + R)``,
changes no faster than ``L = max |c'| + max(|a'|, |b'|)`` (the distance to a segment is
1-Lipschitz in the point and in the end points), so sampling it every ``h`` with
``L h <= sweep_tol_m`` finds every contact that presses in by more than ``sweep_tol_m /
2`` (1 mm by default: 0.5 mm) and bisection then finds its time. This is how a foot
moving 10 m/s at 30 frames/s (33 cm a frame, three ball radii) still hits the ball it
passes through between two frames. The number of samples is capped (``max_samples``).

Convention:
    Positions m world (z up, floor z = 0), velocities m/s, times s measured from the start
    of the step. ``xyz``, ``vel`` are (3,) float64. Limb end points are (L, 2, 3) float64:
    limb, (start, end) of its segment, coordinate; a limb with any NaN end point at either
    end of the step is not seen and does not collide.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "BallPhysics",
    "Contact",
    "StepResult",
    "first_crossing",
    "floor_bounce",
    "fly",
    "keep_inside",
    "kick_response",
    "segment_distance",
    "step",
    "sweep_capsule",
    "wall_bounce",
]

#: Below this gap (m) a ball counts as touching a plane (floor or wall).
_TOUCH_M = 1e-9
#: Bisection of a limb contact's time stops at this width (s).
_BISECT_S = 1e-9


@dataclass(frozen=True)
class BallPhysics:
    """The physical constants of one ball and its scene. No defaults here: they live in
    :class:`blobmocap.stages.scene.SceneConfig`, whose ``physics()`` builds this.

    radius_m : the ball's radius, m (> 0).
    gravity_mps2 : g, m/s² (>= 0), along -z.
    floor_restitution, wall_restitution, kick_restitution : e in [0, 1] of the floor, the
        walls and the limbs.
    floor_friction, kick_friction : Coulomb coefficients (>= 0) on the tangential
        velocity at a floor bounce and at a limb contact.
    rolling_resistance : dimensionless (>= 0); a rolling ball decelerates at this x g.
    walls_m : (xmin, xmax, ymin, ymax) m, the box the ball's surface stays in (each side
        wider than the ball), or None for no walls.
    rest_speed_mps : a floor bounce leaving less normal speed than this ends in rolling,
        and a limb contact leaves at least this much relative normal speed (> 0: each ends
        an infinite series of ever smaller bounces; a push becomes a dribble).
    sweep_tol_m : the swept limb test's sampling, m of relative motion between samples
        (> 0); a contact pressing in less than half of it may be missed.
    max_events : collisions resolved per step at most (>= 1).
    max_samples : samples of one swept limb test at most (>= 1).
    """

    radius_m: float
    gravity_mps2: float
    floor_restitution: float
    floor_friction: float
    rolling_resistance: float
    wall_restitution: float
    walls_m: tuple[float, float, float, float] | None
    kick_restitution: float
    kick_friction: float
    rest_speed_mps: float
    sweep_tol_m: float
    max_events: int
    max_samples: int

    def __post_init__(self) -> None:
        checks = (
            ("radius_m", 0.0, math.inf, True),
            ("gravity_mps2", 0.0, math.inf, False),
            ("floor_restitution", 0.0, 1.0, False),
            ("floor_friction", 0.0, math.inf, False),
            ("rolling_resistance", 0.0, math.inf, False),
            ("wall_restitution", 0.0, 1.0, False),
            ("kick_restitution", 0.0, 1.0, False),
            ("kick_friction", 0.0, math.inf, False),
            ("rest_speed_mps", 0.0, math.inf, True),
            ("sweep_tol_m", 0.0, math.inf, True),
        )
        for name, low, high, strict in checks:
            value = getattr(self, name)
            ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
            ok = ok and (value > low if strict else value >= low) and value <= high
            if not ok:
                span = f"in [{low:g}, {high:g}]" if math.isfinite(high) else ("> 0" if strict else ">= 0")
                raise ValueError(f"BallPhysics.{name}: expected a finite number {span}, got {value!r}")
        for name in ("max_events", "max_samples"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Integral) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"BallPhysics.{name}: expected an integer >= 1, got {value!r}")
        if self.walls_m is not None:
            w = self.walls_m
            ok = len(w) == 4 and all(isinstance(x, numbers.Real) and math.isfinite(x) for x in w)
            if not ok or w[1] - w[0] <= 2 * self.radius_m or w[3] - w[2] <= 2 * self.radius_m:
                raise ValueError(
                    "BallPhysics.walls_m: expected finite (xmin, xmax, ymin, ymax) with each side "
                    f"wider than the ball ({2 * self.radius_m:g} m), got {w!r}"
                )


class Contact(NamedTuple):
    """A ball-limb contact found by :func:`sweep_capsule`.

    t_s : the time of contact, s from the start of the swept interval.
    normal : (3,) unit vector from the limb's surface into the ball.
    point : (3,) m, the closest point of the limb's segment to the ball's centre.
    point_vel : (3,) m/s, the velocity of that point of the limb.
    gap_m : the gap then, m (<= 0: touching, or inside by that much).
    """

    t_s: float
    normal: np.ndarray
    point: np.ndarray
    point_vel: np.ndarray
    gap_m: float


class StepResult(NamedTuple):
    """What :func:`step` returns.

    xyz, vel : (3,) float64, the ball's centre (m) and velocity (m/s) at the end of the step.
    hits : ((limb index, t_s), ...), every limb contact in the step in time order.
    events : the number of collisions resolved (floor, walls, limbs).
    capped : True when ``max_events`` was reached (the step's rest ignored the limbs).
    """

    xyz: np.ndarray
    vel: np.ndarray
    hits: tuple[tuple[int, float], ...]
    events: int
    capped: bool


def _vec3(name: str, x) -> np.ndarray:
    a = np.array(x, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected a finite (3,) vector, got shape {a.shape}")
    return a


def fly(xyz: np.ndarray, vel: np.ndarray, acc: np.ndarray, t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Constant-acceleration motion: ``xyz + vel t + acc t² / 2`` and ``vel + acc t``.

    xyz (m), vel (m/s), acc (m/s²) : (..., 3); t_s : s. Returns (xyz, vel) at t.
    """
    xyz, vel, acc = (np.asarray(v, dtype=np.float64) for v in (xyz, vel, acc))
    return xyz + vel * t_s + 0.5 * acc * (t_s * t_s), vel + acc * t_s


def _reflect(
    vel: np.ndarray,
    point_vel: np.ndarray,
    normal: np.ndarray,
    restitution: float,
    friction: float,
    min_separation: float = 0.0,
) -> np.ndarray:
    """The ball's velocity after an impulse from an infinitely heavy surface (normal into
    the ball, moving at point_vel): relative normal velocity reflected with restitution
    (and at least ``min_separation``), relative tangential velocity slowed by Coulomb
    friction (never reversed)."""
    w = vel - point_vel
    wn = float(w @ normal)
    if wn >= 0.0:  # separating or sliding along: no impulse
        return vel.copy()
    jn = max(-restitution * wn, min_separation) - wn  # normal impulse per unit mass, m/s
    wt = w - wn * normal
    st = float(np.linalg.norm(wt))
    w_after = w + jn * normal
    if st > 0.0 and friction > 0.0:
        w_after = w_after - min(friction * jn, st) * (wt / st)
    return point_vel + w_after


def kick_response(
    vel: np.ndarray,
    point_vel: np.ndarray,
    normal: np.ndarray,
    *,
    restitution: float,
    friction: float,
    min_separation_mps: float = 0.0,
) -> np.ndarray:
    """The ball's velocity after contact with an infinitely heavy limb.

    vel : (3,) m/s, the ball's velocity; point_vel : (3,) m/s, the limb's contact point's;
    normal : (3,) unit, from the limb into the ball. restitution : e_kick in [0, 1];
    friction : Coulomb coefficient >= 0. With w = vel - point_vel and w_n = w . n < 0
    (approaching), the answer is ``point_vel + w - (1 + e) w_n n - f t``, f = min(mu (1 + e)
    |w_n|, |w_t|) along the unit tangential slip t; ``vel`` unchanged when w_n >= 0.
    min_separation_mps : the least relative normal speed after the contact, m/s (>= 0): a
    slow contact leaves at this instead of ``-e w_n`` (the normal impulse, and the friction
    limit, grow to match), so that a limb pushing the ball is a contact every so often, not
    an endless series of ever closer ones. Returns (3,) m/s.
    """
    return _reflect(
        _vec3("vel", vel), _vec3("point_vel", point_vel), _vec3("normal", normal), restitution, friction,
        min_separation_mps,
    )


def floor_bounce(vel: np.ndarray, *, restitution: float, friction: float, rest_speed_mps: float) -> np.ndarray:
    """The ball's velocity after touching the floor (normal +z).

    vel : (3,) m/s. The downward vz becomes ``-e vz`` (0 when that is below
    ``rest_speed_mps``: the ball rolls), the horizontal velocity loses at most ``friction
    (1 + e) |vz|`` in magnitude. An upward or zero vz is returned unchanged. Returns (3,) m/s.
    """
    v = _reflect(_vec3("vel", vel), np.zeros(3), np.array([0.0, 0.0, 1.0]), restitution, friction)
    if v[2] < rest_speed_mps:
        v[2] = 0.0
    return v


def wall_bounce(vel: np.ndarray, axis: int, side: int, *, restitution: float) -> np.ndarray:
    """The ball's velocity after touching a frictionless wall.

    vel : (3,) m/s; axis : 0 (a wall of constant x) or 1 (constant y); side : -1 for the
    lower wall (xmin / ymin), +1 for the upper. A velocity into the wall has that
    component reflected with restitution; one away from it is returned unchanged.
    """
    v = _vec3("vel", vel).copy()
    if axis not in (0, 1) or side not in (-1, 1):
        raise ValueError(f"wall_bounce: expected axis 0/1 and side -1/+1, got {axis!r}, {side!r}")
    if v[axis] * side > 0.0:
        v[axis] = -restitution * v[axis]
    return v


def first_crossing(c0: float, c1: float, c2: float, t_max: float) -> float | None:
    """The first time in [0, t_max] at which a gap ``f(t) = c0 + c1 t + c2 t²`` (m) reaches
    0 while closing (f' < 0): 0 when it is touching (c0 <= 1 nm) and closing; a later root
    when it is touching and opening (the ball comes back down); None when there is none.
    A tangential touch (a double root) is not a crossing.
    """
    if c0 <= _TOUCH_M and c1 < 0.0:
        return 0.0
    roots: list[float] = []
    if abs(c2) < 1e-300:
        if c1 != 0.0:
            roots.append(-c0 / c1)
    else:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc < 0.0:
            return None
        q = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
        if q != 0.0:
            roots += [q / c2, c0 / q]
        else:
            roots.append(0.0)
    best = None
    for t in roots:
        if 0.0 < t <= t_max and c1 + 2.0 * c2 * t < 0.0 and (best is None or t < best):
            best = t
    return best


def segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distance from points to segments, broadcast over leading axes.

    c : (..., 3) m, the points; a, b : (..., 3) m, the segments' end points (a == b is a
    point). Returns (dist (...) m, closest (..., 3) m on the segment, s (...) in [0, 1],
    the closest point's parameter: closest = a + s (b - a)).
    """
    ab = b - a
    den = np.sum(ab * ab, axis=-1)
    num = np.sum((c - a) * ab, axis=-1)
    s = np.where(den > 0.0, np.clip(num / np.where(den > 0.0, den, 1.0), 0.0, 1.0), 0.0)
    q = a + s[..., None] * ab
    return np.linalg.norm(c - q, axis=-1), q, s


def sweep_capsule(
    xyz: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    va: np.ndarray,
    vb: np.ndarray,
    *,
    radius_m: float,
    duration_s: float,
    tol_m: float,
    max_samples: int,
) -> Contact | None:
    """The first contact in [0, duration_s] between a moving ball and a moving capsule.

    The ball's centre moves as ``c(t) = xyz + vel t + acc t² / 2``; the capsule's segment
    end points as ``a + va t`` and ``b + vb t`` (all (3,), m, m/s, m/s²); radius_m is the
    sum of the ball's and the capsule's radii (m). The gap ``d(t) = |c(t) - segment(t)| -
    radius_m`` is sampled every h with ``L h <= tol_m`` (module docstring; at most
    ``max_samples`` samples), a sign change narrowed down to 1 ns. A contact counts only while
    closing (the ball's velocity relative to the contact point has a negative normal
    component): a ball touching and separating, right after a resolved contact, is not
    struck again; one already inside the capsule is struck at the first sample at which it
    closes in (:func:`step` then moves it out along the normal). Returns a
    :class:`Contact`, or None.
    """
    xyz, vel, acc, a, b, va, vb = (np.asarray(v, dtype=np.float64) for v in (xyz, vel, acc, a, b, va, vb))

    def at(t):
        """(gap (...) m, centre (..., 3), closest (..., 3), s (...), closing (...) bool) at t."""
        t = np.asarray(t, dtype=np.float64)[..., None]
        c = xyz + vel * t + 0.5 * acc * t * t
        d, q, s = segment_distance(c, a + va * t, b + vb * t)
        u = (1.0 - s[..., None]) * va + s[..., None] * vb  # the limb's point's velocity
        w = (vel + acc * t) - u  # relative velocity
        closing = np.sum(w * (c - q), axis=-1) < 0.0
        # the centre on the segment: closing if they move at all (it is pushed back out)
        closing = np.where(d > 1e-12, closing, np.sum(w * w, axis=-1) > 0.0)
        return d - radius_m, c, q, s, closing

    def contact(t: float) -> Contact | None:
        gap, c, q, s, closing = at(t)
        if not closing:
            return None
        s = float(s)
        u = (1.0 - s) * va + s * vb
        n = c - q
        norm = float(np.linalg.norm(n))
        if norm > 1e-12:
            n = n / norm
        else:  # the centre on the segment: push the ball back the way it came
            w = vel + acc * t - u
            n = -w / float(np.linalg.norm(w))  # not 0: closing says they move
        return Contact(float(t), n, q, u, float(gap))

    lip = float(np.linalg.norm(vel) + np.linalg.norm(acc) * duration_s + max(np.linalg.norm(va), np.linalg.norm(vb)))
    ends = at(np.array([0.0, duration_s]))[0]
    g0, g1 = float(ends[0]), float(ends[1])
    if g0 > 0.0 and g1 > 0.0 and g0 + g1 > lip * duration_s:  # the Lipschitz bound: never closer than 0
        return None
    n = int(min(max(math.ceil(lip * duration_s / tol_m), 1), max_samples)) if duration_s > 0.0 else 0
    ts = np.linspace(0.0, duration_s, n + 1)
    g, *_, closing = at(ts)
    inside = g <= 0.0
    crossing = np.r_[False, inside[1:] & ~inside[:-1]]
    for k in np.flatnonzero(inside & (crossing | closing)):
        if not crossing[k]:  # inside already, and closing from this sample on
            return contact(float(ts[k]))
        lo, hi = float(ts[k - 1]), float(ts[k])
        while hi - lo > _BISECT_S:  # 32-way bisection: 4 rounds from 0.1 ms to 1 ns
            sub = np.linspace(lo, hi, 33)
            j = int(np.argmax(at(sub[1:])[0] <= 0.0))  # g(lo) > 0 >= g(hi): there is one
            lo, hi = float(sub[j]), float(sub[j + 1])
        hit = contact(hi)
        if hit is not None:
            return hit
    return None


def keep_inside(xyz: np.ndarray, vel: np.ndarray, physics: BallPhysics) -> tuple[np.ndarray, np.ndarray]:
    """The ball put above the floor and inside the walls, its velocity into them reflected
    (a start outside, or the rest of a step that hit the event cap).

    xyz : (3,) m; vel : (3,) m/s. Returns new (xyz, vel).
    """
    xyz, vel = _vec3("xyz", xyz).copy(), _vec3("vel", vel).copy()
    _keep_inside(xyz, vel, physics)
    return xyz, vel


def _keep_inside(xyz: np.ndarray, vel: np.ndarray, physics: BallPhysics) -> None:
    """:func:`keep_inside` in place."""
    r = physics.radius_m
    if xyz[2] < r:
        xyz[2] = r
        vel[:] = floor_bounce(
            vel, restitution=physics.floor_restitution, friction=physics.floor_friction,
            rest_speed_mps=physics.rest_speed_mps,
        )
    if physics.walls_m is not None:
        for axis in (0, 1):
            lo, hi = physics.walls_m[2 * axis] + r, physics.walls_m[2 * axis + 1] - r
            for side, bound in ((-1, lo), (1, hi)):
                if (xyz[axis] - bound) * side > 0.0:
                    xyz[axis] = bound
                    vel[:] = wall_bounce(vel, axis, side, restitution=physics.wall_restitution)


def _motion(xyz: np.ndarray, vel: np.ndarray, physics: BallPhysics) -> tuple[np.ndarray, float]:
    """In place: a ball touching the floor without a hop is put on it (z = r, vz = 0).
    Returns (acceleration (3,) m/s², how long it holds, s: inf, or until a rolling ball
    stops)."""
    r, g = physics.radius_m, physics.gravity_mps2
    if xyz[2] <= r + _TOUCH_M and abs(vel[2]) < physics.rest_speed_mps:
        xyz[2], vel[2] = r, 0.0
        speed = math.hypot(vel[0], vel[1])
        decel = physics.rolling_resistance * g
        if speed == 0.0 or decel == 0.0:
            return np.zeros(3), math.inf
        return np.array([-vel[0] / speed * decel, -vel[1] / speed * decel, 0.0]), speed / decel
    return np.array([0.0, 0.0, -g]), math.inf


def step(
    xyz: np.ndarray,
    vel: np.ndarray,
    dt_s: float,
    physics: BallPhysics,
    limbs0: np.ndarray | None = None,
    limbs1: np.ndarray | None = None,
    radii_m: np.ndarray | None = None,
) -> StepResult:
    """One time step of the ball (module docstring: event-driven, exact between events).

    xyz : (3,) m, the ball's centre at the start; vel : (3,) m/s; dt_s : s (>= 0).
    physics : :class:`BallPhysics`.
    limbs0, limbs1 : (L, 2, 3) m world, the limbs' segments (start, end point) at the start
        and at the end of the step, moving linearly in between (NaN: that limb does not
        collide); None for no limbs. radii_m : (L,) m, the capsules' radii (>= 0).
    Returns a :class:`StepResult`. Deterministic: the same inputs give bit-identical
    outputs. A ball starting under the floor or outside the walls is first put back.
    """
    p, v = _vec3("xyz", xyz).copy(), _vec3("vel", vel).copy()
    if not (isinstance(dt_s, numbers.Real) and math.isfinite(dt_s) and dt_s >= 0.0):
        raise ValueError(f"dt_s: expected a finite time >= 0 s, got {dt_s!r}")
    if not isinstance(physics, BallPhysics):
        raise ValueError(f"physics: expected a BallPhysics, got {type(physics).__name__}")
    dt_s = float(dt_s)
    if limbs0 is None and limbs1 is None:
        seen = np.zeros(0, dtype=np.int64)
    else:
        l0, l1 = np.asarray(limbs0, dtype=np.float64), np.asarray(limbs1, dtype=np.float64)
        if l0.ndim != 3 or l0.shape[1:] != (2, 3) or l1.shape != l0.shape:
            raise ValueError(f"limbs0, limbs1: expected two (L, 2, 3) arrays, got {l0.shape} and {l1.shape}")
        rad = np.asarray(radii_m, dtype=np.float64)
        if rad.shape != (l0.shape[0],) or not np.all(np.isfinite(rad) & (rad >= 0.0)):
            raise ValueError(f"radii_m: expected ({l0.shape[0]},) finite radii >= 0 m, got {rad!r}")
        seen = np.flatnonzero(np.all(np.isfinite(l0) & np.isfinite(l1), axis=(1, 2)))
        if dt_s == 0.0:
            seen = seen[:0]
        if seen.size:
            lv = (l1 - l0) / dt_s  # (L, 2, 3) m/s, the end points' velocities
    r = physics.radius_m
    _keep_inside(p, v, physics)
    hits: list[tuple[int, float]] = []
    t, events = 0.0, 0
    while t < dt_s and events < physics.max_events:
        acc, holds = _motion(p, v, physics)
        span = min(dt_s - t, holds)
        best_t, best = span, None
        if acc[2] < 0.0:  # in flight: the floor
            tf = first_crossing(p[2] - r, v[2], 0.5 * acc[2], span)
            if tf is not None and tf < best_t:
                best_t, best = tf, ("floor",)
        if physics.walls_m is not None:
            for axis in (0, 1):
                lo, hi = physics.walls_m[2 * axis] + r, physics.walls_m[2 * axis + 1] - r
                for side, c0, c1, c2 in (
                    (-1, p[axis] - lo, v[axis], 0.5 * acc[axis]),
                    (1, hi - p[axis], -v[axis], -0.5 * acc[axis]),
                ):
                    tw = first_crossing(c0, c1, c2, best_t)
                    if tw is not None and (tw < best_t or best is None):
                        best_t, best = tw, ("wall", axis, side)
        for i in seen:
            ends = l0[i] + lv[i] * t
            hit = sweep_capsule(
                p, v, acc, ends[0], ends[1], lv[i, 0], lv[i, 1], radius_m=r + float(rad[i]),
                duration_s=best_t, tol_m=physics.sweep_tol_m, max_samples=physics.max_samples,
            )
            if hit is not None and (hit.t_s < best_t or best is None):
                best_t, best = hit.t_s, ("limb", int(i), hit)
        p, v = fly(p, v, acc, best_t)
        if best is None:
            if span >= dt_s - t:
                t = dt_s
            else:  # the rolling ball stops
                t += span
                v[:2] = 0.0
            continue
        t += best_t
        events += 1
        if best[0] == "floor":
            p[2] = r
            v = floor_bounce(
                v, restitution=physics.floor_restitution, friction=physics.floor_friction,
                rest_speed_mps=physics.rest_speed_mps,
            )
        elif best[0] == "wall":
            _, axis, side = best
            p[axis] = physics.walls_m[2 * axis + (side > 0)] - side * r
            v = wall_bounce(v, axis, side, restitution=physics.wall_restitution)
        else:
            _, i, hit = best
            v = _reflect(
                v, hit.point_vel, hit.normal, physics.kick_restitution, physics.kick_friction,
                physics.rest_speed_mps,
            )
            if hit.gap_m < 0.0:  # inside (by at most the sampling's half tolerance, or a start
                # inside): out along the normal, so that a push is a series of separate contacts
                p = p - hit.gap_m * hit.normal
                _keep_inside(p, v, physics)
            hits.append((i, t))
    capped = t < dt_s
    if capped:  # the event cap: move on without the limbs, kept inside
        acc, holds = _motion(p, v, physics)
        rest = dt_s - t
        p, v = fly(p, v, acc, min(rest, holds))
        if holds < rest:
            v[:2] = 0.0
        _keep_inside(p, v, physics)
    return StepResult(p, v, tuple(hits), events, capped)
