"""Settings in seconds and speeds, converted with the session's fps at ``open``
(ARCHITECTURE.md: "Settings are physical ... never frames").

Each stage opened at 60 fps keeps the same *durations* and *speeds* as at 30 fps: a check
that fires after 0.5 s fires on the 15th frame at 30 fps and on the 30th at 60 fps; a
gate in px per frame is half as wide at 60 fps. Unit-level (the stages' own methods on
hand-made inputs, no rendering); 30 fps, the default, keeps the values the settings had
when they were counted in frames.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from blobmocap.body import ik
from blobmocap.body.blobs import blob_centres
from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs
from blobmocap.conventions import BLOB_INDEX, BLOBS, COLOR_CLASSES, JOINT_INDEX
from blobmocap.stages.associate import Associate, AssociateConfig, Associated, clear_of_head
from blobmocap.stages.pose import IMAGE_SETTINGS, PoseConfig, PoseStage, solve_sequence
from blobmocap.stages.track2d import SKIN, Track2D, Track2DConfig
from blobmocap.types import Blobs2D, Blobs3D, ImageSize

BAD_FPS = (0, -30.0, math.nan, math.inf, "30", None, True)
LH, RH = BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]


# -- Track2D: the gates are speeds (image widths per second) --------------------------------
def _tracker(fps: float = 30.0, **cfg) -> Track2D:
    """A numpy-path tracker on a 640x480 view; open needs only the LUT's class order and
    the background's internal size."""
    config = Track2DConfig(kernel="numpy", **cfg)
    h = round(480 * config.internal_width / 640)
    lut = SimpleNamespace(classes=COLOR_CLASSES)
    background = SimpleNamespace(mean=np.zeros((h, config.internal_width, 3)))
    return Track2D().open("cam0", ImageSize(480, 640), lut, background, config, fps=fps)


def test_track2d_gates_per_frame_follow_the_fps() -> None:
    at30, at60 = _tracker(), _tracker(60.0)
    # the values the gates had in px per frame at 320 px and 30 fps
    assert (at30.gate_px, at30.max_jump_px, at30.window_px) == (15.0, 40.0, 12)
    assert (at60.gate_px, at60.max_jump_px, at60.window_px) == (7.5, 20.0, 6)
    assert at60._margin < at30._margin
    # image widths per second: twice the px at twice the internal width
    wide = _tracker(internal_width=640)
    assert (wide.gate_px, wide.max_jump_px, wide.window_px) == (30.0, 80.0, 24)
    assert _tracker(window_wps=None)._margin is None
    for fps in BAD_FPS:
        with pytest.raises(ValueError, match="fps"):
            _tracker(fps)
    with pytest.raises(ValueError, match="gate_wps"):
        _tracker(gate_wps=0.0)


def test_track2d_gate_claims_the_same_speed_at_both_rates() -> None:
    """The tracked head claims a skin region 20 px (edge to prediction) away at 30 fps
    (600 px/s, within twice the gate: 2 x 450 px/s), not at 60 fps (1200 px/s): there the
    seed's heuristic labels the region nearest the top instead. A region 10 px away at
    60 fps (600 px/s) is claimed."""
    pred_uv = (100.0, 120.0)
    head = BLOB_INDEX["head"]

    def claimed(fps: float, step_px: float) -> tuple[float, float]:
        tr = _tracker(fps)
        mask = np.zeros((240, 320), np.uint8)
        cv2.circle(mask, (round(pred_uv[0] + 4 + step_px), round(pred_uv[1])), 4, 1, -1)  # near, small
        cv2.circle(mask, (200, 30), 8, 1, -1)  # larger, higher: the heuristic's head
        _, comp, stats, cents = cv2.connectedComponentsWithStats(mask, connectivity=8)
        pred = np.full((len(BLOBS), 2), np.nan)
        pred[head] = pred_uv
        uv, count = np.full((len(BLOBS), 2), np.nan), np.zeros(len(BLOBS), np.int64)
        k = 1 + int(np.argmin(np.hypot(*(cents[1:] - pred_uv).T)))  # the near region's label
        edge = math.hypot(*(cents[k] - pred_uv)) - math.sqrt(stats[k, 4] / math.pi)
        assert abs(edge - step_px) < 1.0
        tr._group((0, 0, comp, stats, cents), (head,), pred, (0, 0, 320, 240), uv, count, {}, [])
        return tuple(uv[head])

    near = (pred_uv[0] + 24, pred_uv[1])
    assert claimed(30.0, 20.0) == pytest.approx(near, abs=0.5)
    assert claimed(60.0, 20.0) == pytest.approx((200.0, 30.0), abs=0.5)
    assert claimed(60.0, 10.0) == pytest.approx((pred_uv[0] + 14, pred_uv[1]), abs=0.5)


# -- Associate: the side checks' durations ------------------------------------------------
def test_associate_counts_its_durations_in_frames_of_the_session(rig4) -> None:
    at30 = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"))
    at60 = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"), fps=60.0)
    assert (at30.flip_frames, at30.drift_frames, at30.hand_flip_frames) == (15, 30, 15)
    assert (at60.flip_frames, at60.drift_frames, at60.hand_flip_frames) == (30, 60, 30)
    short = AssociateConfig(kernel="numpy", flip_s=0.001)
    assert Associate().open(list(rig4), config=short).flip_frames == 1  # at least one frame
    for fps in BAD_FPS:
        with pytest.raises(ValueError, match="fps"):
            Associate().open(list(rig4), fps=fps)
    with pytest.raises(ValueError, match="drift_s"):
        Associate().open(list(rig4), config=AssociateConfig(drift_s=-1.0))


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_feet_flip_after_the_same_time_at_either_rate(rig4, fps) -> None:
    """Feet clearly crossed against the facing flip after flip_s (0.5 s: frame 15 at 30
    fps, 30 at 60), in the numpy check and the kernel; feet slightly crossed (a narrow
    gait, under flip_lateral_m) after drift_s (1 s)."""
    from blobmocap.stages import _associate_kernels as ak

    facing = np.array([1.0, 0.0, 0.0])  # the subject's left is +y

    def first_flip(L: np.ndarray, R: np.ndarray) -> tuple[int | None, int | None]:
        cfg = AssociateConfig(kernel="numpy")
        stage = Associate().open(list(rig4), config=cfg, fps=fps)
        state = np.zeros(2, np.int64)
        pts = np.array([L, R])
        ref = fast = None
        tol = cfg.flip_facing_tol_rad
        for f in range(int(2 * fps)):
            if stage._standing_check([L, R], facing, "feet", [], False) and ref is None:
                ref = f + 1
            _, flag = ak.decide(pts, 2, pts, True, facing, state, 0.35, 0.06, 0.06, 0.15, cfg.flip_lateral_m,
                                stage.flip_frames, cfg.drift_lateral_m, stage.drift_frames, math.cos(tol), math.sin(tol))
            if flag == ak.FLAG_FLIP and fast is None:
                fast = f + 1
        return ref, fast

    clear = first_flip(np.array([0.0, -0.15, 0.05]), np.array([0.0, 0.15, 0.05]))
    assert clear == (round(0.5 * fps), round(0.5 * fps))
    slight = first_flip(np.array([0.0, -0.02, 0.05]), np.array([0.0, 0.02, 0.05]))
    assert slight == (round(1.0 * fps), round(1.0 * fps))


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_hands_flip_after_the_same_time_at_either_rate(rig4, fps) -> None:
    """A hand on the wrong side behind the body: the hands flip after hand_flip_s (0.5 s)."""
    stage = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"), fps=fps)
    torso, facing = np.zeros(3), np.array([1.0, 0.0, 0.0])
    behind_right, front_left = np.array([-0.05, -0.20, 1.0]), np.array([0.30, 0.05, 1.1])
    flips = [f + 1 for f in range(int(fps)) if stage._hands_check(behind_right, front_left, torso, facing, [], False)]
    assert flips[0] == round(0.5 * fps)


def test_clear_of_head_tracks_a_hand_at_the_same_speed_at_either_rate() -> None:
    """A hand point at the head counts where the hand was fused, the frame before, within
    one frame's move at 3 m/s: 7 cm is within 0.10 m (30 fps), not within 0.05 m (60 fps)."""
    C, B = 2, len(BLOBS)
    uv, count, rel = np.full((C, B, 2), 100.0), np.full((C, B), 50, np.int64), np.full((C, B), 0.9)
    cuv, ccnt = np.full((C, 4, 2), 90.0), np.full((C, 4), 8, np.int64)
    points = np.array([[0.02, 0.05, 1.48], [0.30, -0.40, 1.00], [0.0, 0.1, 0.05], [0.0, -0.1, 0.05]])
    blobs = [Blobs2D(5, 0, f"cam{v}", uv[v], count[v], rel[v], ()) for v in range(C)]
    assoc = Associated(blobs, cuv, ccnt, np.array([1.0, 0.0, 0.0]), (), uv, count, rel, points)
    head = np.array([0.0, 0.0, 1.58])
    prev_xyz = np.zeros((B, 3))
    prev_xyz[LH] = points[0] + [0.0, 0.07, 0.0]
    prev = Blobs3D(4, 0, prev_xyz, np.full(B, 4), np.zeros(B, bool))
    assert clear_of_head(assoc, head, prev) == (assoc, ())
    assert clear_of_head(assoc, head, prev, fps=60.0)[1] == ("at_head:left_hand",)
    prev_xyz[LH] = points[0] + [0.0, 0.04, 0.0]
    assert clear_of_head(assoc, head, prev, fps=60.0) == (assoc, ())
    with pytest.raises(ValueError, match="fps"):
        clear_of_head(assoc, head, prev, fps=0.0)


# -- PoseStage: holds, warm-ups, smoothing windows and memories ----------------------------
DIMS = BodyDims.from_height(1.70)


def test_pose_durations_in_frames_of_the_session() -> None:
    cfg = PoseConfig.for_images()
    at30, at60 = PoseStage().open(DIMS, cfg), PoseStage().open(DIMS, cfg, fps=60.0)
    # the frame values the settings had at 30 fps
    assert (at30.foot_hold_frames, at30.lean_window_frames, at30.heading_smooth_frames, at30.axis_smooth_frames) == (
        15, 30, 8.0, 2.0)
    assert (at30.estimate_frames, at30.estimate_every, at30.torso_calib_frames, at30.torso_min_frames) == (300, 15, 300, 15)
    assert (at30.neck_memory, at30.heading_memory) == (3.0, 3.0)
    assert (at60.foot_hold_frames, at60.lean_window_frames, at60.heading_smooth_frames, at60.axis_smooth_frames) == (
        30, 60, 16.0, 4.0)
    assert (at60.estimate_frames, at60.estimate_every, at60.torso_calib_frames, at60.torso_min_frames) == (600, 30, 600, 30)
    assert (at60.neck_memory, at60.heading_memory) == (6.0, 6.0)
    assert at60._reach_every == 4 * 30
    assert IMAGE_SETTINGS["foot_hold_s"] == 0.5 and PoseConfig().foot_hold_s == 0.0
    assert PoseStage().open(DIMS).foot_hold_frames == 0  # off
    for fps in BAD_FPS:
        with pytest.raises(ValueError, match="fps"):
            PoseStage().open(DIMS, fps=fps)
        with pytest.raises(ValueError, match="fps"):
            solve_sequence(np.zeros((1, 6, 3)), None, DIMS, fps=fps)


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_a_foot_is_held_for_the_same_time_at_either_rate(fps) -> None:
    """A foot whose cuff is hidden keeps the last cuff's direction for foot_hold_s (here
    1/6 s: 5 frames at 30 fps, 10 at 60), then no longer."""
    J = forward_kinematics(standing_dofs(DIMS), DIMS)
    xyz = blob_centres(J)
    hints = J[[JOINT_INDEX[n] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")]].copy()
    stage = PoseStage().open(DIMS, PoseConfig(swivel=ik.SwivelModel.constant_angles(arm=0.3, leg=0.2),
                                              foot_hold_s=1 / 6), fps=fps)
    held = []
    for f in range(int(fps)):
        h = hints.copy()
        if f >= 3:
            h[2] = np.nan  # the left ankle's cuff hidden from frame 3
        pose = stage.process(Blobs3D(f, round(f * 1e6 / fps), xyz, np.full(6, 4), np.zeros(6, bool)), h)
        held.append("foot_held:left_leg" in pose.flags)
    n = round(fps / 6)
    assert held == [False] * 3 + [True] * n + [False] * (int(fps) - 3 - n)


def test_pose_online_warm_up_lasts_the_same_time_at_either_rate() -> None:
    """estimate_s: the online estimate freezes after the same time (here 1 s)."""
    J = forward_kinematics(standing_dofs(DIMS), DIMS)
    xyz = blob_centres(J)
    for fps in (30.0, 60.0):
        cfg = PoseConfig(estimate_dims=True, estimate_s=1.0, estimate_every_s=0.5)
        stage = PoseStage().open(DIMS, cfg, fps=fps)
        frozen = []
        for f in range(int(1.5 * fps)):
            stage.process(Blobs3D(f, round(f * 1e6 / fps), xyz, np.full(6, 4), np.zeros(6, bool)))
            frozen.append(stage._est_frozen)
        assert frozen.index(True) + 1 == round(fps)
