"""Re-run only the pose stage (IK) on processed sessions: seconds per try instead of minutes.

For each session folder (made by ``bench/accuracy.py --work DIR`` or by ``blobmocap synth``
+ ``blobmocap process``), the pose stage is fed, frame by frame, what the pipeline fed it,
read back from ``output/blobs3d.csv`` (the six fused blobs, held ones included) and
``output/cuffs3d.csv`` (the cuff hints), and its joints are
compared with ``truth/joints3d.csv``: MPJPE over the 12 limb joints and per-joint medians
(each column: the mean of the left and right medians, the worse in brackets), per
session and pooled over all frames. With the runner's own settings (the defaults) it
reproduces ``output/joints3d.csv`` (the same joints to 1e-9 m on the twelve clips of
``bench/accuracy.py`` and ``--held-out``), so its MPJPE is ``bench/accuracy.py``'s.

The runner gives the stage the hands with their ghosts dropped and the hands' and feet's
gaps filled (``stages/limb_gaps.py``; ``--hold-hands``: both as fused, held or placed by
the blob rules where no view saw them), and a
cuff as NaN where its fusion held it (no rays this frame): a row
of ``cuffs3d.csv`` whose ``<cuff>_views`` is 0 (in files written before that column, a
row repeating the previous frame's exactly, which a fused point never does).

``--truth-blobs`` replaces the perception by the truth: blobs = ``blob_centres`` of the
true joints (plus ``--noise-cm`` of Gaussian noise per coordinate), hints = the true
wrists/ankles moved ``--hint-offset-cm`` up the forearm/shank (``--no-hints`` for none):
the IK's own floor.

Settings: ``--config images`` (default, ``PoseConfig.for_images()``) or ``plain``
(``PoseConfig(estimate_torso_blob=True)``, the runner's before), then ``--set NAME=VALUE``
overrides; ``--dims``: the dimensions the stage is opened with, ``mocap`` (default,
``BodyDims.from_height(H, ratios="mocap")``; ``--loso``: the ratios of the other
skeletons only, for a subject the ratios were not derived from), ``drillis`` (the
runner's before) or ``joints`` (``BodyDims.from_joints(truth)``, an oracle);
``--estimate``: ``session`` (default, ``PoseStage.calibrate`` first, the offline runner's
two passes), ``online`` (the stage estimates over its first frames) or ``none``. With
``session``, the shoulder-level slices the runner wrote (``output/slices.csv``) are passed
to ``calibrate`` as the runner passes them, and so are the shirt's axes
(``output/trunk_axis.csv``) (``--no-slices``: neither; the ``--steps`` rows
before step 7, and the online, leave-one-out and oracle rows, go without them).

``--steps`` prints the table of what each step bought (each row adds one thing):

    .venv/bin/python bench/accuracy.py --work /tmp/acc --reuse --seconds 8   # renders + process
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --steps
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/                    # the new settings
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --config plain --dims drillis --estimate none  # the old
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --truth-blobs --noise-cm 1 --hint-offset-cm 3
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --set hint_gate_m=0.03 --show-dims --per-joint

Measured at commit 44d4ff8 (pooled; MPJPE and medians in cm, mean of left and right; the 4
clips of bench/accuracy.py, 8 s, seed 0, 693 frames; held out: the 8 clips of
``bench/accuracy.py --held-out``, 1483 frames, processed by the same commit):

    step                                                 accuracy clips       held out
                                                         MPJPE wrist elbow   MPJPE wrist elbow
    0 shipped: Drillis ratios, cuffs as the joints        7.08  3.23 11.35     8.38  2.59 12.95
    1 + ratios of real mocap skeletons                    6.20  3.61  5.84     6.91  2.93  5.84
    2 + cuff offset, blob distances from the session      5.60  2.74  5.93     6.06  2.37  5.57
    3 + cuff gate 4 cm                                    5.59  2.72  5.93     6.03  2.36  5.56
    4 + body axis from the measured head lean             5.20  2.72  6.99     5.00  2.47  5.87
    5 + shoulders, arm length from the wrists' reach      4.78  2.20  5.50     4.75  1.57  5.41
    6 + arm swivel 1/4 to the cuff's                      4.70  2.20  4.85     4.66  1.57  4.94
    7 + shoulders' breadth from shoulder-level slices     4.55  2.19  4.64     4.29  1.62  4.76
    8 + a swinging foot's toe cue counts less             4.55  2.25  4.61     4.11  1.62  4.78
    9 + arm links 2 % beyond the reach                    4.51  2.13  4.54     4.06  1.47  4.14
    10 + heading smoothed over time                       4.39  2.11  4.37     3.92  1.44  4.11
    11 + other leg's cuff dropped, hidden cuff's foot kept 4.37  2.12  4.40     3.92  1.44  4.10
    12 + torso on the smoothed head direction (for_images) 4.31  2.08  4.44     3.90  1.44  4.12

(``--steps`` prints all columns, ankles, knees, shoulders and hips too.) Decisions were made
on the accuracy clips and checked on the held-out ones, except step 8, found on a
held-out clip (the Bandai dataset-1 walk). Some columns get worse at a step: 1 the
wrists, ankles and hips (the shorter, real-skeleton limbs meet goals still placed as if
the cuffs were the joints), 4 the elbows (the corrected trunk moves the prior shoulders;
step 5 refits them).

Exit code 0, or 2 on bad arguments / unreadable sessions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from blobmocap.body.blobs import blob_centres
from blobmocap.body.model import BodyDims
from blobmocap.conventions import BLOBS, JOINT_INDEX, JOINTS, LIMBS, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.io.session import read_session_info
from blobmocap.metrics import joint_errors, mpjpe, summarise_joint_errors
from blobmocap.stages import pose as pose_mod
from blobmocap.stages.limb_gaps import fill_limbs
from blobmocap.stages.pose import PoseConfig, PoseStage

CUFFS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")
#: Columns of the short table: (label, joints whose medians are averaged; worst also shown).
GROUPS = (
    ("wrist", ("left_wrist", "right_wrist")),
    ("ankle", ("left_ankle", "right_ankle")),
    ("elbow", ("left_elbow", "right_elbow")),
    ("knee", ("left_knee", "right_knee")),
    ("shoulder", ("left_shoulder", "right_shoulder")),
    ("hip", ("left_hip", "right_hip")),
)


# ------------------------------------------------------------------------- reading
def _points(path: Path, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, dict[str, int], np.ndarray]:
    """(frames (N,), xyz (N, len(names), 3), column index, raw data) of a CSV."""
    header, data = read_csv(path)
    col = {c: i for i, c in enumerate(header)}
    xyz = np.full((len(data), len(names), 3), np.nan)
    for k, name in enumerate(names):
        cols = xyz_columns([name])
        if all(c in col for c in cols):
            xyz[:, k] = data[:, [col[c] for c in cols]]
    return data[:, col["frame"]].astype(np.int64), xyz, col, data


def held_repeats(xyz: np.ndarray) -> np.ndarray:
    """(N, K) bool: rows that repeat the previous frame's exactly (a held point)."""
    held = np.zeros(xyz.shape[:2], bool)
    held[1:] = np.all(xyz[1:] == xyz[:-1], axis=-1)
    return held


def _source(root: Path) -> str:
    """The motion file a synthetic session was rendered from (session.toml [source]), else its name."""
    import tomllib  # noqa: PLC0415

    try:
        doc = tomllib.loads((root / "session.toml").read_text(encoding="utf-8"))
        return str(doc.get("source", {}).get("source") or root.name)
    except (OSError, tomllib.TOMLDecodeError):
        return root.name


@dataclasses.dataclass
class Session:
    name: str
    source: str
    height_m: float
    truth: np.ndarray  # (F, J, 3)
    blobs: np.ndarray  # (F, 6, 3)
    hints: np.ndarray | None  # (F, 4, 3)
    output: np.ndarray | None  # (F, J, 3) the pipeline's own joints, when there
    slices: np.ndarray | None = None  # (F, V, 4) shoulder-level slices (output/slices.csv), when there
    trunk_axes: np.ndarray | None = None  # (F, 3) the shirt's axis (output/trunk_axis.csv), when there
    shanks: np.ndarray | None = None  # (F, 2, 4) the shanks from the trousers (output/shank_axis.csv), when there
    hand_reach: np.ndarray | None = None  # (F, 2) the hands' skin beyond the blobs (output/hand_reach.csv), when there


def load_slices(path: Path, frames: np.ndarray) -> np.ndarray | None:
    """(len(frames), V, 4) rows (ex, ey, width_m, z_m) of output/slices.csv, NaN where a
    frame/camera has none; None when the file is missing (a session processed before it)."""
    if not path.exists():
        return None
    import csv  # noqa: PLC0415

    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    cams = sorted({r["camera"] for r in rows})
    out = np.full((len(frames), max(len(cams), 1), 4), np.nan)
    where = {int(f): i for i, f in enumerate(frames)}
    for r in rows:
        i = where.get(int(r["frame"]))
        if i is not None:
            out[i, cams.index(r["camera"])] = [float(r[k]) for k in ("ex", "ey", "width_m", "z_m")]
    return out


def _per_frame(path: Path, frames: np.ndarray, columns: tuple, by: str | None = None,
               labels: tuple = ()) -> np.ndarray | None:
    """Rows of a per-frame output CSV, (len(frames), [len(labels),] len(columns)): the
    ``columns`` of each row, at its frame's index (and, with ``by``, at its label's index
    in ``labels``), NaN where the file has none; None when the file is missing (a
    session processed before the file existed)."""
    if not path.exists():
        return None
    import csv  # noqa: PLC0415

    shape = (len(frames), len(labels), len(columns)) if by else (len(frames), len(columns))
    out = np.full(shape, np.nan)
    where = {int(f): i for i, f in enumerate(frames)}
    with path.open(newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            i = where.get(int(r["frame"]))
            if i is not None:
                row = [float(r[k]) for k in columns]
                if by:
                    out[i, labels.index(r[by])] = row
                else:
                    out[i] = row
    return out


def load_trunk_axes(path: Path, frames: np.ndarray) -> np.ndarray | None:
    """(len(frames), 3) unit trunk axes of output/trunk_axis.csv (see :func:`_per_frame`)."""
    return _per_frame(path, frames, ("ax", "ay", "az"))


def load_shanks(path: Path, frames: np.ndarray) -> np.ndarray | None:
    """(len(frames), 2, 4) rows (ux, uy, uz, score) of output/shank_axis.csv per leg."""
    return _per_frame(path, frames, ("ux", "uy", "uz", "score"), "leg", ("left_leg", "right_leg"))


def load_hand_reach(path: Path, frames: np.ndarray) -> np.ndarray | None:
    """(len(frames), 2) m of output/hand_reach.csv per hand."""
    out = _per_frame(path, frames, ("reach_m",), "hand", ("left_hand", "right_hand"))
    return None if out is None else out[..., 0]


def load_session(root: Path, args) -> Session:
    info = read_session_info(root)
    height = info.height_m if info.height_m is not None else 1.70
    # the stature the runner used (measured from the head blob where session.toml has none)
    try:
        summary = json.loads((root / "output" / "summary.json").read_text(encoding="utf-8"))
        height = float(summary["subject"]["stature_m"])
    except (OSError, KeyError, TypeError, ValueError):
        pass
    source = _source(root)
    f_t, truth, _, _ = _points(root / "truth" / "joints3d.csv", JOINTS)
    out = root / "output"
    if args.truth_blobs:
        rng = np.random.default_rng(args.seed)
        blobs = blob_centres(truth) + rng.normal(0.0, args.noise_cm / 100.0, (len(truth), len(BLOBS), 3))
        hints = None
        if not args.no_hints:
            hints = np.empty((len(truth), 4, 3))
            for k, (_, _, mid, end) in enumerate(LIMBS):
                w, m = truth[:, JOINT_INDEX[end]], truth[:, JOINT_INDEX[mid]]
                u = (m - w) / np.linalg.norm(m - w, axis=-1, keepdims=True)
                hints[:, k] = w + (args.hint_offset_cm / 100.0) * u
            hints += rng.normal(0.0, args.noise_cm / 100.0, hints.shape)
        return Session(root.name, source, height, truth, blobs, hints, None)
    f_b, blobs, b_col, b_data = _points(out / "blobs3d.csv", BLOBS)
    if not getattr(args, "hold_hands", False) and all(f"{b}_views" in b_col for b in BLOBS):
        # the runner's own: the hands' ghosts dropped, the hands' and feet's gaps filled (stages/limb_gaps.py)
        views = np.stack([b_data[:, b_col[f"{b}_views"]] for b in BLOBS], axis=1)
        blobs, _ = fill_limbs(blobs, views, read_session_info(root).fps, height)
    f_c, cuffs, c_col, c_data = _points(out / "cuffs3d.csv", CUFFS)
    f_o, joints, _, _ = _points(out / "joints3d.csv", JOINTS) if (out / "joints3d.csv").exists() else (f_b, None, 0, 0)
    frames = f_b
    if not (np.array_equal(f_b, f_t) and np.array_equal(f_c, f_t)):
        frames = np.intersect1d(np.intersect1d(f_b, f_c), f_t)
        truth = truth[np.isin(f_t, frames)]
        blobs, cuffs = blobs[np.isin(f_b, frames)], cuffs[np.isin(f_c, frames)]
        c_data = c_data[np.isin(f_c, frames)]
        joints = joints[np.isin(f_o, frames)] if joints is not None else None
    # the runner's hints: the cuff points, NaN where held (no view made them); files
    # written before the views columns: a point repeating the previous frame's is held
    if all(f"{c}_views" in c_col for c in CUFFS):
        held = np.stack([c_data[:, c_col[f"{c}_views"]] == 0 for c in CUFFS], axis=1)
    else:
        held = held_repeats(cuffs)
    cuffs = np.where(held[..., None], np.nan, cuffs)
    slices = load_slices(out / "slices.csv", frames)
    axes = load_trunk_axes(out / "trunk_axis.csv", frames)
    shanks = load_shanks(out / "shank_axis.csv", frames)
    reach = load_hand_reach(out / "hand_reach.csv", frames)
    return Session(root.name, source, height, truth, blobs, None if args.no_hints else cuffs, joints, slices, axes,
                   shanks, reach)


# ------------------------------------------------------------------------- running
def parse_set(items: list[str]) -> dict:
    """``name=value`` PoseConfig overrides (value: Python literal, or a bare string)."""
    import ast  # noqa: PLC0415

    fields = {f.name for f in dataclasses.fields(PoseConfig)}
    out = {}
    for item in items:
        name, _, text = item.partition("=")
        if name not in fields:
            raise SystemExit(f"--set: PoseConfig has no field {name!r} (fields: {', '.join(sorted(fields))})")
        try:
            out[name] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[name] = text
    return out


def prior_dims(s: Session, args) -> BodyDims:
    """The dimensions the stage is opened with (``--dims``, ``--loso``)."""
    if args.dims == "joints":
        return BodyDims.from_joints(s.truth)
    if args.dims == "drillis":
        return BodyDims.from_height(s.height_m, ratios="drillis")
    if args.loso:  # the mocap ratios without this subject's skeleton
        sys.path.insert(0, str(Path(__file__).parent))
        from body_ratios import ratios, skeleton_of  # noqa: PLC0415

        r = ratios(exclude=skeleton_of(s.source))
        return BodyDims(**{k: v * s.height_m for k, v in r.items()})
    return BodyDims.from_height(s.height_m, ratios="mocap")


def run_session(s: Session, args, overrides: dict) -> tuple[np.ndarray, float, BodyDims]:
    """Joints (F, J, 3) of the stage on one session, seconds per frame, the dims used."""
    base = PoseConfig.for_images() if args.config == "images" else PoseConfig(estimate_torso_blob=True)
    cfg_kw = {"estimate_dims": args.estimate != "none", **overrides}
    if args.truth_blobs:
        cfg_kw.setdefault("estimate_torso_blob", False)  # true blobs are the pelvis-neck midpoint
    cfg = dataclasses.replace(base, **cfg_kw)
    stage = PoseStage().open(prior_dims(s, args), cfg)
    if args.estimate == "session":  # the runner's optional first pass
        stage.calibrate(s.blobs, s.hints, None if args.no_slices else s.slices,
                        trunk_axes=None if args.no_slices else s.trunk_axes,
                        shanks=None if args.no_slices else s.shanks,
                        hand_reach=None if args.no_slices else s.hand_reach)
    joints = np.empty_like(s.truth)
    t0 = time.perf_counter()
    for f in range(len(s.blobs)):
        stage.solve(s.blobs[f], None if s.hints is None else s.hints[f], frame=f)
        joints[f] = stage.last_joints()
    dt = (time.perf_counter() - t0) / max(len(s.blobs), 1)
    used = stage.dims
    stage.close()
    return joints, dt, used


def figures(est: np.ndarray, truth: np.ndarray) -> dict:
    err = joint_errors(est, truth)
    per = summarise_joint_errors(err, JOINTS)
    out = {"frames": len(err), "mpjpe_cm": mpjpe(err, JOINTS)["mpjpe_cm"], "joints": {j: per[j]["median_cm"] for j in JOINTS}}
    for label, names in GROUPS:
        meds = [per[j]["median_cm"] for j in names]
        out[label] = (float(np.mean(meds)), float(np.max(meds)))
    return out


def _row(name: str, fig: dict) -> str:
    cells = [f"{fig['mpjpe_cm']:6.2f}"] + [f"{fig[g][0]:5.2f} ({fig[g][1]:5.2f})" for g, _ in GROUPS]
    return f"{name[:34]:34s} {fig['frames']:5d} " + " ".join(cells)


def _header() -> str:
    return f"{'session':34s} {'frm':>5s} {'MPJPE':>6s} " + " ".join(f"{g + ' (max)':>13s}" for g, _ in GROUPS)


#: for_images without its latest settings: before step 13, 12, 11, 10 and 8
_BEFORE_13 = {"lean_window_s": None}
_BEFORE_12 = {**_BEFORE_13, "axis_smooth_s": None}
_BEFORE_11 = {**_BEFORE_12, "leg_hint_other_foot": False, "foot_hold_s": 0.0}
_BEFORE_10 = {**_BEFORE_11, "heading_smooth_s": None}
_BEFORE_8 = {**_BEFORE_10, "toe_lift_m": None, "arm_reach_flexion_rad": 0.0}
#: ``--steps``: (label, settings); each row adds one thing to the one before.
STEPS: tuple[tuple[str, dict], ...] = (
    ("0 shipped: Drillis ratios, cuffs as the joints", {"config": "plain", "dims": "drillis", "estimate": "none"}),
    ("1 + ratios of real mocap skeletons", {"config": "plain", "dims": "mocap", "estimate": "none"}),
    ("2 + cuff offset, blob distances from the session",
     {"config": "plain", "estimate": "session", "set": {"fit_reach": False}}),
    ("3 + cuff gate 4 cm", {"config": "plain", "estimate": "session", "set": {"fit_reach": False, "hint_gate_m": 0.04}}),
    ("4 + body axis from the measured head lean",
     {"config": "plain", "estimate": "session", "set": {"fit_reach": False, "hint_gate_m": 0.04, "neck": "lean"}}),
    ("5 + shoulders, arm length from the wrists' reach",
     {"config": "plain", "estimate": "session", "set": {"hint_gate_m": 0.04, "neck": "lean"}}),
    ("6 + arm swivel 1/4 to the cuff's", {"config": "images", "estimate": "session", "set": _BEFORE_8}),
    ("7 + shoulders' breadth from the shoulder-level slices",
     {"config": "images", "estimate": "session", "slices": True, "set": _BEFORE_8}),
    ("8 + a swinging foot's toe cue counts less",
     {"config": "images", "estimate": "session", "slices": True, "set": {**_BEFORE_10, "arm_reach_flexion_rad": 0.0}}),
    ("9 + arm links 2 % beyond the reach",
     {"config": "images", "estimate": "session", "slices": True, "set": _BEFORE_10}),
    ("10 + heading smoothed over time",
     {"config": "images", "estimate": "session", "slices": True, "set": _BEFORE_11}),
    ("11 + other leg's ankle cuff dropped, hidden cuff's foot held",
     {"config": "images", "estimate": "session", "slices": True, "set": _BEFORE_12}),
    ("12 + torso blob on the smoothed head direction",
     {"config": "images", "estimate": "session", "slices": True, "set": _BEFORE_13}),
    ("13 + the head's lasting lean changes against the shirt's axis (for_images)",
     {"config": "images", "estimate": "session", "slices": True}),
    ("13, online (no first pass: no slices, no smoothing)", {"config": "images", "estimate": "online"}),
    ("13, leave-one-skeleton-out ratios, no slices", {"config": "images", "estimate": "session", "loso": True}),
    ("oracle: 13 with the true skeleton, no slices", {"config": "images", "dims": "joints", "estimate": "session",
                                          "set": {"fit_reach": False}}),
)


def run_all(sessions: list[Session], args, overrides: dict, quiet: bool = False) -> tuple[dict, list[float]]:
    """Figures per session and pooled; seconds per frame per session."""
    results, est_all, truth_all, times = {}, [], [], []
    for s in sessions:
        est, dt, dims = run_session(s, args, overrides)
        fig = figures(est, s.truth)
        results[s.name] = fig
        est_all.append(est)
        truth_all.append(s.truth)
        times.append(dt)
        if not quiet:
            print(_row(s.name, fig))
            if args.show_dims:
                d = dataclasses.asdict(dims)
                print("    dims: " + ", ".join(f"{k}={v:.3f}" for k, v in d.items()))
    results["pooled"] = figures(np.concatenate(est_all), np.concatenate(truth_all))
    return results, times


def steps_table(sessions: list[Session], args) -> dict:
    """The ``--steps`` table (markdown), printed; returns {label: pooled figures}."""
    cols = ["MPJPE"] + [g for g, _ in GROUPS]
    print("| step | " + " | ".join(cols) + " |")
    print("|---" * (len(cols) + 1) + "|")
    out = {}
    for label, step in STEPS:
        a = argparse.Namespace(**{**vars(args), "dims": "mocap", "loso": False,
                                  **{k: v for k, v in step.items() if k not in ("set", "slices")}})
        a.no_slices = args.no_slices or not step.get("slices", False)
        res, _ = run_all(sessions, a, step.get("set", {}), quiet=True)
        fig = res["pooled"]
        out[label] = fig
        print(f"| {label} | {fig['mpjpe_cm']:.2f} | " + " | ".join(f"{fig[g][0]:.2f} ({fig[g][1]:.2f})" for g, _ in GROUPS) + " |")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/ik_replay.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path, help="processed session folders")
    ap.add_argument("--dims", choices=("mocap", "drillis", "joints"), default="mocap",
                    help="the dimensions the stage is opened with: BodyDims.from_height(session height, ratios=...) "
                    "or from_joints(truth) (default: mocap)")
    ap.add_argument("--loso", action="store_true",
                    help="with --dims mocap: ratios of the other skeletons only (bench/body_ratios.py)")
    ap.add_argument("--estimate", choices=("none", "online", "session"), default="session",
                    help="the stage's dimension estimation: off, online (warm-up), or a first pass "
                    "over the session (PoseStage.calibrate) (default: session)")
    ap.add_argument("--config", choices=("images", "plain"), default="images",
                    help="the stage's settings before --set: PoseConfig.for_images() (default), or "
                    "PoseConfig(estimate_torso_blob=True) (the runner's before for_images)")
    ap.add_argument("--truth-blobs", action="store_true", help="blobs (and hints) from the true joints")
    ap.add_argument("--noise-cm", type=float, default=0.0, help="with --truth-blobs: Gaussian noise per coordinate, cm")
    ap.add_argument("--hint-offset-cm", type=float, default=0.0, help="with --truth-blobs: hints this far up the forearm/shank")
    ap.add_argument("--no-hints", action="store_true", help="feed no wrist/ankle hints")
    ap.add_argument("--hold-hands", action="store_true",
                    help="give the stage the hands and feet as fused (held where no view saw them), without the "
                         "runner's ghosts dropped and gaps filled (stages/limb_gaps.py)")
    ap.add_argument("--no-slices", action="store_true",
                    help="calibrate without output/slices.csv (the shoulders' breadth from the wrists' reach)")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (--truth-blobs)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a PoseConfig field")
    ap.add_argument("--per-joint", action="store_true", help="print every joint's median too")
    ap.add_argument("--show-dims", action="store_true", help="print the dimensions used per session")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    ap.add_argument("--steps", action="store_true", help="the table of steps (STEPS): each row adds one thing")
    args = ap.parse_args(argv)
    overrides = parse_set(args.set)
    try:
        sessions = [load_session(p, args) for p in args.sessions]
    except (OSError, ValueError, KeyError) as exc:
        print(f"ik_replay: {exc}", file=sys.stderr)
        return 2

    if args.steps:
        results = steps_table(sessions, args)
        if args.json:
            args.json.write_text(json.dumps({"argv": sys.argv[1:] if argv is None else argv, "steps": results}, indent=1))
        return 0
    print(_header())
    results, times = run_all(sessions, args, overrides)
    print(_row("pooled", results["pooled"]))
    print(f"pose stage: {1000 * max(times):.3f} ms per frame (slowest session mean; calibrate() not counted)")
    if args.per_joint:
        for j in JOINTS:
            print(f"  {j:16s} " + " ".join(f"{results[k]['joints'][j]:6.2f}" for k in results))
    if args.json:
        args.json.write_text(json.dumps({"argv": sys.argv[1:] if argv is None else argv, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
