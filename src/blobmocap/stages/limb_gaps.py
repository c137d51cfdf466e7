"""The hands' and feet's paths across the frames no view saw them, offline (issue 14: no
draw above 8 cm, swaps). **[our choice]**

METHOD.md §4 holds a blob where it was last seen when fewer than two rays make it. For a
hand that is the right thing live, where the future is unknown; offline it is not. A hand
hidden behind the trunk for half a second stays where it was lost while the body walks
on, and with three cameras a hidden hand often comes back for a frame as a *ghost*: two
rays that meet by chance (one through the other hand, say), fused once and then held for
the rest of the gap. (The cases and figures: docs/accuracy-notes.md, "The hands across the
frames no view saw them".)

:func:`ghost_runs` finds such points: a run of at most ``max_frames`` frames fused from
only two views (with two rays there is nothing to check them against), held on both sides,
and further than ``off_m`` from the straight path between where the hand was fused before
and after. Such a run is treated as unseen.

:func:`fill_gaps` then carries each hand across a gap of at most ``max_frames`` frames in a
straight line from where it was fused last to where it is fused next, instead of holding
it. Longer gaps, and gaps at the session's ends, keep the hold; so do gaps whose far end
(or near end) is such a short two-view run that cannot be judged, having no fused frame on
its other side (a ghost held to the session's end would draw the gap towards itself).

Every frame the fusion had no rays for counts, whether it held the hand or a blob rule
placed it (at the face, at the other hand: ``stages/blob_rules.py``): between two fused
frames the straight line is nearer than either. (Crossing hands, ``studio/hand_poses.py``:
the hand behind is lost for four frames where they pass and reported at the seen one, 10-
15 cm off its truth; on the line it is 2 cm off.) Live, with no frame after the gap, the
blob rules' places stand.

The feet's gaps are carried the same way (no ghost test: a foot is seldom fused from two
views by chance, its candidates lie on the floor). A foot is lost where it passes the
other, merged with it in the views; the fusion holds it, or the blob rules report it
inside the merged region (``associate.SplitMergedFeet``), and the swinging foot's line
between the frames either side is its step (docs/accuracy-notes.md, "The feet's gaps
carried offline").

Pure: arrays in, arrays out; ``runtime/offline.py`` applies :func:`fill_limbs` to what the
pose stage is given, and ``bench/ik_replay.py`` does the same, so the outputs' blobs3d.csv
keeps what was perceived.
"""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.stages.label_continuity import true_runs

__all__ = ["GHOST_MAX_S", "GHOST_OFF_M", "GHOST_VIEWS", "MAX_GAP_S", "fill_gaps", "fill_limbs", "ghost_runs", "held_in_place"]

#: s: the longest run of two-view fusions that may be a ghost
GHOST_MAX_S = 0.1
#: the most views a ghost is fused from
GHOST_VIEWS = 2
#: m (1.70 m subject): how far off the path before and after a ghost lies (about a hand's
#: length and a half; beyond a two-view fusion's own error, docs/accuracy-notes.md)
GHOST_OFF_M = 0.15
#: s: the longest gap carried in a straight line (about a walk's arm swing)
MAX_GAP_S = 1.0

_HANDS = (BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"])
_FEET = (BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"])


def held_in_place(xyz: np.ndarray, views: np.ndarray) -> np.ndarray:
    """(F,) bool: frames where the fusion held the point where it was (no views, and the
    position of the frame before exactly: Fuse3D repeats its last output)."""
    xyz = np.asarray(xyz, dtype=np.float64)
    same = np.zeros(len(xyz), dtype=bool)
    same[1:] = np.all(xyz[1:] == xyz[:-1], axis=1)
    return (np.asarray(views) == 0) & same


def _chord(xyz: np.ndarray, lo: int, hi: int, frames: np.ndarray) -> np.ndarray:
    t = ((frames - lo) / (hi - lo))[:, None]
    return (1.0 - t) * xyz[lo] + t * xyz[hi]


def _lone_runs(views: np.ndarray, held: np.ndarray, max_frames: int, max_views: int) -> list[tuple[int, int]]:
    """The runs of at most ``max_frames`` frames fused from at most ``max_views`` views
    with the point held (or the session's edge) on both sides."""
    n = len(views)
    out = []
    for a, b in true_runs(views > 0):
        if b - a > max_frames or np.any(views[a:b] > max_views):
            continue
        if (a == 0 or held[a - 1]) and (b >= n or held[b]):
            out.append((a, b))
    return out


def ghost_runs(xyz: np.ndarray, views: np.ndarray, held: np.ndarray, max_frames: int,
               max_views: int = GHOST_VIEWS, off_m: float = GHOST_OFF_M) -> tuple[list, list]:
    """``(ghosts, unjudged)``: the runs ``(first, stop)`` of a point's frames that are
    ghosts (see the module), and those that could be but cannot be judged (no frame fused
    before them or none after: no path to hold them against).

    xyz : (F, 3) m; views : (F,) the views each frame's point was fused from (0 = none);
    held : (F,) bool, :func:`held_in_place`.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    views = np.asarray(views)
    held = np.asarray(held, dtype=bool)
    fused = views > 0
    ghosts, unjudged = [], []
    for a, b in _lone_runs(views, held, max_frames, max_views):
        before, after = np.flatnonzero(fused[:a]), np.flatnonzero(fused[b:])
        if len(before) == 0 or len(after) == 0:
            unjudged.append((a, b))
            continue
        lo, hi = int(before[-1]), b + int(after[0])
        off = np.linalg.norm(xyz[a:b] - _chord(xyz, lo, hi, np.arange(a, b)), axis=1)
        if float(off.max()) > off_m:
            ghosts.append((a, b))
    return ghosts, unjudged


def fill_gaps(xyz: np.ndarray, missing: np.ndarray, fused: np.ndarray, max_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """``(xyz', filled)``: each run of ``missing`` frames of at most ``max_frames``, with a
    ``fused`` frame on both sides, replaced by the straight line between those two frames'
    points; ``filled`` (F,) bool marks the frames replaced."""
    out = np.array(xyz, dtype=np.float64, copy=True)
    missing, fused = np.asarray(missing, dtype=bool), np.asarray(fused, dtype=bool)
    filled = np.zeros(len(out), dtype=bool)
    n = len(out)
    for a, b in true_runs(missing):
        lo, hi = a - 1, b
        if b - a > max_frames or lo < 0 or hi >= n or not (fused[lo] and fused[hi]):
            continue
        out[a:b] = _chord(out, lo, hi, np.arange(a, b))
        filled[a:b] = True
    return out, filled


def fill_limbs(xyz: np.ndarray, views: np.ndarray, fps: float, stature_m: float = 1.70) -> tuple[np.ndarray, dict]:
    """The six blobs of every frame with the hands' ghosts dropped and the hands' and
    feet's gaps filled.

    xyz : (F, 6, 3) m, views : (F, 6), as fused (and relabelled) over the session.
    Returns ``(xyz', counts)``: xyz' a copy with the hands' and feet's rows changed;
    counts ``{"ghost:<hand>": frames, "gap_filled:<hand or foot>": frames}`` (non-zero only).
    """
    xyz = np.array(xyz, dtype=np.float64, copy=True)
    views = np.asarray(views)
    ghost_frames = max(1, round(GHOST_MAX_S * fps))
    gap_frames = max(1, round(MAX_GAP_S * fps))
    off = GHOST_OFF_M * stature_m / 1.70
    counts: dict[str, int] = {}
    for k in (*_HANDS, *_FEET):
        name = BLOBS[k]
        fused = views[:, k] > 0
        missing = ~fused
        anchors = fused.copy()
        if k in _HANDS:  # the feet have no ghost test (the module's docstring)
            held = held_in_place(xyz[:, k], views[:, k])
            ghosts, unjudged = ghost_runs(xyz[:, k], views[:, k], held, ghost_frames, off_m=off)
            for g0, g1 in ghosts:
                missing[g0:g1] = True
                anchors[g0:g1] = False
                counts[f"ghost:{name}"] = counts.get(f"ghost:{name}", 0) + (g1 - g0)
            # a run that may be a ghost, with no path on one side to tell, is kept as fused
            # but carries no gap towards itself
            for u0, u1 in unjudged:
                anchors[u0:u1] = False
        xyz[:, k], filled = fill_gaps(xyz[:, k], missing, anchors, gap_frames)
        if filled.any():
            counts[f"gap_filled:{name}"] = int(filled.sum())
    return xyz, counts
