"""The scene after the pose: a virtual ball that the avatar kicks (METHOD.md §6.2, in the
RRM of §1, which "computes reactions" beside rendering).

The seed's online demonstration is a soccer scene: the avatar, reproduced in real time,
kicks a virtual ball; "collision is judged by the distance between the foot and the ball;
on a collision the ball bounces back". This stage is that scene's physics, one step per
pose: the ball (radius, gravity, floor bounce with restitution and friction, rolling
resistance, the walls of the capture area) and its collisions with the feet, and the hands
too, each limb a capsule around two of the pose's joints (the foot ankle -> toe end
point, the hand wrist -> hand end point), whose velocity is passed on at contact. The
maths, and the choices of the model (no spin, infinitely heavy limbs, a swept test so that
a 10 m/s foot at 30 frames/s cannot pass through the ball), are in
:mod:`blobmocap.geometry.ballistics`.

Per frame (:meth:`Scene.process`): the step's duration is the difference of the packets'
capture times ``t_us`` (never a frame count, so a dropped frame is a longer step), and
each limb moves linearly from its joints in the previous pose to those in this one (its
velocity: the last two poses). A limb with a NaN joint in either pose is not seen and
does not collide; the first frame, and the first after a gap longer than
``SceneConfig.max_gap_s``, only record the limbs (the ball moves on without them). The
limb that touched the ball is reported in ``BallState.hit`` on the frame of the contact
(the first one, when two touch it within one step).
Offline, the same poses give the same ball, bit for bit.

What the frame rate costs: the stage's maths is exact between poses (the same steady
kick gives the same ball at 30 and at 60 frames/s to 1e-9 m), but a limb's velocity is
the mean over the step between two poses, so a swing that changes speed within a frame
passes on a speed that depends on where the contact falls in the frame. A swing peaking
at 4 m/s (up to 42 m/s², 1.4 m/s in a 30 fps frame) sent the ball off at 6.18 m/s from
30 fps poses and 6.37 m/s from 60 fps ones (tests/stages/test_scene.py). A quadratic
through the last three poses was tried and is no better: near the peak of the swing,
where kicks meet the ball, it overshoots (6.5-6.6 m/s at 30 fps against 6.3-6.4 m/s from
240 fps poses).
"""

from __future__ import annotations

import math
import numbers
import operator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from blobmocap.conventions import DEFAULT_FPS, JOINT_INDEX, JOINTS, US_PER_S
from blobmocap.geometry import ballistics
from blobmocap.types import BallState, PoseFrame, SceneFrame

__all__ = ["DEFAULT_LIMBS", "KickMoment", "LimbCapsule", "Scene", "SceneConfig", "find_kick"]


@dataclass(frozen=True)
class LimbCapsule:
    """A body part the ball collides with: a capsule of ``radius_m`` around the segment
    from joint ``start`` to joint ``end`` (``conventions.JOINTS`` names; the same joint
    twice for a sphere). ``name`` is what ``BallState.hit`` reports."""

    name: str
    start: str
    end: str
    radius_m: float

    def __post_init__(self) -> None:
        for joint in (self.start, self.end):
            if joint not in JOINT_INDEX:
                raise ValueError(f"LimbCapsule {self.name!r}: unknown joint {joint!r} (conventions.JOINTS)")
        r = self.radius_m
        if not (isinstance(r, numbers.Real) and math.isfinite(r) and 0.0 <= r < 1.0):
            raise ValueError(f"LimbCapsule {self.name!r}: radius_m expected in [0, 1) m, got {r!r}")


#: Feet and hands, radii in metres. Foot: the ankle joint sits ~7 cm above the sole
#: (0.039 H) and the foot is ~10 cm broad (0.055 H, Drillis & Contini), so a 4.5 cm
#: capsule about the ankle -> toe line covers instep, sole and toe cap. Hand: wrist -> hand
#: end point with 4 cm, between half the palm's breadth (~5 cm) and the closed hand's
#: thickness (~3 cm). In metres, not fractions of the subject's height: the stage gets
#: poses, not the subject's dimensions, and adults' foot and hand breadths differ by about
#: +-5 mm, less than the error of the pose's end points (cm).
DEFAULT_LIMBS: tuple[LimbCapsule, ...] = (
    LimbCapsule("left_foot", "left_ankle", "left_toe", 0.045),
    LimbCapsule("right_foot", "right_ankle", "right_toe", 0.045),
    LimbCapsule("left_hand", "left_wrist", "left_hand_tip", 0.04),
    LimbCapsule("right_hand", "right_wrist", "right_hand_tip", 0.04),
)


@dataclass(frozen=True)
class SceneConfig:
    """Settings of the scene (physical; see :class:`ballistics.BallPhysics` for the model).

    radius_m, mass_kg : a size-5 football (FIFA: 68-70 cm round, 410-450 g). The mass is
        recorded for the renderer and exports; it does not enter the motion (the limbs are
        infinitely heavy, ballistics module docstring).
    gravity_mps2 : 9.81.
    floor_restitution : 0.65, a football dropped on a hard floor (FIFA's rebound test:
        from 2 m it must come back 120-165 cm, e = sqrt(h1/h0) = 0.77-0.91; a studio floor
        with a carpet or a sports mat, and a ball at a lower pressure, give less; 0.65 lets
        the bounces die out within a second or two).
    floor_friction : 0.3, Coulomb coefficient at a bounce (rubber on a floor is 0.5-0.8,
        but without spin the full coefficient would stop too much horizontal speed).
    rolling_resistance : 0.1, a ball on grass or a carpet: it decelerates at 0.98 m/s², so
        a 3 m/s kick rolls 4.6 m, about the capture area's width (before the walls).
    wall_restitution : 0.6, a padded wall or a rebound board.
    walls_m : (xmin, xmax, ymin, ymax), the capture area's box, +-2.5 m; None: no walls.
    kick_restitution : 0.6: against an infinitely heavy foot a ball at rest leaves at
        (1 + e) = 1.6 times the foot's speed, the top of the ball-to-foot speed ratios
        usually reported for instep kicks (about 1.2-1.6; a real foot's finite effective
        mass gives less, which the model leaves out for a livelier game).
    kick_friction : 0.3, Coulomb coefficient on the tangential slip at a limb contact.
    rest_speed_mps : 0.05, a bounce with less normal speed (a hop of 0.13 mm) rolls.
    start_xyz : (0.6, 0.0, 0.11), the ball at rest on the floor at the start and after
        ``reset()`` without a place: 0.6 m from the capture area's centre along +x.
    limbs : :data:`DEFAULT_LIMBS` (both feet and both hands).
    max_gap_s : 0.2, a step longer than this (a stall, lost frames) does not sweep the
        limbs: their straight-line motion over it would be a guess (the ball moves on).
    sweep_tol_m : 0.001, relative motion between samples of the swept limb test (a
        contact pressing in less than 0.5 mm may be missed).
    max_events : 32 collisions per step at most; max_samples : 4096 samples per swept
        test at most (full accuracy up to 4 m of relative motion in one step).
    """

    radius_m: float = 0.11
    mass_kg: float = 0.43
    gravity_mps2: float = 9.81
    floor_restitution: float = 0.65
    floor_friction: float = 0.3
    rolling_resistance: float = 0.1
    wall_restitution: float = 0.6
    walls_m: tuple[float, float, float, float] | None = (-2.5, 2.5, -2.5, 2.5)
    kick_restitution: float = 0.6
    kick_friction: float = 0.3
    rest_speed_mps: float = 0.05
    start_xyz: tuple[float, float, float] = (0.6, 0.0, 0.11)
    limbs: tuple[LimbCapsule, ...] = DEFAULT_LIMBS
    max_gap_s: float = 0.2
    sweep_tol_m: float = 0.001
    max_events: int = 32
    max_samples: int = 4096

    def __post_init__(self) -> None:
        self.physics()  # checks the physical constants
        m = self.mass_kg
        if not (isinstance(m, numbers.Real) and math.isfinite(m) and m > 0.0):
            raise ValueError(f"SceneConfig.mass_kg: expected a finite mass > 0 kg, got {m!r}")
        g = self.max_gap_s
        if not (isinstance(g, numbers.Real) and math.isfinite(g) and g > 0.0):
            raise ValueError(f"SceneConfig.max_gap_s: expected a finite duration > 0 s, got {g!r}")
        start = np.asarray(self.start_xyz, dtype=np.float64)
        if start.shape != (3,) or not np.all(np.isfinite(start)):
            raise ValueError(f"SceneConfig.start_xyz: expected a finite (x, y, z) in m, got {self.start_xyz!r}")
        if not all(isinstance(limb, LimbCapsule) for limb in self.limbs):
            raise ValueError("SceneConfig.limbs: expected LimbCapsule objects")
        names = [limb.name for limb in self.limbs]
        if len(set(names)) != len(names):
            raise ValueError(f"SceneConfig.limbs: names must be unique, got {names}")

    def physics(self) -> ballistics.BallPhysics:
        """The ballistics constants of this config."""
        return ballistics.BallPhysics(
            radius_m=self.radius_m,
            gravity_mps2=self.gravity_mps2,
            floor_restitution=self.floor_restitution,
            floor_friction=self.floor_friction,
            rolling_resistance=self.rolling_resistance,
            wall_restitution=self.wall_restitution,
            walls_m=None if self.walls_m is None else tuple(float(w) for w in self.walls_m),
            kick_restitution=self.kick_restitution,
            kick_friction=self.kick_friction,
            rest_speed_mps=self.rest_speed_mps,
            sweep_tol_m=self.sweep_tol_m,
            max_events=self.max_events,
            max_samples=self.max_samples,
        )


class KickMoment(NamedTuple):
    """Where a foot kicks hardest in a sequence of poses (:func:`find_kick`).

    index : the frame (row of the joints); limb : the :class:`LimbCapsule` name;
    point : (3,) m world, the limb's end joint (the toe) at that frame; vel : (3,) m/s, its
    velocity there (central difference over the neighbouring frames' ``t_us``).
    """

    index: int
    limb: str
    point: np.ndarray
    vel: np.ndarray


def find_kick(
    joints: np.ndarray,
    t_us: np.ndarray,
    config: SceneConfig | None = None,
    limbs: tuple[str, ...] = ("left_foot", "right_foot"),
) -> KickMoment | None:
    """The frame at which one of ``limbs`` moves fastest horizontally while its end joint
    is low enough to reach a ball on the floor (below ``2 radius + capsule radius``): for
    a demo, from a pre-pass over a recording, then :meth:`Scene.place_for_kick`.

    joints : (F, J, 3) float m world, ``conventions.JOINTS`` order (NaN = not seen);
    t_us : (F,) int µs, strictly increasing. Returns a :class:`KickMoment`, or None when
    no listed limb is seen low and moving on a frame with both neighbours.
    """
    config = SceneConfig() if config is None else config
    joints = np.asarray(joints, dtype=np.float64)
    t = np.asarray(t_us, dtype=np.int64)
    if joints.ndim != 3 or joints.shape[1:] != (len(JOINTS), 3):
        raise ValueError(f"joints: expected (F, {len(JOINTS)}, 3), got {joints.shape}")
    if t.shape != (joints.shape[0],) or np.any(np.diff(t) <= 0):
        raise ValueError(f"t_us: expected ({joints.shape[0]},) strictly increasing times, got {t.shape}")
    by_name = {limb.name: limb for limb in config.limbs}
    best: KickMoment | None = None
    best_speed = 0.0
    if joints.shape[0] < 3:
        return None
    dt = (t[2:] - t[:-2]) / US_PER_S
    for name in limbs:
        if name not in by_name:
            raise ValueError(f"limbs: {name!r} is not in the config's limbs {sorted(by_name)}")
        limb = by_name[name]
        end = joints[:, JOINT_INDEX[limb.end]]
        vel = (end[2:] - end[:-2]) / dt[:, None]
        speed = np.hypot(vel[:, 0], vel[:, 1])
        low = end[1:-1, 2] <= 2.0 * config.radius_m + limb.radius_m
        speed = np.where(low & np.isfinite(speed), speed, -1.0)
        k = int(np.argmax(speed))
        if speed[k] > best_speed:
            best_speed = float(speed[k])
            best = KickMoment(k + 1, name, end[k + 1].copy(), vel[k].copy())
    return best


def _time(t_us) -> int:
    try:
        return operator.index(t_us)
    except TypeError:
        raise ValueError(f"t_us: expected an integer number of microseconds, got {t_us!r}") from None


class Scene:
    """The ball and its collisions with the limbs, one step per pose (module docstring).

    Use ``scene = Scene().open(config, fps=fps)``, then ``scene.process(pose_frame)`` per
    frame in capture order; ``scene.reset(xyz)`` or ``scene.place_for_kick(...)`` put the
    ball somewhere at rest at any time; ``close()`` forgets everything.
    """

    def __init__(self) -> None:
        self.config: SceneConfig | None = None

    def open(self, config: SceneConfig | None = None, *, fps: float = DEFAULT_FPS) -> Scene:
        """config : :class:`SceneConfig` (None = defaults); fps : the session's frame rate,
        frames/s: a gap counts (``max_gap_s``) only when longer than 2 frame intervals
        too, so a slow camera is not a stream of gaps. Returns ``self``."""
        config = SceneConfig() if config is None else config
        if not isinstance(config, SceneConfig):
            raise ValueError(f"Scene.open: config expected a SceneConfig, got {type(config).__name__}")
        if not (isinstance(fps, numbers.Real) and math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"Scene.open: fps expected a finite rate > 0, got {fps!r}")
        self.config = config
        self._physics = config.physics()
        self._max_gap_us = max(config.max_gap_s, 2.0 / fps) * US_PER_S
        self._ends = np.array([[JOINT_INDEX[limb.start], JOINT_INDEX[limb.end]] for limb in config.limbs], np.int64)
        self._ends = self._ends.reshape(-1, 2)
        self._radii = np.array([limb.radius_m for limb in config.limbs], dtype=np.float64)
        self._names = tuple(limb.name for limb in config.limbs)
        self._prev_t: int | None = None  # the last pose's time and limbs (L, 2, 3) m
        self._prev_limbs: np.ndarray | None = None
        self.reset()
        return self

    def close(self) -> None:
        """Forget the ball and the limbs (a later ``open`` starts afresh)."""
        self.config = None
        self._prev_t = None
        self._prev_limbs = None

    def _require_open(self) -> SceneConfig:
        if self.config is None:
            raise ValueError("Scene: call open() first")
        return self.config

    @property
    def ball(self) -> BallState:
        """The ball now (a copy), ``hit`` as on the last frame."""
        self._require_open()
        return BallState(self._xyz.copy(), self._vel.copy(), self.config.radius_m, self._hit)

    def reset(self, xyz=None) -> BallState:
        """Put the ball at ``xyz`` ((3,) m world; None = ``config.start_xyz``) at rest. A
        centre under the floor is lifted onto it (z = radius), one outside the walls moved
        inside. The limbs' record is kept. Returns the ball."""
        config = self._require_open()
        try:
            xyz = np.array(config.start_xyz if xyz is None else xyz, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"Scene.reset: xyz expected a finite (3,) position in m, got {xyz!r}") from None
        if xyz.shape != (3,) or not np.all(np.isfinite(xyz)):
            raise ValueError(f"Scene.reset: xyz expected a finite (3,) position in m, got {xyz!r}")
        self._xyz, self._vel = ballistics.keep_inside(xyz, np.zeros(3), self._physics)
        self._hit = None
        return self.ball

    def place_for_kick(self, point_xyz, vel_xyz, *, limb: str = "right_foot", overlap_m: float = 0.02) -> BallState:
        """Put the ball at rest on the floor in front of a limb that will kick it.

        point_xyz : (3,) m world, where the limb's end joint (the toe) will be, e.g. from
        :func:`find_kick` on a pre-pass; vel_xyz : (3,) m/s, its velocity there (only the
        horizontal direction is used); limb : the :class:`LimbCapsule` name (its radius);
        overlap_m : how far the limb at that point would be inside the ball, m (>= 0), so
        that it reaches the ball a moment before it gets there. The ball's centre goes
        along the horizontal direction of ``vel_xyz`` from the point, at the distance that
        leaves ``radius + capsule radius - overlap_m`` between the point and the centre.
        Raises ValueError when the velocity has no horizontal direction or the point is too
        high to reach a ball on the floor. Returns the ball.
        """
        config = self._require_open()
        by_name = dict(zip(self._names, self._radii))
        if limb not in by_name:
            raise ValueError(f"Scene.place_for_kick: limb {limb!r} is not in {list(self._names)}")
        point = np.array(point_xyz, dtype=np.float64)
        vel = np.array(vel_xyz, dtype=np.float64)
        if point.shape != (3,) or vel.shape != (3,) or not (np.all(np.isfinite(point)) and np.all(np.isfinite(vel))):
            raise ValueError("Scene.place_for_kick: point_xyz and vel_xyz expected finite (3,) vectors")
        if not (isinstance(overlap_m, numbers.Real) and math.isfinite(overlap_m) and overlap_m >= 0.0):
            raise ValueError(f"Scene.place_for_kick: overlap_m expected >= 0 m, got {overlap_m!r}")
        speed = math.hypot(vel[0], vel[1])
        if speed < 1e-6:
            raise ValueError("Scene.place_for_kick: vel_xyz has no horizontal direction")
        r = config.radius_m
        reach = r + float(by_name[limb]) - overlap_m
        dz = r - point[2]
        if reach <= 0.0 or abs(dz) >= reach:
            raise ValueError(
                f"Scene.place_for_kick: a point at z = {point[2]:.3f} m cannot reach a ball on the floor "
                f"(centre at {r:.3f} m, reach {max(reach, 0.0):.3f} m)"
            )
        h = math.sqrt(reach * reach - dz * dz)
        xyz = np.array([point[0] + h * vel[0] / speed, point[1] + h * vel[1] / speed, r])
        return self.reset(xyz)

    def process(self, pose_frame: PoseFrame) -> SceneFrame:
        """One step of the ball from the previous pose's time to this one's (module
        docstring). pose_frame : a :class:`PoseFrame` whose ``pose.joints`` is (J, 3) m
        world (NaN = not seen), its ``t_us`` later than the previous frame's. Returns the
        :class:`SceneFrame` with the ball at ``t_us``."""
        self._require_open()
        if not isinstance(pose_frame, PoseFrame):
            raise ValueError(f"Scene.process: expected a PoseFrame, got {type(pose_frame).__name__}")
        t = _time(pose_frame.t_us)
        joints = np.asarray(pose_frame.pose.joints, dtype=np.float64)
        if joints.shape != (len(JOINTS), 3):
            raise ValueError(f"Scene.process: pose.joints expected ({len(JOINTS)}, 3), got {joints.shape}")
        limbs = joints[self._ends]  # (L, 2, 3)
        self._hit = None
        if self._prev_t is not None:
            if t <= self._prev_t:
                raise ValueError(f"Scene.process: t_us {t} is not after the previous frame's {self._prev_t}")
            dt = (t - self._prev_t) / US_PER_S
            sweep = (t - self._prev_t) <= self._max_gap_us and limbs.size > 0
            res = ballistics.step(
                self._xyz, self._vel, dt, self._physics,
                self._prev_limbs if sweep else None, limbs if sweep else None, self._radii if sweep else None,
            )
            self._xyz, self._vel = res.xyz, res.vel
            if res.hits:
                self._hit = self._names[res.hits[0][0]]
        self._prev_t, self._prev_limbs = t, limbs
        return SceneFrame(pose_frame.frame, t, pose_frame, self.ball)
