"""What a whole run saw, for the warnings at its end (issue 14, deliverable 4: "nothing
silently wrong"). A run can finish with every output written and still be wrong in a way
no single frame shows:

* a blob never found in any view over the session (its colour is not in the model, or
  the clothing is not the one the patches show): its limb is the prior's on every frame;
* the subject's facing never measured (stages/associate.py measures it from the feet and
  their cuffs): left and right were guessed and never checked;
* a stature given in session.toml that the head blob contradicts by more than
  ``STATURE_TOL_M``: every length of the body model is scaled from it;
* a hand or foot not located in 3-D on more than ``UNSEEN_SHARE`` of the frames, or
  located from two views only on more than ``TWO_VIEW_SHARE`` (nothing checks a two-view
  point: where the other views lose the hand, two views' rays can meet at a ghost), where
  some camera's background, dimmed as a shadow dims it, has that blob's colour over at least
  ``LOOKALIKE_SHARE`` of its pixels (:func:`shadow_lookalikes`): the foreground test takes
  such a hand before such a floor for the subject's shadow (background.foreground_mask;
  the 2-D tracker keeps a hand there only where no shadow of the subject can fall,
  Track2DConfig.shadow_reach_m), and the limb is held or guessed there. (A hand hidden
  behind the trunk or clasped in the other is unseen as often, and is not warned about:
  it has no such cause.)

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
#: A hand or foot unlocated in 3-D on more than this share of the frames ...
UNSEEN_SHARE = 0.25
#: ... or located from two views only (or not at all) on more than this share ...
TWO_VIEW_SHARE = 0.5
#: ... with a camera whose background dims to its colour over this share of the pixels
LOOKALIKE_SHARE = 0.25
#: :func:`shadow_lookalikes`: the dimming factors tried across background.SHADOW_RATIO
_LOOKALIKE_ALPHAS = 12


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
        self.unlocated = np.zeros(len(BLOBS), np.int64)  # frames each blob was not fused in 3-D
        self.two_views = np.zeros(len(BLOBS), np.int64)  # frames each blob was fused from two views

    def add(self, per, facing) -> None:
        """One frame: per a types.Perceived, facing the association's (3,) (NaN = none yet)."""
        self.frames += 1
        for bl in per.blobs2d:
            if bl is not None:
                self.seen_2d |= np.asarray(bl.count) > 0
        b3 = per.blobs3d
        self.seen_3d |= np.asarray(b3.views) > 0
        self.unlocated += np.asarray(b3.views) == 0
        self.two_views += np.asarray(b3.views) == 2
        if not self.facing_measured and facing is not None and bool(np.all(np.isfinite(facing))):
            self.facing_measured = True
        h = BLOB_INDEX["head"]
        self._head_z.append(float(b3.xyz[h, 2]) if b3.views[h] > 0 else float("nan"))

    @property
    def head_z(self) -> np.ndarray:
        """(F,) float64 m, the fused head blob's z per frame (NaN = not fused)."""
        return np.asarray(self._head_z, dtype=np.float64)


def shadow_lookalikes(background, lut, step: int = 4) -> dict[str, float]:
    """Per colour class of ``lut`` (a colour.ColourLUT): the share of the pixels of
    ``background`` (a background.BackgroundModel; every ``step``-th row and column) whose
    colour, dimmed by some factor in background.SHADOW_RATIO, the table identifies as that
    class. A blob of that colour before such pixels is a dimmed copy of the background to
    the foreground test, i.e. a shadow."""
    from blobmocap.background import SHADOW_RATIO  # noqa: PLC0415

    bgr = np.asarray(background.mean, dtype=np.float32)[::step, ::step].reshape(1, -1, 3)
    hit = np.zeros((len(lut.classes), bgr.shape[1]), bool)
    for alpha in np.linspace(SHADOW_RATIO[0], SHADOW_RATIO[1], _LOOKALIKE_ALPHAS):
        cls = lut.identify(np.clip(np.rint(alpha * bgr), 0, 255).astype(np.uint8))[0]
        for k in range(len(lut.classes)):
            hit[k] |= cls == k
    return {name: float(hit[k].mean()) for k, name in enumerate(lut.classes)}


def _warn_lookalikes(summary, checks: SessionChecks, backgrounds: dict | None, lut) -> None:
    """The hands and feet unlocated, or located from two views only, on many frames before
    backgrounds that dim to their colour (the module's docstring)."""
    n = checks.frames
    share, two = checks.unlocated / n, checks.two_views / n
    limbs = [BLOB_INDEX[name] for name in ("left_hand", "right_hand", "left_foot", "right_foot")]
    often = [b for b in limbs if checks.seen_2d[b] and (share[b] > UNSEEN_SHARE or share[b] + two[b] > TWO_VIEW_SHARE)]
    if not often or not backgrounds or lut is None:
        return
    looks = {cam: shadow_lookalikes(bg, lut) for cam, bg in backgrounds.items()}
    for b in often:
        name, cls = BLOBS[b], BLOB_CLASS[BLOBS[b]]
        cams = {cam: v.get(cls, 0.0) for cam, v in looks.items() if v.get(cls, 0.0) >= LOOKALIKE_SHARE}
        if not cams:
            continue
        where = ", ".join(f"{cam} {100 * v:.0f} %" for cam, v in cams.items())
        summary.count(f"shadow_lookalike:{name}")
        summary.warn(f"{name} not located in 3-D on {100 * share[b]:.0f} % of the {n} frames and from two views "
                     f"only on {100 * two[b]:.0f} %: the background, "
                     f"dimmed, has the {cls!r} colour ({where} of its pixels), and {cls} before it passes for the "
                     "subject's shadow there; a floor or wall of another colour avoids it")


def warn_session(summary, checks: SessionChecks, session_toml: Path, given_height_m: float | None,
                 backgrounds: dict | None = None, lut=None) -> None:
    """The end-of-run warnings of ``checks`` into ``summary`` (one each; nothing for a run
    without frames). ``given_height_m``: session.toml's stature, or None (not checked).
    ``backgrounds`` (camera name → background.BackgroundModel) and ``lut`` (the session's
    colour.ColourLUT): for the backgrounds that dim to a blob's colour (None: not checked)."""
    from blobmocap.body.stature import STATURE_RANGE_M, estimate_stature  # noqa: PLC0415

    n = checks.frames
    if n == 0:
        return
    _warn_lookalikes(summary, checks, backgrounds, lut)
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
