"""The 3-D blob reconstruction stage, 3DPM (METHOD.md §4).

Per frame and per blob: (a) every view with reliability R > 0 (eq. 3) and a finite
centroid is a candidate, the highest R gives the most reliable ray; (b) candidates whose ray
passes within a threshold of the most reliable ray are selected (the epipolar test); the
selected rays are integrated into one 3-D point (eq. 4, or the symmetric least-squares
point); fewer than two rays hold the previous position.

Our choices beyond the seed, each marked **[our choice]** where it is made:

* View selection (``Fuse3DConfig.selection``). Two rays "agree" when they pass within the
  threshold of each other. ``"seed"`` is §4.1 (a)(b) literally. ``"fallback"``: if the most
  reliable ray has no partner but other rays agree (the most reliable view is a mislabel,
  e.g. hands swapped), the reference becomes the ray with the most partners (ties by R).
  ``"consensus"`` (default): the largest set of views whose rays agree *pairwise*; the
  reference is its most reliable ray. Sets of the same size go to the larger sum of R,
  or, for a point the caller gives a position ``near`` (the offline runner: the hands'
  and wrist cuffs' predictions), to the one whose rays pass nearest it (``tie_near_m``).
  Why not R there: with 4 cameras two disjoint pairs can each agree, and R favours the
  larger regions. One hand before the other on a line of sight in two views makes one
  region there, larger than a hand, whose two rays meet 30 cm off both (Bandai
  wave-both-hands at ``--seed 2``).
  The subsets are not enumerated (2^C of them; studios have 8 to 16 cameras): since the
  size dominates the score, the best consistent subset is a maximal clique of the graph of
  agreeing views, found by a Bron–Kerbosch search (any C up to 64, the same pick as the
  enumeration, smallest bitmask of equals; ``_fuse_kernels.consensus_pick``).
  When the views agree it selects what the seed selects. Why it is the default: agreement
  with one reference ray is not transitive. Two cameras at equal height see both hands in
  one epipolar plane whenever the line between the hands is parallel to their baseline
  (arms out, facing a camera pair), so a left/right swap in one view still finds one
  false partner; the seed and "fallback" rules then fuse the wrong point from 2 rays while
  the other views agree among themselves on the right one.
* The epipolar test also needs both closest points in front of their cameras, so two rays
  that "meet" behind a camera do not count.
* An optional pixel test drops views whose reprojection of the fused point lies further
  than ``max_reproj_px`` from the observed centroid, then re-integrates once.
* A jump gate flags (keeps, but records) a fused position faster than ``max_speed_mps``
  from the blob's last fused position.

Two implementations (``Fuse3DConfig.kernel``): ``"numba"`` (default) runs the selection
and the integration of a frame in one compiled call (stages/_fuse_kernels.py: the default
"consensus" selection, "eq4" or "lsq", without the pixel test; other settings use the
numpy path);
``"numpy"`` is the reference, which tests/stages/test_fuse3d.py checks it against (same
views and held flags, xyz within 1e-9 m). Both undistort with OpenCV.

Per-frame diagnostics are attributes of the stage (``last_used``, ``last_mask``,
``last_reference``, ``last_fallback``, ``last_jump``) because :class:`~blobmocap.types.Blobs3D` carries only
``xyz``, ``views`` and ``held``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from blobmocap.calib.rig import Rig
from blobmocap.conventions import US_PER_S
from blobmocap.geometry.camera import Camera
from blobmocap.geometry.rays import least_squares_point, pairwise_ray_closest, reliability
from blobmocap.types import Blobs2D, Blobs3D

Method = Literal["eq4", "lsq"]
Selection = Literal["consensus", "fallback", "seed"]
_METHODS: tuple[str, ...] = ("eq4", "lsq")
_SELECTIONS: tuple[str, ...] = ("consensus", "fallback", "seed")
#: The undistortion criterion of ``Camera.undistort`` (repeated here because process()
#: calls cv2 directly: that wrapper's checks cost more than the 6-point undistortion).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10)
#: The most cameras a stage takes: ``last_mask`` and the consensus' subsets are int64
#: bitmasks, one bit per camera.
MAX_CAMERAS = 64
#: Up to this many cameras ``open`` tabulates the 2^C view subsets: the numpy path's
#: consensus enumerates them all, and both paths take each subset's ΣR/C from one numpy
#: product (so that sums equal in exact arithmetic round, and ties break, alike). Above
#: it (2^C rows grow too large) both paths search the maximal cliques of the agreement
#: graph and sum each clique's R in camera order (the same pick: see _consensus_pick).
SUBSET_TABLE_MAX_CAMERAS = 10


@dataclass(frozen=True)
class Fuse3DConfig:
    """Settings of the 3DPM (METHOD.md §4); read once at the edge.

    n_min : pixels or None. None (default) ranks views by the ``reliability`` the 2DPM
        delivered in :class:`Blobs2D` (so N_min lives in one place, the tracker's config);
        a number recomputes R from ``count`` with eq. 3 and this N_min.
    epipolar_m : m or None, the epipolar test of §4.1 (b): two rays agree when their closest
        distance is at most this (and they meet in front of both cameras). None disables
        the distance test.
    max_reproj_px : px or None, the optional pixel test **[our choice]**: after integration,
        a selected view whose reprojection of the fused point is further than this from the
        observed centroid (both undistorted, px of that camera's K) is dropped and the point
        re-integrated once. None (default) disables it.
    method : "eq4" (default, the seed's point on the most reliable ray) or "lsq" (the
        symmetric least-squares point of all selected rays).
    min_views : int >= 2, the least number of rays for a fused point; fewer hold.
    max_speed_mps : m/s or None, the jump gate **[our choice]**: a fused position further
        than ``max_speed_mps * dt`` from the blob's last fused one (dt from ``t_us``) is
        flagged in ``Fuse3D.last_jump`` and counted, but kept. None disables it.
    selection : "consensus" (default), "fallback" or "seed": how views are selected, see the
        module docstring **[our choice]**; "seed" follows §4.1 literally.
    tie_near_m : m or None, "consensus" only **[our choice]**: between consistent subsets of
        the same size, for a point given a position ``near`` (``process``), the one whose
        rays pass nearest it wins (by 1 / (1 + mean distance / tie_near_m), then by R).
        None, or no ``near``: by R alone.
    kernel : "numba" (default): "consensus" with "eq4" or "lsq", without the pixel test,
        runs in one compiled call (stages/_fuse_kernels.py), other settings in numpy; "numpy": always
        the numpy path (the reference; the same results).
    """

    n_min: float | None = None
    epipolar_m: float | None = 0.05
    max_reproj_px: float | None = None
    method: Method = "eq4"
    min_views: int = 2
    max_speed_mps: float | None = 8.0
    selection: Selection = "consensus"
    tie_near_m: float | None = 0.05
    kernel: str = "numba"

    def __post_init__(self) -> None:
        for name in ("n_min", "epipolar_m", "max_reproj_px", "max_speed_mps", "tie_near_m"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"Fuse3DConfig.{name}: expected None or a finite number > 0, got {value!r}")
        if self.method not in _METHODS:
            raise ValueError(f"Fuse3DConfig.method: expected one of {_METHODS}, got {self.method!r}")
        if self.selection not in _SELECTIONS:
            raise ValueError(f"Fuse3DConfig.selection: expected one of {_SELECTIONS}, got {self.selection!r}")
        if self.kernel not in ("numba", "numpy"):
            raise ValueError(f"Fuse3DConfig.kernel: expected 'numba' or 'numpy', got {self.kernel!r}")
        if isinstance(self.min_views, bool) or not isinstance(self.min_views, int | np.integer) or self.min_views < 2:
            raise ValueError(f"Fuse3DConfig.min_views: expected an int >= 2, got {self.min_views!r}")


class Fuse3D:
    """The 3DPM stage: per-camera 2-D blobs of one frame → fused 3-D blobs.

    Use ``stage = Fuse3D().open(cameras, config)``, then ``stage.process(blobs)`` per frame
    in time order, then ``stage.close()``. Single-threaded; holds the previous positions.

    Diagnostics of the last processed frame (C cameras, B blobs):

    last_used : (B, C) bool, the views whose rays made each fused point (all False when held).
    last_mask : (B,) int64, the same as bits: bit c set when camera c's ray was used.
    last_reference : (B,) int64, camera index of the reference ray (-1 when held).
    last_fallback : (B,) bool, the reference was not the most reliable candidate (the
        "fallback" or "consensus" selection rejected it).
    last_jump : (B,) bool, the fused position failed the jump gate (kept nevertheless).
    jumps : int, jump-gate flags since ``open``.
    """

    def __init__(self) -> None:
        self._cameras: tuple[Camera, ...] = ()
        self.config = Fuse3DConfig()
        self._reset_state()

    def _reset_state(self) -> None:
        self._n_blobs: int | None = None
        # (B, 3) m, the last output, which is also each blob's last fused position (a held
        # blob repeats it), and (B,) int64 µs, the time of that fix.
        self._xyz: np.ndarray | None = None
        self._fix_t_us: np.ndarray | None = None
        self.last_used = np.zeros((0, len(self._cameras)), dtype=bool)
        self.last_mask = np.zeros(0, dtype=np.int64)
        self.last_reference = np.zeros(0, dtype=np.int64)
        self.last_fallback = np.zeros(0, dtype=bool)
        self.last_jump = np.zeros(0, dtype=bool)
        self.jumps = 0

    # -- stage contract ---------------------------------------------------------
    def open(self, rig: Rig | Iterable[Camera], config: Fuse3DConfig | None = None) -> "Fuse3D":
        """Take the calibrated cameras (a :class:`~blobmocap.calib.rig.Rig`, or a sequence of
        :class:`Camera` made into one; index c = axis 0 of camera-first arrays) and the
        config. Returns ``self``."""
        if not isinstance(rig, Rig):
            cams = tuple(rig)
            if not cams:
                raise ValueError("Fuse3D.open: expected at least one camera, got none")
            for i, cam in enumerate(cams):
                if not isinstance(cam, Camera):
                    raise ValueError(f"Fuse3D.open: camera {i} expected a Camera, got {type(cam).__name__}")
            rig = Rig(cams)
        cams = rig.cameras
        config = Fuse3DConfig() if config is None else config
        if not isinstance(config, Fuse3DConfig):
            raise ValueError(f"Fuse3D.open: config expected a Fuse3DConfig, got {type(config).__name__}")
        C = len(cams)
        if C > MAX_CAMERAS:
            raise ValueError(f"Fuse3D.open: at most {MAX_CAMERAS} cameras (one bit each of an int64 mask), got {C}")
        self._rig = rig
        self._cameras = cams
        self._names = rig.names
        self.config = config
        # The rig's camera-first arrays, and what process() derives from them, computed
        # once here, so that it does no per-camera work beyond the undistortion.
        a = rig.arrays()
        self._centers = a.centres  # (C, 3) m, world
        self._R = a.R  # (C, 3, 3) cam_from_world
        self._R_T = self._R.transpose(0, 2, 1).copy()
        self._t = a.t[:, None, :]  # (C, 1, 3) m
        self._f_T = a.K[:, :2, :2].transpose(0, 2, 1).copy()  # (C, 2, 2) px, transposed
        self._principal = a.K[:, None, :2, 2]  # (C, 1, 2) px
        self._intrinsics = tuple(zip(a.K, a.dist))  # per camera: K (3, 3), dist (5,)
        # Every subset of >= 2 views as (S, C) membership rows (for "consensus"), up to
        # SUBSET_TABLE_MAX_CAMERAS cameras; None above (the clique search).
        self._subsets = self._subset_pairs = self._subset_npairs = self._subset_size = None
        self._subset_members_mean = self._subset_mean = None
        if config.selection == "consensus" and C <= SUBSET_TABLE_MAX_CAMERAS:
            members = (np.arange(1 << C)[:, None] >> np.arange(C)) & 1 == 1
            self._subsets = members[members.sum(axis=1) >= 2]
            # (C*C, S): 1 where the ordered pair (a, b), a != b, lies in subset s
            pairs = self._subsets[:, :, None] & self._subsets[:, None, :] & ~np.eye(C, dtype=bool)
            self._subset_pairs = pairs.reshape(len(pairs), C * C).T.astype(np.float64)
            self._subset_npairs = pairs.sum(axis=(1, 2))
            self._subset_size = self._subsets.sum(axis=1)
            self._subset_members_mean = self._subsets.T / self._subset_size  # (C, S): off @ this = the mean over s
            self._subset_mean = self._subsets.T / C  # (C, S): R_bc @ this = Σ R over s / C
        self._bits = np.int64(1) << np.arange(C, dtype=np.int64)  # (C,): last_mask = Σ used * bits
        self._kernel = self._open_kernel(config)
        self._reset_state()
        return self

    def _open_kernel(self, config: Fuse3DConfig):
        """stages/_fuse_kernels, loaded (compiled the first time, then from its cache) and
        called once on a tiny input so that the first frame is not slow; None where the
        settings have no kernel (the numpy path runs) or numba is unavailable."""
        fast = config.selection == "consensus" and config.max_reproj_px is None
        if config.kernel != "numba" or not fast:
            return None
        try:
            from blobmocap.stages import _fuse_kernels  # noqa: PLC0415
        except ImportError as exc:  # as Track2D: no numba, the numpy path
            warnings.warn(f"Fuse3D: numba kernel unavailable ({exc}); using the numpy path", RuntimeWarning, stacklevel=3)
            return None
        C = len(self._cameras)
        S = 0 if self._subsets is None else len(self._subsets)
        _fuse_kernels.fuse_consensus(np.zeros((C, 1, 2)), np.zeros((1, C)), np.zeros((1, S)),
                                     self._centers, self._R, 0.05, True, 2, True, 1e-6, 0, np.zeros((1, 3)),
                                     np.zeros(1, np.int64), config.method == "lsq", np.full((1, 3), np.nan), 0.0)
        return _fuse_kernels

    def close(self) -> None:
        """Forget the held positions (a later ``open`` starts afresh)."""
        self._reset_state()

    def process(self, blobs: Sequence[Blobs2D | None], near: np.ndarray | None = None) -> Blobs3D:
        """Fuse one frame.

        blobs : C entries in camera order, each the :class:`Blobs2D` of that camera for the
            same frame, or None for a view with no result (it contributes no rays, as does a
            view whose centroids are NaN or whose reliabilities are 0). At least one entry
            must be present, to give the frame number and time.
        near : (B, 3) m or None, where each point is expected (NaN rows: not known), for
            the consensus' ties (``tie_near_m``).
        Returns :class:`Blobs3D`: ``xyz (B, 3)`` m world, ``views (B,)`` rays used (0 =
        held), ``held (B,)`` True where no point was fused this frame and the previous
        position (NaN if never seen) is repeated, so ``held == (views == 0)``. ``frame``
        and ``t_us`` are those of the first present view.
        """
        uv, R, frame, t_us = self._gather(blobs)  # (C, B, 2) px, (C, B)
        return self._fuse(uv, R, frame, t_us, self._near(near, uv.shape[1]))

    def process_stacked(self, frame: int, t_us: int, uv: np.ndarray, weight: np.ndarray,
                        near: np.ndarray | None = None) -> Blobs3D:
        """``process`` from camera-first arrays (for a caller that holds them stacked: no
        Blobs2D per view to build, the same result).

        uv : (C, B, 2) float64 px, the centroids of every view (NaN = not seen).
        weight : (C, B) float64, what ``process`` reads from each view's Blobs2D: the
            reliability R, or the pixel count where ``config.n_min`` is set (0 = no ray).
        near : as in ``process``.
        """
        C = len(self._cameras)
        if C == 0:
            raise ValueError("Fuse3D.process_stacked: the stage is not open")
        uv = np.asarray(uv, dtype=np.float64)
        R = np.asarray(weight, dtype=np.float64)
        B = self._n_blobs if self._n_blobs is not None else (uv.shape[1] if uv.ndim == 3 else -1)
        if uv.shape != (C, B, 2) or R.shape != (C, B):
            raise ValueError(f"Fuse3D.process_stacked: expected uv ({C}, {B}, 2) and weight ({C}, {B}), "
                             f"got {uv.shape} and {R.shape}")
        if self.config.n_min is not None:
            R = reliability(R, self.config.n_min)
        self._start(B)
        return self._fuse(uv, R, int(frame), int(t_us), self._near(near, B))

    def _near(self, near: np.ndarray | None, B: int) -> np.ndarray | None:
        """``near`` checked: None, or (B, 3) float64 with at least one finite row."""
        if near is None or self.config.tie_near_m is None:
            return None
        near = np.asarray(near, dtype=np.float64)
        if near.shape != (B, 3):
            raise ValueError(f"Fuse3D.process: near expected ({B}, 3), got {near.shape}")
        return near if np.isfinite(near).all(axis=1).any() else None

    def _fuse(self, uv: np.ndarray, R: np.ndarray, frame: int, t_us: int, near: np.ndarray | None) -> Blobs3D:
        """The frame's fusion from uv (C, B, 2) px and R (C, B) (see ``process``)."""
        if self._kernel is not None:
            return self._fuse_numba(uv, R, frame, t_us, near)
        cfg = self.config
        # (Array methods and few temporaries throughout: on 24 rays numpy's per-call
        # overhead is the whole cost.)

        # Candidates (§4.1 a): R > 0 and a finite centroid. NaN R compares False.
        valid = (R > 0) & np.isfinite(uv).all(axis=-1)  # (C, B)
        R_bc = np.where(valid, R, -1.0).T  # (B, C), -1 = not a candidate
        # Rays (§4 "Rays"): undistort (non-candidates at the principal point, NaN after),
        # then d = R^T [x, y, 1] in world.
        uv = np.where(valid[..., None], uv, self._principal)
        xy1 = np.ones(uv.shape[:2] + (3,))
        for c, (K, dist_coeffs) in enumerate(self._intrinsics):
            xy1[c, :, :2] = cv2.undistortPoints(uv[c], K, dist_coeffs, None, None, None, _UNDISTORT_CRITERIA)[:, 0]
        xy1[~valid] = np.nan
        d_world = (xy1 @ self._R).swapaxes(0, 1)  # (B, C, 3); xy1 @ R is R^T d row-wise

        # Epipolar test (§4.1 b) between every pair of views: (B, C, C). NaN rays fail it.
        dist, t, sin2 = pairwise_ray_closest(self._centers, d_world)
        agree = (t > 0) & (t.swapaxes(1, 2) > 0)  # [our choice]: they meet in front of both
        if cfg.epipolar_m is not None:
            agree &= dist <= cfg.epipolar_m

        best = R_bc.argmax(axis=1)  # the most reliable ray (meaningless without candidates)
        if cfg.selection == "consensus" and self._subsets is None:  # many cameras: no table
            ref, selected = self._consensus_cliques(agree, R_bc, d_world, valid, near)
        else:
            tie = self._tie_break(R_bc, d_world, valid, near) if cfg.selection == "consensus" else None
            ref, selected = self._select(agree, R_bc, best, tie)
        xyz = self._integrate(ref, d_world, selected, t, sin2)
        if cfg.max_reproj_px is not None:
            bad = selected & ~self._reprojects(xyz, xy1, cfg.max_reproj_px)
            if bad.any():
                selected &= ~bad
                # The reference may have gone (possible with "lsq"): the most reliable left.
                ref = np.where(selected, R_bc, -1.0).argmax(axis=1)
                xyz = self._integrate(ref, d_world, selected, t, sin2)

        views = selected.sum(axis=1)
        fused = (views >= cfg.min_views) & np.isfinite(xyz).all(axis=1)
        fused_col = fused[:, None]
        self._gate_jumps(xyz, fused, t_us)
        out = np.where(fused_col, xyz, self._xyz)
        self._xyz = out
        self._fix_t_us[fused] = t_us
        self.last_used = selected & fused_col
        self.last_mask = (self.last_used * self._bits).sum(axis=1)
        self.last_reference = np.where(fused, ref, -1)
        self.last_fallback = fused & (ref != best)
        return Blobs3D(frame=frame, t_us=t_us, xyz=out.copy(), views=views * fused, held=~fused)

    def _fuse_numba(self, uv: np.ndarray, R: np.ndarray, frame: int, t_us: int, near: np.ndarray | None) -> Blobs3D:
        """The frame's fusion in stages/_fuse_kernels.fuse_consensus (the numpy path's
        decisions, see there); the undistortion and the subsets' summed R here, with
        OpenCV and numpy as in the numpy path. Views that are no candidate are undistorted
        too (cv2 gives NaN for NaN) and ignored by the kernel."""
        cfg = self.config
        # candidates and their summed R per subset as the numpy path computes them (the
        # same rounding, so that tied sums pick the same subset)
        valid = (R > 0) & np.isfinite(uv).all(axis=-1)  # (C, B)
        R_bc = np.where(valid, R, -1.0).T  # (B, C), -1 = not a candidate
        xy = np.empty(uv.shape)
        for c, (K, dist_coeffs) in enumerate(self._intrinsics):
            xy[c] = cv2.undistortPoints(uv[c], K, dist_coeffs, None, None, None, _UNDISTORT_CRITERIA)[:, 0]
        # (B, S); the tie-break's distances in the kernel; (B, 0) without a table
        subset_sum = np.zeros((R_bc.shape[0], 0)) if self._subset_mean is None else R_bc @ self._subset_mean
        gate = cfg.max_speed_mps is not None
        xyz, views, held, used, ref, fallback, jump, mask = self._kernel.fuse_consensus(
            xy, R_bc, subset_sum, self._centers, self._R,
            0.0 if cfg.epipolar_m is None else cfg.epipolar_m, cfg.epipolar_m is not None, cfg.min_views,
            gate, cfg.max_speed_mps / US_PER_S if gate else 0.0, t_us, self._xyz, self._fix_t_us,
            cfg.method == "lsq",
            np.full((uv.shape[1], 3), np.nan) if near is None else near, 0.0 if near is None else cfg.tie_near_m,
        )  # (self._fix_t_us is updated in place where fused)
        self._xyz = xyz
        self.last_used = used
        self.last_mask = mask
        self.last_reference = ref
        self.last_fallback = fallback
        self.last_jump = jump
        self.jumps += int(jump.sum())
        return Blobs3D(frame=frame, t_us=t_us, xyz=xyz.copy(), views=views, held=held)

    # -- helpers ----------------------------------------------------------------
    def _gather(self, blobs: Sequence[Blobs2D | None]) -> tuple[np.ndarray, np.ndarray, int, int]:
        """Stack the views camera-first: uv (C, B, 2) px, R (C, B); frame and t_us."""
        C = len(self._cameras)
        if C == 0:
            raise ValueError("Fuse3D.process: the stage is not open")
        if isinstance(blobs, Blobs2D) or not isinstance(blobs, Sequence) or len(blobs) != C:
            got = f"{len(blobs)} entries" if isinstance(blobs, Sequence) else type(blobs).__name__
            raise ValueError(f"Fuse3D.process: expected a sequence of {C} Blobs2D or None (one per camera), got {got}")
        first = next((b for b in blobs if b is not None), None)
        if first is None:
            raise ValueError("Fuse3D.process: every view is None; at least one Blobs2D is needed for the frame time")
        frame = first.frame
        B = self._n_blobs if self._n_blobs is not None else np.shape(first.uv)[0]
        from_count = self.config.n_min is not None
        field = "count" if from_count else "reliability"
        for c, b in enumerate(blobs):
            if b is None:
                continue
            if not isinstance(b, Blobs2D):
                raise ValueError(f"Fuse3D.process: view {c} expected Blobs2D or None, got {type(b).__name__}")
            if b.camera != self._names[c]:
                raise ValueError(f"Fuse3D.process: view {c} expected camera {self._names[c]!r}, got {b.camera!r}")
            if b.frame != frame:
                raise ValueError(f"Fuse3D.process: views disagree on the frame: {frame} and {b.frame} ({b.camera})")
            r = getattr(b, field)
            if np.shape(b.uv) != (B, 2) or np.shape(r) != (B,):
                raise ValueError(
                    f"Fuse3D.process: {b.camera} expected uv ({B}, 2) and {field} ({B},), "
                    f"got {np.shape(b.uv)} and {np.shape(r)}"
                )
        absent_uv = np.full((B, 2), np.nan)
        absent_r = np.zeros(B)
        uv = np.array([absent_uv if b is None else b.uv for b in blobs], dtype=np.float64)
        R = np.array([absent_r if b is None else getattr(b, field) for b in blobs], dtype=np.float64)
        if from_count:
            R = reliability(R, self.config.n_min)
        self._start(B)
        return uv, R, int(frame), int(first.t_us)

    def _start(self, B: int) -> None:
        """The first frame fixes the number of blobs B; nothing is held yet."""
        if self._n_blobs is None:
            self._n_blobs = B
            self._xyz = np.full((B, 3), np.nan)
            self._fix_t_us = np.zeros(B, dtype=np.int64)

    def _tie_break(
        self, R_bc: np.ndarray, d_world: np.ndarray, valid: np.ndarray, near: np.ndarray | None
    ) -> np.ndarray:
        """(B, S) in [0, 1): what orders the consistent subsets of one size ("consensus").

        R_bc : (B, C) R, -1 for non-candidates; d_world : (B, C, 3) the rays' directions
        (not unit; NaN for non-candidates), as _fuse has them; valid : (C, B) the
        candidates; near : (B, 3) or None (see ``process``). ΣR/C over the subset; for a
        point with a finite ``near`` row, 0.5 ΣR/C + 0.5 / (1 + m / tie_near_m), m the
        mean distance of the subset's rays from it. (The numpy path's; the kernel
        computes the same per subset.)
        """
        tb = R_bc @ self._subset_mean
        if near is None:
            return tb
        off, known = self._near_offsets(d_world, valid, near)
        mean = off @ self._subset_members_mean  # (B, S) m
        return np.where(known[:, None], 0.5 * tb + 0.5 / (1.0 + mean / self.config.tie_near_m), tb)

    def _near_offsets(self, d_world: np.ndarray, valid: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``off (B, C)`` m, each candidate ray's distance from its point's ``near`` row (0
        for non-candidates and unknown rows: non-members of a consistent set add 0), and
        ``known (B,)``, the finite rows (arguments as :meth:`_tie_break`)."""
        known = np.isfinite(near).all(axis=1)
        w = near[:, None, :] - self._centers  # (B, C, 3)
        with np.errstate(invalid="ignore"):
            along = (w * d_world).sum(axis=2) / np.sqrt((d_world * d_world).sum(axis=2))
            off = np.sqrt(np.maximum((w * w).sum(axis=2) - along * along, 0.0))
        return np.where(valid.T & known[:, None], off, 0.0), known

    def _consensus_cliques(self, agree: np.ndarray, R_bc: np.ndarray, d_world: np.ndarray, valid: np.ndarray,
                           near: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The "consensus" of :meth:`_select` without the subset table (more than
        SUBSET_TABLE_MAX_CAMERAS cameras): per blob the best maximal clique of the
        agreement graph (:func:`_consensus_pick`, the kernel's consensus_pick in Python),
        each clique's ΣR and mean offset summed in camera order. Arguments as
        :meth:`_select` and :meth:`_tie_break`; returns ``ref (B,)`` and ``selected (B, C)``."""
        B, C = R_bc.shape
        cand = R_bc > 0
        # the agreement graph: candidates whose rays agree both ways (a subset is
        # consistent when every ordered pair of it agrees)
        both = agree & agree.swapaxes(1, 2) & cand[:, :, None] & cand[:, None, :]
        both[:, np.arange(C), np.arange(C)] = False
        adj = (both * (np.uint64(1) << np.arange(C, dtype=np.uint64))).sum(axis=2, dtype=np.uint64).tolist()
        off = known = None
        if near is not None:
            off, known = self._near_offsets(d_world, valid, near)
            off = off.tolist()
        r = R_bc.tolist()
        selected = np.zeros((B, C), dtype=bool)
        for b in range(B):
            has_near = known is not None and bool(known[b])
            pick, _ = _consensus_pick(adj[b], r[b], off[b] if has_near else None, self.config.tie_near_m or 0.0)
            selected[b] = [(pick >> c) & 1 == 1 for c in range(C)]
        ref = np.where(selected, R_bc, -1.0).argmax(axis=1)
        return ref, selected

    def _select(self, agree: np.ndarray, R_bc: np.ndarray, best: np.ndarray,
                tie: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """View selection of §4.1 (b) per blob.

        agree : (B, C, C) bool, the pairs of candidate rays that pass the epipolar test
            (symmetric, diagonal False). R_bc : (B, C) R, -1 for non-candidates.
        best : (B,) the most reliable candidate. tie : (B, S) the consensus' tie-break
            (:meth:`_tie_break`; None: ΣR/C).
        Returns ``ref (B,)`` camera index of the reference ray and ``selected (B, C)`` bool
        (all False where nothing agrees).
        """
        B, C = R_bc.shape
        rows = np.arange(B)
        mode = self.config.selection
        if mode == "consensus":
            # A subset is consistent when all its ordered pairs agree; its score is its size,
            # then its summed R (size + ΣR/C orders so because ΣR/C < 1). Members of a
            # consistent subset are candidates, so their R > 0.
            ok = agree.reshape(B, C * C) @ self._subset_pairs == self._subset_npairs  # (B, S)
            tie = R_bc @ self._subset_mean if tie is None else tie
            score = np.where(ok, self._subset_size + tie, -1.0)
            pick = score.argmax(axis=1)
            selected = self._subsets[pick] & (score[rows, pick] > 0)[:, None]
            ref = np.where(selected, R_bc, -1.0).argmax(axis=1)
            return ref, selected
        ref = best
        has_partner = agree[rows, best].any(axis=1)
        if mode == "fallback":
            # n + R orders by partners first, then R, because 0 <= R < 1
            n_partners = agree.sum(axis=2)
            score = np.where(n_partners > 0, n_partners + R_bc, -1.0)
            alt = score.argmax(axis=1)
            use_alt = ~has_partner & (score[rows, alt] > 0)
            ref = np.where(use_alt, alt, best)
            has_partner |= use_alt
        selected = agree[rows, ref] & has_partner[:, None]
        selected[rows, ref] |= has_partner
        return ref, selected

    def _integrate(
        self, ref: np.ndarray, d_world: np.ndarray, selected: np.ndarray, t: np.ndarray, sin2: np.ndarray
    ) -> np.ndarray:
        """(B, 3) m: the selected rays of each blob integrated (NaN where they fix no point).

        ref (B,), d_world (B, C, 3), selected (B, C) bool; t, sin2 (B, C, C) from
        :func:`pairwise_ray_closest`.

        "eq4" reuses the pairwise results: for unit d1, d1ᵀ M_j d1 = sin²θ_1j and
        d1ᵀ M_j (O1 - O_j) = -sin²θ_1j t_1j, with t_1j the parameter of ray 1's point
        closest to ray j, so eq. 4 is the sin²-weighted mean of the t_1j:
        t1 = Σ_j sin²θ_1j t_1j / Σ_j sin²θ_1j (tests check it against
        :func:`closest_point_on_ray`).
        """
        rows = np.arange(selected.shape[0])
        if self.config.method == "lsq":
            return least_squares_point(self._centers, d_world, selected)
        others = selected.copy()
        others[rows, ref] = False  # t_11 is NaN; its term is 0 anyway
        s_ref = np.where(others, sin2[rows, ref], 0.0)  # (B, C); NaN for absent views
        t_ref = np.where(others, t[rows, ref], 0.0)  # selected pairs have finite t
        with np.errstate(invalid="ignore", divide="ignore"):
            t1 = (s_ref * t_ref).sum(axis=1) / s_ref.sum(axis=1)  # 0 / 0 = NaN: no point
        return self._centers[ref] + t1[:, None] * d_world[rows, ref]

    def _reprojects(self, xyz: np.ndarray, xy1: np.ndarray, max_px: float) -> np.ndarray:
        """(B, C) bool: the point ``xyz (B, 3)`` lies in front of camera c and projects within
        ``max_px`` of the observed normalised coordinates ``xy1 (C, B, 3)`` (error in px of
        that camera's K, in the undistorted image)."""
        x_cam = xyz @ self._R_T + self._t  # (C, B, 3)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = x_cam[..., :2] / x_cam[..., 2:] - xy1[..., :2]
        err_px = np.sqrt(((err @ self._f_T) ** 2).sum(axis=-1))
        return ((x_cam[..., 2] > 0) & (err_px <= max_px)).T  # NaN compares False

    def _gate_jumps(self, xyz: np.ndarray, fused: np.ndarray, t_us: int) -> None:
        """Set ``last_jump``: fused blobs that moved faster than ``max_speed_mps`` since
        their last fix. A non-increasing time skips the gate (no speed to speak of)."""
        if self.config.max_speed_mps is None:
            jump = np.zeros(fused.shape, dtype=bool)
        else:
            reach = (t_us - self._fix_t_us) * (self.config.max_speed_mps / US_PER_S)  # (B,) m
            step2 = ((xyz - self._xyz) ** 2).sum(axis=1)  # NaN where never fixed or not fused
            jump = fused & (step2 > reach * reach) & (reach > 0)  # NaN compares False
        self.last_jump = jump
        self.jumps += int(jump.sum())


def _consensus_pick(adj: list[int], r: list[float], off: list[float] | None, tie_scale: float) -> tuple[int, float]:
    """``_fuse_kernels.consensus_pick`` without a subset table, in Python (the numpy path
    above SUBSET_TABLE_MAX_CAMERAS cameras; see there for why the best consistent subset
    is the best maximal clique): ``(pick, score)``, the bitmask of the consistent subset
    of >= 2 views of the highest score, the smallest bitmask of equals, and its score
    (0 and -inf where no two views agree).

    adj : C ints, bit e of ``adj[a]`` set where views a != e are candidates and agree both
        ways; r : C floats, R (> 0 for candidates); off : C floats, each ray's distance
        from ``near``, or None (ΣR/C alone); tie_scale : m, Fuse3DConfig.tie_near_m.
    The score: size + ΣR/C, or size + 0.5 ΣR/C + 0.5 / (1 + mean off / tie_scale), ΣR and
    Σoff summed in camera order (the kernel's arithmetic, so the two paths agree bit for
    bit). Bron–Kerbosch with Tomita's pivot, an explicit stack, and the kernel's cut of
    branches that cannot reach the largest clique found where every fractional part is
    below 1.
    """
    C = len(adj)
    pick, pick_score, pick_size = 0, -math.inf, 0
    root = 0
    r_sum = 0.0
    for a in range(C):
        if adj[a]:
            root |= 1 << a
            r_sum += r[a]
    if not root:
        return pick, pick_score
    bound = r_sum / C
    if off is not None:
        bound = 0.5 * bound + 0.5
    prune = bound < 1.0 - 1e-9  # then a clique of k views scores below k + 1

    def pivot(P: int, X: int) -> int:
        best, best_n = 0, -1
        for a in range(C):
            if (P | X) >> a & 1:
                n = (P & adj[a]).bit_count()
                if n > best_n:
                    best, best_n = a, n
        return best

    def score_of(m: int, size: int) -> float:
        total = 0.0
        for a in range(C):
            if m >> a & 1:
                total += r[a]
        frac = total / C
        if off is None:
            return size + frac
        total = 0.0
        for a in range(C):
            if m >> a & 1:
                total += off[a]
        return size + (0.5 * frac + 0.5 / (1.0 + (total / size) / tie_scale))

    # frames [R, P, X, Q, |R|]: the clique so far, the views that extend it, those already
    # tried, the views of P still to branch on (P less the pivot's neighbours)
    stack = [[0, root, 0, root & ~adj[pivot(root, 0)], 0]]
    while stack:
        frame = stack[-1]
        q = frame[3]
        if not q:
            stack.pop()
            continue
        bit = q & -q
        v = bit.bit_length() - 1
        R_, P, X, _, n = frame
        frame[1], frame[2], frame[3] = P & ~bit, X | bit, q & ~bit
        nR, nP, nX, size = R_ | bit, P & adj[v], X & adj[v], n + 1
        if not nP:
            if not nX and size >= 2 and not (prune and size < pick_size):  # a maximal clique
                score = score_of(nR, size)
                if score > pick_score or (score == pick_score and nR < pick):
                    pick, pick_score, pick_size = nR, score, size
            continue
        if prune and size + nP.bit_count() < pick_size:
            continue
        stack.append([nR, nP, nX, nP & ~adj[pivot(nP, nX)], size])
    if not pick_score > 0:
        return 0, pick_score
    return pick, pick_score
