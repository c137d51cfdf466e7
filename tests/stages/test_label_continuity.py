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
