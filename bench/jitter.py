"""Research benchmark: jitter and lag of the One-Euro filter (stages/smooth.py, issue 12
deliverable 7) on processed synthetic sessions. Not a pipeline stage.

Two sessions are rendered by ``blobmocap synth`` and processed by ``blobmocap process``
(4 cameras, 30 frames/s, seed 0):

- *still*: CMU 131_01 frame 60 (0.5 s in) repeated: the subject stands exactly still,
  so every frame-to-frame change of the output is jitter;
- *kick*: CMU 11_01 "soccer - kick ball" from 1.5 s: the right foot reaches 11 m/s.

The filters run causally, offline, over the processed output, timed by the frames'
capture times (``t_us = frame * 1e6 / fps``). Signals (:func:`smooth_session`):

- ``blobs``: ``SmoothBlobs`` on output/blobs3d.csv;
- ``offline IK``: ``SmoothPose`` on output/pose.csv (joints by forward kinematics with
  the dims measured from output/joints3d.csv, which reproduces its joints to 0.01 mm);
  that IK saw the whole session (the subject measured first, headings smoothed with a
  centred window), so it is smoother than a live one;
- ``live IK``: the pose stage run here frame by frame as the live runner runs it, on the
  fused blobs and cuffs, then ``SmoothPose`` with the stage's current dims;
- ``+2 mm noise``: a reference, the still truth's blobs plus white noise (N(0, 2 mm) per
  coordinate, seed 0), as pixel noise would give: the renders' own blobs are piecewise
  constant, changing in steps when the set of views used changes.

Figures, before and after the filter:

- jitter: RMS over frames and points of the second difference |x[i+1] - 2 x[i] + x[i-1]|,
  mm per frame² (x fps² / 1000 = m/s²); on the kick also of the error (estimate - truth),
  which leaves out the true motion's own acceleration;
- error: RMS distance to the truth (truth/blobs3d.csv; truth/joints3d.csv at the 12 limb
  joints), cm;
- lag: the delay (ms) that best aligns the filtered with the unfiltered output (least
  squares, on a grid of 1/64 frame), and the mean error along the true direction of
  motion, by the truth's speed (cm; positive = behind the truth; the filter's own lag is
  after minus before).

    .venv/bin/python bench/jitter.py [--work DIR] [--reuse] [--seconds 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import os
import sys
import tomllib
from pathlib import Path

import numpy as np

from blobmocap.body import ik
from blobmocap.body.model import BodyDims
from blobmocap.conventions import BLOBS, DOFS, JOINT_INDEX, JOINTS, LIMB_JOINTS, time_us, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.stages.pose import PoseConfig, PoseStage
from blobmocap.stages.smooth import ANGLE_DEFAULT, POSITION_DEFAULT, OneEuroConfig, SmoothBlobs, SmoothPose, SmoothPoseConfig
from blobmocap.types import Blobs3D, Pose

ROOT = Path(__file__).resolve().parents[1]
STILL_CLIP = "cmu_mocap/bvh/131_01.bvh"
STILL_FRAME = 60  # of the 120 Hz clip: 0.5 s in, standing
KICK_CLIP = "cmu_mocap/asf_amc/11_01.amc"
KICK_START_S = 1.5  # the kick itself is at 3.0-3.5 s of the clip
#: speed bins (m/s, of the truth) for the lag along the motion
SPEED_BINS = (0.5, 1.0, 2.0, 4.0, math.inf)
_LIMB = [JOINT_INDEX[n] for n in LIMB_JOINTS]
NOISE_M = 0.002  # the white-noise reference: the still truth + N(0, 2 mm) per coordinate
CUFFS = ("left_wrist", "right_wrist", "left_ankle", "right_ankle")  # output/cuffs3d.csv


# -- maths (tests/test_jitter_bench.py) ---------------------------------------------
def jitter(x: np.ndarray) -> float:
    """RMS of the second difference, in x's unit per frame².

    x : (F, ...) float; the last axis is a point's coordinates (NaN = missing: a second
    difference touching a NaN is left out). NaN when none is finite.
    """
    x = np.asarray(x, dtype=np.float64)
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    sq = np.sum(d2 * d2, axis=-1)
    sq = sq[np.isfinite(sq)]
    return float(np.sqrt(np.mean(sq))) if sq.size else math.nan


def rms_error(est: np.ndarray, truth: np.ndarray) -> float:
    """RMS of the point-to-point distance, (..., 3) arrays in the same unit; NaN pairs left out."""
    sq = np.sum((np.asarray(est, dtype=np.float64) - truth) ** 2, axis=-1)
    sq = sq[np.isfinite(sq)]
    return float(np.sqrt(np.mean(sq))) if sq.size else math.nan


def _shifted(x: np.ndarray, delay: float) -> np.ndarray:
    """x (F, ...) delayed by ``delay`` frames (x(i - delay), linear interpolation; NaN
    outside the record)."""
    f = np.arange(len(x)) - delay
    i0 = np.floor(f).astype(int)
    w = (f - i0).reshape((-1,) + (1,) * (x.ndim - 1))
    ok = (i0 >= 0) & (i0 + 1 < len(x))
    out = np.full(x.shape, np.nan)
    out[ok] = (1.0 - w[ok]) * x[i0[ok]] + w[ok] * x[i0[ok] + 1]
    exact = (f == np.round(f)) & (f >= 0) & (f <= len(x) - 1)
    out[exact] = x[np.round(f[exact]).astype(int)]
    return out


def delay_frames(reference: np.ndarray, delayed: np.ndarray, max_frames: float = 6.0, step: float = 1.0 / 64) -> float:
    """The delay d >= 0 (frames) minimising the mean |delayed(i) - reference(i - d)|²:
    how far ``delayed`` trails ``reference``. Both (F, ..., 3)."""
    best, best_d = math.inf, 0.0
    for d in np.arange(0.0, max_frames + 1e-12, step):
        sq = np.sum((delayed - _shifted(reference, float(d))) ** 2, axis=-1)
        ok = np.isfinite(sq)
        if ok.sum() == 0:
            continue
        m = float(np.mean(sq[ok]))
        if m < best:
            best, best_d = m, float(d)
    return best_d


def lag_along_motion(est: np.ndarray, truth: np.ndarray, fps: float, bins=SPEED_BINS) -> list[dict]:
    """The mean error along the true motion's direction, per speed bin.

    est, truth : (F, P, 3) m. The truth's velocity by central differences (frames 1..F-2);
    the error's component along it, sign flipped so that positive = behind the truth.
    Returns one dict per bin [lo, hi) m/s: ``lo``, ``hi``, ``n`` samples, ``behind_m``.
    """
    v = (truth[2:] - truth[:-2]) * (0.5 * fps)
    speed = np.linalg.norm(v, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / speed[..., None]
    behind = -np.sum((est[1:-1] - truth[1:-1]) * u, axis=-1)
    out = []
    for lo, hi in zip(bins[:-1], bins[1:], strict=True):
        sel = (speed >= lo) & (speed < hi) & np.isfinite(behind)
        out.append({"lo": lo, "hi": hi, "n": int(sel.sum()),
                    "behind_m": float(np.mean(behind[sel])) if sel.any() else math.nan})
    return out


# -- data ---------------------------------------------------------------------------
def find_shared_data() -> Path | None:
    """``$BLOBMOCAP_SHARED`` (the shared folder or its data/), else ``<repo>/../shared/data``."""
    env = os.environ.get("BLOBMOCAP_SHARED")
    candidates = [Path(env) / "data", Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "data")
    return next((p for p in candidates if (p / KICK_CLIP).is_file() and (p / STILL_CLIP).is_file()), None)


def write_still_bvh(src: Path, dst: Path, frame: int, seconds: float) -> None:
    """A BVH whose every frame is ``frame`` of ``src`` (the header kept, the frame's
    motion line repeated for ``seconds`` at the clip's rate, plus a margin)."""
    lines = src.read_text(encoding="utf-8").splitlines()
    i = next(k for k, line in enumerate(lines) if line.strip().upper() == "MOTION")
    frame_time = float(lines[i + 2].split(":")[1])
    n = int(math.ceil((seconds + 1.0) / frame_time))
    body = [lines[i + 3 + frame]] * n
    dst.write_text("\n".join([*lines[: i + 1], f"Frames: {n}", lines[i + 2], *body]) + "\n", encoding="utf-8")


def _cli(argv: list[str]) -> None:
    from blobmocap.cli import main as cli_main  # noqa: PLC0415

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        rc = cli_main(argv)
    if rc != 0:
        raise RuntimeError(f"blobmocap {' '.join(argv)} failed ({rc}): {buf.getvalue().strip()}")


def render(session: Path, clip: Path, *, start: float, seconds: float, reuse: bool) -> None:
    """Render and process one session (kept when ``reuse`` and its output exists)."""
    if reuse and (session / "output" / "pose.csv").is_file():
        return
    _cli(["synth", "--bvh", str(clip), "--out", str(session), "--seconds", str(seconds), "--start", str(start),
          "--seed", "0", "--quiet"])
    _cli(["process", str(session), "--quiet"])


def _points(path: Path, names) -> tuple[np.ndarray, np.ndarray]:
    """(frames (F,) int, (F, len(names), 3) m) from a CSV with <name>_x/y/z columns."""
    header, data = read_csv(path)
    col = {c: i for i, c in enumerate(header)}
    xyz = np.stack([data[:, [col[c] for c in xyz_columns([n])]] for n in names], axis=1)
    return data[:, col["frame"]].astype(np.int64), xyz


def load_session(session: Path) -> dict:
    """The processed output and the truth of a session, on the output's frames."""
    meta = tomllib.loads((session / "session.toml").read_text(encoding="utf-8"))
    fps = float(meta.get("session", {}).get("fps", 30.0))
    height = float(meta.get("subject", {}).get("height_m", 1.70))
    frames, blobs = _points(session / "output" / "blobs3d.csv", BLOBS)
    _, joints = _points(session / "output" / "joints3d.csv", JOINTS)
    header, data = read_csv(session / "output" / "pose.csv")
    dofs = data[:, [header.index(n) for n in DOFS]]
    header, data = read_csv(session / "output" / "cuffs3d.csv")
    _, cuffs = _points(session / "output" / "cuffs3d.csv", CUFFS)
    held = data[:, [header.index(f"{n}_views") for n in CUFFS]] == 0
    tf, truth_b = _points(session / "truth" / "blobs3d.csv", BLOBS)
    tj, truth_j = _points(session / "truth" / "joints3d.csv", JOINTS)
    pos_b = {f: i for i, f in enumerate(tf)}
    pos_j = {f: i for i, f in enumerate(tj)}
    return {
        "fps": fps, "height_m": height, "frames": frames, "blobs": blobs, "joints": joints, "dofs": dofs,
        "hints": np.where(held[..., None], np.nan, cuffs),
        "truth_blobs": np.stack([truth_b[pos_b[f]] for f in frames]),
        "truth_joints": np.stack([truth_j[pos_j[f]] for f in frames]),
    }


def smooth_session(s: dict, blob_cfg: OneEuroConfig, pose_cfg: SmoothPoseConfig) -> tuple[dict, float]:
    """Run the filters causally over a session. Returns {signal: (before, after, truth)}
    with (F, P, 3) m arrays, and how far FK of output/pose.csv's DOFs is from
    output/joints3d.csv (max, m: the dims measured from its joints reproduce them).

    Signals: ``blobs`` (SmoothBlobs on output/blobs3d.csv); ``offline IK`` (SmoothPose on
    output/pose.csv, whose IK used the whole session: the subject measured in a first
    pass, headings smoothed with a centred window); ``live IK`` (the pose stage run here
    frame by frame as the live runner runs it: ``PoseConfig.for_images()``, the subject
    measured as it goes, on the fused blobs and cuffs; SmoothPose's joints from the
    stage's current dims).
    """
    dims = BodyDims.from_joints(s["joints"])
    fk_err = float(np.nanmax(np.abs(ik.pose_joints(s["dofs"], dims) - s["joints"])))
    live = PoseStage().open(BodyDims.from_height(s["height_m"], ratios="mocap"), PoseConfig.for_images())
    sb = SmoothBlobs().open(blob_cfg)
    so = SmoothPose().open(dims, pose_cfg)
    sl = SmoothPose().open(lambda d: ik.pose_joints(d, live.dims), pose_cfg)
    t_us = time_us(s["frames"], s["fps"])
    zeros = np.zeros(len(BLOBS), dtype=np.int64)
    rows: dict[str, list] = {k: [] for k in ("blobs", "offline", "live", "live_raw")}
    for f, t, xyz, dofs, j, hints in zip(s["frames"].tolist(), t_us.tolist(), s["blobs"], s["dofs"], s["joints"],
                                         s["hints"], strict=True):
        b3 = Blobs3D(f, t, xyz, zeros, zeros.astype(bool))
        rows["blobs"].append(sb.process(b3).xyz)
        rows["offline"].append(so.process(Pose(f, t, dofs, j)).joints)
        pose = live.process(b3, hints)
        rows["live_raw"].append(pose.joints)
        rows["live"].append(sl.process(pose).joints)
    out = {
        "blobs": (s["blobs"], np.stack(rows["blobs"]), s["truth_blobs"]),
        "offline IK": (s["joints"][:, _LIMB], np.stack(rows["offline"])[:, _LIMB], s["truth_joints"][:, _LIMB]),
        "live IK": (np.stack(rows["live_raw"])[:, _LIMB], np.stack(rows["live"])[:, _LIMB], s["truth_joints"][:, _LIMB]),
    }
    return out, fk_err


def figures(signals: dict, fps: float) -> dict:
    """The figures of one session, per signal (module docstring)."""
    out = {}
    for signal, (before, after, truth) in signals.items():
        out[signal] = {
            "jitter_mm_per_frame2": [1e3 * jitter(before), 1e3 * jitter(after)],
            "error_jitter_mm_per_frame2": [1e3 * jitter(before - truth), 1e3 * jitter(after - truth)],
            "truth_jitter_mm_per_frame2": 1e3 * jitter(truth),
            "per_point_jitter_mm_per_frame2": [[1e3 * jitter(x[:, k]) for k in range(x.shape[1])] for x in (before, after)],
            "rms_error_cm": [1e2 * rms_error(before, truth), 1e2 * rms_error(after, truth)],
            "delay_ms": 1e3 * delay_frames(before, after) / fps,
            "behind_cm": [
                [{**b, "behind_cm": 1e2 * b.pop("behind_m")} for b in lag_along_motion(x, truth, fps)]
                for x in (before, after)
            ],
        }
    return out


def print_table(results: dict) -> None:
    print(f"{'session':6s} {'signal':12s} {'jitter mm/fr²':>15s} {'err jitter':>13s} {'RMS err cm':>12s} "
          f"{'delay ms':>8s}  behind the truth, cm (before → after) by speed, m/s")
    for name, sig in results["sessions"].items():
        for signal, r in sig.items():
            j, e, rms = r["jitter_mm_per_frame2"], r["error_jitter_mm_per_frame2"], r["rms_error_cm"]
            bins = " ".join(
                f"[{b0['lo']:g},{b0['hi']:g}):{b0['behind_cm']:+.2f}→{b1['behind_cm']:+.2f}"
                for b0, b1 in zip(*r["behind_cm"], strict=True) if b0["n"] >= 10
            )
            print(f"{name:6s} {signal:12s} {j[0]:6.2f} → {j[1]:5.2f} {e[0]:5.2f} → {e[1]:5.2f} "
                  f"{rms[0]:5.2f} → {rms[1]:4.2f} {r['delay_ms']:8.1f}  {bins}")
    for signal, r in results["sessions"].get("still", {}).items():
        names = results["points"]["blobs" if signal != "offline IK" and signal != "live IK" else "joints"]
        before, after = r["per_point_jitter_mm_per_frame2"]
        print(f"still {signal} per point, jitter mm/frame²: "
              + ", ".join(f"{n} {b:.2f}→{a:.2f}" for n, b, a in zip(names, before, after, strict=True)))
    print("jitter: RMS second difference (1 mm/frame² = 0.9 m/s² at 30 frames/s); err jitter: of (estimate - "
          "truth); delay: filtered against unfiltered")


def _config(text: str) -> OneEuroConfig:
    try:
        return OneEuroConfig(*(float(v) for v in text.split(",")))
    except (TypeError, ValueError) as e:
        raise argparse.ArgumentTypeError(f"expected min_cutoff_hz,beta,d_cutoff_hz: {e}") from None


def _fmt(c: OneEuroConfig) -> str:
    return f"{c.min_cutoff_hz:g},{c.beta:g},{c.d_cutoff_hz:g}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/jitter.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", type=Path, default=ROOT / "bench" / "results" / "jitter_work",
                    help="where the sessions are rendered (default: bench/results/jitter_work)")
    ap.add_argument("--reuse", action="store_true", help="keep sessions already rendered and processed there")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds rendered per session (default: 3)")
    ap.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "jitter.json",
                    help="write the figures here (default: bench/results/jitter.json)")
    ap.add_argument("--position", type=_config, default=POSITION_DEFAULT, metavar="MC,BETA,DC",
                    help="OneEuroConfig of the blobs and the pelvis: min_cutoff_hz,beta,d_cutoff_hz (default: "
                         f"{_fmt(POSITION_DEFAULT)}, stages/smooth.py POSITION_DEFAULT)")
    ap.add_argument("--angle", type=_config, default=ANGLE_DEFAULT, metavar="MC,BETA,DC",
                    help=f"OneEuroConfig of the angles (default: {_fmt(ANGLE_DEFAULT)}, ANGLE_DEFAULT)")
    args = ap.parse_args(argv)
    shared = find_shared_data()
    if shared is None:
        print(f"bench/jitter.py: error: shared data missing: need {STILL_CLIP} and {KICK_CLIP} under "
              f"$BLOBMOCAP_SHARED or {ROOT.parent / 'shared' / 'data'}", file=sys.stderr)
        return 2
    args.work.mkdir(parents=True, exist_ok=True)
    still_bvh = args.work / "still.bvh"
    write_still_bvh(shared / STILL_CLIP, still_bvh, STILL_FRAME, args.seconds)
    plan = {"still": (still_bvh, 0.0), "kick": (shared / KICK_CLIP, KICK_START_S)}
    results = {"config": {"position": dataclasses.asdict(args.position), "angle": dataclasses.asdict(args.angle)},
               "seconds": args.seconds, "sessions": {}, "fk_check_m": {}}
    for name, (clip, start) in plan.items():
        session = args.work / name
        render(session, clip, start=start, seconds=args.seconds, reuse=args.reuse)
        s = load_session(session)
        signals, fk_err = smooth_session(s, args.position, SmoothPoseConfig(args.position, args.angle))
        results["fk_check_m"][name] = fk_err
        if name == "still":
            # a controlled reference: the still truth plus white noise, as pixel noise
            # of real cameras would give (the renders' blobs are piecewise constant)
            noisy = s["truth_blobs"] + np.random.default_rng(0).normal(0.0, NOISE_M, s["truth_blobs"].shape)
            sb = SmoothBlobs().open(args.position)
            t_us = time_us(s["frames"], s["fps"]).tolist()
            zeros = np.zeros(len(BLOBS), dtype=np.int64)
            after = np.stack([sb.process(Blobs3D(0, t, x, zeros, zeros.astype(bool))).xyz for t, x in zip(t_us, noisy, strict=True)])
            signals[f"+{NOISE_M * 1e3:g} mm noise"] = (noisy, after, s["truth_blobs"])
        results["sessions"][name] = figures(signals, s["fps"])
        results["points"] = {"blobs": list(BLOBS), "joints": list(LIMB_JOINTS)}
    print_table(results)
    print(f"(FK of the unfiltered DOFs vs output/joints3d.csv: max {max(results['fk_check_m'].values()) * 1e3:.3f} mm)")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
