"""The hands and feet across the frames no view saw them (stages/limb_gaps.py)."""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX
from blobmocap.stages.limb_gaps import fill_gaps, fill_limbs, ghost_runs, held_in_place

LH, RH = BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]
LF, RF = BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]


def _swing(n: int) -> np.ndarray:
    """(n, 3) m: a hand moving 1 cm a frame along x at 1 m height."""
    return np.stack([0.01 * np.arange(n), np.zeros(n), np.ones(n)], axis=1)


def _as_fused(path: np.ndarray, views: np.ndarray) -> np.ndarray:
    """What Fuse3D outputs: the path where views > 0, the last fused point repeated where 0."""
    out = path.copy()
    for f in range(1, len(out)):
        if views[f] == 0:
            out[f] = out[f - 1]
    return out


def test_held_in_place_needs_no_views_and_the_same_point():
    xyz = np.array([[0, 0, 1], [0, 0, 1], [0.1, 0, 1], [0.1, 0, 1.0]])
    views = np.array([3, 0, 0, 2])
    # frame 2 moved without views (a blob rule placed it): not held in place; frame 3 has views
    assert held_in_place(xyz, views).tolist() == [False, True, False, False]


def test_a_gap_is_carried_in_a_straight_line():
    truth = _swing(20)
    views = np.full(20, 3)
    views[5:12] = 0
    xyz = _as_fused(truth, views)
    filled, mask = fill_gaps(xyz, held_in_place(xyz, views), views > 0, max_frames=10)
    assert mask.tolist() == [5 <= f < 12 for f in range(20)]
    np.testing.assert_allclose(filled, truth, atol=1e-12)  # a straight path comes back exactly
    assert np.abs(xyz[5:12] - truth[5:12]).max() > 0.05  # where the hold had left it


def test_long_gaps_and_gaps_at_the_ends_keep_the_hold():
    truth = _swing(30)
    views = np.full(30, 3)
    views[:3] = 0  # the session starts with the hand unseen: nothing before to start from
    views[10:25] = 0  # 15 frames, longer than allowed
    views[28:] = 0  # nothing after
    xyz = _as_fused(truth, views)
    xyz[:3] = np.nan  # never seen yet
    filled, mask = fill_gaps(xyz, held_in_place(xyz, views), views > 0, max_frames=10)
    assert not mask.any()
    np.testing.assert_array_equal(np.isnan(filled), np.isnan(xyz))
    np.testing.assert_array_equal(filled[3:], xyz[3:])


def test_a_ghost_between_holds_is_dropped_and_the_gap_filled():
    truth = _swing(30)
    views = np.full(30, 3)
    views[8:22] = 0
    views[12] = 2  # one two-view fusion inside the gap, 50 cm off the hand's path
    path = truth.copy()
    path[12] += (0.0, 0.5, 0.3)
    xyz = _as_fused(path, views)
    held = held_in_place(xyz, views)
    assert ghost_runs(xyz, views, held, max_frames=3) == ([(12, 13)], [])
    all6 = np.zeros((30, 6, 3))
    all6[:, LH] = xyz
    all6[:, RH] = truth + (0.4, 0, 0)
    v6 = np.full((30, 6), 3)
    v6[:, LH] = views
    out, counts = fill_limbs(all6, v6, fps=30.0)
    assert counts == {"ghost:left_hand": 1, "gap_filled:left_hand": 14}
    np.testing.assert_allclose(out[:, LH], truth, atol=1e-12)
    np.testing.assert_array_equal(out[:, RH], all6[:, RH])  # the other hand was seen throughout
    np.testing.assert_array_equal(all6[:, LH], xyz)  # the input is not changed


def test_what_is_not_a_ghost_stays():
    truth = _swing(30)
    views = np.full(30, 3)
    views[8:22] = 0
    views[12:14] = 2
    near = _as_fused(truth, views)  # two-view fusions on the hand's path: the hand, seen again
    assert ghost_runs(near, views, held_in_place(near, views), max_frames=3) == ([], [])
    seen = views.copy()
    seen[12:14] = 3  # fused from three views: corroborated, whatever the path says
    path = truth.copy()
    path[12:14] += (0.0, 0.5, 0.0)
    far = _as_fused(path, seen)
    assert ghost_runs(far, seen, held_in_place(far, seen), max_frames=3) == ([], [])
    long = views.copy()
    long[12:17] = 2  # five frames of the same two-view point: longer than a ghost's run
    path = truth.copy()
    path[12:17] += (0.0, 0.5, 0.0)
    run = _as_fused(path, long)
    assert ghost_runs(run, long, held_in_place(run, long), max_frames=3) == ([], [])


def test_no_gap_is_carried_towards_a_two_view_point_that_cannot_be_judged():
    truth = _swing(40)
    views = np.full(40, 3)
    views[10:] = 0  # lost from frame 10 to the end ...
    views[25] = 2  # ... but for one two-view fusion far off its path, held to the end
    path = truth.copy()
    path[25] += (0.0, 0.4, 0.5)
    xyz = _as_fused(path, views)
    held = held_in_place(xyz, views)
    assert ghost_runs(xyz, views, held, max_frames=3) == ([], [(25, 26)])
    all6 = np.zeros((40, 6, 3))
    all6[:, LH] = xyz
    v6 = np.full((40, 6), 3)
    v6[:, LH] = views
    out, counts = fill_limbs(all6, v6, fps=30.0)
    assert counts == {}  # nothing carried towards it (nor from it: nothing is fused after)
    np.testing.assert_array_equal(out[:, LH], xyz)


def test_a_hand_a_blob_rule_placed_is_carried_too():
    """Crossing hands: the one behind is lost for four frames, and the blob rules report it
    at the seen one (merged3d: moved without views, not held in place). Between two fused
    frames the straight line is nearer than that place; the input is not changed."""
    truth = _swing(20)
    other = truth + (0.0, 0.13, 0.0)  # the seen hand, 13 cm beside it
    views = np.full(20, 3)
    views[8:12] = 0
    xyz = truth.copy()
    xyz[8:12] = other[8:12]  # placed at the other hand
    assert not held_in_place(xyz, views)[8:12].any()
    all6 = np.zeros((20, 6, 3))
    all6[:, LH], all6[:, RH] = xyz, other
    v6 = np.full((20, 6), 3)
    v6[:, LH] = views
    out, counts = fill_limbs(all6, v6, fps=30.0)
    assert counts == {"gap_filled:left_hand": 4}
    np.testing.assert_allclose(out[:, LH], truth, atol=1e-12)
    np.testing.assert_array_equal(all6[:, LH], xyz)


def test_a_foot_lost_in_a_merge_is_carried_along_its_step():
    """A crossing step: the swinging right foot, merged with the planted left one in the
    views, is lost for five frames (held where it was, or placed inside the merge: moved
    without views). Between the fused frames either side its step is the straight line;
    a foot lost to the session's end keeps what the fusion gave; no ghost test runs on
    feet (a two-view foot far off its path stays)."""
    n = 30
    step = np.stack([np.zeros(n), -0.02 * np.arange(n), np.full(n, 0.08)], axis=1)  # 2 cm a frame
    planted = np.tile([0.10, -0.30, 0.08], (n, 1))
    views = np.full(n, 3)
    views[10:15] = 0
    xyz = _as_fused(step, views)
    xyz[12:14] = planted[12:14]  # placed inside the merged region
    views[25:] = 0  # lost to the end
    xyz[25:] = xyz[24]
    views[20] = 2
    xyz[20] += (0.0, 0.0, 0.4)  # a two-view point far off the step: kept
    all6 = np.zeros((n, 6, 3))
    all6[:, RF], all6[:, LF] = xyz, planted
    v6 = np.full((n, 6), 3)
    v6[:, RF] = views
    out, counts = fill_limbs(all6, v6, fps=30.0)
    assert counts == {"gap_filled:right_foot": 5}
    np.testing.assert_allclose(out[10:15, RF], step[10:15], atol=1e-12)
    np.testing.assert_array_equal(out[15:, RF], xyz[15:])
    np.testing.assert_array_equal(out[:, LF], planted)
