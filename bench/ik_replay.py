"""Re-run only the pose stage (IK) on processed sessions: seconds per try instead of minutes.

For each session folder (made by ``bench/accuracy.py --work DIR`` or by ``blobmocap synth``
+ ``blobmocap process``), the pose stage is fed, frame by frame, what the pipeline fed it,
read back from ``output/blobs3d.csv`` (the six fused blobs, held ones included, as the
runner passes them) and ``output/cuffs3d.csv`` (the cuff hints), and its joints are
compared with ``truth/joints3d.csv``: MPJPE over the 12 limb joints and per-joint medians,
per session and pooled over all frames.

The runner passes a cuff as NaN where its fusion held it (no rays this frame);
``cuffs3d.csv`` has no views column, so a held cuff is recognised as a row repeating the
previous frame's exactly (a fused point never does).

``--truth-blobs`` replaces the perception by the truth: blobs = ``blob_centres`` of the
true joints (plus ``--noise-cm`` of Gaussian noise per coordinate), hints = the true
wrists/ankles moved ``--hint-offset-cm`` up the forearm/shank (``--no-hints`` for none):
the IK's own floor.

Dimensions (``--dims``): ``height`` = ``BodyDims.from_height(session height)`` (what the
runner does without ``estimate_dims``), ``joints`` = ``BodyDims.from_joints(truth)`` (the
true skeleton: an oracle), ``session`` (default) = the stage's own estimate from the
session (``pose.estimate_session_dims``, the runner's first pass), ``online`` = what the
stage estimates as it goes (``PoseConfig(estimate_dims=True)``), ``prior`` = from_height
alone with the stage's online estimation off.

    .venv/bin/python bench/ik_replay.py /tmp/acc/*/                    # pipeline inputs
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --dims height       # the old default
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --truth-blobs --noise-cm 1
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --set hint_weight=0.7 --set leg_hint_offset_m=0.02
    .venv/bin/python bench/ik_replay.py /tmp/acc/*/ --per-joint       # all joints' medians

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


def load_session(root: Path, args) -> Session:
    info = read_session_info(root)
    height = info.height_m if info.height_m is not None else 1.70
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
    f_b, blobs, _, _ = _points(out / "blobs3d.csv", BLOBS)
    f_c, cuffs, _, _ = _points(out / "cuffs3d.csv", CUFFS)
    f_o, joints, _, _ = _points(out / "joints3d.csv", JOINTS) if (out / "joints3d.csv").exists() else (f_b, None, 0, 0)
    if not (np.array_equal(f_b, f_t) and np.array_equal(f_c, f_t)):
        frames = np.intersect1d(np.intersect1d(f_b, f_c), f_t)
        truth = truth[np.isin(f_t, frames)]
        blobs, cuffs = blobs[np.isin(f_b, frames)], cuffs[np.isin(f_c, frames)]
        joints = joints[np.isin(f_o, frames)] if joints is not None else None
    cuffs = np.where(held_repeats(cuffs)[..., None], np.nan, cuffs)
    return Session(root.name, source, height, truth, blobs, None if args.no_hints else cuffs, joints)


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
    cfg_kw = {"estimate_torso_blob": not args.truth_blobs, **overrides}
    if args.estimate != "none":
        cfg_kw.setdefault("estimate_dims", True)
    cfg = PoseConfig(**cfg_kw)
    stage = PoseStage().open(prior_dims(s, args), cfg)
    t0 = time.perf_counter()
    if args.estimate == "session":  # the runner's optional first pass
        stage.calibrate(s.blobs, s.hints)
    joints = np.empty_like(s.truth)
    for f in range(len(s.blobs)):
        stage.solve(s.blobs[f], None if s.hints is None else s.hints[f])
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
    ap.add_argument("--truth-blobs", action="store_true", help="blobs (and hints) from the true joints")
    ap.add_argument("--noise-cm", type=float, default=0.0, help="with --truth-blobs: Gaussian noise per coordinate, cm")
    ap.add_argument("--hint-offset-cm", type=float, default=0.0, help="with --truth-blobs: hints this far up the forearm/shank")
    ap.add_argument("--no-hints", action="store_true", help="feed no wrist/ankle hints")
    ap.add_argument("--seed", type=int, default=0, help="noise seed (--truth-blobs)")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a PoseConfig field")
    ap.add_argument("--per-joint", action="store_true", help="print every joint's median too")
    ap.add_argument("--show-dims", action="store_true", help="print the dimensions used per session")
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    overrides = parse_set(args.set)
    try:
        sessions = [load_session(p, args) for p in args.sessions]
    except (OSError, ValueError, KeyError) as exc:
        print(f"ik_replay: {exc}", file=sys.stderr)
        return 2

    print(_header())
    results, est_all, truth_all, times = {}, [], [], []
    for s in sessions:
        est, dt, dims = run_session(s, args, overrides)
        fig = figures(est, s.truth)
        results[s.name] = fig
        est_all.append(est)
        truth_all.append(s.truth)
        times.append(dt)
        print(_row(s.name, fig))
        if args.show_dims:
            d = dataclasses.asdict(dims)
            print("    dims: " + ", ".join(f"{k}={v:.3f}" for k, v in d.items()))
    pooled = figures(np.concatenate(est_all), np.concatenate(truth_all))
    results["pooled"] = pooled
    print(_row("pooled", pooled))
    print(f"pose stage: {1000 * max(times):.3f} ms per frame (slowest session mean)")
    if args.per_joint:
        for j in JOINTS:
            print(f"  {j:16s} " + " ".join(f"{results[k]['joints'][j]:6.2f}" for k in results))
    if args.json:
        args.json.write_text(json.dumps({"argv": sys.argv[1:] if argv is None else argv, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
