"""The scene stage (stages/scene.py): a synthetic kick moves the ball away from the foot,
the contact is reported once, the ball rolls, bounces off a wall and stops; NaN limbs do
not collide; the path does not depend on the frame rate; time comes from t_us."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blobmocap.conventions import JOINT_INDEX, JOINTS, time_us
from blobmocap.stages.scene import DEFAULT_LIMBS, Scene, SceneConfig, find_kick
from blobmocap.types import Blobs3D, Perceived, Pose, PoseFrame, SceneFrame

R = 0.11
E_KICK = SceneConfig().kick_restitution

FOOT = 0.14  # ankle -> toe, m

# The kick: the right foot swings along +x, level at the ball's centre height (a side-foot
# pass), then steps aside (+y) out of the ball's way back. Two speed profiles:
# - a swing, x(t) = X0 + D (s - sin(2 pi s) / (2 pi)), s = (t - T0) / T: speed D / T (1 -
#   cos 2 pi s), peaking at 2 D / T = 4 m/s half-way (T0 puts the peak off the frames' grid);
# - a drive: raised-cosine ramps of RAMP s to V = 4 m/s and back, V held for HOLD s in
#   between, so that a contact in the hold is sampled alike at any frame rate.
T0, T, D, X0 = 0.21, 0.3, 0.6, -0.9
V, RAMP, HOLD = 4.0, 0.15, 0.2


def swing_x(t: float) -> float:
    s = min(max((t - T0) / T, 0.0), 1.0)
    return X0 + D * (s - math.sin(2 * math.pi * s) / (2 * math.pi))


def drive_x(t: float) -> float:
    s1 = min(max((t - T0) / RAMP, 0.0), 1.0)
    x = X0 + V * RAMP * (s1 - math.sin(math.pi * s1) / math.pi) / 2
    x += V * min(max(t - T0 - RAMP, 0.0), HOLD)
    s3 = min(max((t - T0 - RAMP - HOLD) / RAMP, 0.0), 1.0)
    return x + V * RAMP * (s3 + math.sin(math.pi * s3) / math.pi) / 2


KICK_END = {swing_x: T0 + T, drive_x: T0 + 2 * RAMP + HOLD}


def foot_joints(foot_x):
    """joints_at(t) -> (J, 3) m: the right ankle and toe at foot_x(t), the left foot
    standing; NaN elsewhere."""

    def joints_at(t: float) -> np.ndarray:
        j = np.full((len(JOINTS), 3), np.nan)
        side = 0.4 * min(max((t - (KICK_END[foot_x] + 0.1)) / 0.3, 0.0), 1.0)  # steps aside
        x = foot_x(t)
        j[JOINT_INDEX["right_ankle"]] = [x, side, R]
        j[JOINT_INDEX["right_toe"]] = [x + FOOT, side, R - 0.01]
        j[JOINT_INDEX["left_ankle"]] = [-0.9, 0.3, 0.07]
        j[JOINT_INDEX["left_toe"]] = [-0.76, 0.3, 0.0]
        return j

    return joints_at


kick_joints = foot_joints(swing_x)
foot_x = swing_x


def packet(frame: int, t_us: int, joints: np.ndarray) -> PoseFrame:
    b3 = Blobs3D(frame, t_us, np.full((6, 3), np.nan), np.zeros(6, np.int64), np.zeros(6, bool))
    perceived = Perceived(frame, t_us, (), (), b3, b3, (), np.zeros(6, np.int64))
    return PoseFrame(frame, t_us, perceived, Pose(frame, t_us, np.zeros(23), joints))


def session(fps: float, seconds: float, joints_at=kick_joints, frames=None):
    """PoseFrames of ``joints_at(t)`` at fps over seconds (only ``frames`` if given)."""
    n = round(seconds * fps)
    keep = range(n) if frames is None else frames
    return [packet(f, time_us(f, fps), joints_at(time_us(f, fps) / 1e6)) for f in keep]


def play(packets, fps, ball_xyz, config=None) -> list[SceneFrame]:
    scene = Scene().open(config, fps=fps)
    scene.reset(ball_xyz)
    out = [scene.process(p) for p in packets]
    scene.close()
    return out


def ball_spot() -> np.ndarray:
    """Where the demo would put the ball: from a 30 fps pre-pass, in front of the fastest foot."""
    pre = session(30.0, 1.0)
    joints = np.stack([p.pose.joints for p in pre])
    kick = find_kick(joints, np.array([p.t_us for p in pre]))
    assert kick is not None and kick.limb == "right_foot"
    assert abs(kick.index / 30.0 - (T0 + T / 2)) <= 0.5 / 30  # the peak of the swing
    scene = Scene().open(fps=30.0)
    ball = scene.place_for_kick(kick.point, kick.vel, limb=kick.limb)
    assert ball.xyz[2] == R and np.all(ball.vel == 0.0)
    return ball.xyz


def test_a_kick_sends_the_ball_off_rolling_off_a_wall_and_to_a_stop() -> None:
    fps = 30.0
    spot = ball_spot()
    packets = session(fps, 12.0)
    frames = play(packets, fps, spot)
    hits = [k for k, f in enumerate(frames) if f.ball.hit is not None]
    assert len(hits) == 1, hits
    k = hits[0]
    assert frames[k].ball.hit == "right_foot"
    t_hit = frames[k].t_us / 1e6
    assert T0 < t_hit < T0 + T
    # off along +x at (1 + e) x the foot's speed (the frame's chord speed at contact)
    v_foot = (foot_x(t_hit) - foot_x(t_hit - 1 / fps)) * fps
    v_ball = frames[k + 1].ball.vel
    assert v_ball[0] == pytest.approx((1 + E_KICK) * v_foot, rel=0.08)
    assert abs(v_ball[1]) < 1e-9 and abs(v_ball[2]) < 0.2
    x = np.array([f.ball.xyz for f in frames])
    assert np.all(np.diff(x[k : k + 10, 0]) > 0)  # away from the foot
    assert np.all(x[k + 1 : k + 10, 0] > np.array([foot_x(f.t_us / 1e6) + FOOT for f in frames[k + 1 : k + 10]]))
    # it bounces off the wall at x = 2.5 and comes back, never outside the box
    vx = np.array([f.ball.vel[0] for f in frames])
    assert np.any(vx < -0.5)
    assert np.all(np.abs(x[:, :2]) <= 2.5 - R + 1e-9) and np.all(x[:, 2] >= R)
    assert x[:, 0].max() > 2.2
    # and stops
    np.testing.assert_array_equal(frames[-1].ball.vel, 0.0)
    assert frames[-1].ball.xyz[2] == R
    # the packets: frame, t_us and the pose frame passed through
    assert all(f.frame == p.frame and f.t_us == p.t_us and f.pose_frame is p for f, p in zip(frames, packets))
    assert frames[0].ball.radius_m == R


def paths(joints_at, spot, seconds=3.0):
    """The ball's centres at 30 and at 60 frames/s, at the 30 fps instants, and the frames."""
    f30 = play(session(30.0, seconds, joints_at), 30.0, spot)
    f60 = play(session(60.0, seconds, joints_at), 60.0, spot)
    assert [f.t_us for f in f30] == [f.t_us for f in f60][::2]
    return np.array([f.ball.xyz for f in f30]), np.array([f.ball.xyz for f in f60])[::2], f30, f60


def test_30_and_60_fps_give_the_same_path_within_centimetres() -> None:
    """The stage's own maths does not depend on the frame rate: a foot whose motion both
    rates sample alike (a drive, the contact in its steady part) gives the same ball at
    30 and 60 frames/s. (A discrete check at the frames would strike the ball at different
    depths and times; frame counts instead of t_us would run the 60 fps ball twice as
    slow.)"""
    scene = Scene().open(fps=30.0)
    t_touch = T0 + RAMP + 0.09  # in the hold, off both frame grids
    spot = scene.place_for_kick([drive_x(t_touch) + FOOT, 0.0, R - 0.01], [V, 0.0, 0.0], overlap_m=0.0).xyz
    p30, p60, f30, f60 = paths(foot_joints(drive_x), spot)
    err = np.linalg.norm(p30 - p60, axis=1)
    assert err.max() < 0.02, err.max()  # 2 cm over 3 s, a wall bounce included (in fact ~1e-9 m)
    assert np.ptp(p30[:, 0]) > 2.0 and np.any(np.array([f.ball.vel[0] for f in f30]) < 0)  # it went, and came back
    for frames in (f30, f60):
        hits = [f for f in frames if f.ball.hit]
        assert len(hits) == 1 and abs(hits[0].t_us / 1e6 - t_touch) < 1 / 30
        # (1 + e) V along the normal (tilted 3.7° up: the toe is 1 cm low), less the rolling
        # resistance over the rest of the frame (< 0.5 %)
        tilt = math.asin(0.01 / (R + 0.045))
        assert np.linalg.norm(hits[0].ball.vel) == pytest.approx((1 + E_KICK) * V * math.cos(tilt), rel=0.005)


def test_a_fast_swing_at_30_fps_passes_on_the_frames_mean_speed() -> None:
    """What 30 frames/s costs: a limb's velocity is the mean over the frame's step, so a
    swing that changes speed within a frame (this one peaks at 4 m/s and changes by up to
    42 m/s², 1.4 m/s in a frame) gives the ball a speed that depends on where the contact
    falls in the frame: a few per cent between 30 and 60 frames/s here."""
    p30, p60, f30, f60 = paths(kick_joints, ball_spot(), seconds=1.0)
    speed = []
    for frames in (f30, f60):
        k = next(i for i, f in enumerate(frames) if f.ball.hit)
        speed.append(np.linalg.norm(frames[k + 1].ball.vel[:2]))
    assert speed[0] == pytest.approx(speed[1], rel=0.08)
    err = np.linalg.norm(p30 - p60, axis=1)
    assert err[: round(0.6 * 30)].max() < 0.06  # 6 cm in the first 0.6 s (the contact at ~0.36 s)


def test_a_nan_foot_does_not_collide() -> None:
    def unseen(t):
        j = kick_joints(t)
        j[JOINT_INDEX["right_toe"]] = np.nan  # the foot's end not seen: no capsule
        return j

    spot = ball_spot()
    frames = play(session(30.0, 1.5, unseen), 30.0, spot)
    assert all(f.ball.hit is None for f in frames)
    for f in frames:
        np.testing.assert_array_equal(f.ball.xyz, spot)
        np.testing.assert_array_equal(f.ball.vel, 0.0)


def test_a_foot_seen_again_is_only_recorded_on_that_frame() -> None:
    """The foot vanishes during the swing and reappears at rest where it ends, over the
    ball's place: no phantom sweep from where it was last seen (a limb seen again has no
    velocity yet), and a still foot does not push a still ball."""
    spot = ball_spot()
    t_hide = (T0 + 0.05, T0 + T + 0.05)

    def hidden(t):
        j = kick_joints(t)
        if t_hide[0] <= t <= t_hide[1]:
            j[JOINT_INDEX["right_ankle"]] = np.nan
        return j

    # a straight sweep from its last seen place to where it reappears would cross the ball
    assert foot_x(t_hide[0] - 1 / 30) + FOOT < spot[0] - R < spot[0] < foot_x(t_hide[1] + 1 / 30) + FOOT
    frames = play(session(30.0, 1.0, hidden), 30.0, spot)
    assert all(f.ball.hit is None for f in frames)
    for f in frames:
        np.testing.assert_array_equal(f.ball.xyz, spot)


def test_first_frame_only_records_the_limbs() -> None:
    inside = np.full((len(JOINTS), 3), np.nan)
    inside[JOINT_INDEX["right_ankle"]] = [0.0, 0.0, R]
    inside[JOINT_INDEX["right_toe"]] = [0.1, 0.0, R]
    scene = Scene().open(fps=30.0)
    scene.reset([0.05, 0.0, R])
    f = scene.process(packet(0, 0, inside))
    assert f.ball.hit is None and np.all(f.ball.vel == 0.0)
    # a still foot inside a ball at rest: nothing closes in, nothing happens
    f = scene.process(packet(1, 33_333, inside))
    assert f.ball.hit is None and np.all(f.ball.vel == 0.0)


def test_a_hand_strikes_a_falling_ball() -> None:
    def hand(t):
        j = np.full((len(JOINTS), 3), np.nan)
        z = 0.6 + 2.0 * t  # the left hand rising at 2 m/s under the ball
        j[JOINT_INDEX["left_wrist"]] = [0.0, -0.08, z]
        j[JOINT_INDEX["left_hand_tip"]] = [0.0, 0.08, z]
        return j

    frames = play(session(30.0, 0.5, hand), 30.0, [0.0, 0.0, 1.5])
    hit = [f for f in frames if f.ball.hit is not None]
    assert len(hit) == 1 and hit[0].ball.hit == "left_hand"
    assert hit[0].ball.vel[2] > 2.0  # sent back up


def test_time_comes_from_t_us() -> None:
    """A dropped frame is a longer step of the same motion: the same ball afterwards."""
    drop = [0.0, 0.0, 1.5]
    full = play(session(30.0, 2.0, lambda t: np.full((len(JOINTS), 3), np.nan)), 30.0, drop)
    keep = [f for f in range(60) if f not in (5, 6, 7, 31)]
    gappy = play(session(30.0, 2.0, lambda t: np.full((len(JOINTS), 3), np.nan), frames=keep), 30.0, drop)
    by_t = {f.t_us: f.ball.xyz for f in full}
    for f in gappy:
        np.testing.assert_allclose(f.ball.xyz, by_t[f.t_us], atol=1e-9)


def test_deterministic() -> None:
    spot = ball_spot()
    a = play(session(30.0, 4.0), 30.0, spot)
    b = play(session(30.0, 4.0), 30.0, spot)
    assert [(f.ball.xyz.tobytes(), f.ball.vel.tobytes(), f.ball.hit) for f in a] == [
        (f.ball.xyz.tobytes(), f.ball.vel.tobytes(), f.ball.hit) for f in b
    ]


def test_checks_and_reset() -> None:
    scene = Scene()
    with pytest.raises(ValueError, match="open"):
        scene.process(packet(0, 0, kick_joints(0.0)))
    scene.open(fps=30.0)
    ball = scene.reset([9.0, 0.0, -1.0])  # outside the walls, under the floor: put inside
    np.testing.assert_allclose(ball.xyz, [2.5 - R, 0.0, R])
    np.testing.assert_allclose(scene.reset().xyz, SceneConfig().start_xyz)
    scene.process(packet(0, 1000, kick_joints(0.0)))
    with pytest.raises(ValueError, match="not after"):
        scene.process(packet(1, 1000, kick_joints(0.0)))
    with pytest.raises(ValueError, match="joints"):
        scene.process(packet(2, 2000, np.zeros((3, 3))))
    with pytest.raises(ValueError, match="horizontal"):
        scene.place_for_kick([0, 0, 0.05], [0, 0, 1.0])
    with pytest.raises(ValueError, match="cannot reach"):
        scene.place_for_kick([0, 0, 0.6], [1.0, 0, 0])
    with pytest.raises(ValueError, match="restitution"):
        SceneConfig(kick_restitution=2.0)
    with pytest.raises(ValueError, match="unknown joint"):
        SceneConfig(limbs=(DEFAULT_LIMBS[0].__class__("x", "left_heel", "left_toe", 0.04),))
    with pytest.raises(ValueError, match="fps"):
        Scene().open(fps=0.0)
