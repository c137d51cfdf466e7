"""Left/right labels that keep each hand's and foot's path continuous over a session
(offline; issue 14: swaps ≤ 1 % in every draw). **[our choice]**

The association labels each frame's pair from its predictions, and checks the labels
against the body's sides (``stages/associate.py``); offline, the frames a side check
later found swapped are exchanged back. Left over are short runs where a ghost point or a
merge handed one point's label to the other and the labels came back a few frames later
(randomised draw 6: the hands 50 cm apart swapped on frames 71-73, each hand's path
jumping half a metre there and back).

:func:`continuous_labels` chooses, for every frame where both points of a pair were
fused from rays (a held point says nothing), whether to keep the association's labels or
to exchange them, by dynamic programming over the session (a two-state Viterbi): the cost
of a labelling is the distance each labelled point moves from one such frame to the next
(per frame between them), plus ``switch_cost_m`` for every frame whose labels it
exchanges. A run is exchanged only when that makes both paths shorter by more than the
switch cost of its frames: hands or feet that cross or touch, where both labellings move
alike, keep the association's.

Pure: arrays in, a boolean per frame out.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SWITCH_COST_M", "continuous_labels"]

#: m per exchanged frame: what a frame's exchange must save in path length
SWITCH_COST_M = 0.05


def continuous_labels(left: np.ndarray, right: np.ndarray, fused: np.ndarray,
                      switch_cost_m: float = SWITCH_COST_M) -> np.ndarray:
    """(F,) bool: the frames whose left and right labels to exchange.

    left, right : (F, 3) m, the pair's points as labelled (NaN = unknown).
    fused : (F,) bool, frames where both were fused from rays this frame.
    Frames that are not ``fused`` follow the last fused frame before them (False before
    the first).
    """
    left = np.asarray(left, dtype=np.float64)
    right = np.asarray(right, dtype=np.float64)
    ok = np.asarray(fused, dtype=bool) & np.all(np.isfinite(left), axis=1) & np.all(np.isfinite(right), axis=1)
    n = len(ok)
    out = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(ok)
    if len(idx) < 2:
        return out
    a, b = left[idx], right[idx]
    gap = np.diff(idx).astype(np.float64)
    # moves between consecutive fused frames, for (previous state, state): kept-kept,
    # kept-exchanged, exchanged-kept, exchanged-exchanged
    same = (np.linalg.norm(a[1:] - a[:-1], axis=1) + np.linalg.norm(b[1:] - b[:-1], axis=1)) / gap
    cross = (np.linalg.norm(b[1:] - a[:-1], axis=1) + np.linalg.norm(a[1:] - b[:-1], axis=1)) / gap
    cost = np.array([0.0, switch_cost_m])
    back = np.zeros((len(idx) - 1, 2), dtype=np.int8)
    for k in range(len(idx) - 1):
        to_kept = (cost[0] + same[k], cost[1] + cross[k])
        to_swapped = (cost[0] + cross[k], cost[1] + same[k])
        back[k] = (int(to_kept[1] < to_kept[0]), int(to_swapped[1] < to_swapped[0]))
        cost = np.array([min(to_kept), min(to_swapped) + switch_cost_m])
    state = int(cost[1] < cost[0])
    states = np.empty(len(idx), dtype=bool)
    states[-1] = bool(state)
    for k in range(len(idx) - 2, -1, -1):
        state = int(back[k, state])
        states[k] = bool(state)
    out[idx] = states
    # frames between fused ones follow the fused frame before them
    last = np.maximum.accumulate(np.where(ok, np.arange(n), -1))
    out = np.where(last >= 0, out[np.maximum(last, 0)], False)
    return out
