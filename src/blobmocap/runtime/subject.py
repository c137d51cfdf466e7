"""``blobmocap subject SESSION``: the subject measured from the session's start (issue 14,
deliverable 2), written to SESSION/subject.toml for ``process`` and ``live``.

A perception pass (the offline graph's tracking, association and fusion, with
session.toml's height or the default one's prior) over the first ``seconds``; then
:func:`blobmocap.body.subject.find_calibration_pose` and
:func:`~blobmocap.body.subject.measure_subject` on the fused blobs and cuffs.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from blobmocap.conventions import time_us
from blobmocap.io.summary import RunSummary

__all__ = ["SECONDS", "SubjectResult", "perceive", "subject_session"]

#: Seconds of the session's start perceived: a calibration pose is recorded first.
SECONDS = 10.0


@dataclass(frozen=True)
class SubjectResult:
    path: Path
    measured: dict  # {quantity: body.subject.Measured}
    pose: dict  # {"kind", "start_s", "stop_s"}
    frames: int
    warnings: list


def perceive(inputs, n_frames: int, settings, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The fused blobs (F, 6, 3) and cuff hints (F, 4, 3) m of the first ``n_frames``
    (NaN where not seen or held), perceived with the prior of ``height_m``."""
    from blobmocap.body.model import BodyDims  # noqa: PLC0415
    from blobmocap.io.video import iter_frames  # noqa: PLC0415
    from blobmocap.runtime.graph import StageGraph, cuff_hints  # noqa: PLC0415
    from blobmocap.runtime.offline import _next_images  # noqa: PLC0415

    rig = inputs.rig
    graph = StageGraph().open(rig, inputs.lut, inputs.backgrounds, BodyDims.from_height(height_m, ratios="mocap"),
                              height_m, settings)
    scratch = RunSummary(echo=False)
    xyz, hints = np.full((n_frames, 6, 3), np.nan), np.full((n_frames, 4, 3), np.nan)
    try:
        iters = [iter_frames(p) for p in inputs.videos]
        for f in range(n_frames):
            per = graph.perceive(f, int(time_us(f, settings.fps)), _next_images(rig, iters, f, scratch))
            b3 = per.blobs3d
            xyz[f] = np.where((b3.views > 0)[:, None], b3.xyz, np.nan)
            hints[f] = cuff_hints(per.cuffs3d)
    finally:
        graph.close()
    return xyz, hints


def subject_session(root: Path, seconds: float = SECONDS, internal_width: int = 320) -> SubjectResult:
    """Measure the subject over the first ``seconds`` of session ``root``; write
    ``root/subject.toml``."""
    from blobmocap.body.subject import find_calibration_pose, measure_subject  # noqa: PLC0415
    from blobmocap.errors import InputError  # noqa: PLC0415
    from blobmocap.io.inputs import load_inputs  # noqa: PLC0415
    from blobmocap.io.subject_file import write_subject  # noqa: PLC0415
    from blobmocap.runtime.graph import GraphSettings  # noqa: PLC0415

    root = Path(root)
    summary = RunSummary(echo=False)
    inputs = load_inputs(root, summary, internal_width, warn_height=False)
    fps = inputs.info.fps
    n = min(inputs.n_frames, max(1, round(seconds * fps)))
    settings = GraphSettings(fps=fps, internal_width=internal_width)
    xyz, hints = perceive(inputs, n, settings, inputs.height_m)
    pose = find_calibration_pose(xyz, fps)
    measured = measure_subject(xyz, hints, fps, pose)
    if "stature_m" not in measured:
        raise InputError(root, f"the head blob was seen too seldom in the first {n / fps:.1f} s to measure the subject")
    warnings = list(summary.warnings)
    if pose is None:
        warnings.append(f"no calibration pose (arms out, still for 1 s) in the first {n / fps:.1f} s: "
                        "only the stature is measured")
        where = {"kind": "none"}
    else:
        where = {"kind": pose.kind, "start_s": pose.start / fps, "stop_s": pose.stop / fps}
    path = write_subject(root, measured, where)
    return SubjectResult(path, measured, where, n, warnings)


def subject_for_run(height_m: float, doc: dict | None) -> tuple:
    """What a run (``process``, ``live``) takes from subject.toml (``doc``, as
    :func:`blobmocap.io.subject_file.read_subject` reads it; None: none).

    Returns (dims, pose_overrides, used): the BodyDims to open the graph with (the
    stature's prior with the file's thigh, shank, upper arm and forearm), the PoseConfig
    settings it fixes as GraphSettings.pose pairs (the arms: ``arm_half_span_m`` and no
    reach fit; the legs: their length is not fitted to the shanks, ``fit_shank_legs``
    False), and {quantity: entry} of what was used."""
    import dataclasses  # noqa: PLC0415

    from blobmocap.body.model import BodyDims  # noqa: PLC0415
    from blobmocap.io.subject_file import USED  # noqa: PLC0415

    dims = BodyDims.from_height(height_m, ratios="mocap")
    if not doc:
        return dims, (), {}
    used = {k: doc[k] for k in USED if k in doc}
    dims = dataclasses.replace(dims, **{USED[k]: v["value"] for k, v in used.items()})
    overrides: tuple = ()
    if "half_span_m" in doc:
        used["half_span_m"] = doc["half_span_m"]
        overrides = (("fit_reach", False), ("arm_half_span_m", doc["half_span_m"]["value"]))
    elif "upper_arm_m" in used or "forearm_m" in used:
        overrides = (("fit_reach", False),)
    if "thigh_m" in used or "shank_m" in used:
        overrides += (("fit_shank_legs", False),)
    return dims, overrides, used
