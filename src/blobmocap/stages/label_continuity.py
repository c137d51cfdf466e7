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
alike, keep the association's. The hands' side evidence (:func:`misplaced_hands`) adds a
cost to each frame whose labelling puts a hand where it cannot be, and a run longer than
``max_run`` is exchanged only where that evidence supports it: continuity alone cannot tell
which side of a jump is right.

:func:`lone_point_runs` does the same for a point fused alone (the other held): by where
each label was fused last before the run and first after it.

:func:`side_relabels` is the session's side check: the labels against the body's sides
by the pose stage's heading over whole stretches between the association's label events.

Pure: arrays in, frames out.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LONE_MARGIN_M", "SIDE_CLEAR_M", "SIDE_COST_M", "SIDE_MIN_FRAMES", "SIDE_SHARE", "SWITCH_COST_M",
           "continuous_labels", "lone_point_runs", "misplaced_hands", "side_relabels", "true_runs"]

#: m per exchanged frame: what a frame's exchange must save in path length
SWITCH_COST_M = 0.05


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """The runs ``(first, stop)`` of consecutive True frames of the (F,) ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))
#: m per frame whose labelling puts a hand where it cannot be (continuous_labels' wrong)
SIDE_COST_M = 0.10


def misplaced_hands(left: np.ndarray, right: np.ndarray, torso: np.ndarray, forward: np.ndarray,
                    cross_m: float, front_m: float, apart_m: float | None = None) -> np.ndarray:
    """(F,) int: +1 where the hands as labelled put one where it cannot be and exchanged
    they would not, -1 the other way round, 0 neither (or no torso / heading). The
    association's hands' rule (``Associate._misplaced``): a hand more than ``cross_m``
    beyond the torso blob on the other side and less than ``front_m`` in front of it (the
    arm would pass through the trunk; crossed arms reach across in front); with
    ``apart_m``, also the hands more than that apart sideways with the left one on the
    right, wherever they are (crossed arms do not put them that far apart)."""
    left, right = np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)
    torso, forward = np.asarray(torso, dtype=np.float64), np.asarray(forward, dtype=np.float64)
    f0, f1 = forward[:, 0], forward[:, 1]

    def bad(x, sign):  # sign +1: x labelled left; the subject's left = up x forward
        r0, r1 = x[:, 0] - torso[:, 0], x[:, 1] - torso[:, 1]
        with np.errstate(invalid="ignore"):
            return (sign * (f0 * r1 - f1 * r0) < -cross_m) & (f0 * r0 + f1 * r1 < front_m)

    as_labelled = bad(left, 1.0) | bad(right, -1.0)
    as_swapped = bad(right, 1.0) | bad(left, -1.0)
    if apart_m is not None:
        side = (left[:, 0] - right[:, 0]) * -f1 + (left[:, 1] - right[:, 1]) * f0
        with np.errstate(invalid="ignore"):
            as_labelled |= side < -apart_m
            as_swapped |= side > apart_m
    return as_labelled.astype(np.int8) * ~as_swapped - as_swapped.astype(np.int8) * ~as_labelled


def continuous_labels(left: np.ndarray, right: np.ndarray, fused: np.ndarray,
                      switch_cost_m: float = SWITCH_COST_M, wrong: np.ndarray | None = None,
                      side_cost_m: float = SIDE_COST_M, max_run: int | None = None) -> np.ndarray:
    """(F,) bool: the frames whose left and right labels to exchange.

    left, right : (F, 3) m, the pair's points as labelled (NaN = unknown).
    fused : (F,) bool, frames where both were fused from rays this frame.
    wrong : (F,) int or None, per frame +1 where the labels put a point where it cannot
        be and exchanged they would not (:func:`misplaced_hands`), -1 the other way round,
        0 neither: that labelling costs ``side_cost_m`` more. Continuity alone cannot tell
        which side of a jump is right (randomised seed-1 draw 19: a run of 6 frames swapped
        by a ghost, continued for 22 more frames after the association had it right again);
        the sides can.
    max_run : frames or None: exchanged runs longer than this are left as they were (a
        ghost's swap is short: where the two points move alike, continuity alone once
        carried a 6-frame swap on for 28 frames), unless ``wrong`` says so of at least
        ``SIDE_MIN_FRAMES`` of its frames and ``SIDE_SHARE`` of those it says anything of.
    Frames that are not ``fused`` follow the fused frames on either side where those agree
    (the last one after the session's last fused frame; False before the first). Between
    an exchanged and a kept fused frame they keep the association's labels, for
    :func:`lone_point_runs` to judge: where did the labels change back among frames that
    do not say? (Randomised seed-1 draw 19: a 4-frame swap, then one hand unfused for 24
    frames; had they followed the swap, the run would have been too long to exchange.)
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
    side = np.zeros(len(idx)) if wrong is None else np.asarray(wrong, dtype=np.float64)[idx]
    unary = np.stack([side_cost_m * (side > 0), switch_cost_m + side_cost_m * (side < 0)], axis=1)
    # moves between consecutive fused frames, for (previous state, state): kept-kept,
    # kept-exchanged, exchanged-kept, exchanged-exchanged
    same = (np.linalg.norm(a[1:] - a[:-1], axis=1) + np.linalg.norm(b[1:] - b[:-1], axis=1)) / gap
    cross = (np.linalg.norm(b[1:] - a[:-1], axis=1) + np.linalg.norm(a[1:] - b[:-1], axis=1)) / gap
    cost = unary[0].copy()
    back = np.zeros((len(idx) - 1, 2), dtype=np.int8)
    for k in range(len(idx) - 1):
        to_kept = (cost[0] + same[k], cost[1] + cross[k])
        to_swapped = (cost[0] + cross[k], cost[1] + same[k])
        back[k] = (int(to_kept[1] < to_kept[0]), int(to_swapped[1] < to_swapped[0]))
        cost = np.array([min(to_kept), min(to_swapped)]) + unary[k + 1]
    state = int(cost[1] < cost[0])
    states = np.empty(len(idx), dtype=bool)
    states[-1] = bool(state)
    for k in range(len(idx) - 2, -1, -1):
        state = int(back[k, state])
        states[k] = bool(state)
    out[idx] = states
    # frames between fused ones follow the fused frames on either side where they agree
    frames = np.arange(n)
    last = np.maximum.accumulate(np.where(ok, frames, -1))
    nxt = np.minimum.accumulate(np.where(ok, frames, n)[::-1])[::-1]
    before = np.where(last >= 0, out[np.maximum(last, 0)], False)
    after = np.where(nxt < n, out[np.minimum(nxt, n - 1)], before)
    out = before & after
    if max_run is not None:
        votes = np.zeros(n) if wrong is None else np.where(ok, np.asarray(wrong, dtype=np.float64), 0.0)
        for a, b in true_runs(out):
            w, r = int(np.sum(votes[a:b] > 0)), int(np.sum(votes[a:b] < 0))
            if b - a > max_run and not (w >= SIDE_MIN_FRAMES and w >= SIDE_SHARE * (w + r)):
                out[a:b] = False
    return out


#: :func:`side_relabels`: m, how far apart sideways a pair must be for a frame to vote; the
#: share of voting frames that must find the labels on the wrong sides; the fewest such
#: frames
SIDE_CLEAR_M = 0.10
SIDE_SHARE = 0.75
SIDE_MIN_FRAMES = 10


def side_relabels(left: np.ndarray, right: np.ndarray, fused: np.ndarray, forward: np.ndarray,
                  events: np.ndarray, clear_m: float = SIDE_CLEAR_M, share: float = SIDE_SHARE,
                  min_frames: int = SIDE_MIN_FRAMES) -> list[tuple[int, int]]:
    """The runs ``(first, stop)`` of frames whose pair is labelled the wrong way round for
    most of a stretch, by the body's sides over the whole session.

    The association labels a pair from the facing when it starts (or loses) it, and then
    keeps the labels by tracking; its side checks count a few frames against the feet's
    facing. Where that facing was wrong when the labels were given (randomised draws of
    seed 1: feet splayed 60° off the heading, the hands then labelled the wrong way round
    and kept so for the whole session, 100 % swaps), nothing later undoes it. Offline the
    pose stage's heading over the session is better (feet line, toes and time together):
    between two of the association's label events (``events``: a frame the pair was
    labelled afresh, or flipped), a stretch where at least ``share`` of the frames with
    the pair ``clear_m`` apart sideways (and at least ``min_frames`` of them) have the
    left one on the right is exchanged.

    left, right : (F, 3) m, the pair as labelled; fused : (F,) bool, both fused from rays.
    forward : (F, 3) unit horizontal headings (NaN = unknown).
    events : (F,) bool, frames where the association labelled the pair afresh.
    """
    left = np.asarray(left, dtype=np.float64)
    right = np.asarray(right, dtype=np.float64)
    forward = np.asarray(forward, dtype=np.float64)
    n = len(left)
    # the subject's left: up x forward = (-f_y, f_x)
    side = (left[:, 0] - right[:, 0]) * -forward[:, 1] + (left[:, 1] - right[:, 1]) * forward[:, 0]
    ok = np.asarray(fused, dtype=bool) & np.isfinite(side)
    wrong = ok & (side < -clear_m)
    right_way = ok & (side > clear_m)
    starts = [0, *np.flatnonzero(np.asarray(events, dtype=bool)).tolist(), n]
    out = []
    for a, b in zip(starts[:-1], starts[1:]):
        if b <= a:
            continue
        w, r = int(wrong[a:b].sum()), int(right_way[a:b].sum())
        if w >= min_frames and w >= share * (w + r):
            out.append((a, b))
    return out


#: m: how much shorter a lone point's jumps must be under the other label for its run to
#: be exchanged (:func:`lone_point_runs`)
LONE_MARGIN_M = 0.10


def lone_point_runs(left: np.ndarray, right: np.ndarray, fused_left: np.ndarray, fused_right: np.ndarray,
                    margin_m: float = LONE_MARGIN_M) -> list[tuple[int, int]]:
    """The runs ``(first, stop)`` where one point of a pair was fused alone (the other held)
    under the wrong label, by where each label was fused last before the run and first
    after it.

    With one hand lost (held where it was last seen) the association labels the one it
    sees by its prediction, or by the side of the torso it is on; a hand raised over the
    head as the other was lost can take the lost one's label for the whole run (randomised
    seed-1 draw 15: frames 45-59, the seen hand 1 cm from where the other label's path
    resumes). The run's point should start near where its label was fused last and end
    near where that label is fused next: the run is exchanged when the other label fits
    both ends better by more than ``margin_m`` in all. Where the lone point changes label
    within a run (one hand seen alone, then only the other), each part is a run of its own.
    """
    left, right = np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)
    fl, fr = np.asarray(fused_left, dtype=bool), np.asarray(fused_right, dtype=bool)
    n = len(left)
    alone = fl ^ fr
    out = []
    # a run whose lone point changes label (one hand seen, then only the other) is judged
    # label by label
    runs = [(a + c, a + d) for a, b in true_runs(alone)
            for part in (fl[a:b], ~fl[a:b]) for c, d in true_runs(part)]
    for a, b in sorted(runs):
        own_left = fl[a:b]
        pts = left[a:b] if own_left[0] else right[a:b]
        mine, other = (fl, fr) if own_left[0] else (fr, fl)
        mine_xyz, other_xyz = (left, right) if own_left[0] else (right, left)

        def last_before(mask):
            k = np.flatnonzero(mask[:a])
            return None if len(k) == 0 else k[-1]

        def first_after(mask):
            k = np.flatnonzero(mask[b:])
            return None if len(k) == 0 else b + k[0]

        keep = swap = 0.0
        ends = 0
        for f_mine, f_other, p in ((last_before(mine), last_before(other), pts[0]),
                                   (first_after(mine), first_after(other), pts[-1])):
            if f_mine is None or f_other is None:
                continue
            keep += float(np.linalg.norm(p - mine_xyz[f_mine]))
            swap += float(np.linalg.norm(p - other_xyz[f_other]))
            ends += 1
        if ends and swap + margin_m < keep:
            out.append((int(a), int(b)))
    return out
