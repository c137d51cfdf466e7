"""Multi-view association of hands and feet, and left/right in 3-D (our addition to
METHOD.md §3 step 4 and §4.1 (b)).

The seed labels left and right in each image, assuming the subject faces the camera.
With cameras all around, the views from behind get that backwards, and feet passing
or hands crossing swap labels in single views. Here every view only delivers
*candidate* regions (hand candidates: skin regions other than the head; foot
candidates: sock regions); the labels are decided once, in 3-D:

1. Hypotheses: every pair of candidate rays from two different views that pass
   within ``pair_m`` of each other gives a 3-D point; points out of the body's reach
   (too far from the torso blob, below the floor) are dropped.
2. Support: a hypothesis is supported in a view by that view's candidate nearest to
   its projection, if nearer than ``support_px``. The hypothesis with most supporting
   views (then least residual) wins, is refined on its supporters, and removes them;
   then the second one (at least ``min_sep_m`` away). When that leaves one point and
   candidates unexplained, a pair is looked for that explains more: feet may share
   candidates (merged, or one behind the other), hands need candidates of their own
   (``_shared_pair``). Predicted positions of the
   previous frame also enter as hypotheses, so a hand seen well stays tracked. While one
   hand is tracked and the other lost, two "hands" within a hand's length of each other
   at the tracked one are one hand seen as two regions (``_echo``).
3. Left/right: while tracked, the pairing with the smaller distance to the predicted
   positions (hands with one tracked and the other lost: by the tracked one, where that
   puts neither hand beside the trunk on the other side, ``_one_tracked``); at
   initialisation, from the facing: the subject faces where the feet point (foot
   centre minus its cuff, the trouser hem, in 3-D; the mean over the last
   ``facing_span_s``, ``_steady_facing``), and the subject's left is
   ``up x forward`` of that (hands take the same facing; the seed assumes an
   uncrossed pose at initialisation; a pair labelled before there is a facing, e.g. on
   the first frame, is labelled again from the first facing, and where that disagrees
   with tracking the guess on, the guessed frames are relabelled offline; a single point
   that no prediction tracks is labelled by the side of the torso it is on). A standing
   check swaps the feet (both on the floor) when their labels contradict the facing clearly
   (``flip_lateral_m``, and still with the facing turned ``flip_facing_tol_rad`` either
   way: on CMU 131_01 at ``--seed 2`` a facing 60° off made wide-apart feet look crossed)
   for ``flip_s`` seconds' worth of frames (a score: a frame that bears the labels out as
   clearly takes one off, one that says neither, a facing estimate off on that frame,
   leaves it; restarting it there had let CMU 131_02's feet stay swapped for 44 frames of
   the randomised draw 3), or slightly but lastingly:
   a score counts up on every frame with the left foot ``drift_lateral_m`` on the right
   and down on every frame with it that far on the left, and swaps at ``drift_s`` seconds'
   worth of frames.
   A narrow gait puts the feet 6 cm apart sideways: labels swapped where such feet
   merged in the views never contradict by 10 cm, but do by 3 cm on most frames (the
   Bandai dataset-1 walk of ``bench/accuracy.py --held-out --seed 1``; no other session
   of the benchmark, seeds 0 and 1, changes). The hands have a side check of their own
   (``_hands_check``): a hand beyond the torso on the other side and not in front of it
   is the other hand, once such frames outnumber those that bear the labels out by
   ``hand_flip_s`` seconds' worth. (The durations are counted in frames of the session's
   rate, ``Associate.open(..., fps=...)``: evidence counts per frame seen, so a frame a
   live stream drops adds nothing and one frame after a gap cannot fire a check.)

The stage returns, per view, a Blobs2D whose hand and foot entries are the
supporting candidates (NaN where a view supports neither), so the 3DPM (Fuse3D) fuses
consistent rays with the seed's eq. 4; the cuff points follow their regions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from blobmocap.calib.rig import Rig
from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.geometry.camera import Camera
from blobmocap.geometry.rays import least_squares_point, reliability
from blobmocap.stages.track2d import Candidates, Tracked2D, frames_of, session_fps
from blobmocap.types import Blobs2D, Blobs3D

LH, RH, LF, RF = (BLOB_INDEX[n] for n in ("left_hand", "right_hand", "left_foot", "right_foot"))
#: Reach of each pair from the torso blob (m, 1.70 m subject), and (cuff index L, R).
_PAIRS = {"hands": (LH, RH, 1.05, (0, 1)), "feet": (LF, RF, 1.25, (2, 3))}


def body_reach(dims) -> dict[str, float]:
    """Each pair's reach gate (m) for a subject of dimensions ``dims`` (a BodyDims):
    ``_PAIRS``' 1.70 m reach scaled by the chain torso blob → shoulder/hip → hand/foot end
    of ``dims`` over that of the 1.70 m prior (the torso blob at half the neck's height),
    so that measured arms and legs, not only the stature, set it."""
    from blobmocap.body.model import BodyDims  # noqa: PLC0415

    def chains(d) -> tuple[float, float]:
        arm = math.hypot(d.shoulder_half_width, d.shoulder_height - 0.5 * d.neck_height) + d.upper_arm + d.forearm + d.hand
        leg = math.hypot(d.hip_half_width, 0.5 * d.neck_height) + d.thigh + d.shank + d.foot
        return arm, leg

    arm, leg = chains(dims)
    arm0, leg0 = chains(BodyDims.from_height(1.70, ratios="mocap"))
    return {"hands": _PAIRS["hands"][2] * arm / arm0, "feet": _PAIRS["feet"][2] * leg / leg0}


#: Per pair: its (left, right) blob rows and (left, right) cuff rows (what a relabel of the
#: pair exchanges, Associated.relabel).
PAIR_ROWS = {name: ((a, b), cuffs) for name, (a, b, _, cuffs) in _PAIRS.items()}
#: Camera.undistort's criterion (repeated: the loop calls cv2 directly, see Associate).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
_NAN3 = np.full(3, np.nan)
_NO_PRED = np.zeros((0, 3))
_LIMBS = [LH, RH, LF, RF]
_NAN23 = np.full((2, 3), np.nan)
#: _associate_kernels.decide's flag codes (FLAG_INIT, FLAG_INIT_UNSURE, FLAG_FLIP there;
#: repeated by value: that module needs numba, this one must import without it) →
#: Associate's flags (+ the pair's name); open() checks they agree when the kernels load.
_FLAG_NAMES = {1: "init:", 2: "init-unsure:", 3: "flip:"}


@dataclass(frozen=True)
class AssociateConfig:
    pair_m: float = 0.06  # two rays of one point pass within this (m)
    support_px: float = 10.0  # a candidate within this of a projection supports it (px)
    min_sep_m: float = 0.08  # two hands (feet) are at least this far apart
    track_gate_m: float = 0.35  # a point farther than this from a prediction is not it
    #: s, how many frames' worth the feet's labels must contradict the facing clearly,
    #: net of the frames that bear them out as clearly, before they swap (15 at 30 fps)
    flip_s: float = 0.5
    flip_lateral_m: float = 0.10  # the left foot this far on the right contradicts the facing
    #: ... with the facing turned by this either way too (rad): a facing estimate that far
    #: off must not make feet wide apart look crossed
    flip_facing_tol_rad: float = 0.5236
    #: a slight contradiction that lasts: each grounded frame with the left foot this far
    #: on the right scores 1, each with it this far on the left takes 1 off (not below 0);
    #: the feet swap when the score reaches drift_s seconds' worth of frames (a narrow
    #: gait's feet, under flip_lateral_m apart; 30 frames at 30 fps)
    drift_lateral_m: float = 0.03
    drift_s: float = 1.0
    #: a hand this far beyond the torso blob on the other side, and less than hand_front_m
    #: in front of it, is on the wrong side: such a frame scores 1, one where only the
    #: labels as they are fit takes 1 off; the hands swap when the score reaches
    #: hand_flip_s seconds' worth of frames (15 frames at 30 fps)
    hand_cross_m: float = 0.10
    hand_front_m: float = 0.10
    hand_flip_s: float = 0.5
    #: a hand's length (m, 1.70 m subject: wrist to fingertip, 0.108 of the stature). One
    #: hand's skin can be two regions in some views (a split region, the forearm apart):
    #: two "hands" this close, where one hand is tracked and the other lost, are one hand
    #: (``Associate._echo``)
    hand_echo_m: float = 0.18
    ambiguous_m: float = 0.06  # predictions this close in cost do not decide left/right
    side_margin_m: float = 0.06  # feet this far apart sideways are told apart by side
    grounded_m: float = 0.15  # a foot blob lower than this (m, 1.70 m subject) is on the floor
    #: s: the facing is the mean of the feet's facings measured over the frames of this
    #: span (``Associate._steady_facing``), not one frame's
    facing_span_s: float = 0.2
    #: "numba": the frame in compiled kernels (stages/_associate_kernels.py);
    #: "numpy": the same decisions with numpy and OpenCV (the reference).
    kernel: str = "numba"
    n_min: int = 6


@dataclass(frozen=True)
class Associated:
    """blobs: per view Blobs2D (hands and feet relabelled); cuffs_uv (C, 4, 2) px and
    cuffs_count (C, 4) in track2d.CUFFS order; facing (3,) unit horizontal or NaN.

    The same blobs camera first, for a caller that fuses them (FramePipeline: no
    restacking of the Blobs2D): uv (C, B, 2) px, count (C, B), reliability (C, B); a
    missing view's rows are NaN / 0 / 0. points (4, 3) m: the association's 3-D hands
    and feet (left_hand, right_hand, left_foot, right_foot; NaN where not found), before
    the fusion (for tests and diagnostics). relabel: see the field."""

    blobs: list[Blobs2D | None]
    cuffs_uv: np.ndarray
    cuffs_count: np.ndarray
    facing: np.ndarray
    flags: tuple[str, ...]
    uv: np.ndarray
    count: np.ndarray
    reliability: np.ndarray
    points: np.ndarray
    #: (pair, n) for each pair ("hands", "feet") that a side check swapped on this frame:
    #: its labels were, by that check's evidence, already wrong on the n frames before
    #: (an offline caller can swap them there too)
    relabel: tuple[tuple[str, int], ...] = ()


class _Rays:
    """The candidates of one kind (hands or feet) of every view, with their rays.

    view, index : (N,) int, the view and the candidate's index in that view's Candidates.
    o, d : (N, 3) m world, the camera centre and the unit ray through the centroid.
    cuff_d : (N, 3) unit ray through the cuff point (NaN where there is none).
    """

    __slots__ = ("cands", "view", "index", "o", "d", "cuff_d", "row")

    def __init__(self, cands, view, index, o, d, cuff_d) -> None:
        self.cands, self.view, self.index, self.o, self.d, self.cuff_d = cands, view, index, o, d, cuff_d
        self.row = {(v, k): i for i, (v, k) in enumerate(zip(view.tolist(), index.tolist()))}


class Associate:
    """Two paths with the same decisions (tests/stages/test_associate.py compares them):

    - ``kernel="numpy"``, the reference: per view, numpy and OpenCV (one
      cv2.undistortPoints per view, one cv2.projectPoints per view and kind) and
      Python bookkeeping of {view: candidate} supports;
    - ``kernel="numba"``: the candidates as padded camera-first arrays (see
      :meth:`_padded`), and a frame in a few compiled calls: the rays
      (stages/_associate_kernels.candidate_rays, OpenCV's undistortion written out), the
      hypotheses and their greedy support (stages/_associate_kernels.ray_hypotheses,
      support_points), the projections (_associate_kernels.project_hypotheses, the
      closed formula of cv2.projectPoints), the shared pair, the facing, the left/right
      decision and the outputs (_associate_kernels.shared_pair, facing_from, decide,
      assign); supports stay arrays (candidate index per view, -1: none), and Python
      is left with the padding, the flags' strings and the Blobs2D of each view.
      About 0.35 ms a frame-set of 4 views (one core) against 1.4 ms with the kernels
      of the hypotheses and support only, and 2.2 ms for the numpy path.

    The camera constants are the rig's (``Rig.arrays()``, the projections
    ``Rig.project_view``, the refinements ``rays.least_squares_point``), and the side
    checks' durations are turned into frames of the session's rate (``flip_frames``,
    ``drift_frames``, ``hand_flip_frames``: the nearest whole number, at least 1)."""

    def open(self, rig: Rig | Sequence[Camera], height_m: float = 1.70, config: AssociateConfig = AssociateConfig(), *,
             fps: float = 30.0, reach_m: dict[str, float] | None = None) -> "Associate":
        """rig: the calibrated views (a Rig, or a sequence of Camera, made into one);
        height_m: the subject's stature (the metre settings are for 1.70 m); fps: the
        session's frame rate; reach_m: {"hands", "feet"} reach gates (m) from the measured
        body (:func:`body_reach`), or None: the 1.70 m ones scaled by the stature."""
        if config.kernel not in ("numba", "numpy"):
            raise ValueError(f"config.kernel: expected 'numba' or 'numpy', got {config.kernel!r}")
        fps = session_fps(fps, "Associate.open")
        for name in ("flip_s", "drift_s", "hand_flip_s", "facing_span_s"):
            value = getattr(config, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"config.{name}: expected a duration > 0 s, got {value!r}")
        self.rig = rig if isinstance(rig, Rig) else Rig(tuple(rig))
        self.cams = list(self.rig.cameras)
        self.cfg = config
        self.fps = fps
        self.flip_frames, self.drift_frames, self.hand_flip_frames, self.facing_frames = (
            frames_of(s, fps) for s in (config.flip_s, config.drift_s, config.hand_flip_s, config.facing_span_s)
        )
        self._ak = None
        if config.kernel == "numba":
            try:
                from blobmocap.stages import _associate_kernels  # noqa: PLC0415

                self._ak = ak = _associate_kernels
                if _FLAG_NAMES != {ak.FLAG_INIT: "init:", ak.FLAG_INIT_UNSURE: "init-unsure:", ak.FLAG_FLIP: "flip:"}:
                    raise RuntimeError("Associate: _FLAG_NAMES and _associate_kernels.FLAG_* disagree")
            except ImportError:  # as Track2D: the numpy path
                self._ak = None
        self.scale = height_m / 1.70
        self.reach = ({name: reach * self.scale for name, (_, _, reach, _) in _PAIRS.items()} if reach_m is None
                      else {name: float(reach_m[name]) for name in _PAIRS})
        # the standing check's counts: frames in a row of a clear contradiction, and the
        # score of slight ones (AssociateConfig.drift_*)
        self._disagree = np.zeros(2, dtype=np.int64)
        self._hands_wrong = 0  # the hands' side-check score (_hands_check)
        # frames processed, the frame each side check's evidence began on, and this
        # frame's relabels (Associated.relabel)
        self._frame = 0
        self._since = {"clear": 0, "drift": 0, "hands": 0}
        self._last_init = {name: -(10**9) for name in _PAIRS}  # the frame a pair was last labelled from the facing
        self._relabel: list[tuple[str, int]] = []
        self._facing = np.full(3, np.nan)
        self._facings: list[tuple[int, np.ndarray]] = []  # (frame, facing) measured in the span
        # pairs whose left/right was guessed without a facing (the first frames): decided
        # again from the facing as soon as there is one
        self._unsure = {name: False for name in _PAIRS}
        self._unsure_since = {name: 0 for name in _PAIRS}  # the frame the guess began on
        # the rig's camera-first arrays (both paths; the kernels take them as they are)
        a = self.rig.arrays()
        self._Ks, self._dists, self._Rs, self._ts, self._centers = a.K, a.dist, a.R, a.t, a.centres
        self._principal = a.K[:, :2, 2]  # (C, 2) px: where the numpy path undistorts NaN pixels
        if self._ak is not None:
            self._warm_up()
        return self

    def _warm_up(self) -> None:
        """Load (or compile, the first time: ~12 s) the kernels now, not on the first
        frame: one frame of two views with one hand each, with the argument types of
        :meth:`_process_numba`."""
        C = len(self.cams)
        uv = np.full((C, 1, 2), np.nan)
        n = np.zeros(C, np.int64)
        n[:2] = 1
        uv[:2, 0] = self._principal[0]
        view, o, d, cuff_d = self._ak.candidate_rays(uv, uv, n, self._Ks, self._dists, self._Rs, self._centers,
                                                     _UNDISTORT_CRITERIA[1], _UNDISTORT_CRITERIA[2])
        X = self._ak.ray_hypotheses(view, o, d, 0.06, np.zeros((2, 3)), _NAN3, 1.0)
        X = np.zeros((1, 3)) if len(X) == 0 else X
        P = self._ak.project_hypotheses(X, self._Rs, self._ts, self._Ks, self._dists)
        rows = np.zeros((C, 1), np.int64)
        pts, sup, nf = self._ak.support_points(P, uv, n, X, 10.0, 0.08, o, d, rows)
        self._ak.shared_pair(P, uv, n, X, 10.0, 0.08, o, d, 1, False)
        self._ak.facing_from(pts, sup, nf, n, o, cuff_d, 0.15)
        self._ak.decide(_NAN23, 1, _NAN23, True, _NAN3, np.zeros(2, dtype=np.int64), 0.35, 0.06, 0.06, 0.15, 0.1, 15,
                        0.03, 30, 1.0, 0.0)
        B = len(BLOB_INDEX)
        out_uv, out_cnt = np.full((C, B, 2), np.nan), np.zeros((C, B), np.int64)
        cuv, ccnt, count = np.full((C, 4, 2), np.nan), np.zeros((C, 4), np.int64), np.zeros((C, 1), np.int64)
        self._ak.assign(out_uv, out_cnt, cuv, ccnt, np.full((4, 3), np.nan), uv, count, uv, count, pts, sup, nf,
                        LH, RH, 0, 1, False)

    def close(self) -> None:
        pass

    def process(self, views: Sequence[Tracked2D | None], torso: np.ndarray, pred: np.ndarray | None) -> Associated:
        """views: per camera; torso: (3,) fused torso blob (m, NaN if unknown);
        pred: (B, 3) predicted 3-D blobs for this frame (NaN = unknown) or None."""
        self._relabel = []
        out = self._process_numba(views, torso, pred) if self._ak is not None else self._process_numpy(views, torso, pred)
        self._frame += 1
        return out

    def _outputs(self, views):
        """Camera-first copies of the views' blobs with the hands and feet cleared (a
        missing view: a row of NaN / 0), the cuffs (C, 4, 2) NaN and (C, 4) 0, and the
        views present."""
        C = len(self.cams)
        present = [v for v, t in enumerate(views) if t is not None]
        B = views[present[0]].blobs.uv.shape[0] if present else 0
        out_uv = np.full((C, B, 2), np.nan)
        out_cnt = np.zeros((C, B), np.int64)
        for v in present:
            out_uv[v] = views[v].blobs.uv
            out_cnt[v] = views[v].blobs.count
        out_uv[:, _LIMBS] = np.nan
        out_cnt[:, _LIMBS] = 0
        return out_uv, out_cnt, np.full((C, 4, 2), np.nan), np.zeros((C, 4), np.int64), present

    def _result(self, views, present, out_uv, out_cnt, cuv, ccnt, points, flags) -> Associated:
        rel = reliability(out_cnt, self.cfg.n_min)
        blobs: list[Blobs2D | None] = [None] * len(views)
        for v in present:
            bl = views[v].blobs
            blobs[v] = Blobs2D(bl.frame, bl.t_us, bl.camera, out_uv[v], out_cnt[v], rel[v], bl.flags)
        # a missing view's cuffs stay NaN / 0, as before
        return Associated(
            blobs, cuv, ccnt, self._facing.copy(), tuple(flags), out_uv, out_cnt, rel, points, tuple(self._relabel)
        )

    def _process_numpy(self, views, torso, pred) -> Associated:
        """The reference path (AssociateConfig(kernel="numpy"))."""
        flags: list[str] = []
        out_uv, out_cnt, cuv, ccnt, present = self._outputs(views)
        points4 = np.full((4, 3), np.nan)
        torso_ok = bool(np.all(np.isfinite(torso)))
        rays = self._rays(views)
        points: dict[str, list] = {}
        for name, (a, b, _, (ca, cb)) in _PAIRS.items():
            r = rays[name]
            found = self._find(r, torso if torso_ok else None, self.reach[name], None if pred is None else pred[[a, b]],
                               exclusive=name == "hands")  # hands: two points of their own (see _shared_pair)
            if name == "hands" and len(found) == 2:
                echo = self._echo(found[0][0], found[1][0], None if pred is None else pred[[a, b]], flags)
                if echo >= 0:
                    found = [found[1 - echo]]
            points[name] = found
            for slot, (X, support) in enumerate(found):
                blob, cuff = (a, ca) if slot == 0 else (b, cb)
                points4[cuff] = X
                for v, k in support.items():
                    c = r.cands[v]
                    out_uv[v, blob] = c.uv[k]
                    out_cnt[v, blob] = c.count[k]
                    cuv[v, cuff] = c.cuff_uv[k]
                    ccnt[v, cuff] = c.cuff_count[k]
        # facing from the feet: foot points minus their cuffs, in 3-D
        facing_now = self._steady_facing(self._facing_from(points["feet"], rays["feet"]))
        # left / right
        for name, (a, b, _, (ca, cb)) in _PAIRS.items():
            found = points[name]
            if len(found) == 0:
                continue
            pts = [X for X, _ in found]
            pred_ab = None if pred is None else pred[[a, b]]
            from_facing = self._unsure[name] and len(found) == 2 and bool(np.all(np.isfinite(facing_now)))
            swap = self._decide(pts, pred_ab, facing_now, name, flags)
            swap = self._after_decide(name, pts, len(found), pred_ab, facing_now, torso, flags, bool(swap), from_facing)
            if swap:
                _swap(out_uv, out_cnt, cuv, ccnt, points4, a, b, ca, cb)
        return self._result(views, present, out_uv, out_cnt, cuv, ccnt, points4, flags)

    def _padded(self, views, name):
        """A kind's candidates, camera first and padded: uv, cuff_uv (C, K, 2) px (NaN
        padding), count, cuff_count (C, K), n (C,) the number of each view (0: a missing
        view or none), K >= 1."""
        C = len(self.cams)
        cands = [None if t is None else (t.hands if name == "hands" else t.feet) for t in views]
        n = np.array([0 if c is None else len(c.uv) for c in cands], np.int64)
        K = max(int(n.max()) if C else 0, 1)
        uv = np.full((C, K, 2), np.nan)
        cuff_uv = np.full((C, K, 2), np.nan)
        count = np.zeros((C, K), np.int64)
        cuff_count = np.zeros((C, K), np.int64)
        for v, c in enumerate(cands):
            m = n[v]
            if m:
                uv[v, :m] = c.uv
                cuff_uv[v, :m] = c.cuff_uv
                count[v, :m] = c.count
                cuff_count[v, :m] = c.cuff_count
        return uv, cuff_uv, count, cuff_count, n

    def _process_numba(self, views, torso, pred) -> Associated:
        """The compiled path: the same steps as :meth:`_process_numpy` on arrays."""
        ak, cfg = self._ak, self.cfg
        C = len(self.cams)
        flags: list[str] = []
        out_uv, out_cnt, cuv, ccnt, present = self._outputs(views)
        points4 = np.full((4, 3), np.nan)
        torso_k = np.ascontiguousarray(torso, dtype=np.float64) if np.all(np.isfinite(torso)) else _NAN3
        found = {}
        for name, (a, b, _, _) in _PAIRS.items():
            uv, cuff_uv, count, cuff_count, n = cands = self._padded(views, name)
            view, o, d, cuff_d = ak.candidate_rays(uv, cuff_uv, n, self._Ks, self._dists, self._Rs, self._centers,
                                                   _UNDISTORT_CRITERIA[1], _UNDISTORT_CRITERIA[2])
            pts, sup, nf = _NAN23, np.full((2, C), -1, np.int64), 0
            X = ak.ray_hypotheses(view, o, d, float(cfg.pair_m), _NO_PRED if pred is None else pred[[a, b]], torso_k,
                                 float(self.reach[name]))
            if len(X) and np.count_nonzero(n) >= 2:
                P = ak.project_hypotheses(X, self._Rs, self._ts, self._Ks, self._dists)
                # each candidate's row in the flat rays: view by view
                rows = (np.cumsum(n) - n)[:, None] + np.arange(uv.shape[1])
                pts, sup, nf = ak.support_points(P, uv, n, X, float(cfg.support_px), float(cfg.min_sep_m), o, d, rows)
                if nf == 1:  # feet may share candidates, hands not (see _shared_pair)
                    ok, pts2, sup2 = ak.shared_pair(P, uv, n, X, float(cfg.support_px), float(cfg.min_sep_m), o, d,
                                                    int(np.count_nonzero(sup[0] >= 0)), name != "feet")
                    if ok:
                        pts, sup, nf = pts2, sup2, 2
                if name == "hands" and nf == 2:
                    echo = self._echo(pts[0], pts[1], None if pred is None else pred[[a, b]], flags)
                    if echo >= 0:  # the other point alone, in slot 0 (as _process_numpy's list)
                        keep = 1 - echo
                        pts2, sup2 = _NAN23.copy(), np.full((2, C), -1, np.int64)
                        pts2[0], sup2[0] = pts[keep], sup[keep]
                        pts, sup, nf = pts2, sup2, 1
            found[name] = (cands, o, cuff_d, pts, sup, nf)
        # facing from the feet: foot points minus their cuffs, in 3-D
        (_, _, _, _, n), o, cuff_d, pts, sup, nf = found["feet"]
        facing = _NAN3
        if nf:
            facing = ak.facing_from(pts, sup, nf, n, o, cuff_d, float(cfg.grounded_m * self.scale))
        facing_now = self._steady_facing(facing)
        # left / right, and the supporting candidates into the outputs
        for name, (a, b, _, (ca, cb)) in _PAIRS.items():
            (uv, cuff_uv, count, cuff_count, _), _, _, pts, sup, nf = found[name]
            if nf == 0:
                continue
            # a pair guessed before there was a facing is decided from the first one
            # (as _decide: no prediction then)
            relabel = self._unsure[name] and nf == 2 and bool(np.all(np.isfinite(facing_now)))
            before = self._disagree.copy()
            swap, flag = ak.decide(
                pts, nf, _NAN23 if pred is None or relabel else pred[[a, b]], name == "feet", facing_now, self._disagree,
                float(cfg.track_gate_m), float(cfg.ambiguous_m), float(cfg.side_margin_m),
                float(cfg.grounded_m * self.scale), float(cfg.flip_lateral_m * self.scale), self.flip_frames,
                float(cfg.drift_lateral_m * self.scale), self.drift_frames,
                math.cos(cfg.flip_facing_tol_rad), math.sin(cfg.flip_facing_tol_rad))
            if flag != ak.FLAG_NONE:
                flags.append(_FLAG_NAMES[flag] + name)
            if name == "feet":
                self._note_feet(before, self._disagree, flag == ak.FLAG_FLIP)
            if flag == ak.FLAG_INIT:
                self._unsure[name] = False
                self._last_init[name] = self._frame
            elif flag == ak.FLAG_INIT_UNSURE:
                self._note_unsure(name)
            swap = self._after_decide(name, pts, nf, None if pred is None else pred[[a, b]], facing_now, torso, flags,
                                      bool(swap), relabel)
            ak.assign(out_uv, out_cnt, cuv, ccnt, points4, uv, count, cuff_uv, cuff_count, pts, sup, nf, a, b, ca, cb,
                      bool(swap))
        return self._result(views, present, out_uv, out_cnt, cuv, ccnt, points4, flags)

    # -- rays and projections -------------------------------------------------------
    def _rays(self, views) -> dict[str, _Rays]:
        """The rays of every hand and foot candidate and of the feet's cuff points: one
        undistortion per view (as Camera.rays: NaN pixels give NaN rays)."""
        per = {"hands": ([], [], [], []), "feet": ([], [], [], [])}
        for v, t in enumerate(views):
            if t is None:
                continue
            parts = [(name, c) for name, c in (("hands", t.hands), ("feet", t.feet)) if c is not None and len(c.uv)]
            if not parts:
                continue
            uv = np.concatenate([np.concatenate([c.uv, c.cuff_uv]) for _, c in parts])
            ok = np.isfinite(uv).all(axis=1)
            pts = np.where(ok[:, None], uv, self._principal[v])
            xy = cv2.undistortPoints(pts[:, None, :], self._Ks[v], self._dists[v], None, None, None,
                                     _UNDISTORT_CRITERIA)[:, 0]
            d = np.empty((len(uv), 3))
            d[:, :2] = xy
            d[:, 2] = 1.0
            d = d @ self._Rs[v]  # R^T d for each row
            d /= np.sqrt((d * d).sum(axis=1))[:, None]
            d[~ok] = np.nan
            i = 0
            for name, c in parts:
                n = len(c.uv)
                views_, index, dirs, cuffs = per[name]
                views_.append(np.full(n, v))
                index.append(np.arange(n))
                dirs.append(d[i : i + n])
                cuffs.append(d[i + n : i + 2 * n])
                i += 2 * n
        out = {}
        for name, (views_, index, dirs, cuffs) in per.items():
            cands = [None if t is None else (t.hands if name == "hands" else t.feet) for t in views]
            if views_:
                vv = np.concatenate(views_)
                out[name] = _Rays(cands, vv, np.concatenate(index), self._centers[vv], np.concatenate(dirs), np.concatenate(cuffs))
            else:
                z = np.zeros((0, 3))
                out[name] = _Rays(cands, np.zeros(0, np.int64), np.zeros(0, np.int64), z, z, z)
        return out

    # -- hypotheses ---------------------------------------------------------------
    def _hypotheses(self, r: _Rays, torso, reach, pred) -> np.ndarray:
        """(H, 3) candidate 3-D points: the midpoints of every pair of rays from two views
        that pass within ``pair_m`` (closest points in front of both cameras), in pair
        order, then the finite predictions; minus those out of reach or under the floor."""
        n = len(r.view)
        hyps = [np.zeros((0, 3))]
        if n >= 2:
            i, j = np.triu_indices(n, 1)
            diff = r.view[i] != r.view[j]
            i, j = i[diff], j[diff]
            oi, di, oj, dj = r.o[i], r.d[i], r.o[j], r.d[j]
            w = oi - oj
            b = (di * dj).sum(axis=1)
            den = 1 - b * b
            dw_i = (di * w).sum(axis=1)
            dw_j = (dj * w).sum(axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                t1 = (b * dw_j - dw_i) / den
                t2 = (dw_j - b * dw_i) / den
            p1 = oi + t1[:, None] * di
            p2 = oj + t2[:, None] * dj
            gap = np.sqrt(((p1 - p2) ** 2).sum(axis=1))
            # parallel rays, rays meeting behind a camera and NaN rays (every comparison
            # False) give no hypothesis
            keep = (den >= 1e-9) & (t1 > 0) & (t2 > 0) & (gap < self.cfg.pair_m)
            hyps.append((p1[keep] + p2[keep]) / 2)
        if pred is not None:
            hyps.append(pred[np.isfinite(pred).all(axis=1)])
        X = np.concatenate(hyps)
        ok = ~(X[:, 2] < -0.1)
        if torso is not None:
            ok &= ~(np.sqrt(((X - torso) ** 2).sum(axis=1)) > reach)
        return X[ok]

    def _find(self, r: _Rays, torso, reach, pred, exclusive: bool = False) -> list[tuple[np.ndarray, dict[int, int]]]:
        """Up to two 3-D points with their supporting candidates {view: index}.

        Support of a hypothesis in a view: that view's candidate nearest to its projection,
        if nearer than ``support_px`` and not used by the first point. The hypothesis with
        most supporting views wins, then the least summed distance, then the first.
        When that leaves a single point and a candidate unexplained, :meth:`_shared_pair`
        looks for two points that explain more: feet that may share candidates (merged,
        or one behind the other), hands each with candidates of their own.
        """
        X = self._hypotheses(r, torso, reach, pred)
        H = len(X)
        cands = r.cands
        views = [v for v, c in enumerate(cands) if c is not None and len(c.uv)]
        if H == 0 or len(views) < 2:
            return []
        # (V, H, 2) projections of the hypotheses and (V, K, 2) candidates (NaN padding)
        K = max(len(cands[v].uv) for v in views)
        V = len(views)
        P = np.empty((V, H, 2))
        cuv = np.full((V, K, 2), np.nan)
        for i, v in enumerate(views):
            P[i] = self.rig.project_view(v, X)  # X: finite hypotheses
            cuv[i, : len(cands[v].uv)] = cands[v].uv
        found = self._greedy(X, _distances(P, cuv), views, r)
        if len(found) == 1:
            pair = self._shared_pair(X, _distances(P, cuv), views, found[0], exclusive=exclusive)
            if pair is not None:
                pts = [self._refine(support, r) for support, _ in pair]
                if np.linalg.norm(pts[0] - pts[1]) >= self.cfg.min_sep_m:  # NaN: no point
                    found = [(pts[0], pair[0][0]), (pts[1], pair[1][0])]
        return found

    def _greedy(self, X, D, views, r) -> list[tuple[np.ndarray, dict[int, int]]]:
        """The numpy reference of stages/_associate_kernels.support_points: D (V, H, K) px, the
        distance of each hypothesis' projection to each candidate (inf: padding, or
        behind the camera); modified (candidates used by the first point become inf)."""
        found: list[tuple[np.ndarray, dict[int, int]]] = []
        for _ in range(2):
            k = D.argmin(axis=2)  # (V, H)
            dk = D.min(axis=2)
            sup = dk < self.cfg.support_px
            nsup = sup.sum(axis=0)
            resid = np.where(sup, dk, 0.0).sum(axis=0)  # in view order, as a running sum
            eligible = nsup >= 2
            if found:
                eligible &= ~(np.sqrt(((X - found[0][0]) ** 2).sum(axis=1)) < self.cfg.min_sep_m)
            if not eligible.any():
                break
            top = nsup[eligible].max()
            h = int(np.argmin(np.where(eligible & (nsup == top), resid, np.inf)))
            support = {v: int(k[i, h]) for i, v in enumerate(views) if sup[i, h]}
            Xr = self._refine(support, r)
            if found and np.linalg.norm(Xr - found[0][0]) < self.cfg.min_sep_m:
                break
            found.append((Xr, support))
            for i, v in enumerate(views):
                if v in support:
                    D[i, :, support[v]] = np.inf  # used by this point
        return found

    def _shared_pair(self, X, D, views, first, exclusive: bool = False) -> list[tuple[dict[int, int], int]] | None:
        """Two points that may share candidates, in place of a single point ``first``
        that leaves a candidate unexplained; None when no pair explains more.

        One image region can be the image of both feet (or hands): they merge into one
        region, or one hides behind the other on nearly the same line of sight. Two feet a
        few centimetres apart then project within ``support_px`` of the same candidates,
        and the greedy search's winner can be a point between them, supported by the left
        foot in one view and the right foot in another; it takes every candidate, the
        other foot is lost and held where it was while it walks on (CMU 131_02, crossing
        steps). Here every pair of hypotheses at least ``min_sep_m`` apart is supported
        with the nearest candidate of each view, shared or not; each point needs two
        supporting views, at least one of them with a candidate of its own (a point made
        of the other's candidates only is an echo). The pair that explains the most
        distinct candidates wins, then the most supporting views, then the least summed
        distance, then the first; it must explain more candidates than ``first`` does.
        D: (V, H, K) px as in :meth:`_greedy`, unmodified.

        exclusive: the two may not share a candidate (the hands). Hands seldom hide each
        other, but a hand next to the head is lost in the head's region in some views;
        the greedy winner can then be a point between the two hands, supported by the left
        hand in one view and the right one in another, which takes their candidates and
        loses a hand (Bandai wave-both-hands). Two points of their own explain more.
        """
        V, H, K = D.shape
        k = D.argmin(axis=2)  # (V, H)
        dk = D.min(axis=2)
        sup = dk < self.cfg.support_px
        nsup = sup.sum(axis=0)
        cand = np.where(sup, np.arange(V)[:, None] * K + k, -1)  # a candidate's id, -1 none
        resid = np.where(sup, dk, 0.0).sum(axis=0)
        hs = np.flatnonzero(nsup >= 2)
        ia, ib = np.triu_indices(len(hs), 1)
        a, b = hs[ia], hs[ib]
        apart = ~(np.sqrt(((X[a] - X[b]) ** 2).sum(axis=1)) < self.cfg.min_sep_m)
        differ = cand[:, a] != cand[:, b]  # (V, pairs): the two use different candidates
        own_a = (sup[:, a] & differ).any(axis=0)
        own_b = (sup[:, b] & differ).any(axis=0)
        explained = nsup[a] + (sup[:, b] & differ).sum(axis=0)
        ok = apart & own_a & own_b & (explained > len(first[1]))
        if exclusive:
            ok &= ~(sup[:, a] & sup[:, b] & ~differ).any(axis=0)
        if not ok.any():
            return None
        # lexicographic: explained, then supporting views, then residual, then order
        score = np.where(ok, explained, -1)
        best = ok & (score == score.max())
        views_ab = np.where(best, nsup[a] + nsup[b], -1)
        best &= views_ab == views_ab.max()
        j = int(np.argmin(np.where(best, resid[a] + resid[b], np.inf)))
        out = []
        for h, g in ((a[j], b[j]), (b[j], a[j])):
            # A shared candidate is the image of both, but its centroid sits nearer the
            # one in front (or the larger share of a merge): it supports only the point it
            # is nearer to, unless that leaves this point fewer than two views.
            mine = sup[:, h] & ~((cand[:, h] == cand[:, g]) & (dk[:, g] < dk[:, h]))
            if mine.sum() < 2:
                mine = sup[:, h]
            out.append(({v: int(k[i, h]) for i, v in enumerate(views) if mine[i]}, int(h)))
        return out

    def _echo(self, X0, X1, pred_ab, flags) -> int:
        """Both paths, the hands' two points X0, X1 (3,) m: the index of the one that is an
        echo of the other (dropped; flag ``echo:hands``), or -1.

        One hand's skin can be two regions in two views (a region split in two, the wrist
        or forearm apart from the hand): two rays through the second regions meet next to
        the hand, and the search finds two "hands" a few centimetres apart. While both
        hands are tracked the predictions tell two hands together from that; but while one
        is lost there is nothing to say the second point is not the lost hand, and it was
        labelled from the facing, taking the lost hand's label to the tracked one's place
        (randomised draw 11, CMU 131_02, 3 cameras: the left hand by the hip seen in one
        view only, the raised right hand two regions in two of the three). So with one hand
        tracked and the other lost, two points within a hand's length of each other, one
        of them within the track gate of the tracked hand's prediction, are that hand: the
        one nearer its prediction is kept. A lost hand found again next to the other (hands
        parting after a clasp) is taken once they are a hand's length apart; until then
        it stays lost (held, or at the seen one by ``merge_lost_hand`` when held near it)."""
        if pred_ab is None:
            return -1
        tracked = np.all(np.isfinite(pred_ab), axis=1)
        if int(tracked.sum()) != 1 or not (_d(X0, X1) < self.cfg.hand_echo_m * self.scale):
            return -1
        p = pred_ab[int(np.argmax(tracked))]
        d0, d1 = _d(X0, p), _d(X1, p)
        if not (min(d0, d1) < self.cfg.track_gate_m):
            return -1
        flags.append("echo:hands")
        return 0 if d1 < d0 else 1

    def _refine(self, support, r: _Rays) -> np.ndarray:
        rows = [r.row[v, k] for v, k in support.items()]
        return least_squares_point(r.o[rows], r.d[rows])

    def _facing_from(self, feet, r: _Rays) -> np.ndarray:
        dirs = []
        for X, support in feet:
            if X[2] > self.cfg.grounded_m * self.scale:
                continue  # a foot in the air (a kick, a swing) points anywhere
            rows = [r.row[v, k] for v, k in support.items()]
            rows = [i for i in rows if np.isfinite(r.cuff_d[i, 0])]
            if len(rows) < 2:
                continue
            ankle = least_squares_point(r.o[rows], r.cuff_d[rows])
            h = (X - ankle)[:2]
            if np.linalg.norm(h) > 0.02:
                dirs.append(h / np.linalg.norm(h))
        if not dirs:
            return np.full(3, np.nan)
        f = np.sum(dirs, axis=0)
        n = np.linalg.norm(f)
        if n < 0.5 * len(dirs):
            return np.full(3, np.nan)
        return np.array([f[0] / n, f[1] / n, 0.0])

    def _steady_facing(self, measured: np.ndarray) -> np.ndarray:
        """Both paths: the facing for this frame, given this frame's ``measured`` one (3,)
        (NaN: none): the mean direction of those measured over the last
        ``facing_span_s``' frames; the last such facing where none was.

        One frame's facing comes from the feet on the floor, foot centre minus its cuff:
        where a foot's region merges with the other's or a hem is mislabelled, it can be
        90 degrees off for a frame or two (randomised seed-1 draw 22, walk-turn: the feet
        labelled from such a facing stayed swapped to the session's end). A body turns
        far less in the span."""
        if np.all(np.isfinite(measured)):
            self._facings.append((self._frame, np.asarray(measured, dtype=np.float64)))
        self._facings = [(f, v) for f, v in self._facings if self._frame - f < self.facing_frames]
        if self._facings:
            mean = np.sum([v for _, v in self._facings], axis=0)
            norm = math.hypot(mean[0], mean[1])
            if norm > 1e-9:
                self._facing = np.array([mean[0] / norm, mean[1] / norm, 0.0])
        return self._facing

    def _decide(self, found, pred, facing, name, flags) -> bool:
        """True when found[0] must be the *right* one (swap the slots); found: the one or
        two 3-D points (3,) m."""
        if self._unsure[name] and np.all(np.isfinite(facing)) and len(found) == 2:
            pred = None  # the guess is what is tracked: decide from the facing now
        if pred is not None and np.any(np.all(np.isfinite(pred), axis=1)):
            P = np.where(np.isfinite(pred), pred, np.inf)
            if len(found) == 2:
                X0, X1 = found[0], found[1]
                keep = _d(X0, P[0]) + _d(X1, P[1])
                swap = _d(X0, P[1]) + _d(X1, P[0])
                if np.isfinite(min(keep, swap)):
                    result = swap < keep
                    if name == "feet" and np.all(np.isfinite(facing)) and abs(keep - swap) < self.cfg.ambiguous_m:
                        # Feet passing each other: the prediction cannot tell them apart,
                        # but the left foot stays on the subject's left (hip width apart).
                        lateral = float((X0 - X1) @ np.cross([0.0, 0.0, 1.0], facing))
                        if abs(lateral) > self.cfg.side_margin_m:
                            result = lateral < 0
                    return self._standing_check(found, facing, name, flags, result)
            else:
                X0 = found[0]
                d0, d1 = _d(X0, P[0]), _d(X0, P[1])
                if min(d0, d1) < self.cfg.track_gate_m:
                    return d1 < d0
        # initialisation: from the facing
        if np.all(np.isfinite(facing)) and len(found) == 2:
            left = np.cross([0.0, 0.0, 1.0], facing)
            flags.append(f"init:{name}")
            self._unsure[name] = False
            self._last_init[name] = self._frame
            return bool((found[0] - found[1]) @ left < 0)
        if len(found) == 2:
            flags.append(f"init-unsure:{name}")
            self._note_unsure(name)
        return False

    def _after_decide(self, name, pts, n: int, pred_ab, facing, torso, flags, swap: bool, from_facing: bool) -> bool:
        """Both paths, after the left/right decision ``swap`` for the ``n`` points ``pts``:
        a guess labelled again from the facing (``from_facing``) is checked against tracking
        it on (:meth:`_note_guess`), a single untracked point goes by its side
        (:meth:`_single_side`), and the hands' side check runs (:meth:`_hands_check`).
        Returns the final swap."""
        if from_facing:
            self._note_guess(name, pts, pred_ab, swap)
        if n == 1:
            return self._single_side(pts[0], pred_ab, facing, torso, flags, name, swap)
        if name == "hands" and n == 2:
            swap = self._one_tracked(pts[0], pts[1], pred_ab, torso, facing, flags, swap)
            return self._hands_check(pts[0], pts[1], torso, facing, flags, swap)
        return swap

    def _one_tracked(self, X0, X1, pred_ab, torso, facing, flags, swap: bool) -> bool:
        """Both paths, two hands X0, X1 (3,) m found while one is tracked and the other
        lost: the decision ``swap`` came from the facing, or a guess without one (no
        prediction pairs both); the
        point nearer the tracked hand's prediction (within the track gate) is that hand
        instead, unless that puts a hand where it cannot be (:meth:`_misplaced`) and the
        facing's labels do not (flag ``one-tracked:hands`` where this changes the labels).

        Crossed hands contradict the facing (a right hand crossed over is on the body's
        left), and where they pass in front of the chest one is before the other on the
        lines of sight: one skin region, the hand behind is lost, and it is found again
        crossed (studio/hand_poses.py "crossing": labelled from the facing, they stayed
        swapped to the end of the crossing). A hand cannot cross behind or beside the
        trunk, so there the facing stays the judge: a track gone over to the other hand
        after a bad frame is put right by it (randomised draw 6, walk-turn: a ghost
        labelled from the facing on one frame, the tracked "right" hand the left one)."""
        if pred_ab is None:
            return swap
        tracked = np.all(np.isfinite(pred_ab), axis=1)
        if int(tracked.sum()) != 1:
            return swap
        t = int(np.argmax(tracked))
        d0, d1 = _d(X0, pred_ab[t]), _d(X1, pred_ab[t])
        if not (min(d0, d1) < self.cfg.track_gate_m):
            return swap
        by_track = (d1 < d0) == (t == 0)  # X0 is the right hand
        if by_track == swap:
            return swap
        L, R = (X1, X0) if by_track else (X0, X1)
        as_labelled, as_swapped = self._misplaced(L, R, torso, facing)
        if as_labelled and not as_swapped:
            return swap
        if "init:hands" in flags:  # the facing's labels are not the ones given
            flags.remove("init:hands")
        flags.append("one-tracked:hands")
        return by_track

    def _misplaced(self, L, R, torso, facing) -> tuple[bool, bool]:
        """Whether the hands labelled left L and right R (3,) m put a hand where it cannot
        be, and whether they would, swapped: more than ``hand_cross_m`` beyond the torso blob
        on the other side and less than ``hand_front_m`` in front of it (the arm would pass
        through the trunk; crossed arms reach across in front). (False, False) without a
        torso or a facing."""
        cfg = self.cfg
        # Python floats: a handful of products per frame, cheaper than numpy on 3-vectors
        t0, t1 = float(torso[0]), float(torso[1])
        f0, f1 = float(facing[0]), float(facing[1])
        if not (math.isfinite(t0) and math.isfinite(t1) and math.isfinite(f0) and math.isfinite(f1)):
            return False, False
        cross, front = cfg.hand_cross_m * self.scale, cfg.hand_front_m * self.scale

        def wrong(X, side: float) -> bool:  # side: +1 for the left hand; left = up x facing
            r0, r1 = float(X[0]) - t0, float(X[1]) - t1
            return side * (f0 * r1 - f1 * r0) < -cross and f0 * r0 + f1 * r1 < front

        return wrong(L, 1.0) or wrong(R, -1.0), wrong(R, 1.0) or wrong(L, -1.0)

    def _single_side(self, X, pred_ab, facing, torso, flags, name: str, swap: bool) -> bool:
        """One point of a pair that no prediction tracks: the subject's side of the torso
        it is on, given a facing, says which it is (flag ``init-side:<pair>``); else
        ``swap`` as decided (left). On the first frame of a session one foot can be
        hidden behind the other in all views but one: it was labelled left whichever it
        was (the Bandai dataset-1 call and bow at ``--seed 3``)."""
        if pred_ab is not None:
            finite = np.all(np.isfinite(pred_ab), axis=1)
            if finite.any() and min(_d(X, p) for p in pred_ab[finite]) < self.cfg.track_gate_m:
                return swap  # tracked
        if not (np.all(np.isfinite(facing)) and np.all(np.isfinite(torso))):
            return swap
        lateral = float((X[0] - torso[0]) * -facing[1] + (X[1] - torso[1]) * facing[0])  # along up x facing
        if lateral == 0.0:
            return swap
        flags.append(f"init-side:{name}")
        return lateral < 0

    def _note_unsure(self, name: str) -> None:
        """A pair labelled without a facing: it is unsure, since the frame the guess began on."""
        if not self._unsure[name]:
            self._unsure_since[name] = self._frame
        self._unsure[name] = True

    def _note_guess(self, name: str, pts, pred_ab, swap: bool) -> None:
        """The pair guessed without a facing has just been labelled from the first one
        (``swap``, for the points ``pts`` (2, 3)). Where tracking the guess on would have
        labelled them the other way, the guess was wrong since it began: those frames are
        relabelled offline (Associated.relabel; the first frame of a session has no facing
        yet, and the Bandai dataset-1 walk's, call's and bow's feet or hands came out
        swapped on it at some camera layouts)."""
        if pred_ab is None or not np.all(np.isfinite(pred_ab)):
            return
        keep = _d(pts[0], pred_ab[0]) + _d(pts[1], pred_ab[1])
        other = _d(pts[0], pred_ab[1]) + _d(pts[1], pred_ab[0])
        if np.isfinite(min(keep, other)) and (other < keep) != swap and self._frame > self._unsure_since[name]:
            self._relabel.append((name, self._frame - self._unsure_since[name]))

    def _standing_check(self, found, facing, name, flags, swap: bool) -> bool:
        if name != "feet" or not np.all(np.isfinite(facing)):
            return swap
        L, R = (found[1], found[0]) if swap else (found[0], found[1])
        if max(L[2], R[2]) > self.cfg.grounded_m * self.scale:
            return swap  # judge the sides only with both feet on the floor
        # only a clear contradiction counts at once: in a stride the feet are fore and aft,
        # and their sideways order says little; a slight one counts when it lasts (a
        # narrow gait puts the feet only a few cm apart sideways). The clear test holds
        # with the facing turned by the tolerance either way too. (The arithmetic of
        # _associate_kernels.decide; the subject's left is up x facing = (-f1, f0).)
        l0, l1 = -float(facing[1]), float(facing[0])
        dx, dy = float(L[0] - R[0]), float(L[1] - R[1])
        side = dx * l0 + dy * l1
        c, s = math.cos(self.cfg.flip_facing_tol_rad), math.sin(self.cfg.flip_facing_tol_rad)
        side_p = dx * (l0 * c - l1 * s) + dy * (l0 * s + l1 * c)
        side_m = dx * (l0 * c + l1 * s) + dy * (l1 * c - l0 * s)
        worst, best = max(side, side_p, side_m), min(side, side_p, side_m)
        before = self._disagree.copy()
        clear = self.cfg.flip_lateral_m * self.scale
        if worst < -clear:
            self._disagree[0] += 1
        elif best > clear and self._disagree[0] > 0:
            self._disagree[0] -= 1
        drift = self.cfg.drift_lateral_m * self.scale
        if side < -drift:
            self._disagree[1] += 1
        elif side > drift and self._disagree[1] > 0:
            self._disagree[1] -= 1
        flip = bool(self._disagree[0] >= self.flip_frames or self._disagree[1] >= self.drift_frames)
        if flip:
            self._disagree[:] = 0
        self._note_feet(before, self._disagree, flip)
        if flip:
            flags.append("flip:feet")
            return not swap
        return swap

    def _note_feet(self, before: np.ndarray, after: np.ndarray, flipped: bool) -> None:
        """Both paths, after the standing check: note the frame each count started on
        (0 → 1), and on a flip the frames it covered (Associated.relabel): back to the
        start of every count still running (each says the labels were swapped since it
        began; of them, the earliest)."""
        frame = self._frame
        if flipped:
            # every count still running says the labels were swapped since it began
            starts = [
                frame if before[k] == 0 else self._since[key]
                for k, key, limit in ((0, "clear", self.flip_frames), (1, "drift", self.drift_frames))
                if before[k] > 0 or before[k] + 1 >= limit
            ]
            self._relabel.append(("feet", frame - min(starts, default=frame)))
            return
        for k, key in ((0, "clear"), (1, "drift")):
            if before[k] == 0 and after[k] > 0:
                self._since[key] = frame

    def _hands_check(self, X0, X1, torso, facing, flags, swap: bool) -> bool:
        """The hands' side check (both paths): whether to swap the hands' slots, given the
        decision ``swap`` for the points X0, X1 (3,) m.

        A hand cannot cross the body's midline behind or beside the trunk: the arm would
        pass through it. So a hand more than ``hand_cross_m`` beyond the torso blob on the
        other side, and less than ``hand_front_m`` in front of it, is the other hand.
        Crossed arms reach across in front. A frame where that holds of the labels, and
        not of the labels swapped, scores 1; one where it holds of the labels swapped
        only (a hand where its own label fits and the other's cannot) takes 1 off, down
        to 0; other frames leave the score. At ``hand_flip_frames`` (``hand_flip_s`` at
        the session's fps) the hands are swapped
        (flag ``flip:hands``). Labels taken from the facing where one hand was behind the
        back and one in front, 65 cm apart fore and aft and 16 cm sideways (CMU 131_01),
        or where a runner's hands swung across (the Bandai dataset-2 run), are otherwise
        kept while both are tracked; a runner's hand behind the body is on the wrong side
        on most frames, not on every one. The frames to relabel offline
        (``Associated.relabel``) go back to where the score started, or to the pair's last
        labelling from the facing when that came at most ``hand_flip_frames`` before it.
        """
        if not all(math.isfinite(float(v)) for v in (torso[0], torso[1], facing[0], facing[1])):
            self._hands_wrong = 0
            return swap
        L, R = (X1, X0) if swap else (X0, X1)
        as_labelled, as_swapped = self._misplaced(L, R, torso, facing)
        if as_labelled and not as_swapped:
            if self._hands_wrong == 0:
                self._since["hands"] = self._frame
            self._hands_wrong += 1
        elif as_swapped and not as_labelled and self._hands_wrong > 0:
            self._hands_wrong -= 1  # a hand where only its own label fits: evidence for it
        if self._hands_wrong >= self.hand_flip_frames:
            self._hands_wrong = 0
            flags.append("flip:hands")
            start = self._since["hands"]
            if start - self.hand_flip_frames <= self._last_init["hands"] < start:
                # labelled from the facing shortly before, and only tracked since: that
                # labelling is what went wrong
                start = self._last_init["hands"]
            self._relabel.append(("hands", self._frame - start))
            return not swap
        return swap


#: A hand point this near the head blob (m, 1.70 m subject) is only taken when the hand
#: was tracked there (:func:`clear_of_head`): the head's radius (0.105 m) and the neck's
#: bare skin below it (the neck's base is 0.27-0.29 m below the head's centre in the
#: CMU skeletons, the collar covers its lower part), whose two views' regions make
#: ghost hand points 0.17-0.19 m from the head (docs/accuracy-notes.md, "Hands at the face").
HEAD_CLEAR_M = 0.20
#: ... tracked there: fused in the previous frame no farther from the point than a hand
#: moves in a frame at this speed (m/s, 1.70 m subject; 0.10 m a frame at 30 fps).
HEAD_TRACK_MPS = 3.0


def clear_of_head(
    assoc: Associated, head: np.ndarray, prev: Blobs3D | None, height_m: float = 1.70,
    clear_m: float = HEAD_CLEAR_M, track_mps: float = HEAD_TRACK_MPS, *, fps: float = 30.0,
) -> tuple[Associated, tuple[str, ...]]:
    """Drop a hand the association found at the head unless it was tracked there.

    Skin next to the head that is not a hand (the neck below a head thrust forward, a
    part of the face the head's region lost) is a hand candidate in every view that sees
    it, and the views agree on its 3-D point. When a hand is hidden (behind the back, in
    a pocket) the association takes that point for it, and the tracking then keeps the
    hand on the head (CMU 131_01: the left hand 50 cm off for 40 frames). A hand that
    touches the face is tracked there from where it was seen before, so a hand point
    within ``clear_m`` of the head blob ``head`` counts only when the previous frame's
    fused hand (``prev``, views > 0) was within ``track_mps / fps`` (one frame's move at
    the session's frame rate ``fps``) of it; otherwise the hand's rays and cuffs are
    removed (Fuse3D holds it) with the flag ``at_head:<hand>``.

    Pure: returns a new Associated (or ``assoc`` itself when nothing changes) and the flags.
    """
    fps = session_fps(fps, "clear_of_head")
    head = np.asarray(head, dtype=np.float64)
    if not np.all(np.isfinite(head)):
        return assoc, ()
    scale = height_m / 1.70
    track_m = track_mps / fps
    drop = []
    for slot, blob in ((0, LH), (1, RH)):
        X = assoc.points[slot]
        if not (np.all(np.isfinite(X)) and np.linalg.norm(X - head) < clear_m * scale):
            continue
        if prev is not None and prev.views[blob] > 0 and np.linalg.norm(prev.xyz[blob] - X) < track_m * scale:
            continue
        drop.append((slot, blob))
    if not drop:
        return assoc, ()
    uv, count, rel = assoc.uv.copy(), assoc.count.copy(), assoc.reliability.copy()
    cuv, ccnt, points = assoc.cuffs_uv.copy(), assoc.cuffs_count.copy(), assoc.points.copy()
    for slot, blob in drop:
        uv[:, blob] = np.nan
        count[:, blob] = 0
        rel[:, blob] = 0.0
        cuv[:, slot] = np.nan
        ccnt[:, slot] = 0
        points[slot] = np.nan
    blobs = [
        None if b is None else Blobs2D(b.frame, b.t_us, b.camera, uv[v], count[v], rel[v], b.flags)
        for v, b in enumerate(assoc.blobs)
    ]
    out = Associated(blobs, cuv, ccnt, assoc.facing, assoc.flags, uv, count, rel, points, assoc.relabel)
    return out, tuple(f"at_head:{BLOBS[blob]}" for _, blob in drop)


#: A lost hand whose last position is this near the other, seen, hand (m, 1.70 m subject)
#: is taken to be merged with it (:func:`merge_lost_hand`).
MERGED_HANDS_M = 0.20


def merge_lost_hand(blobs: Blobs3D, height_m: float = 1.70, merge_m: float = MERGED_HANDS_M) -> tuple[Blobs3D, tuple[str, ...]]:
    """Hands held together (clasped, one in the other, both on the chest) are one skin
    region in every view: the association finds one point, the other hand gets no rays
    and Fuse3D holds it where it was last seen apart. When that held position is within
    ``merge_m`` of the seen hand, the lost hand is reported at the seen hand's position
    instead (still ``views`` 0 and ``held``: no ray made it), with the flag
    ``merged3d:<hand>``. The feet are not put together: a lost foot next to the other is
    more often one planted behind the other (its hold is right) than one inside it; a
    foot that walks on inside a merge is :class:`SplitMergedFeet`'s.

    Pure: returns a new Blobs3D (or ``blobs`` itself when nothing changes) and the flags.
    The tracking state (Fuse3D's hold, the predictions) is not affected.
    """
    xyz = blobs.xyz
    limit = merge_m * height_m / 1.70
    for lost, seen in ((LH, RH), (RH, LH)):
        if blobs.views[lost] == 0 and blobs.views[seen] > 0 and np.all(np.isfinite(xyz[lost])):
            if float(np.linalg.norm(xyz[lost] - xyz[seen])) < limit:
                out = xyz.copy()
                out[lost] = xyz[seen]
                return Blobs3D(blobs.frame, blobs.t_us, out, blobs.views, blobs.held), (f"merged3d:{BLOBS[lost]}",)
    return blobs, ()


class SplitMergedFeet:
    """A foot lost in a merge with the other, reported where the merge says it is.

    In a crossing step (CMU 131_02: feet 6-14 cm apart) the swing foot passes the
    standing one inside one sock region in every view: the association finds one point,
    the swing foot gets no rays, and Fuse3D holds it where it was last seen while it
    walks on; the merged region's centroid, between the two feet, is given to the
    standing foot. The held foot then ends nearer the other foot's truth than its own,
    and the IK swaps the legs. When the seen foot was standing (slower than
    ``still_mps``) in the last frame the lost foot was fused, at ``s0``, and stands
    there still, the seen point ``m`` is about the mean of the two feet: the lost foot is
    reported at ``2 m - s0`` and the seen one at ``s0``, with the flag
    ``mergedfeet:<lost foot>``.

    Only when the merge shows: the hold within ``near_m`` of ``m``, and ``m`` moved
    ``onset_drift_m`` since the loss began (the hidden foot pulls the centroid along), or
    the lost foot was itself moving when lost and ``m`` is ``moving_drift_m`` from
    ``s0`` (a swing foot lost mid-stride: its hold is already behind). Without that the
    hold stays: a foot lost while standing is mostly one planted behind the other, its
    hold right (reporting it at the centroid's mirror image from the onset made the
    knees worse: bench/accuracy.py right knee median 5.21 -> 5.24 cm). Measured on the
    4 benchmark clips, the thresholds tuned on 131_02 (swaps 6.67 -> 0.83 %); the
    held-out clips were only checked (none changes).

    Outputs only, as :func:`merge_lost_hand`: Fuse3D's hold and the predictions keep
    the fused positions. Call :meth:`process` once per frame, in time order, with the
    fused blobs.
    """

    def __init__(self, height_m: float = 1.70, near_m: float = 0.15, onset_drift_m: float = 0.02,
                 moving_drift_m: float = 0.03, still_mps: float = 1.0) -> None:
        scale = height_m / 1.70
        self.near_m, self.onset_drift_m, self.moving_drift_m = near_m * scale, onset_drift_m * scale, moving_drift_m * scale
        self.still_mps = still_mps * scale
        # per lost foot (0: left, 1: right), from the last frame it was fused: the other
        # foot's position (NaN: not fused or not standing then), whether it was moving
        self._anchor = np.full((2, 3), np.nan)
        self._moving = [True, True]
        # the seen foot's point in the first frame of the loss (NaN: none)
        self._onset = np.full((2, 3), np.nan)
        self._prev: Blobs3D | None = None

    def _speed(self, blobs: Blobs3D, prev: Blobs3D | None, blob: int) -> float:
        """m/s of a blob fused in both frames; NaN where unknown."""
        if prev is None or prev.views[blob] == 0 or blobs.views[blob] == 0 or blobs.t_us <= prev.t_us:
            return math.nan
        return float(np.linalg.norm(blobs.xyz[blob] - prev.xyz[blob])) / ((blobs.t_us - prev.t_us) * 1e-6)

    def process(self, blobs: Blobs3D) -> tuple[Blobs3D, tuple[str, ...]]:
        """Returns a new Blobs3D (or ``blobs`` itself when nothing changes) and the flags."""
        xyz, views = blobs.xyz, blobs.views
        prev, self._prev = self._prev, blobs
        for i, (lost, seen) in enumerate(((LF, RF), (RF, LF))):
            if views[lost] > 0:
                self._onset[i] = np.nan
                # unknown speeds: the lost foot may be moving (its hold is not trusted), the
                # seen one is standing unless seen moving (as measured on the benchmarks)
                self._moving[i] = not self._speed(blobs, prev, lost) <= self.still_mps
                standing = not self._speed(blobs, prev, seen) > self.still_mps
                self._anchor[i] = xyz[seen] if views[seen] > 0 and standing else np.nan
                continue
            m, s0, held = xyz[seen], self._anchor[i], xyz[lost]
            if views[seen] == 0 or not (np.all(np.isfinite(s0)) and np.all(np.isfinite(held))):
                continue
            if prev is not None and prev.views[lost] > 0:
                self._onset[i] = m
            if np.linalg.norm(held - m) > self.near_m:
                continue
            onset = self._onset[i]
            drift = float(np.linalg.norm(m - onset)) if np.all(np.isfinite(onset)) else 0.0
            if not (drift >= self.onset_drift_m or (self._moving[i] and np.linalg.norm(m - s0) >= self.moving_drift_m)):
                continue
            out = xyz.copy()
            out[lost] = 2 * m - s0
            out[seen] = s0
            return Blobs3D(blobs.frame, blobs.t_us, out, blobs.views, blobs.held), (f"mergedfeet:{BLOBS[lost]}",)
        return blobs, ()


def _swap(out_uv, out_cnt, cuv, ccnt, points4, a, b, ca, cb) -> None:
    """Exchange the left and right entries of a pair (blobs a, b; cuffs ca, cb)."""
    out_uv[:, [a, b]] = out_uv[:, [b, a]]
    out_cnt[:, [a, b]] = out_cnt[:, [b, a]]
    cuv[:, [ca, cb]] = cuv[:, [cb, ca]]
    ccnt[:, [ca, cb]] = ccnt[:, [cb, ca]]
    points4[[ca, cb]] = points4[[cb, ca]]


def _distances(P: np.ndarray, cuv: np.ndarray) -> np.ndarray:
    """(V, H, K) px distance of each projection P (V, H, 2) to each candidate cuv (V, K, 2);
    inf where either is NaN (padding, a hypothesis behind the camera)."""
    diff = P[:, :, None, :] - cuv[:, None, :, :]
    D = np.sqrt((diff * diff).sum(axis=3))
    D[np.isnan(D)] = np.inf
    return D


def _d(a, b) -> float:
    return float(np.linalg.norm(a - b)) if np.all(np.isfinite(b)) else np.inf
