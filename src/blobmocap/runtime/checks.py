"""What a whole run saw, for the warnings at its end (issue 14, deliverable 4: "nothing
silently wrong"). A run can finish with every output written and still be wrong in a way
no single frame shows:

* a blob never found in any view over the session (its colour is not in the model, or
  the clothing is not the one the patches show): its limb is the prior's on every frame;
* the subject's facing never measured (stages/associate.py measures it from the feet and
  their cuffs): left and right were guessed and never checked;
* a stature given in session.toml that the head blob contradicts by more than
  ``STATURE_TOL_M``: every length of the body model is scaled from it.

:class:`SessionChecks` is fed by the graph's head (``Head.perceive``) on every frame, so
that the offline and the live runner (and any other driving the head) share it;
:func:`warn_session` turns it into warnings in the RunSummary (summary.json and the
terminal).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from blobmocap.conventions import BLOB_CLASS, BLOB_INDEX, BLOBS

#: A measured stature further than this (m) from session.toml's is warned about.
STATURE_TOL_M = 0.05


class SessionChecks:
    """Per run: which blobs were found in some view (``seen_2d``, (B,) bool) and fused in
    3-D (``seen_3d``), whether the facing was ever measured, and on every frame the fused
    head blob's height and ankle cuffs (m, NaN where not fused or held; 56 bytes a frame,
    ~6 MB an hour at 30 fps) for the stature (body/stature.py)."""

    def __init__(self) -> None:
        self.frames = 0
        self.seen_2d = np.zeros(len(BLOBS), bool)
        self.seen_3d = np.zeros(len(BLOBS), bool)
        self.facing_measured = False
        self._head_z: list[float] = []

    def add(self, per, facing) -> None:
        """One frame: per a types.Perceived, facing the association's (3,) (NaN = none yet)."""
        self.frames += 1
        for bl in per.blobs2d:
            if bl is not None:
                self.seen_2d |= np.asarray(bl.count) > 0
        b3 = per.blobs3d
        self.seen_3d |= np.asarray(b3.views) > 0
        if not self.facing_measured and facing is not None and bool(np.all(np.isfinite(facing))):
            self.facing_measured = True
        h = BLOB_INDEX["head"]
        self._head_z.append(float(b3.xyz[h, 2]) if b3.views[h] > 0 else float("nan"))

    @property
    def head_z(self) -> np.ndarray:
        """(F,) float64 m, the fused head blob's z per frame (NaN = not fused)."""
        return np.asarray(self._head_z, dtype=np.float64)


def warn_session(summary, checks: SessionChecks, session_toml: Path, given_height_m: float | None) -> None:
    """The end-of-run warnings of ``checks`` into ``summary`` (one each; nothing for a run
    without frames). ``given_height_m``: session.toml's stature, or None (not checked)."""
    from blobmocap.body.stature import STATURE_RANGE_M, estimate_stature  # noqa: PLC0415

    n = checks.frames
    if n == 0:
        return
    for b, name in enumerate(BLOBS):
        cls = BLOB_CLASS[name]
        if not checks.seen_2d[b]:
            summary.count(f"never_found:{name}")
            summary.warn(f"{name} blob never found in any view over the session's {n} frame(s); check that "
                         f"the clothing is {cls!r} as the patches in colors/{cls}/ show it")
        elif not checks.seen_3d[b]:
            summary.count(f"never_found:{name}")
            summary.warn(f"{name} blob found in the views but never located in 3-D over the session's {n} frame(s) "
                         "(never seen by two cameras at once)")
    if not checks.facing_measured:
        summary.count("facing_never_measured")
        summary.warn(f"the subject's facing was never measured over the session's {n} frame(s) (it comes from "
                     "the feet and the trouser cuffs above them); left and right of the hands and feet are guesses")
    if given_height_m is None:
        return
    est = estimate_stature(checks.head_z)  # as the no-height pre-pass measures it
    if est is None:
        return  # the head too seldom fused: warned about above, or too short a run to tell
    summary.subject["stature_measured_m"] = round(est.stature_m, 4)
    lo, hi = STATURE_RANGE_M
    # a clamped estimate only says "at least hi" / "at most lo": no contradiction when
    # the given stature lies beyond the same end
    beyond = est.clamped and ((est.stature_m >= hi and given_height_m >= hi) or (est.stature_m <= lo and given_height_m <= lo))
    diff = est.stature_m - given_height_m
    if abs(diff) > STATURE_TOL_M and not beyond:
        clamped = " (clamped to the plausible range)" if est.clamped else ""
        summary.count("stature_disagrees")
        summary.warn(f"{session_toml}: subject.height_m is {given_height_m:.2f} m but the head blob measures "
                     f"{est.stature_m:.2f} m{clamped} over {est.frames} frames ({100 * diff:+.0f} cm, more than "
                     f"{100 * STATURE_TOL_M:.0f} cm); the body model is scaled from the given height: check it")
