"""The offline runner: every frame of a session folder through the stages, in order.

This is the only place that knows about files, progress bars and the order of stages;
the stages themselves are pure (ARCHITECTURE.md). Offline mode is deterministic: every
frame is processed, none dropped.

    videos ─► Track2D (one per camera) ─► Associate ─► Fuse3D (blobs) ─┐
                                                  └─► Fuse3D (cuffs) ─┴► PoseStage

blobs3d.csv records per blob the number of rays used (``<blob>_views``) and which
cameras gave them (``<blob>_viewmask``: bit c set for camera c of calibration.toml).

Offline runs take two passes: perception (tracking, association, fusion) over every
frame, writing blobs2d / blobs3d / cuffs3d, and on every ``SLICE_EVERY``-th frame the
shirt's width at shoulder level in each view (stages/shoulder_slice.py, slices.csv) and
the trunk's axis from the shirt's silhouette (stages/trunk_axis.py, trunk_axis.csv); then
the IK, with the subject's proportions measured from the whole session
(``PoseStage.calibrate``, the shoulders' breadth from those widths, the head's changing
lean against that axis), writing joints, pose,
BVH and TRC. Between the two, frames that a side check of the association found with a
pair's left and right swapped (``Associated.relabel``) are exchanged back, and the three
perception files written again (``_PassOne``). The live runtime will do it in one pass
(the stage estimates over its first frames), as ``FramePipeline.process`` does.

Outputs (``SESSION/output/``) are written incrementally, one flushed row per frame, so a
killed run keeps what it finished (the perception files as decided live, before any
relabel); motion.c3d and summary.json are written at the end.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOB_LABELS, BLOBS, DOFS, JOINTS, time_us, xyz_columns
from blobmocap.errors import InputError
from blobmocap.types import Blobs2D, Blobs3D


#: Shoulder-level slices (stages/shoulder_slice.py) are measured on every this-many-th frame.
SLICE_EVERY = 3


@dataclass(frozen=True)
class ProcessConfig:
    overlay: bool = False
    progress: bool = True
    max_frames: int | None = None
    internal_width: int = 320
    use_cuffs: bool = True
    #: the stages' kernel setting (FramePipeline.open): "numba", or "numpy" for the references
    kernel: str = "numba"


@dataclass
class RunSummary:
    frames: int = 0
    cameras: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    #: the subject the IK fitted: its link lengths and offsets (m, BodyDims; the BVH's
    #: skeleton) and where the shoulders' breadth came from ("slices", "reach" or "prior")
    subject: dict = field(default_factory=dict)

    def warn(self, text: str) -> None:
        self.warnings.append(text)
        print(f"blobmocap: warning: {text}", file=sys.stderr)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n


def _open_videos(paths, rig):
    from blobmocap.io.video import find_video, iter_frames, count_frames  # noqa: PLC0415

    sources = []
    counts = []
    for cam in rig:
        p = find_video(paths.videos, cam.name)
        if p is None:
            raise InputError(paths.videos, f"no video for camera {cam.name} (expected {cam.name}.mp4 or {cam.name}/*.png)")
        n = count_frames(p)
        if n == 0:
            raise InputError(p, "camera has no frames")
        first = next(iter(iter_frames(p)))
        if first is None or first.shape[:2] != tuple(cam.size):
            got = "unreadable" if first is None else f"{first.shape[1]}x{first.shape[0]}"
            raise InputError(p, f"frame size {got} disagrees with the calibration ({cam.size.width}x{cam.size.height})")
        sources.append(p)
        counts.append(n)
    if len(set(counts)) > 1:
        detail = ", ".join(f"{c.name}: {n}" for c, n in zip(rig, counts))
        raise InputError(paths.videos, f"cameras have different frame counts ({detail})")
    return sources, counts[0]


def _colour_lut(paths, summary: RunSummary):
    from blobmocap.colour import (  # noqa: PLC0415
        build_lut,
        learn_colour_model,
        load_colour_model,
        load_patches,
        save_colour_model,
        separability_report,
    )

    if paths.colors_model.exists():
        model = load_colour_model(paths.colors_model)
    else:
        patches = load_patches(paths.colors)
        model = learn_colour_model(patches)
        save_colour_model(model, paths.colors_model)
        report, _ = separability_report(model, patches)
        for line in report.splitlines():
            if line.lower().startswith("warning"):
                summary.warn(line)
    missing = [c for c in ("skin", "shirt", "socks") if c not in model.classes]
    if missing:
        raise InputError(paths.colors_model, f"colour model lacks class(es) {', '.join(missing)}")
    return build_lut(model)


@dataclass(frozen=True)
class FrameResult:
    views: list  # Tracked2D per camera
    blobs2d: list  # associated Blobs2D per camera
    blobs3d: Blobs3D
    cuffs3d: Blobs3D
    pose: object  # types.Pose
    flags: tuple[str, ...]
    view_mask: np.ndarray  # (B,) int64: bit c set when camera c's ray made the blob


class FramePipeline:
    """The stages of one frame-set, wired together (used offline and by the benchmarks).

    Single-threaded and deterministic; the live and Ray runners will run the same stage
    objects concurrently.
    """

    def open(self, rig, lut, backgrounds, dims, height_m: float, internal_width: int = 320,
             kernel: str = "numba") -> "FramePipeline":
        """kernel : "numba" (default) or "numpy", the ``kernel`` setting of every stage that
        has one (Track2D, Associate, Fuse3D): "numpy" runs their reference paths (the same
        results, slower; bench/process_speed.py --kernel compares the two)."""
        from blobmocap.stages.associate import Associate, AssociateConfig, SplitMergedFeet  # noqa: PLC0415
        from blobmocap.stages.fuse3d import Fuse3D, Fuse3DConfig  # noqa: PLC0415
        from blobmocap.stages.pose import PoseConfig, PoseStage  # noqa: PLC0415
        from blobmocap.stages.track2d import Track2D, Track2DConfig  # noqa: PLC0415

        self.rig = rig
        tcfg = Track2DConfig(internal_width=internal_width, kernel=kernel)
        self.trackers = [Track2D().open(c.name, c.size, lut, backgrounds[c.name], tcfg) for c in rig]
        self.height_m = height_m
        self.associate = Associate().open(list(rig), height_m=height_m, config=AssociateConfig(kernel=kernel))
        self.fuse_labels = Fuse3D().open(list(rig), Fuse3DConfig(kernel=kernel))  # torso and head, as the views label them
        # the six blobs and the four cuff points, each the least-squares point of its rays
        # (the seed's eq. 4 puts the point on the most reliable ray, i.e. the view with
        # the most pixels; for a cuff that is often the view whose ring also caught the
        # other leg's trousers: bench/accuracy.py pooled MPJPE 6.12 cm with eq. 4, 5.58 lsq)
        self.fuse_blobs = Fuse3D().open(list(rig), Fuse3DConfig(kernel=kernel, method="lsq"))
        # Camera.project's arithmetic without its per-call checks, for the priors (see
        # _priors): per camera R, its third row, t and its third value, K and dist.
        self._proj = [(c.R.T, c.R[2], c.t, c.t[2], c.K, c.dist) for c in rig]
        # the torso blob is the visible shirt's centroid: let the stage find where it sits
        # blobs and cuffs measured in images: the shirt centroid, cuffs up the limbs, the
        # subject's proportions measured from the session (see PoseConfig.for_images)
        self.pose = PoseStage().open(dims, PoseConfig.for_images())
        self.prev: Blobs3D | None = None
        self.prev2: Blobs3D | None = None
        self.prev_cuffs: Blobs3D | None = None  # the fused cuff points, as prev / prev2
        self.prev2_cuffs: Blobs3D | None = None
        self.split_feet = SplitMergedFeet(height_m)  # the outputs: a foot lost in a merge with the other
        return self

    def close(self) -> None:
        for st in (*self.trackers, self.associate, self.fuse_labels, self.fuse_blobs, self.pose):
            st.close()

    def _prediction(self) -> np.ndarray | None:
        """Blobs expected this frame: last fused position + velocity (NaN where unseen)."""
        return _predict(self.prev, self.prev2)

    def _near(self, pred: np.ndarray | None) -> np.ndarray | None:
        """(B + 4, 3) where the fusion's ties go (Fuse3D ``near``): the hands' and the
        wrist cuffs' predictions, NaN for the rest.

        With four cameras two disjoint pairs of views can each agree: one hand before the
        other on the line of sight in two views makes one skin region there (and one
        sleeve ring), whose two rays meet 30 cm off both hands. The consensus took that
        pair on its larger regions (Bandai wave-both-hands at ``--seed 2``: the left hand
        7 cm off on average). The hands' ties go to the pair nearer where they are
        expected. Not the feet: at crossing steps a foot's prediction carries it into the
        other foot's views (CMU 131_02 at ``--seed 3``, swaps 8.8 -> 20.8 % with every
        blob's last position).
        """
        nb = len(BLOBS)
        cuffs = _predict(self.prev_cuffs, self.prev2_cuffs)
        if pred is None and cuffs is None:
            return None
        near = np.full((nb + 4, 3), np.nan)
        if pred is not None:
            near[_HANDS] = pred[_HANDS]
        if cuffs is not None:
            near[nb : nb + 2] = cuffs[:2]  # track2d.CUFFS: left_wrist, right_wrist first
        return near

    def _priors(self, pred: np.ndarray | None) -> list:
        """The predicted blobs ``pred (B, 3)`` in every view (None without a prediction):
        ``Camera.project`` per camera, the same operations without its argument checks
        and its copies (``pred`` is a finite-or-NaN (B, 3) float64 array here)."""
        if pred is None:
            return [None] * len(self._proj)
        zero = np.zeros(3)
        priors = []
        for R_T, R_z, t, t_z, K, dist in self._proj:
            out = np.full((pred.shape[0], 2), np.nan)
            z = pred @ R_z + t_z
            ok = np.isfinite(z) & (z > 1e-9)
            if ok.any():
                uv, _ = cv2.projectPoints((pred[ok] @ R_T + t)[:, None, :], zero, zero, K, dist)
                out[ok] = uv.reshape(-1, 2)
            priors.append(out)
        return priors

    def perceive(self, frame: int, t_us: int, images: list) -> "Perceived":
        """Everything before the IK: 2-D tracking, association, 3-D fusion."""
        from blobmocap.geometry.rays import reliability  # noqa: PLC0415
        from blobmocap.stages.associate import clear_of_head, merge_lost_hand  # noqa: PLC0415

        pred = self._prediction()
        priors = self._priors(pred)
        views = [tr.process(frame, t_us, img, pr) for tr, img, pr in zip(self.trackers, images, priors)]
        flags: list[str] = [fl for v in views for fl in v.blobs.flags]
        # the torso and the head as the views label them: the association needs the torso
        # (its reach test), clear_of_head the head. (The fusions take camera-first arrays:
        # what Fuse3D.process would stack from Blobs2D.)
        labelled = self.fuse_labels.process_stacked(
            frame, t_us, np.array([v.blobs.uv[:2] for v in views]), np.array([v.blobs.reliability[:2] for v in views])
        )
        assoc = self.associate.process(views, labelled.xyz[0], pred)
        flags.extend(assoc.flags)
        # skin at the head that is not a hand (the neck, a part of the face) is not
        # taken for a hidden hand (the head as the views label it: torso, head order)
        assoc, at_head = clear_of_head(assoc, labelled.xyz[1], self.prev, self.height_m)
        flags.extend(at_head)
        # one fusion for the six blobs and the four cuff points (10 points per view), from
        # the association's camera-first arrays (a view without blobs, None, has NaN / 0
        # rows there: no rays, as in Fuse3D.process)
        nb = len(BLOBS)
        uv = np.concatenate([assoc.uv, assoc.cuffs_uv], axis=1)
        weight = np.concatenate([assoc.reliability, reliability(assoc.cuffs_count, 2)], axis=1)
        fused = self.fuse_blobs.process_stacked(frame, t_us, uv, weight, self._near(pred))
        b3 = Blobs3D(frame, t_us, fused.xyz[:nb], fused.views[:nb], fused.held[:nb])
        cuffs = Blobs3D(frame, t_us, fused.xyz[nb:], fused.views[nb:], fused.held[nb:])
        self.prev2, self.prev = self.prev, b3  # the predictions follow the fusion's own state
        self.prev2_cuffs, self.prev_cuffs = self.prev_cuffs, cuffs
        b3, merged = merge_lost_hand(b3, self.height_m)  # the outputs: a hand held inside the other
        flags.extend(merged)
        b3, merged = self.split_feet.process(b3)
        flags.extend(merged)
        mask = self.fuse_blobs.last_mask[:nb]  # bit c: camera c's ray was used
        return Perceived(views, assoc.blobs, b3, cuffs, tuple(flags), mask, assoc.relabel)

    @staticmethod
    def hints_of(cuffs: Blobs3D) -> np.ndarray:
        """(4, 3) wrist/ankle hints for the IK: fused cuff points, NaN where held."""
        return np.where(cuffs.held[:, None], np.nan, cuffs.xyz)

    def process(self, frame: int, t_us: int, images: list, use_cuffs: bool = True) -> FrameResult:
        """One frame-set, online (the IK estimates the subject over the first frames)."""
        per = self.perceive(frame, t_us, images)
        pose = self.pose.process(per.blobs3d, self.hints_of(per.cuffs3d) if use_cuffs else None)
        return FrameResult(per.views, per.blobs2d, per.blobs3d, per.cuffs3d, pose, per.flags + tuple(pose.flags), per.view_mask)


@dataclass(frozen=True)
class Perceived:
    views: list
    blobs2d: list
    blobs3d: Blobs3D
    cuffs3d: Blobs3D
    flags: tuple[str, ...]
    view_mask: np.ndarray
    #: Associated.relabel: (pair, n) for a pair a side check swapped on this frame, whose
    #: labels were already wrong on the n frames before
    relabel: tuple[tuple[str, int], ...] = ()


_HANDS = [BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]]


def _predict(prev: Blobs3D | None, prev2: Blobs3D | None) -> np.ndarray | None:
    """Points expected this frame from the last two fused frames: the last position plus
    the velocity where both were fused, the last position where only it was, NaN where it
    was held; None before the first frame."""
    if prev is None:
        return None
    xyz = prev.xyz.copy()
    if prev2 is not None:
        vel = prev.xyz - prev2.xyz
        xyz = np.where(np.isfinite(vel) & (prev2.views[:, None] > 0), xyz + vel, xyz)
    xyz[prev.views == 0] = np.nan
    return xyz


def _exchanged(a: np.ndarray, i: int, j: int) -> np.ndarray:
    """A copy of ``a`` with rows (or entries) i and j exchanged."""
    out = a.copy()
    out[[i, j]] = a[[j, i]]
    return out


class _PassOne:
    """What the perception pass keeps of every frame, and its three CSV files.

    Rows are written as frames come (a kill leaves every frame processed so far). A side
    check of the association can find, frames later, that a pair's labels had been
    swapped for a while (Associated.relabel); :meth:`relabel` exchanges the pair on those
    frames here, and :meth:`rewrite` writes the files again at the end of the pass, so
    that blobs2d/blobs3d/cuffs3d.csv and the pose pass see the same, corrected, labels.
    """

    def __init__(self, out: Path, fps: float) -> None:
        from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
        from blobmocap.stages.track2d import CUFFS  # noqa: PLC0415

        self.out, self.fps = out, fps
        self._columns = {
            "blobs2d.csv": ["frame", "camera", *[f"{b}_{k}" for b in BLOBS for k in ("u", "v", "count", "R")]],
            "blobs3d.csv": ["frame", "time_s", *xyz_columns(BLOBS), *[f"{b}_views" for b in BLOBS],
                            *[f"{b}_viewmask" for b in BLOBS]],
            "cuffs3d.csv": ["frame", "time_s", *xyz_columns(CUFFS), *[f"{c}_views" for c in CUFFS]],
        }
        self._writers = {name: CsvWriter(out / name, cols) for name, cols in self._columns.items()}
        self.b3: list[Blobs3D] = []
        self.cuffs: list[Blobs3D] = []
        self.masks: list[np.ndarray] = []
        self.blobs2d: list[list] = []
        self.relabelled: list[tuple[str, int, int]] = []  # (pair, first frame, last frame)

    def add(self, per: "Perceived") -> None:
        self.b3.append(per.blobs3d)
        self.cuffs.append(per.cuffs3d)
        self.masks.append(per.view_mask)
        self.blobs2d.append(list(per.blobs2d))
        self._write(len(self.b3) - 1, self._writers)

    def _write(self, f: int, writers) -> None:
        t = f / self.fps
        for bl in self.blobs2d[f]:
            writers["blobs2d.csv"].write([f, bl.camera, *np.column_stack([bl.uv, bl.count, bl.reliability]).ravel()])
        b3, cuffs = self.b3[f], self.cuffs[f]
        writers["blobs3d.csv"].write([f, t, *b3.xyz.ravel(), *b3.views.tolist(), *self.masks[f].tolist()])
        writers["cuffs3d.csv"].write([f, t, *cuffs.xyz.ravel(), *cuffs.views.tolist()])

    def relabel(self, pair: str, first: int, stop: int) -> None:
        """Exchange ``pair``'s left and right on frames first .. stop - 1."""
        from blobmocap.stages.associate import PAIR_ROWS  # noqa: PLC0415

        (i, j), (ci, cj) = PAIR_ROWS[pair]
        for f in range(max(first, 0), stop):
            b, c = self.b3[f], self.cuffs[f]
            self.b3[f] = Blobs3D(b.frame, b.t_us, _exchanged(b.xyz, i, j), _exchanged(b.views, i, j),
                                 _exchanged(b.held, i, j))
            self.cuffs[f] = Blobs3D(c.frame, c.t_us, _exchanged(c.xyz, ci, cj), _exchanged(c.views, ci, cj),
                                    _exchanged(c.held, ci, cj))
            self.masks[f] = _exchanged(self.masks[f], i, j)
            self.blobs2d[f] = [
                Blobs2D(v.frame, v.t_us, v.camera, _exchanged(v.uv, i, j), _exchanged(v.count, i, j),
                        _exchanged(v.reliability, i, j), v.flags)
                for v in self.blobs2d[f]
            ]
        if stop > first:
            self.relabelled.append((pair, max(first, 0), stop - 1))

    def close(self) -> None:
        for w in self._writers.values():
            w.close()

    def rewrite(self) -> None:
        """Write the three files again from the kept (relabelled) frames, each to a
        temporary file first and then in its place (a kill leaves the old file whole)."""
        import os  # noqa: PLC0415

        from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415

        self.close()
        tmp = {name: CsvWriter(self.out / f".{name}.tmp", cols) for name, cols in self._columns.items()}
        try:
            for f in range(len(self.b3)):
                self._write(f, tmp)
        finally:
            for w in tmp.values():
                w.close()
        for name in self._columns:
            os.replace(self.out / f".{name}.tmp", self.out / name)


def _next_images(rig, iters, f: int, summary: "RunSummary") -> list:
    """The next image of every camera (None where a frame is missing or corrupt)."""
    images = []
    for c, it in zip(rig, iters):
        img = next(it, None)
        if img is None:
            summary.count(f"no_frame:{c.name}")
            if summary.counts[f"no_frame:{c.name}"] == 1:
                summary.warn(f"{c.name}: frame {f} missing or corrupt; the view is skipped where it has no frame")
        images.append(img)
    return images


def _rows(b: Blobs2D, rows: slice) -> Blobs2D:
    """The same view's Blobs2D for a subset of its points."""
    return Blobs2D(b.frame, b.t_us, b.camera, b.uv[rows], b.count[rows], b.reliability[rows], b.flags)


def load_pipeline_inputs(root: Path, summary: "RunSummary", internal_width: int = 320):
    """Read a session's calibration, info, colour LUT and background models."""
    from blobmocap.background import load_backgrounds  # noqa: PLC0415
    from blobmocap.calib.rig import load_rig  # noqa: PLC0415
    from blobmocap.io.session import read_session_info, session_paths  # noqa: PLC0415
    from blobmocap.types import ImageSize  # noqa: PLC0415

    paths = session_paths(root)
    if not paths.calibration.exists():
        raise InputError(paths.calibration, "calibration file not found")
    rig = load_rig(paths.calibration)
    info = read_session_info(paths.root)
    sources, n_frames = _open_videos(paths, rig)
    lut = _colour_lut(paths, summary)
    if not paths.background.is_dir():
        raise InputError(paths.background, "background folder not found (one empty-room image per camera)")
    c0 = rig[0]
    size = ImageSize(round(c0.size.height * internal_width / c0.size.width), internal_width)
    backgrounds = load_backgrounds(paths.background, list(rig.names), size=size)
    return paths, rig, info, sources, n_frames, lut, backgrounds


def process_session(root: Path, cfg: ProcessConfig = ProcessConfig()) -> RunSummary:
    """Run the method on every frame of session ``root``; write ``root/output/``."""
    from tqdm import tqdm  # noqa: PLC0415

    from blobmocap.body.bvh_write import BvhWriter  # noqa: PLC0415
    from blobmocap.body.model import BodyDims  # noqa: PLC0415
    from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
    from blobmocap.io.exports import TrcWriter, write_c3d  # noqa: PLC0415
    from blobmocap.io.video import VideoWriter, iter_frames  # noqa: PLC0415
    from blobmocap.stages.shoulder_slice import shoulder_slice  # noqa: PLC0415
    from blobmocap.stages.trunk_axis import trunk_axis  # noqa: PLC0415

    t_start = time.perf_counter()
    summary = RunSummary()
    paths, rig, info, sources, n_frames, lut, backgrounds = load_pipeline_inputs(root, summary, cfg.internal_width)
    summary.cameras = list(rig.names)
    if cfg.max_frames is not None:
        n_frames = min(n_frames, cfg.max_frames)
    if info.height_m is not None:
        height = info.height_m
    else:
        height = 1.70
        summary.warn(f"{paths.root / 'session.toml'}: no subject height; assuming 1.70 m")
    dims = BodyDims.from_height(height, ratios="mocap")
    pipe = FramePipeline().open(rig, lut, backgrounds, dims, height, cfg.internal_width, cfg.kernel)

    out = paths.output
    out.mkdir(parents=True, exist_ok=True)
    fps = info.fps
    perception = _PassOne(out, fps)
    wj = CsvWriter(out / "joints3d.csv", ["frame", "time_s", *xyz_columns(JOINTS)])
    wp = CsvWriter(out / "pose.csv", ["frame", "time_s", *DOFS], precision=6)
    ws = CsvWriter(out / "slices.csv", ["frame", "camera", "ex", "ey", "width_m", "z_m"])
    wa = CsvWriter(out / "trunk_axis.csv", ["frame", "ax", "ay", "az"], precision=6)
    bvh = None  # opened after the first pass: its offsets are the subject measured there
    trc = TrcWriter(out / "motion.trc", JOINTS, fps)
    if cfg.overlay:
        (out / "overlay").mkdir(exist_ok=True)
    overlays = [VideoWriter(out / "overlay" / f"{c.name}.mp4", fps) for c in rig] if cfg.overlay else []
    all_joints = []
    kept_rects, kept_slices, kept_axes = [], [], []
    no_slice, no_axis = np.full((len(rig), 4), np.nan), np.full(3, np.nan)
    cams = list(rig)
    try:
        # Pass 1: perception. Every frame's 2-D and 3-D blobs are written as they come.
        iters = [iter_frames(p) for p in sources]
        for f in tqdm(range(n_frames), desc="track", unit="frame", disable=not cfg.progress, file=sys.stderr):
            t_us = int(time_us(f, fps))
            images = _next_images(rig, iters, f, summary)
            per = pipe.perceive(f, t_us, images)
            for fl in per.flags:
                summary.count(fl.split(":")[0])
            b3 = per.blobs3d
            if np.all(b3.views == 0):
                summary.count("frames_without_3d")
            perception.add(per)
            for pair, n in per.relabel:
                # offline, the frames a side check found wrong are corrected too
                perception.relabel(pair, f - n, f)
            # the shirt's width at shoulder level, for the shoulders' breadth, and the
            # trunk's axis from the shirt's silhouette, which tells the head's own lean
            # from the trunk's (every SLICE_EVERY-th frame is plenty for statistics over
            # the session)
            sl, ax = no_slice, no_axis
            if f % SLICE_EVERY == 0:
                sl = shoulder_slice(images, cams, lut, b3.xyz[BLOB_INDEX["head"]], b3.xyz[BLOB_INDEX["torso"]], height)
                for c, row in zip(cams, sl):
                    if np.isfinite(row[2]):
                        ws.write([f, c.name, *row])
                ax = trunk_axis(images, cams, lut, [v.rect for v in per.views])
                if np.all(np.isfinite(ax)):
                    wa.write([f, *ax])
            kept_slices.append(sl)
            kept_axes.append(ax)
            if overlays:
                kept_rects.append([v.rect for v in per.views])
            summary.frames = f + 1
        if perception.relabelled:
            perception.rewrite()
            for pair, first, last in perception.relabelled:
                summary.count(f"relabelled:{pair}", last - first + 1)
                summary.warn(f"frames {first}-{last}: {pair} relabelled left/right (the labelling found them swapped)")
        kept_b3 = perception.b3
        kept_hints = [pipe.hints_of(c) if cfg.use_cuffs else np.full((4, 3), np.nan) for c in perception.cuffs]
        kept_blobs2d = perception.blobs2d
        # The subject's proportions, measured over the whole session (METHOD.md §5.2 asks
        # for lengths from a height or from the data; offline we can use all of it).
        if kept_b3:
            est = pipe.pose.calibrate(
                np.stack([b.xyz for b in kept_b3]),
                np.stack(kept_hints) if cfg.use_cuffs else None,
                np.stack(kept_slices),
                trunk_axes=np.stack(kept_axes),
            )
            shoulders = "slices" if est.shoulder_half_width_m is not None else ("reach" if est.frames else "prior")
            summary.subject = {"dims_m": {k: round(v, 4) for k, v in dataclasses.asdict(est.dims).items()},
                               "shoulders_from": shoulders, "frames": est.frames}
        # Pass 2: the IK on every frame, and the exports. The BVH's skeleton is the one the
        # IK fits with (the session's measured proportions, not the height's prior), so
        # that a BVH reader puts the joints where joints3d.csv has them.
        bvh = BvhWriter(out / "motion.bvh", pipe.pose.dims, fps)
        iters = [iter_frames(p) for p in sources] if overlays else None
        for f, b3 in enumerate(tqdm(kept_b3, desc="fit", unit="frame", disable=not cfg.progress, file=sys.stderr)):
            pose = pipe.pose.process(b3, kept_hints[f] if cfg.use_cuffs else None)
            for fl in pose.flags:
                summary.count(fl.split(":")[0])
            t = f / fps
            wj.write([f, t, *pose.joints.ravel()])
            wp.write([f, t, *pose.dofs])
            bvh.write_frame(pose.dofs)
            trc.write(pose.joints)
            all_joints.append(pose.joints)
            if overlays:
                images = [next(it, None) for it in iters]
                for c, img, rect, bl, ow in zip(rig, images, kept_rects[f], kept_blobs2d[f], overlays):
                    if img is not None:
                        pic = draw_overlay(img, rect, bl, c.project(pose.joints))
                        ow.write(pic)
                        if f == n_frames // 2:
                            cv2.imwrite(str(out / "overlay" / f"{c.name}.png"), pic)
    finally:
        perception.close()
        for w in (wj, wp, ws, wa):
            w.close()
        if bvh is not None:
            bvh.close()
        trc.close()
        for ow in overlays:
            ow.close()
        pipe.close()
        if all_joints:
            write_c3d(out / "motion.c3d", JOINTS, np.array(all_joints), fps)
        summary.seconds = time.perf_counter() - t_start
        (out / "summary.json").write_text(json.dumps(summary.__dict__, indent=2))
    return summary


_COLOURS = {
    "torso": (255, 255, 255),
    "head": (0, 0, 255),
    "left_hand": (0, 255, 0),
    "right_hand": (255, 0, 0),
    "left_foot": (0, 255, 255),
    "right_foot": (255, 0, 255),
}


def draw_overlay(image: np.ndarray, rect, blobs: Blobs2D, joints_uv: np.ndarray | None = None) -> np.ndarray:
    """A picture like the seed's Fig. 2: crosses on the blobs labelled T, H, LH, RH, LF, RF,
    the foreground rectangle, and the fitted skeleton (thin lines) when given."""
    from blobmocap.body.model import PARTS  # noqa: PLC0415

    pic = image.copy()
    if rect is not None:
        x0, y0, x1, y1 = rect
        cv2.rectangle(pic, (x0, y0), (x1, y1), (200, 200, 200), 1)
    if joints_uv is not None:
        for _, _, a, b in PARTS:
            pa, pb = joints_uv[JOINTS.index(a)], joints_uv[JOINTS.index(b)]
            if np.all(np.isfinite(pa)) and np.all(np.isfinite(pb)):
                cv2.line(pic, tuple(int(x) for x in pa), tuple(int(x) for x in pb), (0, 200, 255), 1, cv2.LINE_AA)
    for i, name in enumerate(BLOBS):
        u, v = blobs.uv[i]
        if np.isfinite(u):
            col = _COLOURS[name]
            cv2.drawMarker(pic, (int(round(u)), int(round(v))), col, cv2.MARKER_CROSS, 14, 2)
            cv2.putText(pic, BLOB_LABELS[name], (int(u) + 6, int(v) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
    return pic
