"""The offline runner's left/right checks over a whole session (issue 14: swaps ≤ 1 % in
every draw), on the kept 3-D blobs of every frame and the pose stage's headings from a
first ``calibrate``; the maths is :mod:`blobmocap.stages.label_continuity`'s.

:func:`side_check_relabels` finds the stretches between the association's label events
whose pair the headings put on the wrong sides; :func:`continuity_relabels` the runs
whose exchange keeps each pair's path continuous (and the hands where they can be), and
a point fused alone under the other's label. ``runtime/offline.py`` exchanges what they
find, calibrates again and asks again, up to ``LABEL_ROUNDS`` times.
"""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX

__all__ = ["CONTINUITY_MAX_S", "HANDS_APART_M", "LABEL_EVENTS", "continuity_relabels", "side_check_relabels"]

#: m (1.70 m subject): hands this far apart sideways are not crossed arms, so the
#: session's side check (side_check_relabels) may count them
HANDS_APART_M = 0.40

#: The association's flags that label a pair afresh (stages/associate.py): the session's
#: side check (label_continuity.side_relabels) judges the stretches between them.
LABEL_EVENTS = ("init", "init-unsure", "init-side", "flip", "one-tracked")


def side_check_relabels(b3: list, headings: np.ndarray | None, events: dict,
                        stature_m: float) -> list[tuple[str, int, int]]:
    """``(pair, first, stop)``: the stretches whose hands or feet are labelled the wrong
    way round by the pose stage's headings over the session (label_continuity.side_relabels);
    ``events``: per pair the frames the association labelled it afresh."""
    from blobmocap.stages.associate import PAIR_ROWS, AssociateConfig  # noqa: PLC0415
    from blobmocap.stages.label_continuity import side_relabels  # noqa: PLC0415

    if not b3 or headings is None or len(headings) != len(b3):
        return []
    xyz = np.stack([b.xyz for b in b3])
    views = np.stack([b.views for b in b3])
    scale = stature_m / 1.70  # the association's distances are for a 1.70 m subject
    # feet: the association's own "clearly on the wrong side"; hands: farther apart than
    # crossed arms put them (folded arms 20-30 cm, hands at the other shoulders 30-35)
    clear = {"feet": AssociateConfig().flip_lateral_m * scale, "hands": HANDS_APART_M * scale}
    out = []
    for pair in ("hands", "feet"):
        (i, j), _ = PAIR_ROWS[pair]
        marks = np.zeros(len(b3), dtype=bool)
        marks[sorted(events.get(pair, ()))] = True
        fused = (views[:, i] > 0) & (views[:, j] > 0)
        runs = side_relabels(xyz[:, i], xyz[:, j], fused, headings, marks, clear_m=clear[pair])
        out.extend((pair, a, b) for a, b in runs)
    return out


#: s: the longest run of frames the continuity pass exchanges (stages/label_continuity.py)
CONTINUITY_MAX_S = 0.5


def continuity_relabels(b3: list, headings: np.ndarray | None = None, stature_m: float = 1.70,
                        fps: float = 30.0) -> list[tuple[str, int, int]]:
    """``(pair, first, stop)``: the runs of frames whose hands' or feet's labels
    (stages/label_continuity.py) to exchange, given the kept 3-D blobs of every frame:
    the paths continuous, and with ``headings`` (the pose stage's, (F, 3)) the hands
    where they can be."""
    from blobmocap.stages.associate import PAIR_ROWS, AssociateConfig  # noqa: PLC0415
    from blobmocap.stages.label_continuity import (  # noqa: PLC0415
        continuous_labels, lone_point_runs, misplaced_hands, true_runs)

    out = []
    if not b3:
        return out
    xyz = np.stack([b.xyz for b in b3])
    views = np.stack([b.views for b in b3])
    for pair in ("hands", "feet"):
        (i, j), _ = PAIR_ROWS[pair]
        wrong = None
        if pair == "hands" and headings is not None and len(headings) == len(b3):
            torso = np.where((views[:, BLOB_INDEX["torso"]] > 0)[:, None], xyz[:, BLOB_INDEX["torso"]], np.nan)
            cfg, scale = AssociateConfig(), stature_m / 1.70
            wrong = misplaced_hands(xyz[:, i], xyz[:, j], torso, headings, cfg.hand_cross_m * scale,
                                    cfg.hand_front_m * scale, HANDS_APART_M * scale)
        swap = continuous_labels(xyz[:, i], xyz[:, j], (views[:, i] > 0) & (views[:, j] > 0), wrong=wrong,
                                 max_run=max(1, round(CONTINUITY_MAX_S * fps)))
        # then, on those labels, a point fused alone under the other's label (the other held)
        s = swap[:, None]
        li, lj = np.where(s, xyz[:, j], xyz[:, i]), np.where(s, xyz[:, i], xyz[:, j])
        fi, fj = np.where(swap, views[:, j] > 0, views[:, i] > 0), np.where(swap, views[:, i] > 0, views[:, j] > 0)
        for a, b in lone_point_runs(li, lj, fi, fj):
            swap[a:b] = ~swap[a:b]
        out.extend((pair, a, b) for a, b in true_runs(swap))
    return out
