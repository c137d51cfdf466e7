"""Left/right labels that keep each path continuous (stages/label_continuity.py)."""

from __future__ import annotations

import numpy as np

from blobmocap.stages.label_continuity import continuous_labels


def paths(n: int = 60):
    t = np.arange(n) / 30.0
    left = np.stack([0.3 * np.sin(2 * t), 0.25 + 0.05 * t, 1.0 + 0.1 * np.cos(3 * t)], axis=1)
    right = np.stack([0.3 * np.cos(2 * t), -0.25 + 0.02 * t, 0.9 + 0.1 * np.sin(3 * t)], axis=1)
    return left, right


def exchanged(left, right, frames):
    a, b = left.copy(), right.copy()
    a[frames], b[frames] = right[frames], left[frames]
    return a, b


def test_a_short_swap_is_found_exactly():
    left, right = paths()
    a, b = exchanged(left, right, slice(20, 23))
    swap = continuous_labels(a, b, np.ones(len(a), bool))
    assert np.flatnonzero(swap).tolist() == [20, 21, 22]


def test_right_labels_are_kept():
    left, right = paths()
    assert not continuous_labels(left, right, np.ones(len(left), bool)).any()


def test_crossing_paths_keep_the_association_labels():
    n = 40
    t = np.linspace(-1, 1, n)[:, None]
    left = np.hstack([t * 0.3, np.zeros((n, 1)), np.ones((n, 1))])  # hands passing each other
    right = np.hstack([-t * 0.3, np.full((n, 1), 0.02), np.ones((n, 1))])
    assert not continuous_labels(left, right, np.ones(n, bool)).any()


def test_held_frames_say_nothing_and_follow_the_fused_frame_before():
    left, right = paths()
    a, b = exchanged(left, right, slice(20, 26))
    fused = np.ones(len(a), bool)
    fused[23:25] = False  # held: stale points, not counted
    a[23:25] = 5.0
    swap = continuous_labels(a, b, fused)
    assert np.flatnonzero(swap).tolist() == list(range(20, 26))


def test_a_swap_to_the_end_of_the_session_is_undone_too():
    # labels swapped from frame 50 on and never back: one jump, at 50, and none after
    left, right = paths()
    a, b = exchanged(left, right, slice(50, 60))
    swap = continuous_labels(a, b, np.ones(len(a), bool))
    assert np.flatnonzero(swap).tolist() == list(range(50, 60))  # the jump at 50 is removed


def test_too_few_fused_frames_change_nothing():
    left, right = paths(3)
    assert not continuous_labels(left, right, np.array([True, False, False])).any()


# ---------------------------------------------------------------- the session's side check
from blobmocap.stages.label_continuity import side_relabels  # noqa: E402


def hands_apart(n: int = 90):
    """Hands 40 cm apart sideways, the subject facing +x (its left is +y)."""
    t = np.arange(n) / 30.0
    left = np.stack([0.1 * np.sin(t), 0.2 + 0.02 * np.sin(3 * t), np.full(n, 1.5)], axis=1)
    right = np.stack([0.1 * np.cos(t), -0.2 + 0.02 * np.cos(3 * t), np.full(n, 1.5)], axis=1)
    forward = np.tile([1.0, 0.0, 0.0], (n, 1))
    return left, right, forward


def test_a_pair_labelled_the_wrong_way_round_all_session_is_exchanged():
    left, right, forward = hands_apart()
    runs = side_relabels(right, left, np.ones(90, bool), forward, np.zeros(90, bool))
    assert runs == [(0, 90)]


def test_only_the_stretch_between_label_events_that_is_wrong():
    left, right, forward = hands_apart()
    a, b = left.copy(), right.copy()
    a[40:], b[40:] = right[40:], left[40:]  # relabelled (wrongly) from the facing on frame 40
    events = np.zeros(90, bool)
    events[40] = True
    assert side_relabels(a, b, np.ones(90, bool), forward, events) == [(40, 90)]


def test_right_labels_a_wrong_heading_for_a_while_or_close_hands_are_left_alone():
    left, right, forward = hands_apart()
    assert side_relabels(left, right, np.ones(90, bool), forward, np.zeros(90, bool)) == []
    # the heading turned round on the first 20 frames (a pose stage's start): a minority
    flipped = forward.copy()
    flipped[:20] *= -1
    assert side_relabels(left, right, np.ones(90, bool), flipped, np.zeros(90, bool)) == []
    # hands together (clasped, crossing): under 10 cm apart sideways, no votes
    close = left.copy()
    close[:, 1] = right[:, 1] - 0.05
    assert side_relabels(close, right, np.ones(90, bool), forward, np.zeros(90, bool)) == []
    # a short stretch (under 10 voting frames) is not enough
    a, b = left.copy(), right.copy()
    a[:8], b[:8] = right[:8], left[:8]
    events = np.zeros(90, bool)
    events[8] = True
    assert side_relabels(a, b, np.ones(90, bool), forward, events) == []


def test_unknown_headings_and_unfused_frames_do_not_vote():
    left, right, forward = hands_apart()
    unknown = np.full_like(forward, np.nan)
    assert side_relabels(right, left, np.ones(90, bool), unknown, np.zeros(90, bool)) == []
    assert side_relabels(right, left, np.zeros(90, bool), forward, np.zeros(90, bool)) == []


def test_the_hands_rule_spares_arms_crossed_in_front():
    from blobmocap.stages.label_continuity import misplaced_hands

    left, right, forward = hands_apart()
    torso = np.tile([0.0, 0.0, 1.2], (90, 1))
    assert np.all(misplaced_hands(left, right, torso, forward, 0.1, 0.1) == -1)  # exchanged, they would be
    assert np.all(misplaced_hands(right, left, torso, forward, 0.1, 0.1) == 1)
    # crossed arms: each hand 20 cm over on the other side, but 30 cm in front: neither
    crossed_l, crossed_r = right.copy(), left.copy()
    crossed_l[:, 0] += 0.3
    crossed_r[:, 0] += 0.3
    assert np.all(misplaced_hands(crossed_l, crossed_r, torso, forward, 0.1, 0.1) == 0)


def test_a_continuity_jump_is_resolved_by_the_sides():
    # a ghost swapped the labels on frames 30-35; the association had them right again
    # from 36, but the paths jump at 36 as much as at 30: the sides say which run is wrong
    from blobmocap.stages.label_continuity import misplaced_hands

    left, right, forward = hands_apart()
    a, b = exchanged(left, right, slice(30, 36))
    torso = np.tile([0.0, 0.0, 1.2], (90, 1))
    wrong = misplaced_hands(a, b, torso, forward, 0.1, 0.1)
    swap = continuous_labels(a, b, np.ones(90, bool), wrong=wrong)
    assert np.flatnonzero(swap).tolist() == list(range(30, 36))


def test_runs_longer_than_max_run_are_left_alone():
    left, right = paths()
    a, b = exchanged(left, right, slice(20, 40))
    assert np.flatnonzero(continuous_labels(a, b, np.ones(60, bool))).tolist() == list(range(20, 40))
    assert not continuous_labels(a, b, np.ones(60, bool), max_run=15).any()


def test_a_long_run_is_exchanged_when_the_sides_say_so():
    # hands raised in front of the face (no misplaced-rule votes), swapped by tracking
    # where they met on frame 20 and kept so: far apart sideways the sides tell
    from blobmocap.stages.label_continuity import misplaced_hands

    left, right, forward = hands_apart()
    left[:, 0] += 0.3
    right[:, 0] += 0.3  # 30 cm in front
    a, b = exchanged(left, right, slice(20, 90))
    torso = np.tile([0.0, 0.0, 1.2], (90, 1))
    assert np.all(misplaced_hands(a, b, torso, forward, 0.1, 0.1)[20:] == 0)
    wrong = misplaced_hands(a, b, torso, forward, 0.1, 0.1, apart_m=0.3)
    assert np.all(wrong[20:] == 1) and np.all(wrong[:20] == -1)
    swap = continuous_labels(a, b, np.ones(90, bool), wrong=wrong, max_run=15)
    assert np.flatnonzero(swap).tolist() == list(range(20, 90))


def test_a_point_fused_alone_under_the_other_label_is_found():
    from blobmocap.stages.label_continuity import lone_point_runs

    left, right = paths()
    fl, fr = np.ones(60, bool), np.ones(60, bool)
    # frames 20-34: the left one lost (held where it was), the right one seen but labelled left
    a, b = left.copy(), right.copy()
    a[20:35] = right[20:35]
    b[20:35] = right[19]  # the right label held
    fl[20:35], fr[20:35] = True, False
    assert lone_point_runs(a, b, fl, fr) == [(20, 35)]
    # the right one seen and labelled right while the left is held: nothing to do
    a2, b2 = left.copy(), right.copy()
    a2[20:35] = left[19]
    fl2, fr2 = np.ones(60, bool), np.ones(60, bool)
    fl2[20:35] = False
    assert lone_point_runs(a2, b2, fl2, fr2) == []


def test_held_frames_between_an_exchanged_and_a_kept_run_keep_their_labels():
    # frames 20-23 swapped and fused, then one point held for 24 frames and the labels
    # right after: only the fused run is exchanged, short enough for max_run; the held
    # frames are left for lone_point_runs (had they followed it, 28 frames: too long)
    left, right = paths()
    a, b = exchanged(left, right, slice(20, 24))
    fused = np.ones(60, bool)
    fused[24:48] = False
    a[24:48] = a[23]
    swap = continuous_labels(a, b, fused, max_run=15)
    assert np.flatnonzero(swap).tolist() == list(range(20, 24))


def test_a_lone_point_that_changes_label_is_judged_in_parts():
    from blobmocap.stages.label_continuity import lone_point_runs

    left, right = paths()
    a, b = left.copy(), right.copy()
    fl, fr = np.ones(60, bool), np.ones(60, bool)
    # frames 20-24: the left one lost (held where it was), the right one seen; frames
    # 25-39: the right one seen but labelled left, the right label held where it was
    a[20:25] = left[19]
    fl[20:25] = False
    a[25:40] = right[25:40]
    b[25:40] = right[24]
    fr[25:40] = False
    assert lone_point_runs(a, b, fl, fr) == [(25, 40)]
