"""The offline runner: every frame of a session folder through the stage graph, in order.

The graph (runtime/graph.py) is the same one the live runner drives; this runner owns
the files, the progress bars and the two passes. Offline mode is deterministic: every
frame is processed, none dropped, each view tracked with the expectation of the frame
before.

blobs3d.csv records per blob the number of rays used (``<blob>_views``) and which
cameras gave them (``<blob>_viewmask``: bit c set for camera c of calibration.toml).

Offline runs take two passes: perception (tracking, association, fusion, blob rules)
over every frame, writing blobs2d / blobs3d / cuffs3d, and every ``SLICE_EVERY_S`` seconds
the shirt's width at shoulder level in each view (stages/shoulder_slice.py,
slices.csv) and the trunk's axis from the shirt's silhouette (stages/trunk_axis.py,
trunk_axis.csv); then the IK, with the subject's proportions measured from the whole
session (``PoseStage.calibrate``, the shoulders' breadth from those widths, the head's
changing lean against that axis), writing joints, pose, BVH and TRC. Between the two,
frames that a side check of the association found with a pair's left and right swapped
(``Perceived.relabel``) are exchanged back, and the three perception files written again
(io/outputs.py). The live runner does it in one pass (the pose stage estimates over its
first frames), as ``StageGraph.process`` does.

Outputs (``SESSION/output/``) are written incrementally, one flushed row per frame, so a
killed run keeps what it finished (the perception files as decided live, before any
relabel); motion.c3d and summary.json are written at the end.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from blobmocap.conventions import BLOB_INDEX, time_us
from blobmocap.io.inputs import load_inputs, load_pipeline_inputs  # noqa: F401  (benches import it here)
from blobmocap.io.overlay import draw_overlay
from blobmocap.io.summary import RunSummary
from blobmocap.runtime.checks import warn_session
from blobmocap.runtime.graph import GraphSettings, StageGraph, cuff_hints
from blobmocap.runtime.session_labels import LABEL_EVENTS, continuity_relabels, side_check_relabels
from blobmocap.types import Blobs3D, Perceived  # noqa: F401  (Perceived re-exported)

__all__ = ["MEASURED", "SLICE_EVERY_S", "ProcessConfig", "RunSummary", "StageGraph", "load_pipeline_inputs",
           "measured_subject", "process_session", "draw_overlay"]

#: Shoulder-level slices (stages/shoulder_slice.py) and the trunk's axis are measured this
#: often, s (every 3rd frame at 30 fps).
SLICE_EVERY_S = 0.1

#: How far up the shank its direction is measured from the ankle cuff (stages/shank_axis.py),
#: as a fraction of the shank: the trousers' tube below the knee's bulge.
SHANK_FOLLOW = 0.6

#: Without a height in session.toml, the stature is measured from the head blob over the
#: session's first STATURE_PASS_S seconds (a perception pre-pass with the default height).
STATURE_PASS_S = 3.0


@dataclass(frozen=True)
class ProcessConfig:
    overlay: bool = False
    progress: bool = True
    max_frames: int | None = None
    internal_width: int = 320
    use_cuffs: bool = True
    #: the stages' kernel setting (GraphSettings.kernel): "numba", or "numpy" for the references
    kernel: str = "numba"
    #: the One-Euro filter on the 3-D blobs and the pose (GraphSettings.smooth)
    smooth: bool = False


def _next_images(rig, iters, f: int, summary: RunSummary) -> list:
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


def _head_heights(inputs, n_frames: int, settings: GraphSettings) -> np.ndarray:
    """The fused head blob's z (m; NaN where no ray saw it) over the first ``n_frames``,
    from a perception pass with the default height's prior (the pre-pass of a session
    without a height)."""
    from blobmocap.body.model import BodyDims  # noqa: PLC0415
    from blobmocap.io.inputs import DEFAULT_HEIGHT_M  # noqa: PLC0415
    from blobmocap.io.video import iter_frames  # noqa: PLC0415

    rig, head = inputs.rig, BLOB_INDEX["head"]
    graph = StageGraph().open(rig, inputs.lut, inputs.backgrounds, BodyDims.from_height(DEFAULT_HEIGHT_M, ratios="mocap"),
                              DEFAULT_HEIGHT_M, settings)
    scratch = RunSummary(echo=False)  # the main pass counts and warns about missing frames
    z = np.full(n_frames, np.nan)
    try:
        iters = [iter_frames(p) for p in inputs.videos]
        for f in range(n_frames):
            b3 = graph.perceive(f, int(time_us(f, settings.fps)), _next_images(rig, iters, f, scratch)).blobs3d
            if b3.views[head] > 0:
                z[f] = b3.xyz[head, 2]
    finally:
        graph.close()
    return z


def _subject_height(inputs, n_frames: int, settings: GraphSettings, summary: RunSummary,
                    subject: dict | None = None) -> float:
    """The stature the run uses: session.toml's, or subject.toml's (``subject``, measured by
    ``blobmocap subject``), or else measured from the head blob (body/stature.py) over the
    first STATURE_PASS_S seconds. The measurement costs a perception pass over those
    frames (~3 s of processing at the offline rate)."""
    from blobmocap.body.stature import estimate_stature  # noqa: PLC0415

    if inputs.info.height_m is not None:
        summary.subject.update({"stature_m": round(float(inputs.height_m), 4), "stature_from": "session.toml"})
        return inputs.height_m
    if subject and "stature_m" in subject:
        st = subject["stature_m"]
        summary.subject.update({"stature_m": round(st["value"], 4), "stature_from": "subject.toml",
                                "stature_spread_m": round(st["spread"], 4)})
        return st["value"]
    toml = inputs.paths.root / "session.toml"
    n = min(n_frames, max(1, round(STATURE_PASS_S * settings.fps)))
    est = estimate_stature(_head_heights(inputs, n, settings)) if n_frames > 0 else None
    if est is None:
        summary.warn(f"{toml}: no subject height, and the head blob was seen too seldom to measure it; "
                     f"assuming {inputs.height_m:.2f} m")
        summary.subject.update({"stature_m": round(float(inputs.height_m), 4), "stature_from": "default"})
        return inputs.height_m
    clamped = " (clamped to the plausible range)" if est.clamped else ""
    summary.warn(f"{toml}: no subject height; measured {est.stature_m:.2f} m from the head blob over "
                 f"{est.frames} frames{clamped}")
    summary.subject.update({"stature_m": round(est.stature_m, 4), "stature_from": "head blob",
                            "stature_spread_m": round(est.spread_m, 4), "stature_frames": est.frames})
    return est.stature_m


#: What ``summary.json``'s ``subject.measured`` lists, and how each is measured (the
#: others are the stature's prior ratios).
MEASURED = {
    "upper_arm": "wrists' reach", "forearm": "wrists' reach", "shoulder_height": "wrists' reach",
    "shoulder_half_width": "shoulder slices or the wrists' reach", "torso_below_neck_m": "head-torso blob distance",
    "foot_blob_m": "foot blob - ankle cuff", "arm_hint_offset_m": "hand blob - wrist cuff",
    "head_lean_rad": "head - torso blob lean",
    "thigh": "shanks in the trousers", "shank": "shanks in the trousers",
    "neck_height": "shanks in the trousers (the hips' height)",
    "hand_blob_m": "the hands' skin beyond their blobs",
}
#: what only the shanks' fit and the hands' reach measure: reported only where they ran
#: (a spread above 0)
_FROM_SHANKS = ("thigh", "shank", "neck_height", "hand_blob_m")


def measured_subject(est) -> dict:
    """summary.json's ``subject.measured``: per quantity the pose stage measures from the
    session (a :class:`~blobmocap.stages.pose.SubjectEstimate`), its value (m, rad for
    the lean), its spread (the jackknife standard error over stretches of the session,
    ``SubjectEstimate.spread``) and what it is measured from."""
    dims, spread = dataclasses.asdict(est.dims), est.spread or {}
    values = {**dims, "torso_below_neck_m": est.torso_below_neck_m, "foot_blob_m": est.foot_blob_m,
              "hand_blob_m": est.hand_blob_m,
              "arm_hint_offset_m": est.arm_hint_offset_m, "head_lean_rad": est.head_lean_rad}
    out = {}
    for name, source in MEASURED.items():
        v = values.get(name)
        if v is None:
            continue
        sd = spread.get(name)
        if name in _FROM_SHANKS and not sd:
            continue  # the prior's: too few shanks measured (or none: no ankle cuffs)
        out[name] = {"value": round(float(v), 4), "spread": None if sd is None or not np.isfinite(sd) else round(sd, 4),
                     "from": source}
    return out


def file_measured(used: dict, est) -> dict:
    """summary.json's ``subject.measured`` entries for what subject.toml gave (``used``,
    from runtime/subject.py's ``subject_for_run``): value, spread and ``from``
    "subject.toml: ..."; with its half span, the arms as the span less the breadth."""
    from blobmocap.io.subject_file import USED  # noqa: PLC0415

    out = {}
    for key, entry in used.items():
        name = USED.get(key, key)
        value = getattr(est.dims, name) if name in USED.values() else entry["value"]
        out[name] = {"value": round(float(value), 4), "spread": round(entry["spread"], 4),
                     "from": f"subject.toml: {entry['from']}"}
    if "half_span_m" in used:
        for name in ("upper_arm", "forearm"):
            out[name] = {"value": round(float(getattr(est.dims, name)), 4), "spread": round(used["half_span_m"]["spread"], 4),
                         "from": "subject.toml's half span less the shoulders' half breadth"}
    return out


#: Rounds of the session's label checks, each on the headings of the labels before it
LABEL_ROUNDS = 3


#: hand_reach.csv's columns
HAND_REACH_COLUMNS = ("frame", "hand", "reach_m")


def _shank_rows(f: int, shanks: np.ndarray) -> list:
    """shank_axis.csv's rows of frame ``f`` (its measured legs)."""
    return [[f, ("left_leg", "right_leg")[leg], *row] for leg, row in enumerate(shanks) if np.isfinite(row[0])]


def _reach_rows(f: int, reach: np.ndarray) -> list:
    """hand_reach.csv's rows of frame ``f`` (its measured hands)."""
    return [[f, ("left_hand", "right_hand")[k], r] for k, r in enumerate(reach) if np.isfinite(r)]


def _rewrite_limb_files(out: Path, shanks: list, reach: list) -> None:
    """shank_axis.csv and hand_reach.csv again from the kept (relabelled) rows, each to a
    temporary file first and then in its place (a kill leaves the old file whole)."""
    import os  # noqa: PLC0415

    from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
    from blobmocap.stages.shank_axis import SHANK_COLUMNS  # noqa: PLC0415

    with CsvWriter(out / ".shank_axis.csv.tmp", list(SHANK_COLUMNS), precision=6) as w:
        for f, rows in enumerate(shanks):
            for row in _shank_rows(f, rows):
                w.write(row)
    with CsvWriter(out / ".hand_reach.csv.tmp", list(HAND_REACH_COLUMNS)) as w:
        for f, rows in enumerate(reach):
            for row in _reach_rows(f, rows):
                w.write(row)
    os.replace(out / ".shank_axis.csv.tmp", out / "shank_axis.csv")
    os.replace(out / ".hand_reach.csv.tmp", out / "hand_reach.csv")


def process_session(root: Path, cfg: ProcessConfig = ProcessConfig()) -> RunSummary:
    """Run the method on every frame of session ``root``; write ``root/output/``."""
    from tqdm import tqdm  # noqa: PLC0415

    from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
    from blobmocap.io.subject_file import read_subject  # noqa: PLC0415
    from blobmocap.io.outputs import PerceptionWriter, PoseWriter  # noqa: PLC0415
    from blobmocap.io.video import VideoWriter, iter_frames  # noqa: PLC0415
    from blobmocap.stages.limb_gaps import fill_limbs  # noqa: PLC0415
    from blobmocap.stages.hand_reach import hand_reach  # noqa: PLC0415
    from blobmocap.stages.shank_axis import SHANK_COLUMNS, shank_axis  # noqa: PLC0415
    from blobmocap.stages.shoulder_slice import shoulder_slice  # noqa: PLC0415
    from blobmocap.stages.trunk_axis import trunk_axis  # noqa: PLC0415
    from blobmocap.runtime.subject import subject_for_run  # noqa: PLC0415

    t_start = time.perf_counter()
    summary = RunSummary()
    inputs = load_inputs(root, summary, cfg.internal_width, warn_height=False)
    paths, rig, info, sources, n_frames, lut = inputs.paths, inputs.rig, inputs.info, inputs.videos, inputs.n_frames, inputs.lut
    summary.cameras = list(rig.names)
    if cfg.max_frames is not None:
        n_frames = min(n_frames, cfg.max_frames)
    fps = info.fps
    settings = GraphSettings(fps=fps, internal_width=cfg.internal_width, kernel=cfg.kernel, use_cuffs=cfg.use_cuffs,
                             smooth=cfg.smooth)
    subject = read_subject(root)  # SESSION/subject.toml (blobmocap subject); a bad one fails here
    height = _subject_height(inputs, n_frames, settings, summary, subject)
    dims, overrides, from_file = subject_for_run(height, subject)
    settings = dataclasses.replace(settings, pose=overrides)
    graph = StageGraph().open(rig, lut, inputs.backgrounds, dims, height, settings)

    out = paths.output
    out.mkdir(parents=True, exist_ok=True)
    perception = PerceptionWriter(out, fps)
    ws = CsvWriter(out / "slices.csv", ["frame", "camera", "ex", "ey", "width_m", "z_m"])
    wa = CsvWriter(out / "trunk_axis.csv", ["frame", "ax", "ay", "az"], precision=6)
    wk = CsvWriter(out / "shank_axis.csv", list(SHANK_COLUMNS), precision=6)
    wh = CsvWriter(out / "hand_reach.csv", list(HAND_REACH_COLUMNS))
    # the BVH is opened after the first pass: its offsets are the subject measured there
    poses = PoseWriter(out, fps)
    if cfg.overlay:
        (out / "overlay").mkdir(exist_ok=True)
    overlays = [VideoWriter(out / "overlay" / f"{c.name}.mp4", fps) for c in rig] if cfg.overlay else []
    kept_rects, kept_slices, kept_axes, kept_shanks, kept_reach = [], [], [], [], []
    label_events: dict[str, set] = {"hands": set(), "feet": set()}

    def exchange(pair: str, first: int, stop: int) -> None:
        """Relabel ``pair`` on frames first .. stop - 1: the perception's rows and the
        per-leg / per-hand measurements of those frames."""
        perception.relabel(pair, first, stop)
        kept = kept_shanks if pair == "feet" else kept_reach
        for k in range(max(first, 0), min(stop, len(kept))):
            kept[k] = kept[k][::-1].copy()
    shank_guess = np.full((2, 3), np.nan)  # the previous frame's shanks: where to search
    shank_length = SHANK_FOLLOW * graph.pose.dims.shank
    no_slice, no_axis = np.full((len(rig), 4), np.nan), np.full(3, np.nan)
    cams = list(rig)
    slice_every = max(1, round(SLICE_EVERY_S * fps))
    try:
        # Pass 1: perception. Every frame's 2-D and 3-D blobs are written as they come.
        iters = [iter_frames(p) for p in sources]
        for f in tqdm(range(n_frames), desc="track", unit="frame", disable=not cfg.progress, file=sys.stderr):
            t_us = int(time_us(f, fps))
            images = _next_images(rig, iters, f, summary)
            per = graph.perceive(f, t_us, images)
            for fl in per.flags:
                summary.count(fl.split(":")[0])
                kind, _, what = fl.partition(":")
                if kind in LABEL_EVENTS and what in label_events:
                    label_events[what].add(f)
            b3 = per.blobs3d
            if np.all(b3.views == 0):
                summary.count("frames_without_3d")
            perception.add(per)
            for pair, n in per.relabel:
                # offline, the frames a side check found wrong are corrected too
                exchange(pair, f - n, f)
            # the shirt's width at shoulder level, for the shoulders' breadth, and the
            # trunk's axis from the shirt's silhouette, which tells the head's own lean
            # from the trunk's (every SLICE_EVERY_S is plenty for statistics over
            # the session)
            sl, ax = no_slice, no_axis
            if f % slice_every == 0:
                sl = shoulder_slice(images, cams, lut, b3.xyz[BLOB_INDEX["head"]], b3.xyz[BLOB_INDEX["torso"]], height)
                for c, row in zip(cams, sl):
                    if np.isfinite(row[2]):
                        ws.write([f, c.name, *row])
                ax = trunk_axis(images, cams, lut, [v.rect for v in per.views])
                if np.all(np.isfinite(ax)):
                    wa.write([f, *ax])
            kept_slices.append(sl)
            kept_axes.append(ax)
            # the shanks from the trousers above the ankle cuffs: the knees' evidence
            hints = cuff_hints(per.cuffs3d) if cfg.use_cuffs else np.full((4, 3), np.nan)
            shanks = shank_axis(images, cams, lut, hints[2:4], shank_guess, shank_length)
            for row in _shank_rows(f, shanks):
                wk.write(row)
            shank_guess = np.where(np.isfinite(shanks[:, :3]), shanks[:, :3], shank_guess)
            kept_shanks.append(shanks)
            # how far each hand's skin reaches beyond its blob: where the blob sits on the
            # hand (a statistic over the session, so on the slices' frames)
            reach = np.full(2, np.nan)
            if f % slice_every == 0:
                hands = b3.xyz[[BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]]]
                reach = hand_reach(images, cams, lut, hands, hints[0:2])
                for row in _reach_rows(f, reach):
                    wh.write(row)
            kept_reach.append(reach)
            if overlays:
                kept_rects.append([v.rect for v in per.views])
            summary.frames = f + 1
        # blobs never found, the facing never measured, a given stature the head contradicts,
        # hands or feet lost before a background that dims to their colour
        warn_session(summary, graph.head.checks, paths.root / "session.toml", info.height_m, inputs.backgrounds, lut)
        pose_stage = graph.pose

        def calibrate(b3s=None):
            # The subject's proportions, measured over the whole session (METHOD.md §5.2
            # asks for lengths from a height or from the data; offline we can use all of it).
            hints = [cuff_hints(c) if cfg.use_cuffs else np.full((4, 3), np.nan) for c in perception.cuffs]
            est = pose_stage.calibrate(
                np.stack([b.xyz for b in (perception.b3 if b3s is None else b3s)]),
                np.stack(hints) if cfg.use_cuffs else None,
                np.stack(kept_slices),
                trunk_axes=np.stack(kept_axes),
                shanks=np.stack(kept_shanks),
                hand_reach=np.stack(kept_reach),
            )
            return est, hints

        if perception.b3:
            est, kept_hints = calibrate()
            for _ in range(LABEL_ROUNDS):
                # the session's side check, by the pose stage's headings over the session:
                # a pair labelled the wrong way round for a whole stretch
                wrong = side_check_relabels(perception.b3, pose_stage.headings, label_events, height)
                for pair, first, stop in wrong:
                    exchange(pair, first, stop)
                # then the labels that keep each pair's path continuous and the hands on
                # their sides (short swaps a ghost or a merge left)
                jumps = continuity_relabels(perception.b3, pose_stage.headings, height, fps)
                for pair, first, stop in jumps:
                    exchange(pair, first, stop)
                if not (wrong or jumps):
                    break
                # the feet's labels feed the headings: calibrated again, and looked at again
                est, kept_hints = calibrate()
        if perception.relabelled:
            perception.rewrite()
            _rewrite_limb_files(out, kept_shanks, kept_reach)
            for pair, first, last in perception.relabelled:
                summary.count(f"relabelled:{pair}", last - first + 1)
                summary.warn(f"frames {first}-{last}: {pair} relabelled left/right (the labelling found them swapped)")
        kept_b3 = perception.b3
        kept_blobs2d = perception.blobs2d
        if kept_b3:
            # the hands and feet across the frames no view saw them: the hands' ghosts
            # dropped, gaps carried in a straight line (stages/limb_gaps.py), for the pose
            # stage only
            filled, gap_counts = fill_limbs(np.stack([b.xyz for b in kept_b3]), np.stack([b.views for b in kept_b3]),
                                            fps, height)
            if gap_counts:
                kept_b3 = [Blobs3D(b.frame, b.t_us, x, b.views, b.held) for b, x in zip(kept_b3, filled, strict=True)]
                for name, n in gap_counts.items():
                    summary.count(name, n)
                est, kept_hints = calibrate(kept_b3)
        if kept_b3:
            shoulders = "slices" if est.shoulder_half_width_m is not None else ("reach" if est.frames else "prior")
            measured = measured_subject(est)
            if dict(overrides).get("fit_reach") is False:
                measured.pop("shoulder_height", None)  # the reach fit, off: the prior's
            summary.subject |= {"dims_m": {k: round(v, 4) for k, v in dataclasses.asdict(est.dims).items()},
                               "shoulders_from": shoulders, "frames": est.frames,
                               "measured": measured | file_measured(from_file, est)}
        # Pass 2: the IK on every frame, and the exports. The BVH's skeleton is the one the
        # IK fits with (the session's measured proportions, not the height's prior), so
        # that a BVH reader puts the joints where joints3d.csv has them.
        poses.open_bvh(pose_stage.dims)
        smooth = graph.head.smooth
        iters = [iter_frames(p) for p in sources] if overlays else None
        for f, b3 in enumerate(tqdm(kept_b3, desc="fit", unit="frame", disable=not cfg.progress, file=sys.stderr)):
            pose = pose_stage.process(b3, kept_hints[f] if cfg.use_cuffs else None)
            if smooth is not None:
                pose = smooth.smooth_pose(pose)
            for fl in pose.flags:
                summary.count(fl.split(":")[0])
            poses.write(f, pose)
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
        for w in (ws, wa, wk, wh):
            w.close()
        poses.close()
        for ow in overlays:
            ow.close()
        graph.close()
        summary.seconds = time.perf_counter() - t_start
        summary.write(out / "summary.json")
    return summary
