"""The ball's maths (geometry/ballistics.py): bounces, rolling, walls, the swept limb test
and the kick's response. Tolerances are stated per test; all inputs are fixed or seeded."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from blobmocap.geometry import ballistics as B

R = 0.11  # the ball's radius, m
FPS = 30.0
DT = 1.0 / FPS


def physics(**changes) -> B.BallPhysics:
    base = B.BallPhysics(
        radius_m=R, gravity_mps2=9.81, floor_restitution=0.65, floor_friction=0.3, rolling_resistance=0.1,
        wall_restitution=0.6, walls_m=None, kick_restitution=0.6, kick_friction=0.3, rest_speed_mps=0.05,
        sweep_tol_m=0.001, max_events=32, max_samples=4096,
    )
    return dataclasses.replace(base, **changes)


def run(xyz, vel, ph, seconds, dt=DT):
    """The ball's states at the end of every step of dt over ``seconds``: (N, 3), (N, 3)."""
    xyz, vel = np.asarray(xyz, float), np.asarray(vel, float)
    ps, vs = [], []
    for _ in range(round(seconds / dt)):
        res = B.step(xyz, vel, dt, ph)
        xyz, vel = res.xyz, res.vel
        ps.append(xyz)
        vs.append(vel)
    return np.array(ps), np.array(vs)


def energy(p, v, g=9.81):
    """Kinetic plus potential energy per unit mass, J/kg."""
    return 0.5 * np.sum(v * v, axis=-1) + g * p[..., 2]


# --------------------------------------------------------------------------- floor, rolling, walls


def test_dropped_ball_bounce_heights_decay_by_e_squared() -> None:
    ph = physics(floor_restitution=0.7)
    p, v = run([0.0, 0.0, R + 1.0], [0.0, 0.0, 0.0], ph, 4.0, dt=0.001)
    z = p[:, 2] - R
    # the flights between bounces: apexes are the local maxima (1 ms sampling: <= 1.3 µm low)
    peaks = [z[i] for i in range(1, len(z) - 1) if z[i] >= z[i - 1] and z[i] > z[i + 1] and z[i] > 1e-3]
    assert len(peaks) >= 4
    ratios = np.array(peaks[1:5]) / np.array(peaks[0:4])
    np.testing.assert_allclose(ratios, 0.7**2, rtol=2e-3)
    np.testing.assert_allclose(peaks[0], 0.49, rtol=2e-3)  # 1 m x e²
    # the bounces die out: the ball ends at rest on the floor
    np.testing.assert_array_equal(v[-1], 0.0)
    assert p[-1, 2] == R


def test_energy_never_grows() -> None:
    rng = np.random.default_rng(7)
    ph = physics(walls_m=(-2.5, 2.5, -2.0, 2.0))
    for _ in range(10):
        xyz = np.r_[rng.uniform(-2, 2, 2), rng.uniform(R, 2.0)]
        vel = rng.uniform(-6, 6, 3)
        p, v = run(xyz, vel, ph, 4.0)
        e = np.r_[energy(xyz, vel), energy(p, v)]
        assert np.all(np.diff(e) <= 1e-9), np.diff(e).max()
        assert np.all(p[:, 2] >= R)
        assert np.all(np.abs(p[:, 0]) <= 2.5 - R + 1e-12) and np.all(np.abs(p[:, 1]) <= 2.0 - R + 1e-12)


def test_rolling_ball_decelerates_and_stops() -> None:
    ph = physics(rolling_resistance=0.1)
    decel = 0.1 * 9.81
    p, v = run([0.0, 0.0, R], [2.0, 1.0, 0.0], ph, 4.0)
    speed0 = np.hypot(2.0, 1.0)
    stop_s = speed0 / decel  # 2.28 s
    travel = speed0**2 / (2 * decel)
    np.testing.assert_allclose(np.hypot(*p[-1, :2]), travel, rtol=1e-9)
    np.testing.assert_allclose(p[-1, :2] / np.hypot(*p[-1, :2]), [2 / speed0, 1 / speed0], rtol=1e-12)
    np.testing.assert_array_equal(v[-1], 0.0)
    assert np.all(p[:, 2] == R)  # rolling, never hopping
    # before the stop the speed falls linearly
    k = round(1.0 / DT) - 1  # the state at t = 1 s
    np.testing.assert_allclose(np.linalg.norm(v[k]), speed0 - decel * 1.0, rtol=1e-9)
    assert (k + 1) * DT < stop_s


def test_walls_reflect() -> None:
    ph = physics(walls_m=(-1.0, 1.0, -1.0, 1.0), rolling_resistance=0.0, wall_restitution=0.6)
    res = B.step(np.array([0.5, 0.0, R]), np.array([3.0, 0.0, 0.0]), 0.2, ph)
    # reaches x = 1 - R = 0.89 after 0.13 s, comes back at 1.8 m/s for 0.07 s
    np.testing.assert_allclose(res.vel, [-1.8, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(res.xyz[0], 0.89 - 1.8 * (0.2 - 0.39 / 3.0), atol=1e-12)
    assert res.events == 1
    # a corner: both walls, in flight
    res = B.step(np.array([0.8, -0.8, 1.0]), np.array([2.0, -2.0, 0.0]), 0.1, physics(walls_m=(-1, 1, -1, 1)))
    assert res.vel[0] < 0 and res.vel[1] > 0 and res.events == 2
    np.testing.assert_allclose(res.vel[:2], [-1.2, 1.2], atol=1e-12)
    # a ball started outside is put back inside
    res = B.step(np.array([3.0, 0.0, -1.0]), np.array([1.0, 0.0, -1.0]), 0.0, ph)
    np.testing.assert_allclose(res.xyz, [0.89, 0.0, R])
    assert res.vel[0] <= 0 and res.vel[2] >= 0


def test_floor_bounce_and_friction_limits() -> None:
    v = B.floor_bounce(np.array([1.0, 0.0, -2.0]), restitution=0.5, friction=0.2, rest_speed_mps=0.05)
    np.testing.assert_allclose(v, [1.0 - 0.2 * 1.5 * 2.0, 0.0, 1.0])
    v = B.floor_bounce(np.array([0.1, 0.0, -2.0]), restitution=0.5, friction=0.2, rest_speed_mps=0.05)
    np.testing.assert_allclose(v, [0.0, 0.0, 1.0])  # friction stops the slip, never reverses it
    v = B.floor_bounce(np.array([1.0, 0.0, -0.05]), restitution=0.5, friction=0.0, rest_speed_mps=0.05)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.0])  # too small a hop: rolls
    v = B.floor_bounce(np.array([1.0, 0.0, 0.3]), restitution=0.5, friction=0.2, rest_speed_mps=0.05)
    np.testing.assert_allclose(v, [1.0, 0.0, 0.3])  # leaving the floor: unchanged


def test_first_crossing() -> None:
    assert B.first_crossing(1.0, -1.0, 0.0, 2.0) == pytest.approx(1.0)
    assert B.first_crossing(1.0, -1.0, 0.0, 0.5) is None
    assert B.first_crossing(0.0, -1.0, 0.0, 1.0) == 0.0  # touching and closing
    assert B.first_crossing(0.0, 1.0, -4.905, 1.0) == pytest.approx(1.0 / 4.905)  # up and back down
    assert B.first_crossing(1.0, 0.0, 1.0, 9.0) is None  # never reaches it
    assert B.first_crossing(1.0, -2.0, 1.0, 9.0) is None  # a tangential touch


# --------------------------------------------------------------------------- limbs


def sphere_limb(x0, x1, y=0.0, z=1.0):
    """A zero-length capsule (a hand, a sphere) moving along x from x0 to x1 at height z."""
    l0 = np.array([[[x0, y, z], [x0, y, z]]])
    l1 = np.array([[[x1, y, z], [x1, y, z]]])
    return l0, l1


def test_swept_capsule_catches_a_10mps_foot_a_discrete_check_misses() -> None:
    ph = physics(gravity_mps2=0.0)
    ball = np.array([0.0, 0.0, 1.0])
    rad = np.array([0.045])
    reach = R + 0.045  # 0.155 m
    # 10 m/s at 30 frames/s: 33 cm in one frame, from 17 cm behind the ball to 17 cm past it
    v_foot = 10.0
    l0, l1 = sphere_limb(-v_foot * DT / 2, v_foot * DT / 2)
    for lx in (l0, l1):  # both ends of the step are clear of the ball
        d, *_ = B.segment_distance(ball, lx[0, 0], lx[0, 1])
        assert d > reach + 0.01
    # a discrete check at the frames would have missed it ...
    discrete = [B.segment_distance(ball, lx[0, 0], lx[0, 1])[0] <= reach for lx in (l0, l1)]
    assert not any(discrete)
    # ... the swept step does not
    res = B.step(ball, np.zeros(3), DT, ph, l0, l1, rad)
    assert len(res.hits) == 1 and res.hits[0][0] == 0
    t_hit = res.hits[0][1]
    np.testing.assert_allclose(t_hit, (v_foot * DT / 2 - reach) / v_foot, atol=1e-8)
    np.testing.assert_allclose(res.vel, [(1 + 0.6) * v_foot, 0.0, 0.0], atol=1e-6)
    # ... and so does a foot capsule (ankle -> toe across the motion), and a faster one
    for speed in (10.0, 15.0):
        foot0 = np.array([[[-speed * DT / 2, -0.05, 1.0], [-speed * DT / 2, 0.15, 1.0]]])
        foot1 = foot0 + [speed * DT, 0.0, 0.0]
        assert B.segment_distance(ball, foot1[0, 0], foot1[0, 1])[0] > reach
        res = B.step(ball, np.zeros(3), DT, ph, foot0, foot1, rad)
        assert len(res.hits) == 1
        np.testing.assert_allclose(res.vel, [1.6 * speed, 0.0, 0.0], atol=1e-6)


def test_ball_at_rest_gets_one_plus_e_times_the_foot_speed_along_the_normal() -> None:
    ph = physics(gravity_mps2=0.0, kick_friction=0.0, kick_restitution=0.55)
    ball = np.array([0.0, 0.0, 1.0])
    for v_foot in (1.0, 4.0, 9.0):
        start = -(R + 0.04) - v_foot * DT / 2  # reaches the ball half-way through the step
        l0, l1 = sphere_limb(start, start + v_foot * DT)
        res = B.step(ball, np.zeros(3), DT, ph, l0, l1, np.array([0.04]))
        np.testing.assert_allclose(res.vel, [1.55 * v_foot, 0.0, 0.0], rtol=1e-9)
    # an oblique contact: the ball leaves along the normal with (1 + e) v.n
    off = 0.08  # the ball's centre 8 cm to the side of the limb's line
    l0, l1 = sphere_limb(-0.3, 0.0, y=-off)
    res = B.step(ball, np.zeros(3), DT, ph, l0, l1, np.array([0.04]))
    assert len(res.hits) == 1
    reach = R + 0.04
    n = np.array([np.sqrt(reach**2 - off**2), off, 0.0]) / reach
    v_foot = 0.3 / DT
    np.testing.assert_allclose(res.vel, 1.55 * v_foot * n[0] * n, rtol=1e-6, atol=1e-6)


def test_kick_response_passes_on_the_limb_velocity() -> None:
    n = np.array([1.0, 0.0, 0.0])
    # a ball coming at a still foot bounces back with e
    np.testing.assert_allclose(B.kick_response([-2.0, 0, 0], [0, 0, 0], n, restitution=0.5, friction=0.0), [1.0, 0, 0])
    # a ball at rest struck by a foot at 3 m/s: (1 + e) 3
    np.testing.assert_allclose(B.kick_response([0, 0, 0], [3.0, 0, 0], n, restitution=0.5, friction=0.0), [4.5, 0, 0])
    # friction drags the tangential slip toward the foot's, by at most mu (1 + e) |w_n|
    v = B.kick_response([0, 0, 0], [3.0, 1.0, 0], n, restitution=0.5, friction=0.1)
    np.testing.assert_allclose(v, [4.5, 0.45, 0.0])
    # separating: unchanged
    np.testing.assert_allclose(B.kick_response([5.0, 0, 0], [3.0, 0, 0], n, restitution=0.5, friction=0.3), [5.0, 0, 0])
    # a slow contact leaves at the least separation speed
    v = B.kick_response([0.99, 0, 0], [1.0, 0, 0], n, restitution=0.5, friction=0.0, min_separation_mps=0.05)
    np.testing.assert_allclose(v, [1.05, 0, 0])


def test_grazing_miss_does_not_hit() -> None:
    ph = physics(gravity_mps2=0.0)
    ball = np.array([0.0, 0.0, 1.0])
    reach = R + 0.045
    for clearance, hits in ((0.01, 0), (0.002, 0), (-0.002, 1)):
        l0, l1 = sphere_limb(-0.17, 0.17, y=reach + clearance)
        res = B.step(ball, np.zeros(3), DT, ph, l0, l1, np.array([0.045]))
        assert len(res.hits) == hits, clearance
        if hits == 0:
            np.testing.assert_array_equal(res.vel, 0.0)


def test_nan_limb_does_not_collide() -> None:
    ph = physics(gravity_mps2=0.0)
    ball = np.array([0.0, 0.0, 1.0])
    l0, l1 = sphere_limb(-0.17, 0.17)
    for bad in (l0, l1):
        bad = bad.copy()
        bad[0, 1, 2] = np.nan
        for pair in ((bad, l1), (l0, bad)):
            res = B.step(ball, np.zeros(3), DT, ph, *pair, np.array([0.045]))
            assert res.hits == () and np.all(res.vel == 0.0)


def test_contact_is_resolved_once_and_the_ball_stays_outside_a_pushing_foot() -> None:
    """A slow foot pushing a ball on the floor: one contact per push, the ball ahead of it."""
    ph = physics()
    ball, vel = np.array([0.0, 0.0, R]), np.zeros(3)
    foot = np.array([[-0.25, 0.0, R], [-0.156, 0.0, R]])
    hits = 0
    for k in range(60):  # 2 s at 0.5 m/s
        nxt = foot + [0.5 * DT, 0.0, 0.0]
        res = B.step(ball, vel, DT, ph, foot[None], nxt[None], np.array([0.045]))
        ball, vel, foot = res.xyz, res.vel, nxt
        hits += len(res.hits)
        d, *_ = B.segment_distance(ball, foot[0], foot[1])
        assert d >= R + 0.045 - 0.0005, k  # the swept test's sampling: at most half of 1 mm in
    # a dribble: the first touch sends it off at 0.8 m/s; rolling resistance lets the foot
    # catch up, each touch leaves 0.6 of the closing speed, then 5 cm/s (rest_speed_mps)
    # every ~0.1 s (2 x 0.05 / 0.98), not a touch on every sample
    assert 5 <= hits <= 30, hits
    assert np.all(vel >= 0) and ball[0] > 0.9  # pushed along by 2 s x 0.5 m/s, ahead of the foot


def test_step_is_deterministic() -> None:
    rng = np.random.default_rng(3)
    ph = physics(walls_m=(-2.0, 2.0, -2.0, 2.0))
    limbs = rng.uniform(-0.5, 0.5, (4, 2, 3)) + [0, 0, 0.3]
    moves = rng.uniform(-0.3, 0.3, (50, 4, 2, 3))

    def sequence():
        xyz, vel, out = np.array([0.0, 0.0, 0.5]), np.array([0.5, -0.2, 1.0]), []
        l0 = limbs.copy()
        for m in moves:
            res = B.step(xyz, vel, DT, ph, l0, l0 + m, np.full(4, 0.045))
            xyz, vel, l0 = res.xyz, res.vel, l0 + m
            out.append((res.xyz.tobytes(), res.vel.tobytes(), res.hits, res.events))
        return out

    a, b = sequence(), sequence()
    assert a == b
    assert sum(len(h) for _, _, h, _ in a) > 0  # the limbs did strike it


def test_event_cap_keeps_the_ball_inside() -> None:
    ph = physics(walls_m=(-0.2, 0.2, -0.2, 0.2), max_events=3, rolling_resistance=0.0, wall_restitution=1.0)
    res = B.step(np.array([0.0, 0.0, R]), np.array([20.0, 0.0, 0.0]), 1.0, ph)
    assert res.capped and res.events == 3
    assert abs(res.xyz[0]) <= 0.2 - R + 1e-12


def test_input_checks() -> None:
    with pytest.raises(ValueError, match="floor_restitution"):
        physics(floor_restitution=1.5)
    with pytest.raises(ValueError, match="walls_m"):
        physics(walls_m=(-0.1, 0.1, -1.0, 1.0))
    with pytest.raises(ValueError, match="max_events"):
        physics(max_events=0)
    with pytest.raises(ValueError, match="xyz"):
        B.step(np.zeros(2), np.zeros(3), DT, physics())
    with pytest.raises(ValueError, match="dt_s"):
        B.step(np.zeros(3), np.zeros(3), -1.0, physics())
    with pytest.raises(ValueError, match="limbs0"):
        B.step(np.zeros(3), np.zeros(3), DT, physics(), np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2))
