"""Benchmark: side-by-side peer comparisons of the pipeline (issue 12, deliverable 8).

In one run, on the same inputs:

* **3-D fusion** (METHOD.md §4, :class:`~blobmocap.stages.fuse3d.Fuse3D` exactly as
  ``runtime/offline.py`` runs it: ``kernel="numba"``, ``method="lsq"``, the hands' and
  wrist cuffs' predictions as ``near``) against aniposelib's
  ``CameraGroup.triangulate(points (C, N, 2), undistort=True)`` called per frame (the
  same cameras converted to aniposelib's, see :func:`aniposelib_group`). Inputs: the six
  blobs and four cuff points (wrists, ankles) of the shipped real walk
  (``data/cmu_131_01_walk_30fps.bvh``, retargeted at 1.70 m, played forwards then
  backwards for more frames), projected with full lens distortion, plus Gaussian pixel
  noise, views missing at random (NaN) and an occasional outlier view (a centroid 20 to
  60 px off, as a mislabelled region gives). aniposelib triangulates every view it is
  given (no outlier rejection): that is the peer as the issue names it, and its errors
  are reported as they come. Target: ours >= 30x faster at equal or lower error (median
  and p95 of the 3-D error against the truth, over the points both returned).
* **IK** (METHOD.md §5): the analytic per-frame solve the pose stage runs,
  :meth:`~blobmocap.stages.pose.PoseStage.solve` (blobs only, ``PoseConfig()``'s
  defaults, no session calibration: the per-frame cost alone), against a numerical IK:
  ``scipy.optimize.least_squares`` over the same 23 DOFs of the same model
  (:func:`~blobmocap.body.model.forward_kinematics`), minimising the distance between
  the model's six blob centres (:func:`~blobmocap.body.blobs.blob_centres`) and the
  goals, warm-started from the previous frame's solution (:class:`NumericalIK`). The
  fast setting is the one timed: ``method="dogbox"``, a forward-difference Jacobian from
  one vectorised FK call over the 24 DOF vectors, ``xtol=1e-6``, at most 100
  evaluations a frame; scipy's defaults (``"trf"``, ``jac="2-point"``: one FK call per
  DOF) are timed on a few frames too. Goals (:func:`ik_goals`): the blob centres of the
  same real walk, by default moved onto what the model can reach (the real hand bends at
  the wrist, the model's is rigid with the forearm: 10-20 % of the blob goals lie up to
  7 cm beyond a straight limb, where the numerical solver crawls, up to seconds a frame,
  and ours clamps); ``goals="mocap"`` takes them as they are. The body's dimensions are
  the clip's own (``BodyDims.from_joints``). Target: >= 100x faster (medians). 18
  residuals for 23 DOFs: the numerical solution is not unique (each limb's swivel, the
  torso's turn about its axis), so the joints of the two are compared as agreement, not
  as error.

    .venv/bin/python -m blobmocap.benchmarks.peers       # 300 fusion frames, 200 IK frames
    .venv/bin/python bench/peers.py --frames 100 --json /tmp/peers.json   # the same (a shim)

``blobmocap bench pipeline`` (benchmarks/pipeline.py) calls :func:`fusion_vs_aniposelib`
(on its 4-camera session's rig) and :func:`ik_vs_numerical` and merges their dicts into
its JSON. aniposelib is a
benchmark-only dependency (the ``bench`` extra). Its wheel asks for opencv-contrib-python,
which would overwrite the cv2 of opencv-python-headless in the same environment, so
install it beside ours without that: ``pip install --no-deps aniposelib`` and then
``pip install toml pandas jax`` (what it imports; 0.8's ``triangulate`` runs on jax).
Without it the fusion comparison reports ``"aniposelib": "not installed"`` and our own
figures.
Timings are medians over frames of ``time.perf_counter`` around each call, after a
warm-up (numba's compile, jax's trace), on whatever else the machine is running.
Exit code 0, or 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

import blobmocap
from blobmocap.body.blobs import BLOB_JOINTS, blob_centres
from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs
from blobmocap.body.retarget import load_motion
from blobmocap.calib.rig import Rig
from blobmocap.conventions import BLOB_INDEX, BLOBS, DOFS, JOINT_INDEX, JOINTS, LIMB_JOINTS, time_us
from blobmocap.stages.fuse3d import Fuse3D, Fuse3DConfig
from blobmocap.stages.pose import PoseConfig, PoseStage
from blobmocap.studio.cameras import studio_cameras
from blobmocap.studio.synth import place_in_volume

#: The shipped real clip (CMU 131_01 walk, 30 frames/s, 180 frames).
CLIP = Path(blobmocap.__file__).parent / "data" / "cmu_131_01_walk_30fps.bvh"
HEIGHT_M = 1.70
FPS = 30.0
#: The cuff points fused with the blobs (track2d.CUFFS order): their true positions.
CUFF_JOINTS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
TARGET_FUSION_RATIO = 30.0
TARGET_IK_RATIO = 100.0
#: mm: errors this close count as equal (at zero noise both are ~1e-10 mm).
ERROR_TIE_MM = 0.01
#: The reliability R given to every seen view (the 2DPM's eq. 3 is in [0, 1)).
VIEW_WEIGHT = 0.9
#: Rows of the 10 fused points whose ties go to their prediction (runtime/offline.py
#: FramePipeline._near: the hands and the wrist cuffs).
_NEAR_ROWS = [BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"], len(BLOBS), len(BLOBS) + 1]


# --------------------------------------------------------------------------- inputs
def mocap_joints(n_frames: int, *, start: int = 0, clip: Path = CLIP) -> np.ndarray:
    """(n_frames, J, 3) m world joints of the real clip at 1.70 m, centred in the capture
    volume; the clip is played forwards then backwards (no jump) from frame ``start`` as
    often as ``n_frames`` needs."""
    if n_frames < 1:
        raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
    joints, _ = place_in_volume(load_motion(clip, height_m=HEIGHT_M).joints)
    F = joints.shape[0]
    cycle = np.r_[np.arange(F), np.arange(F - 2, 0, -1)]  # 0 .. F-1 .. 1
    return joints[cycle[(start + np.arange(n_frames)) % len(cycle)]]


def fusion_inputs(
    rig: Rig,
    n_frames: int,
    seed: int = 0,
    *,
    noise_px: float = 1.0,
    missing_fraction: float = 0.1,
    outlier_fraction: float = 0.03,
) -> dict[str, np.ndarray]:
    """The fusion's inputs: ``truth (F, 10, 3)`` m (six blobs, four cuffs), ``uv (F, C,
    10, 2)`` px (NaN = not seen: missing at random, behind the camera or outside the
    image), ``weight (F, C, 10)`` (``VIEW_WEIGHT`` where seen, 0 elsewhere) and ``outlier
    (F, C, 10)`` bool (that view's centroid was moved 20-60 px)."""
    joints = mocap_joints(n_frames)
    cuffs = joints[:, [JOINT_INDEX[j] for j in CUFF_JOINTS]]
    truth = np.concatenate([blob_centres(joints), cuffs], axis=1)
    F, N = truth.shape[:2]
    rng = np.random.default_rng(seed)
    uv = rig.project(truth.reshape(-1, 3)).reshape(len(rig), F, N, 2).transpose(1, 0, 2, 3).copy()
    inside = np.stack([cam.in_image(uv[:, c].reshape(-1, 2)).reshape(F, N) for c, cam in enumerate(rig)], axis=1)
    uv += rng.normal(0.0, noise_px, uv.shape) if noise_px > 0 else 0.0
    seen = inside & np.isfinite(uv).all(axis=-1) & (rng.random((F, len(rig), N)) >= missing_fraction)
    outlier = seen & (rng.random(seen.shape) < outlier_fraction)
    angle = rng.uniform(0.0, 2.0 * math.pi, seen.shape)
    radius = np.where(outlier, rng.uniform(20.0, 60.0, seen.shape), 0.0)
    uv[..., 0] += radius * np.cos(angle)
    uv[..., 1] += radius * np.sin(angle)
    uv[~seen] = np.nan
    weight = np.where(seen, VIEW_WEIGHT, 0.0)
    return {"truth": truth, "uv": uv, "weight": weight, "outlier": outlier}


# --------------------------------------------------------------------------- fusion
def aniposelib_group(rig: Rig):
    """aniposelib's ``CameraGroup`` for ``rig`` (the same K, 5 distortion coefficients,
    cam_from_world R as a Rodrigues vector and t, size as [width, height])."""
    from aniposelib.cameras import Camera as AniposeCamera  # noqa: PLC0415 - optional peer
    from aniposelib.cameras import CameraGroup  # noqa: PLC0415

    cams = [
        AniposeCamera(
            name=cam.name,
            size=[cam.size.width, cam.size.height],
            matrix=cam.K.copy(),
            dist=cam.dist.copy(),
            rvec=cv2.Rodrigues(cam.R)[0].ravel(),
            tvec=cam.t.copy(),
        )
        for cam in rig
    ]
    return CameraGroup(cams)


def _aniposelib_version() -> str | None:
    try:
        from importlib.metadata import PackageNotFoundError, version  # noqa: PLC0415

        import aniposelib  # noqa: F401, PLC0415
    except ImportError:
        return None
    try:
        return version("aniposelib")
    except PackageNotFoundError:
        return "unknown"


def _predict(prev: np.ndarray | None, prev2: np.ndarray | None) -> np.ndarray | None:
    """Last fused position + velocity where both were fused, the last where only it was
    (NaN = not fused), as ``runtime/offline.py`` predicts."""
    if prev is None:
        return None
    if prev2 is None:
        return prev
    return np.where(np.isfinite(prev2), 2.0 * prev - prev2, prev)


def _near(pred: np.ndarray | None, n_points: int) -> np.ndarray | None:
    if pred is None:
        return None
    near = np.full((n_points, 3), np.nan)
    near[_NEAR_ROWS] = pred[_NEAR_ROWS]
    return near


def _run_ours(rig: Rig, uv: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Our fusion of every frame: (F, N, 3) m (NaN where held: fewer than 2 rays) and the
    (F,) seconds of each ``process_stacked`` call."""
    stage = Fuse3D().open(list(rig), Fuse3DConfig(kernel="numba", method="lsq"))
    F, _, N, _ = uv.shape
    out = np.full((F, N, 3), np.nan)
    seconds = np.empty(F)
    prev = prev2 = None
    for f in range(F):
        near = _near(_predict(prev, prev2), N)
        t0 = time.perf_counter()
        fused = stage.process_stacked(f, time_us(f, FPS), uv[f], weight[f], near)
        seconds[f] = time.perf_counter() - t0
        out[f] = np.where(fused.held[:, None], np.nan, fused.xyz)
        prev2, prev = prev, out[f]
    stage.close()
    return out, seconds


def _run_aniposelib(group, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """aniposelib's triangulation of every frame: (F, N, 3) m and (F,) seconds per call."""
    F, _, N, _ = uv.shape
    out = np.full((F, N, 3), np.nan)
    seconds = np.empty(F)
    for f in range(F):
        points = uv[f].copy()
        t0 = time.perf_counter()
        xyz = group.triangulate(points, undistort=True)
        seconds[f] = time.perf_counter() - t0
        out[f] = xyz
    return out, seconds


def _stats_mm(err_m: np.ndarray) -> dict[str, float]:
    e = 1000.0 * np.asarray(err_m, dtype=np.float64).ravel()
    e = e[np.isfinite(e)]
    if e.size == 0:  # None, not NaN: the figures go into JSON
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(e)), "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def _ms(seconds: np.ndarray) -> dict[str, float]:
    return {"median": float(1000.0 * np.median(seconds)), "mean": float(1000.0 * np.mean(seconds))}


def fusion_vs_aniposelib(
    rig: Rig,
    n_frames: int = 300,
    seed: int = 0,
    *,
    noise_px: float = 1.0,
    missing_fraction: float = 0.1,
    outlier_fraction: float = 0.03,
    warmup_frames: int = 10,
) -> dict:
    """Our 3-D fusion against aniposelib's per-frame ``CameraGroup.triangulate``, on the
    same inputs (:func:`fusion_inputs`).

    rig : the cameras (e.g. ``Rig(tuple(studio_cameras(4)))``). n_frames : frames timed.
    seed : the noise, missing views and outliers. noise_px : px, σ of the pixel noise.
    missing_fraction, outlier_fraction : per view and point.
    Returns a dict: the setting, ``ours_ms`` / ``aniposelib_ms`` (median and mean per
    frame), ``speed_ratio`` (their median / ours), ``ours_error_mm`` /
    ``aniposelib_error_mm`` (median, p95, max over the points both returned),
    the same over the points that had an outlier view (``*_error_outlier_points_mm``),
    ``target`` and ``pass``. Without aniposelib: ``"aniposelib": "not installed"`` and
    our own figures only.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
    inputs = fusion_inputs(
        rig, n_frames, seed, noise_px=noise_px, missing_fraction=missing_fraction, outlier_fraction=outlier_fraction
    )
    truth, uv, weight, outlier = inputs["truth"], inputs["uv"], inputs["weight"], inputs["outlier"]
    F, C, N, _ = uv.shape
    result: dict = {
        "frames": F,
        "cameras": C,
        "points_per_frame": N,
        "noise_px": noise_px,
        "missing_fraction": missing_fraction,
        "outlier_fraction": outlier_fraction,
        "views_seen_fraction": float((weight > 0).mean()),
        "ours": "Fuse3D(kernel='numba', method='lsq').process_stacked, consensus view selection",
        "target": f">= {TARGET_FUSION_RATIO:g}x faster at equal or lower error",
    }
    version = _aniposelib_version()
    group = aniposelib_group(rig) if version is not None else None

    # warm-up: numba's kernels (a throwaway stage), jax's trace for this input shape
    w = min(warmup_frames, F)
    _run_ours(rig, uv[:w], weight[:w])
    if group is not None:
        _run_aniposelib(group, uv[: min(3, F)])
    gc.collect()
    ours, t_ours = _run_ours(rig, uv, weight)
    err_ours = np.linalg.norm(ours - truth, axis=-1)  # (F, N) m, NaN where held
    result["ours_ms"] = _ms(t_ours)
    result["ours_points_returned"] = int(np.isfinite(err_ours).sum())
    if group is None:
        result["aniposelib"] = "not installed"
        result["ours_error_mm"] = _stats_mm(err_ours)
        return result

    gc.collect()
    theirs, t_theirs = _run_aniposelib(group, uv)
    err_theirs = np.linalg.norm(theirs - truth, axis=-1)
    both = np.isfinite(err_ours) & np.isfinite(err_theirs)
    hit = outlier.any(axis=1) & both  # (F, N): a point one of whose views was an outlier
    ratio = float(np.median(t_theirs) / np.median(t_ours))
    e_ours, e_theirs = _stats_mm(err_ours[both]), _stats_mm(err_theirs[both])
    result.update(
        aniposelib=version,
        peer="aniposelib CameraGroup.triangulate(points, undistort=True), per frame, all views",
        aniposelib_ms=_ms(t_theirs),
        aniposelib_points_returned=int(np.isfinite(err_theirs).sum()),
        speed_ratio=ratio,
        points_compared=int(both.sum()),
        ours_error_mm=e_ours,
        aniposelib_error_mm=e_theirs,
        outlier_points=int(hit.sum()),
        ours_error_outlier_points_mm=_stats_mm(err_ours[hit]),
        aniposelib_error_outlier_points_mm=_stats_mm(err_theirs[hit]),
    )
    lower_error = bool(both.any()) and all(e_ours[k] <= e_theirs[k] + ERROR_TIE_MM for k in ("median", "p95"))
    result["equal_or_lower_error"] = bool(lower_error)
    result["pass"] = bool(ratio >= TARGET_FUSION_RATIO and lower_error)
    return result


# --------------------------------------------------------------------------- IK
def _blob_matrix() -> np.ndarray:
    """(B, J) the blob centres as a linear map of the joints (:data:`BLOB_JOINTS`)."""
    W = np.zeros((len(BLOBS), len(JOINTS)))
    for b, name in enumerate(BLOBS):
        for j in BLOB_JOINTS[name]:
            W[b, JOINT_INDEX[j]] = 1.0 / len(BLOB_JOINTS[name])
    return W


class NumericalIK:
    """``scipy.optimize.least_squares`` over the 23 DOFs: minimise |blob centres of
    ``forward_kinematics(dofs)`` - goals| (18 residuals), warm-started from the previous
    frame's solution.

    fast : True: ``method="dogbox"`` and a forward-difference Jacobian from one FK call
        over the 24 DOF vectors (x and x + h e_k, vectorised); False: scipy's defaults,
        ``"trf"`` with ``jac="2-point"`` (one FK call per DOF).
    xtol : scipy's ``xtol`` (relative step); ``ftol``, ``gtol`` are scipy's defaults.
    max_nfev : the most residual evaluations per frame (a real-time solver caps its
        iterations; a goal out of reach makes a straight limb's Jacobian singular there,
        where the iterations crawl). ``capped`` counts the frames that hit it.

    Of the settings tried on the real walk (warm-started, 100-200 frames), dogbox with
    this Jacobian was the fastest that reached the goals: "trf" took 3x its time, "lm"
    (with a damping term, since MINPACK needs as many residuals as unknowns) the same
    time; bounds on the flexions ([0, π]) made both slower and no more reliable. With 5
    DOFs more than residuals the solution drifts along the free directions from frame to
    frame; on a few stretches it ends in a minimum off the goals (an elbow flexed through
    0, a limb's chart turned round) and stays there for some frames: ``ik_vs_numerical``
    counts those frames.
    """

    _STEP = 1e-7  # rad / m: forward-difference step (FK is smooth; ~sqrt of float eps)

    def __init__(self, dims: BodyDims, *, fast: bool = True, xtol: float = 1e-6, max_nfev: int | None = 100) -> None:
        from scipy.optimize import least_squares  # noqa: PLC0415

        self._lsq = least_squares
        self.dims, self.fast, self.xtol, self.max_nfev = dims, fast, xtol, max_nfev
        self._W = _blob_matrix()
        self._X = np.vstack([np.zeros(len(DOFS)), self._STEP * np.eye(len(DOFS))])  # (24, 23)
        self.x: np.ndarray | None = None
        self.nfev: list[int] = []
        self.capped = 0

    def _residual(self, x: np.ndarray, goals: np.ndarray) -> np.ndarray:
        return (self._W @ forward_kinematics(x, self.dims) - goals).ravel()

    def _jacobian(self, x: np.ndarray, goals: np.ndarray) -> np.ndarray:
        blobs = (self._W @ forward_kinematics(x + self._X, self.dims)).reshape(len(self._X), -1)  # (24, 18)
        return ((blobs[1:] - blobs[0]) / self._STEP).T  # (18, 23)

    def solve(self, goals: np.ndarray) -> np.ndarray:
        """DOFs (23,) for the blob goals (6, 3) m world, from ``self.x`` (the previous
        frame's solution; set it before the first frame, else a standing pose at the
        torso blob facing +x is the start)."""
        if self.x is None:
            self.x = standing_dofs(self.dims, xy=(float(goals[0, 0]), float(goals[0, 1])))
        jac, method = (self._jacobian, "dogbox") if self.fast else ("2-point", "trf")
        r = self._lsq(self._residual, self.x, jac=jac, args=(goals,), method=method, xtol=self.xtol,
                      max_nfev=self.max_nfev)
        self.x = r.x
        self.nfev.append(int(r.nfev))
        self.capped += int(r.status == 0)
        return r.x.copy()


def _time_solver(solve, goals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dofs = np.empty((goals.shape[0], len(DOFS)))
    seconds = np.empty(goals.shape[0])
    for f in range(goals.shape[0]):
        t0 = time.perf_counter()
        dofs[f] = solve(goals[f])
        seconds[f] = time.perf_counter() - t0
    return dofs, seconds


def _residuals(dofs: np.ndarray, goals: np.ndarray, dims: BodyDims) -> np.ndarray:
    """(F, 6) m, |blob centres of the DOFs' pose - goals|."""
    return np.linalg.norm(blob_centres(forward_kinematics(dofs, dims)) - goals, axis=-1)


def _residual_report(res_m: np.ndarray) -> dict:
    """Residuals (F, 6) m → mm figures over all blobs, and per blob (median, p95)."""
    out = _stats_mm(res_m)
    out["per_blob"] = {b: {k: v for k, v in _stats_mm(res_m[:, i]).items() if k != "max"} for i, b in enumerate(BLOBS)}
    return out


def _ms_tail(seconds: np.ndarray) -> dict[str, float]:
    return {**_ms(seconds), "p95": float(1000.0 * np.percentile(seconds, 95)), "max": float(1000.0 * seconds.max())}


def ik_goals(n_frames: int, seed: int = 0, *, goals: str = "reachable") -> dict:
    """The IK comparison's goals: ``goals (n_frames + 1, 6, 3)`` m (row 0: the frame before
    the timed window, for the numerical solver's first start), ``dims``, ``start`` (the
    clip frame ``seed`` drew) and ``moved_mm`` (how far the goals lie from the real blob
    centres).

    goals : "mocap": the real walk's blob centres; "reachable" (default): those moved onto
        what the model can reach, the blob centres of the model posed by our IK on the real
        blobs (equal where a real blob is within reach; a real hand bends at the wrist,
        the model's is rigid with the forearm, so some hand and foot blobs lie beyond a
        straight limb, where a numerical solver crawls and ours clamps).
    """
    if goals not in ("mocap", "reachable"):
        raise ValueError(f"goals: expected 'mocap' or 'reachable', got {goals!r}")
    start = int(np.random.default_rng(seed).integers(0, 10_000))
    joints = mocap_joints(n_frames + 1, start=start - 1)
    dims = BodyDims.from_joints(joints)
    real = blob_centres(joints)
    out = real
    if goals == "reachable":
        stage = PoseStage().open(dims, PoseConfig())
        dofs = np.stack([stage.solve(b)[0] for b in real])
        out = blob_centres(forward_kinematics(dofs, dims))
    moved = np.linalg.norm(out - real, axis=-1)[1:]
    return {"goals": out, "dims": dims, "start": start, "moved_mm": _stats_mm(moved),
            "moved_over_1mm_fraction": float((moved > 1e-3).mean())}


def ik_vs_numerical(
    n_frames: int = 200,
    seed: int = 0,
    *,
    goals: str = "reachable",
    xtol: float = 1e-6,
    max_nfev: int | None = 100,
    plain_frames: int = 20,
) -> dict:
    """Our analytic IK (:meth:`PoseStage.solve` per frame) against ``least_squares`` on the
    same 23-DOF chain and blob goals (:func:`ik_goals`).

    n_frames : frames timed, from a start in the clip that ``seed`` draws. goals :
        "reachable" (default) or "mocap", see :func:`ik_goals`. xtol, max_nfev : the
        numerical solver's (:class:`NumericalIK`). plain_frames : frames also timed with
        scipy's default setting (0 = none).
    What is timed: one ``PoseStage.solve(blobs)`` per frame (``PoseConfig()``: blobs at
    the model's own points, no hints, no session calibration), against one
    ``least_squares`` call per frame. Both start the window warm: ours from a fresh
    stage (its neutral pose), the numerical one from our solution of the frame before.
    Returns a dict: ``analytic_ms``, ``numerical_ms`` (median, mean, p95, max),
    ``speed_ratio`` (medians), the blob residuals of each (mm: median, p95, max, and per
    blob), the agreement of the two over the 12 limb joints (mm),
    ``*_frames_off_goals`` (frames with a blob more than 1 mm from its goal: ours where
    its smoothing or clamping keeps it off, the numerical one where it fell into a wrong
    minimum), ``numerical_nfev_median``, ``numerical_capped_frames``, ``plain`` (scipy's
    defaults), ``target`` and ``pass``.
    """
    if n_frames < 1:
        raise ValueError(f"n_frames: expected >= 1, got {n_frames}")
    g = ik_goals(n_frames, seed, goals=goals)
    dims, lead, window = g["dims"], g["goals"][0], g["goals"][1:]

    # warm-up on throwaway solvers of each kind (imports, first-call costs)
    warm = window[: min(5, n_frames)]
    warm_stage = PoseStage().open(dims, PoseConfig())
    _time_solver(lambda b: warm_stage.solve(b)[0], warm)
    _time_solver(NumericalIK(dims, xtol=xtol, max_nfev=max_nfev).solve, warm)

    gc.collect()
    stage = PoseStage().open(dims, PoseConfig())
    ours, t_ours = _time_solver(lambda b: stage.solve(b)[0], window)
    # The numerical solver's first start: our solution of the frame before the window (a
    # tracker's previous pose; from a standing pose facing +x it can settle in a wrong,
    # turned-round minimum). From then on each frame starts from its own last solution.
    x0 = PoseStage().open(dims, PoseConfig()).solve(lead)[0]
    gc.collect()
    numerical = NumericalIK(dims, xtol=xtol, max_nfev=max_nfev)
    numerical.x = x0.copy()
    theirs, t_theirs = _time_solver(numerical.solve, window)

    limb = [JOINT_INDEX[j] for j in LIMB_JOINTS]
    agree = np.linalg.norm(forward_kinematics(ours, dims)[:, limb] - forward_kinematics(theirs, dims)[:, limb], axis=-1)
    ratio = float(np.median(t_theirs) / np.median(t_ours))
    res_ours, res_theirs = _residuals(ours, window, dims), _residuals(theirs, window, dims)
    result = {
        "frames": int(n_frames),
        "start_frame": g["start"],
        "goals": goals,
        "goals_moved_from_real_blobs_mm": g["moved_mm"],
        "goals_moved_over_1mm_fraction": g["moved_over_1mm_fraction"],
        "dofs": len(DOFS),
        "residuals": 3 * len(BLOBS),
        "ours": "PoseStage.solve(blobs) per frame, PoseConfig() defaults, no hints, no session calibration",
        "peer": (f"scipy least_squares(method='dogbox', forward-difference jac in one vectorised FK call, "
                 f"xtol={xtol:g}, max_nfev={max_nfev}), warm-started from the previous frame"),
        "analytic_ms": _ms_tail(t_ours),
        "numerical_ms": _ms_tail(t_theirs),
        "speed_ratio": ratio,
        "numerical_nfev_median": float(np.median(numerical.nfev)),
        "numerical_capped_frames": int(numerical.capped),
        "analytic_residual_mm": _residual_report(res_ours),
        "numerical_residual_mm": _residual_report(res_theirs),
        # frames where some blob is further than 1 mm from its goal
        "analytic_frames_off_goals": int((res_ours.max(axis=1) > 1e-3).sum()),
        "numerical_frames_off_goals": int((res_theirs.max(axis=1) > 1e-3).sum()),
        "limb_joint_agreement_mm": _stats_mm(agree),
        "target": f">= {TARGET_IK_RATIO:g}x faster",
        "pass": bool(ratio >= TARGET_IK_RATIO),
    }
    if plain_frames > 0:
        k = min(plain_frames, n_frames)
        plain = NumericalIK(dims, fast=False, xtol=xtol, max_nfev=max_nfev)
        plain.x = x0.copy()
        gc.collect()
        p_dofs, t_plain = _time_solver(plain.solve, window[:k])
        result["plain"] = {
            "peer": (f"scipy least_squares defaults (method='trf', jac='2-point'), xtol={xtol:g}, "
                     f"max_nfev={max_nfev}, warm-started"),
            "frames": k,
            "numerical_ms": _ms_tail(t_plain),
            "speed_ratio": float(np.median(t_plain) / np.median(t_ours)),
            "numerical_nfev_median": float(np.median(plain.nfev)),
            "numerical_capped_frames": int(plain.capped),
            "numerical_residual_mm": _stats_mm(_residuals(p_dofs, window[:k], dims)),
        }
    return result


# --------------------------------------------------------------------------- report
def _fmt(x: float, digits: int = 2) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def format_table(fusion: dict, ik: dict) -> str:
    """The short side-by-side table of both comparisons with their targets."""
    rows = [f"{'comparison':<46} {'ours':>13} {'peer':>13} {'ratio':>8}  target"]
    if fusion.get("aniposelib") == "not installed":
        rows.append(f"{'3-D fusion vs aniposelib: not installed':<46} {_fmt(fusion['ours_ms']['median'], 3):>10} ms")
    else:
        verdict = "PASS" if fusion["pass"] else "FAIL"
        rows.append(
            f"{'3-D fusion vs aniposelib ' + fusion['aniposelib'] + ' triangulate':<46} "
            f"{_fmt(fusion['ours_ms']['median'], 3):>10} ms {_fmt(fusion['aniposelib_ms']['median'], 3):>10} ms "
            f"{_fmt(fusion['speed_ratio'], 1):>7}x  >= {TARGET_FUSION_RATIO:g}x at equal or lower error: {verdict}"
        )
        eo, ea = fusion["ours_error_mm"], fusion["aniposelib_error_mm"]
        rows.append(
            f"{'  3-D error vs truth, median / p95 (mm)':<46} {_fmt(eo['median'], 1) + ' / ' + _fmt(eo['p95'], 1):>13} "
            f"{_fmt(ea['median'], 1) + ' / ' + _fmt(ea['p95'], 1):>13}"
        )
        po, pa = fusion["ours_error_outlier_points_mm"], fusion["aniposelib_error_outlier_points_mm"]
        rows.append(
            f"{'  points with an outlier view (' + str(fusion['outlier_points']) + '), same':<46} "
            f"{_fmt(po['median'], 1) + ' / ' + _fmt(po['p95'], 1):>13} {_fmt(pa['median'], 1) + ' / ' + _fmt(pa['p95'], 1):>13}"
        )
    verdict = "PASS" if ik["pass"] else "FAIL"
    rows.append(
        f"{'IK analytic vs least_squares (dogbox, fast)':<46} {_fmt(ik['analytic_ms']['median'], 3):>10} ms "
        f"{_fmt(ik['numerical_ms']['median'], 3):>10} ms {_fmt(ik['speed_ratio'], 1):>7}x  >= {TARGET_IK_RATIO:g}x: {verdict}"
    )
    ra, rn = ik["analytic_residual_mm"], ik["numerical_residual_mm"]
    rows.append(
        f"{'  blob residual, median / p95 (mm)':<46} {_fmt(ra['median'], 2) + ' / ' + _fmt(ra['p95'], 2):>13} "
        f"{_fmt(rn['median'], 2) + ' / ' + _fmt(rn['p95'], 2):>13}"
    )
    rows.append(
        f"{'  frames with a blob > 1 mm off its goal':<46} {ik['analytic_frames_off_goals']:>13} "
        f"{ik['numerical_frames_off_goals']:>13}   of {ik['frames']}"
    )
    if "plain" in ik:
        p = ik["plain"]
        rows.append(
            f"{'IK vs least_squares (scipy defaults, ' + str(p['frames']) + ' fr)':<46} "
            f"{_fmt(ik['analytic_ms']['median'], 3):>10} ms {_fmt(p['numerical_ms']['median'], 3):>10} ms "
            f"{_fmt(p['speed_ratio'], 1):>7}x"
        )
    a = ik["limb_joint_agreement_mm"]
    rows.append(f"  limb joints, analytic vs numerical: median {_fmt(a['median'], 1)} mm, p95 {_fmt(a['p95'], 1)} mm "
                f"(23 DOFs for 18 residuals: swivels and the turn are free in the numerical fit)")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=None,
                    help="frames of both comparisons (default: 300 fusion frames, 200 IK frames)")
    ap.add_argument("--seed", type=int, default=0,
                    help="seed of the noise, missing views and outliers, and of the IK window's start (default 0)")
    ap.add_argument("--cameras", type=int, default=4, help="studio cameras of the rig (default 4)")
    ap.add_argument("--rig-seed", type=int, default=0, help="seed of the studio rig's layout (default 0)")
    ap.add_argument("--noise-px", type=float, default=1.0, help="sigma of the pixel noise, px (default 1)")
    ap.add_argument("--ik-goals", choices=("reachable", "mocap"), default="reachable",
                    help="IK goals: the real blobs moved onto the model's reach, or the real blobs as they are "
                         "(default reachable)")
    ap.add_argument("--json", type=Path, default=None, help="also write every figure to this JSON file")
    args = ap.parse_args(argv)
    if args.frames is not None and args.frames < 1:
        ap.error(f"--frames: expected >= 1, got {args.frames}")
    if args.cameras < 2:
        ap.error(f"--cameras: expected >= 2, got {args.cameras}")
    rig = Rig(tuple(studio_cameras(args.cameras, seed=args.rig_seed)))
    fusion = fusion_vs_aniposelib(rig, args.frames or 300, args.seed, noise_px=args.noise_px)
    ik = ik_vs_numerical(args.frames or 200, args.seed, goals=args.ik_goals)
    print(format_table(fusion, ik))
    if args.json is not None:
        doc = {"fusion_vs_aniposelib": fusion, "ik_vs_numerical": ik}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
