"""Benchmark: 3-D accuracy of the method on sessions rendered from real mocap (issue 3).

For each clip: ``blobmocap synth`` renders a session with ground truth, ``blobmocap
process`` runs the method on it, and the output is compared with the truth
(:mod:`blobmocap.metrics`): per-joint median / p95 error, MPJPE over the 12 limb
joints, the left/right swap rate, and per-blob errors, per clip and pooled over the
frames of all clips. The figures are checked against the issue 3 targets:

    MPJPE (12 limb joints)          <= 4 cm
    wrists and ankles, median       <= 2.5 cm   (each of the four)
    elbows and knees, median        <= 5 cm     (each of the four)
    left/right swaps                <= 0.5 % of frames

and written to ``--out`` as accuracy.md (tables), accuracy.json (every figure) and
accuracy.png (per-joint errors pooled, MPJPE per clip).

    .venv/bin/python bench/accuracy.py                 # 4 real clips, 8 s each
    .venv/bin/python bench/accuracy.py --quick         # 2 s each: a smoke run
    .venv/bin/python bench/accuracy.py --work /tmp/acc --reuse   # keep / reuse renders
    .venv/bin/python bench/accuracy.py --held-out      # 8 clips never used for a choice
    .venv/bin/python bench/accuracy.py --randomise 24  # issue 14: randomised subjects and sessions

A clip whose processing fails is recorded with its error and left out of the pooled
figures; the run goes on. When the output and the truth have different frames, the
common frames are compared and a note says so. Exit code 0 when at least one clip was
measured (whether or not the targets pass), 1 when none was, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import numpy as np

from blobmocap.cli import main as cli_main
from blobmocap.conventions import BLOBS, JOINTS, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.io.session import read_session_info
from blobmocap.metrics import SWAP_MARGIN_M, SWAP_PAIRS, blob_errors, joint_errors, mpjpe, summarise_joint_errors, swap_rate

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "bench" / "results" / "accuracy"

#: Default clips, relative to shared/data, with what they exercise.
DEFAULT_CLIPS: dict[str, str] = {
    "cmu_mocap/asf_amc/11_01.amc": "CMU 11_01 soccer kick (ASF/AMC)",
    "bandai_namco_motion/dataset-2/dataset-2_wave-both-hands_normal_001.bvh": "Bandai wave both hands (arms)",
    "bandai_namco_motion/dataset-2/dataset-2_walk-turn-left_normal_001.bvh": "Bandai walk, turn left (a turn)",
    "cmu_mocap/bvh/131_02.bvh": "CMU 131_02 walk",
}
#: Clips never used to choose a setting (``--held-out``): the check that nothing was
#: tuned to the default four.
HELD_OUT_CLIPS: dict[str, str] = {
    "cmu_mocap/bvh/01_01.bvh": "CMU 01_01 forward jumps, turn around",
    "cmu_mocap/bvh/131_01.bvh": "CMU 131_01 walk (stylised)",
    "bandai_namco_motion/dataset-1/dataset-1_bow_normal_001.bvh": "Bandai bow",
    "bandai_namco_motion/dataset-1/dataset-1_call_normal_001.bvh": "Bandai call",
    "bandai_namco_motion/dataset-1/dataset-1_run_active_001.bvh": "Bandai run",
    "bandai_namco_motion/dataset-1/dataset-1_walk_normal_001.bvh": "Bandai walk (dataset-1)",
    "bandai_namco_motion/dataset-2/dataset-2_walk_normal_001.bvh": "Bandai walk (dataset-2)",
    "bandai_namco_motion/dataset-2/dataset-2_wave-right-hand_normal_001.bvh": "Bandai wave right hand",
}
QUICK_SECONDS = 2.0
#: File written into a session once synth finished, with the settings it was made with.
SYNTH_STAMP = "bench_synth.json"


# -- targets -------------------------------------------------------------------------
@dataclass(frozen=True)
class Target:
    """One issue 3 target: ``value <= limit``; a NaN value (no estimate) fails.

    ``kind``: "mpjpe" (limb-joint MPJPE, cm), "median" (the worst median of ``joints``,
    cm) or "swaps" (left/right swap rate, % of frames).
    """

    label: str
    limit: float
    unit: str
    kind: str
    joints: tuple[str, ...] = ()

    def value(self, figures: dict) -> tuple[float, str]:
        """(value, note) of this target for one set of figures (see :func:`figures_for`)."""
        if self.kind == "mpjpe":
            m = figures["mpjpe"]
            return m["mpjpe_cm"], f"{100 * m['missing_fraction']:.1f} % of entries missing"
        if self.kind == "swaps":
            s = figures["swaps"]
            return 100 * s["rate"], f"{s['frames_swapped']} of {s['frames_evaluated']} frames"
        meds = {j: figures["joints"][j]["median_cm"] for j in self.joints}
        missing = [j for j, v in meds.items() if math.isnan(v)]
        if missing:
            return float("nan"), f"no estimate for {', '.join(missing)}"
        worst = max(meds, key=meds.get)
        return meds[worst], f"worst: {worst}"


TARGETS: tuple[Target, ...] = (
    Target("MPJPE, 12 limb joints", 4.0, "cm", "mpjpe"),
    Target("wrists and ankles, median", 2.5, "cm", "median", ("left_wrist", "right_wrist", "left_ankle", "right_ankle")),
    Target("elbows and knees, median", 5.0, "cm", "median", ("left_elbow", "right_elbow", "left_knee", "right_knee")),
    Target("left/right swaps", 0.5, "% of frames", "swaps"),
)


def evaluate_targets(figures: dict) -> list[dict]:
    """Each target's value, limit and PASS/FAIL for one set of figures."""
    out = []
    for t in TARGETS:
        v, note = t.value(figures)
        out.append({"target": t.label, "value": v, "limit": t.limit, "unit": t.unit, "note": note,
                    "pass": bool(v <= t.limit) if not math.isnan(v) else False})
    return out


# -- data ----------------------------------------------------------------------------
def find_shared_data() -> Path | None:
    """``$BLOBMOCAP_SHARED`` (the shared folder or its data/), else ``<repo>/../shared/data``."""
    candidates = []
    env = os.environ.get("BLOBMOCAP_SHARED")
    if env:
        candidates += [Path(env) / "data", Path(env)]
    candidates.append(ROOT.parent / "shared" / "data")
    return next((p.resolve() for p in candidates if p.is_dir()), None)


def resolve_clip(spec: str, shared: Path | None) -> Path | None:
    """A clip given as a path (absolute, or relative to the working directory) or
    relative to shared/data; None when it is in neither place."""
    p = Path(spec)
    if p.is_file():
        return p.resolve()
    if shared is not None and (shared / spec).is_file():
        return shared / spec
    return None


def read_points(path: Path, names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Frames (N,) int, positions (N, len(names), 3) m and the names whose columns are
    absent from the CSV (filled with NaN)."""
    header, data = read_csv(path)
    if "frame" not in header:
        raise ValueError(f"{path}: no 'frame' column")
    col = {c: i for i, c in enumerate(header)}
    frames = data[:, col["frame"]].astype(np.int64)
    xyz = np.full((len(data), len(names), 3), np.nan)
    missing = []
    for k, name in enumerate(names):
        cols = xyz_columns([name])
        if all(c in col for c in cols):
            xyz[:, k] = data[:, [col[c] for c in cols]]
        else:
            missing.append(name)
    return frames, xyz, missing


def read_views(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(frames (N,), views (N, B)) from output/blobs3d.csv's ``<blob>_views``, or None."""
    header, data = read_csv(path)
    cols = [f"{b}_views" for b in BLOBS]
    if "frame" not in header or not all(c in header for c in cols):
        return None
    return data[:, header.index("frame")].astype(np.int64), data[:, [header.index(c) for c in cols]]


def truth_seen_by(session: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """(frames (N,), cameras that see each blob (N, B)) from truth/visibility.csv."""
    path = session / "truth" / "visibility.csv"
    if not path.exists():
        return None
    header, data = read_csv(path)  # the camera column is text: read back as NaN, unused
    frames = data[:, header.index("frame")].astype(np.int64)
    seen = data[:, [header.index(b) for b in BLOBS]] > 0
    uniq, inv = np.unique(frames, return_inverse=True)
    counts = np.zeros((len(uniq), len(BLOBS)))
    np.add.at(counts, inv, seen)
    return uniq, counts


def _on_frames(frames: np.ndarray, values: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """values (N, ...) at the frame numbers ``wanted`` (NaN where absent)."""
    out = np.full((len(wanted), *values.shape[1:]), np.nan)
    _, iw, iv = np.intersect1d(wanted, frames, return_indices=True)
    out[iw] = values[iv]
    return out


# -- one clip ------------------------------------------------------------------------
def _cli(argv: list[str]) -> tuple[int, str]:
    """Run ``blobmocap ARGV`` in this process; (exit code, what it printed). Exceptions
    propagate (a traceback from the CLI is a bug, recorded by the caller)."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        rc = cli_main(argv)
    return rc, buf.getvalue()


def _last_lines(text: str, n: int = 3) -> str:
    return " | ".join(line.strip() for line in text.strip().splitlines()[-n:])


def figures_for(est_j: np.ndarray, truth_j: np.ndarray, est_b: np.ndarray, truth_b: np.ndarray,
                views: np.ndarray, seen: np.ndarray) -> dict:
    """All figures of one clip (or of the pooled frames of several)."""
    err = joint_errors(est_j, truth_j)
    blobs = blob_errors(est_b, truth_b)
    for k, b in enumerate(BLOBS):
        col_v, col_s = views[:, k], seen[:, k]
        blobs[b]["fused_fraction"] = float(np.mean(col_v[np.isfinite(col_v)] > 0)) if np.isfinite(col_v).any() else float("nan")
        blobs[b]["truth_seen_2plus"] = float(np.mean(col_s[np.isfinite(col_s)] >= 2)) if np.isfinite(col_s).any() else float("nan")
    figures = {
        "frames": int(len(err)),
        "joints": summarise_joint_errors(err, JOINTS),
        "mpjpe": mpjpe(err, JOINTS),
        "swaps": swap_rate(est_j, truth_j),
        "blobs": blobs,
    }
    figures["targets"] = evaluate_targets(figures)
    return figures


def run_clip(spec: str, path: Path | None, args, work: Path) -> tuple[dict, dict | None]:
    """Render, process and measure one clip: (result record, arrays for pooling or None)."""
    label = {**DEFAULT_CLIPS, **HELD_OUT_CLIPS}.get(spec, Path(spec).name)
    rec: dict = {"clip": spec, "label": label, "status": "ok", "error": None, "notes": []}
    if path is None:
        rec.update(status="missing", error=f"clip not found (as a path or under shared/data: {find_shared_data()})")
        return rec, None
    name = f"{path.stem}_{args.seconds:g}s_c{args.cameras}_seed{args.seed}"
    session = work / name
    rec["session"] = str(session)
    settings = {"clip": str(path), "seconds": args.seconds, "cameras": args.cameras, "seed": args.seed}
    stamp = session / SYNTH_STAMP

    # 1. synth (or reuse a finished render made with the same settings)
    reused = False
    if args.reuse and stamp.exists():
        try:
            reused = json.loads(stamp.read_text(encoding="utf-8")) == settings
        except (OSError, json.JSONDecodeError):
            reused = False
    t0 = time.perf_counter()
    if not reused:
        if session.exists():
            shutil.rmtree(session)  # a stale or partial render of ours
        synth_argv = ["synth", "--bvh", str(path), "--out", str(session), "--cameras", str(args.cameras),
                      "--seconds", str(args.seconds), "--seed", str(args.seed), "--quiet"]
        try:
            rc, text = _cli(synth_argv)
        except Exception:  # noqa: BLE001 - a crash is recorded, the benchmark goes on
            rec.update(status="synth failed", error=_last_lines(traceback.format_exc()))
            return rec, None
        if rc != 0:
            rec.update(status="synth failed", error=_last_lines(text))
            return rec, None
        stamp.write_text(json.dumps(settings), encoding="utf-8")
    rec["synth_s"] = None if reused else time.perf_counter() - t0
    rec["reused_render"] = reused
    return measure_session(session, rec)


def measure_session(session: Path, rec: dict) -> tuple[dict, dict | None]:
    """Process a rendered session and compare it with its truth: (record, arrays or None)."""
    # 2. process (always: the pipeline is what is measured; never read a stale output)
    out = session / "output"
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    try:
        rc, text = _cli(["process", str(session), "--quiet"])
    except Exception:  # noqa: BLE001 - a crash is recorded, the benchmark goes on
        rc, text = -1, traceback.format_exc()
    rec["process_s"] = time.perf_counter() - t0
    if rc != 0:
        rec.update(status="process failed", error=_last_lines(text))
        return rec, None
    summary_path = out / "summary.json"
    if summary_path.exists():
        run = json.loads(summary_path.read_text(encoding="utf-8"))
        rec["pipeline_warnings"] = run.get("warnings", [])
        rec["pipeline_counts"] = run.get("counts", {})

    # 3. compare on the common frames
    try:
        f_tj, truth_j, _ = read_points(session / "truth" / "joints3d.csv", JOINTS)
        f_tb, truth_b, _ = read_points(session / "truth" / "blobs3d.csv", BLOBS)
        f_ej, est_j, miss_j = read_points(out / "joints3d.csv", JOINTS)
        f_eb, est_b, miss_b = read_points(out / "blobs3d.csv", BLOBS)
        vw = read_views(out / "blobs3d.csv")
        seen = truth_seen_by(session)
    except (OSError, ValueError, IndexError) as exc:
        rec.update(status="unreadable output", error=f"{type(exc).__name__}: {exc}")
        return rec, None
    for what, miss in (("joints3d.csv", miss_j), ("blobs3d.csv", miss_b)):
        if miss:
            rec["notes"].append(f"output/{what} lacks columns of {', '.join(miss)} (counted as missing)")
    frames = np.intersect1d(f_tj, f_ej)
    if len(f_ej) != len(f_tj) or len(frames) != len(f_tj):
        rec["notes"].append(f"output has {len(f_ej)} frames, truth {len(f_tj)}: compared the {len(frames)} common frames")
    if len(frames) == 0:
        rec.update(status="no common frames", error="output and truth share no frame numbers")
        return rec, None
    arrays = {
        "est_j": _on_frames(f_ej, est_j, frames),
        "truth_j": _on_frames(f_tj, truth_j, frames),
        "est_b": _on_frames(f_eb, est_b, frames),
        "truth_b": _on_frames(f_tb, truth_b, frames),
        "views": _on_frames(*vw, frames) if vw else np.full((len(frames), len(BLOBS)), np.nan),
        "seen": _on_frames(*seen, frames) if seen else np.full((len(frames), len(BLOBS)), np.nan),
    }
    if vw is None:
        rec["notes"].append("output/blobs3d.csv has no <blob>_views columns")
    rec["seconds"] = len(frames) / read_session_info(session).fps
    rec.update(figures_for(**arrays))
    return rec, arrays


def pool(parts: list[dict]) -> dict | None:
    """Figures over the frames of all measured clips together."""
    if not parts:
        return None
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return figures_for(**cat)


# -- reporting -----------------------------------------------------------------------
def _f(v, fmt: str = "{:.2f}") -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else fmt.format(v)


def table(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table with columns padded to line up in a terminal as well."""
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(str(c).ljust(w) for c, w in zip(cells, widths)) + " |"

    return "\n".join([line(header), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, rows)])


def joint_table(fig: dict) -> str:
    rows = [[j, _f(s["median_cm"]), _f(s["p95_cm"]), _f(100 * s["coverage"], "{:.1f}")]
            for j, s in fig["joints"].items()]
    return table(["joint", "median cm", "p95 cm", "coverage %"], rows)


def blob_table(fig: dict) -> str:
    rows = [[b, _f(s["median_cm"]), _f(s["p95_cm"]), _f(100 * s["coverage"], "{:.1f}"),
             _f(100 * s["fused_fraction"], "{:.1f}"), _f(100 * s["truth_seen_2plus"], "{:.1f}")]
            for b, s in fig["blobs"].items()]
    return table(["blob", "median cm", "p95 cm", "coverage %", "fused (views > 0) %", "truth: seen by >= 2 cams %"], rows)


def target_table(fig: dict) -> str:
    rows = [[t["target"], _f(t["value"]), f"<= {t['limit']:g} {t['unit']}", "PASS" if t["pass"] else "FAIL", t["note"]]
            for t in fig["targets"]]
    return table(["target", "value", "target", "result", "note"], rows)


def headline(fig: dict) -> str:
    m, s = fig["mpjpe"], fig["swaps"]
    pairs = ", ".join(f"{p} {_f(100 * s['pairs'][p]['rate'])} %" for p in SWAP_PAIRS)
    return (f"MPJPE (12 limb joints, over finite entries) {_f(m['mpjpe_cm'])} cm; "
            f"{100 * m['missing_fraction']:.1f} % of entries missing. "
            f"Left/right swaps {_f(100 * s['rate'])} % of {s['frames_evaluated']} frames ({pairs}; "
            f"margin {s['margin_cm']:g} cm).")


def section(title: str, fig: dict, level: str = "##") -> str:
    return "\n\n".join([f"{level} {title}", headline(fig), target_table(fig), joint_table(fig), blob_table(fig)])


def clip_title(rec: dict) -> str:
    t = f"{rec['label']} — `{rec['clip']}`"
    if rec["status"] == "ok":
        timing = "render reused" if rec.get("reused_render") else f"synth {rec['synth_s']:.1f} s"
        t += f": {rec['frames']} frames ({rec['seconds']:.1f} s), {timing}, process {rec['process_s']:.1f} s"
    return t


def overview_table(records: list[dict], pooled: dict | None) -> str:
    rows = []
    for rec in [*records, *([{"label": "pooled", "clip": "", "status": "ok", **pooled}] if pooled else [])]:
        if rec["status"] != "ok":
            rows.append([rec["label"], rec["status"], "", "", "", "", "", ""])
            continue
        v = {t["target"]: t for t in rec["targets"]}
        cells = [_f(v[t.label]["value"]) + (" ✓" if v[t.label]["pass"] else " ✗") for t in TARGETS]
        rows.append([rec["label"], str(rec["frames"]), *cells, _f(100 * rec["mpjpe"]["missing_fraction"], "{:.1f}"),
                     f"{sum(t['pass'] for t in rec['targets'])}/{len(TARGETS)}"])
    header = ["clip", "frames", "MPJPE cm (<= 4)", "wrist/ankle median cm (<= 2.5)", "elbow/knee median cm (<= 5)",
              "swaps % (<= 0.5)", "missing %", "targets passed"]
    return table(header, rows)


def git_commit() -> str:
    """Short HEAD hash, with "+uncommitted" when the working tree differs; "unknown" without git."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + (" +uncommitted changes" if dirty else "")


def _jsonable(x):
    """NaN -> None (JSON has no NaN), numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if math.isnan(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def plot(path: Path, records: list[dict], pooled: dict | None) -> None:
    """accuracy.png: pooled per-joint median and p95 (top), MPJPE per clip (bottom)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(12, 8), gridspec_kw={"height_ratios": [3, 2]})
    x = np.arange(len(JOINTS))
    if pooled:
        med = [pooled["joints"][j]["median_cm"] for j in JOINTS]
        p95 = [pooled["joints"][j]["p95_cm"] for j in JOINTS]
        ax1.bar(x - 0.2, med, 0.4, label="median")
        ax1.bar(x + 0.2, p95, 0.4, label="p95", alpha=0.7)
        ax1.axhline(2.5, ls="--", c="g", lw=1, label="target: wrist/ankle median 2.5 cm")
        ax1.axhline(5.0, ls=":", c="r", lw=1, label="target: elbow/knee median 5 cm")
        ax1.legend(fontsize=8)
    else:
        ax1.text(0.5, 0.5, "no clip measured", ha="center", transform=ax1.transAxes)
    ax1.set_xticks(x, JOINTS, rotation=60, ha="right", fontsize=8)
    ax1.set_ylabel("3-D error, cm")
    ax1.set_title("Per-joint error, pooled over all clips")
    labels = [r["label"] for r in records] + (["pooled"] if pooled else [])
    vals = [r["mpjpe"]["mpjpe_cm"] if r["status"] == "ok" else np.nan for r in records]
    vals += [pooled["mpjpe"]["mpjpe_cm"]] if pooled else []
    xs = np.arange(len(labels))
    ax2.bar(xs, np.nan_to_num(vals), 0.6, color=["C0"] * len(records) + ["C3"] * bool(pooled))
    for xi, v, r in zip(xs, vals, [*records, None]):
        if math.isnan(v):
            ax2.text(xi, 0.1, r["status"] if r else "", ha="center", fontsize=8, rotation=90)
    ax2.axhline(4.0, ls="--", c="k", lw=1, label="target 4 cm")
    ax2.set_xticks(xs, labels, rotation=15, ha="right", fontsize=8)
    ax2.set_ylabel("MPJPE, cm")
    ax2.set_title("MPJPE over the 12 limb joints, per clip")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_reports(out: Path, records: list[dict], pooled: dict | None, meta: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    md = [
        "# Accuracy benchmark (issue 3)",
        f"Command: `{meta['command']}`  \nDate: {meta['date']}  \nCommit: {meta['commit']}  \n"
        f"Settings: {meta['seconds']:g} s per clip (or the whole clip if shorter), {meta['cameras']} cameras, seed {meta['seed']}.",
        "Errors are 3-D distances between output and truth (`truth/*.csv` of the rendered session). Medians and p95 "
        "are over frames with an estimate; coverage is the fraction of frames with one. MPJPE is the mean over the "
        "finite (frame, joint) entries of the 12 limb joints, with the missing fraction beside it. A frame is a "
        "left/right swap when, for the wrists or the ankles, exchanging the estimate's labels lowers the summed error "
        f"by more than {meta['swap_margin_cm']:g} cm. Pooled = all frames of all measured clips together.",
        "## Overview",
        overview_table(records, pooled),
    ]
    failed = [r for r in records if r["status"] != "ok"]
    if failed:
        md += ["## Clips not measured", "\n".join(f"- {r['label']} (`{r['clip']}`): {r['status']}: {r['error']}" for r in failed)]
    if pooled:
        md.append(section("Pooled over all measured clips", pooled))
    for r in records:
        if r["status"] == "ok":
            md.append(section(clip_title(r), r, "###"))
            if r["notes"]:
                md.append("\n".join(f"- note: {n}" for n in r["notes"]))
    md.append("![per-joint errors and MPJPE per clip](accuracy.png)")
    (out / "accuracy.md").write_text("\n\n".join(md) + "\n", encoding="utf-8")
    doc = {**meta, "targets": [{"target": t.label, "limit": t.limit, "unit": t.unit, "joints": list(t.joints)} for t in TARGETS],
           "clips": records, "pooled": pooled}
    (out / "accuracy.json").write_text(json.dumps(_jsonable(doc), indent=1, allow_nan=False), encoding="utf-8")
    plot(out / "accuracy.png", records, pooled)


# -- randomised subjects and sessions (issue 14) ------------------------------------
RANDOMISE_OUT = ROOT / "bench" / "results"
#: Issue 14 targets over the draws.
RANDOM_TARGETS = {"median_mpjpe_cm": 5.0, "max_mpjpe_cm": 8.0, "swaps_pct_each": 1.0}
RANDOM_SECONDS = 3.0
#: ``--hand-poses``: draw k's arms are edited into the k-th of these, in turn.
HAND_POSES = ("guard", "phone", "crossing", "clasp")


def run_draw(k: int, spec: str, path: Path | None, args, work: Path) -> tuple[dict, dict | None]:
    """Draw k: render ``spec`` with the seeded draw ``args.seed * 1000 + k``, process, score."""
    from blobmocap.body.retarget import load_motion  # noqa: PLC0415
    from blobmocap.studio.draw import draw_session  # noqa: PLC0415
    from blobmocap.studio.synth import SynthConfig, synth_session  # noqa: PLC0415

    seed = args.seed * 1000 + k
    draw = draw_session(seed)
    label = DEFAULT_CLIPS.get(spec, Path(spec).name)
    rec: dict = {"draw": k, "draw_seed": seed, "clip": spec, "label": label, "status": "ok", "error": None,
                 "notes": [], "factors": draw.factors(), "colors_rgb": draw.subject.colors_rgb}
    if path is None:
        rec.update(status="missing", error="clip not found")
        return rec, None
    pose = HAND_POSES[k % len(HAND_POSES)] if args.hand_poses else None
    rec["hand_pose"] = pose
    session = work / f"draw{k:03d}_seed{seed}_{path.stem}{'_' + pose if pose else ''}_{args.seconds:g}s"
    rec["session"] = str(session)
    settings = {"clip": str(path), "seconds": args.seconds, "draw_seed": seed, "kind": "randomise-v1"}
    if pose:
        settings["hand_pose"] = pose
    stamp = session / SYNTH_STAMP
    reused = False
    if args.reuse and stamp.exists():
        with contextlib.suppress(OSError, json.JSONDecodeError):
            reused = json.loads(stamp.read_text(encoding="utf-8")) == settings
    t0 = time.perf_counter()
    if not reused:
        if session.exists():
            shutil.rmtree(session)
        try:
            motion = load_motion(path, height_m=draw.subject.stature_m).resample(30.0)
            motion = motion.window(0.0, min(args.seconds, len(motion.joints) / 30.0))
            joints = motion.joints
            if pose:  # the clip's arms edited into a hand pose (studio/hand_poses.py)
                from blobmocap.studio.hand_poses import POSES  # noqa: PLC0415

                joints = POSES[pose](joints, 30.0)
            synth_session(joints, session, SynthConfig(seed=seed), source=path.name + (f" ({pose})" if pose else ""),
                          progress=False, draw=draw)
        except Exception:  # noqa: BLE001 - recorded, the benchmark goes on
            rec.update(status="synth failed", error=_last_lines(traceback.format_exc()))
            return rec, None
        stamp.write_text(json.dumps(settings), encoding="utf-8")
    rec["synth_s"] = None if reused else time.perf_counter() - t0
    rec["reused_render"] = reused
    rec, arrays = measure_session(session, rec)
    if arrays is not None:
        rec["subject_errors"] = subject_errors(session)  # each measured length against the draw's truth
        arrays = (arrays, hand_pose_classes(session, arrays["truth_b"], draw.subject.stature_m))
        rec["hand_poses"] = hand_pose_figures([arrays])
    return rec, arrays


#: The hand situations reported separately (studio.hand_poses.truth_hand_classes).
HAND_CLASSES = {"at_face": "a hand at the face", "together": "hands together",
                "occluded": "one hand before the other (some camera)", "none": "none of these"}


def subject_errors(session: Path) -> dict:
    """bench/subject_errors.py's ``session_errors``: {quantity: {true, measured, error}} m;
    {} when the session cannot be compared (recorded, the benchmark goes on)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    try:
        from subject_errors import session_errors  # noqa: PLC0415

        return session_errors(session)
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return {}
    finally:
        sys.path.pop(0)


def subject_error_table(records: list[dict]) -> str:
    """Per draw each measured quantity's error (measured - true, cm) and the median of the
    absolute errors over the draws."""
    rows_in = [(r["draw"], r.get("subject_errors") or {}) for r in records if r["status"] == "ok"]
    names = [k for k in ("stature", "thigh", "shank", "upper_arm", "forearm", "neck_height", "shoulder_half_width",
                         "shoulder_height", "hip_half_width", "head_to_pelvis", "torso_below_neck")
             if any(k in e for _, e in rows_in)]
    rows = [[str(d), *(f"{100 * e[k]['error']:+.1f}" if k in e else "-" for k in names)] for d, e in rows_in]
    med = [f"{100 * float(np.median([abs(e[k]['error']) for _, e in rows_in if k in e])):.1f}" for k in names]
    return table(["draw", *names], rows + [["median abs", *med]])


def hand_pose_classes(session: Path, truth_b: np.ndarray, stature_m: float) -> dict[str, np.ndarray]:
    """Per compared frame, the hand situation of the truth (issue 14, deliverable 3)."""
    from blobmocap.calib.rig import load_rig  # noqa: PLC0415
    from blobmocap.studio.hand_poses import truth_hand_classes  # noqa: PLC0415

    cls = truth_hand_classes(truth_b, load_rig(session / "calibration.toml").cameras, stature_m)
    cls["none"] = ~(cls["at_face"] | cls["together"] | cls["occluded"])
    return cls


def hand_pose_figures(parts: list[tuple[dict, dict]]) -> dict[str, dict]:
    """Wrist errors and hand swaps on the frames of each hand situation, pooled over
    ``parts`` ((arrays of measure_session, classes) per session)."""
    out = {}
    wl, wr = JOINTS.index("left_wrist"), JOINTS.index("right_wrist")
    for name in HAND_CLASSES:
        errs, sw, ev, n = [], 0, 0, 0
        for arrays, cls in parts:
            m = cls[name]
            if not m.any():
                continue
            n += int(m.sum())
            e = joint_errors(arrays["est_j"][m], arrays["truth_j"][m])
            errs.append(e[:, [wl, wr]].ravel())
            s = swap_rate(arrays["est_j"][m], arrays["truth_j"][m])["pairs"]["hands"]
            sw += s["frames_swapped"]
            ev += s["frames_evaluated"]
        e = np.concatenate(errs) * 100 if errs else np.zeros(0)
        e = e[np.isfinite(e)]
        out[name] = {"frames": n, "wrist_median_cm": float(np.median(e)) if len(e) else float("nan"),
                     "wrist_p95_cm": float(np.percentile(e, 95)) if len(e) else float("nan"),
                     "hand_swaps_pct": 100 * sw / ev if ev else float("nan")}
    return out


def hand_pose_table(fig: dict[str, dict]) -> str:
    rows = [[HAND_CLASSES[k], str(v["frames"]), _f(v["wrist_median_cm"]), _f(v["wrist_p95_cm"]), _f(v["hand_swaps_pct"])]
            for k, v in fig.items()]
    return table(["frames with", "frames", "wrist median cm", "wrist p95 cm", "hand swaps %"], rows)


def never_found(rec: dict) -> list[str]:
    """Blobs with no estimate in any frame of one draw."""
    return [b for b, v in rec["blobs"].items() if not (v.get("coverage") or 0) > 0]


def randomise_summary(records: list[dict]) -> dict:
    """Per joint median / worst draw, per-draw MPJPE, and the issue 14 targets."""
    ok = [r for r in records if r["status"] == "ok"]
    per_joint = {}
    for j in JOINTS:
        meds = np.array([r["joints"][j]["median_cm"] for r in ok], float)
        if len(meds) == 0 or not np.isfinite(meds).any():
            per_joint[j] = {"median_cm": float("nan"), "worst_cm": float("nan"), "worst_draw": None}
            continue
        w = int(np.nanargmax(meds))
        per_joint[j] = {"median_cm": float(np.nanmedian(meds)), "worst_cm": float(meds[w]), "worst_draw": ok[w]["draw"]}
    mp = np.array([r["mpjpe"]["mpjpe_cm"] for r in ok], float)
    swaps = np.array([100 * r["swaps"]["rate"] for r in ok], float)
    lost = {r["draw"]: never_found(r) for r in ok if never_found(r)}
    failed = [r["draw"] for r in records if r["status"] != "ok"]
    med = float(np.nanmedian(mp)) if len(mp) else float("nan")
    mx = float(np.nanmax(mp)) if len(mp) else float("nan")
    targets = [
        {"target": "median MPJPE over draws", "value": med, "limit": RANDOM_TARGETS["median_mpjpe_cm"], "unit": "cm",
         "pass": bool(med <= RANDOM_TARGETS["median_mpjpe_cm"])},
        {"target": "worst draw MPJPE", "value": mx, "limit": RANDOM_TARGETS["max_mpjpe_cm"], "unit": "cm",
         "pass": bool(mx <= RANDOM_TARGETS["max_mpjpe_cm"]) and not failed},
        {"target": "no blob never found", "value": float(len(lost)), "limit": 0.0, "unit": "draws",
         "pass": not lost and not failed, "note": "; ".join(f"draw {k}: {', '.join(v)}" for k, v in lost.items())},
        {"target": "swaps in every draw", "value": float(np.nanmax(swaps)) if len(swaps) else float("nan"),
         "limit": RANDOM_TARGETS["swaps_pct_each"], "unit": "% (worst draw)",
         "pass": bool(len(swaps) and np.nanmax(swaps) <= RANDOM_TARGETS["swaps_pct_each"]) and not failed},
        {"target": "at least 24 draws", "value": float(len(ok)), "limit": 24.0, "unit": "draws", "pass": len(ok) >= 24},
    ]
    return {"draws": len(records), "measured": len(ok), "failed": failed, "per_joint": per_joint,
            "mpjpe_cm": mp.tolist(), "targets": targets, "never_found": lost}


def factor_correlations(records: list[dict]) -> dict[str, float]:
    """Pearson r of MPJPE with each factor over the measured draws (NaN when undefined)."""
    ok = [r for r in records if r["status"] == "ok" and math.isfinite(r["mpjpe"]["mpjpe_cm"])]
    if len(ok) < 3:
        return {}
    y = np.array([r["mpjpe"]["mpjpe_cm"] for r in ok])
    out = {}
    for f in ok[0]["factors"]:
        x = np.array([r["factors"][f] for r in ok])
        out[f] = float(np.corrcoef(x, y)[0, 1]) if x.std() > 0 and y.std() > 0 else float("nan")
    return out


def plot_factors(path: Path, records: list[dict]) -> None:
    """MPJPE against each randomised factor, one subplot per factor."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    ok = [r for r in records if r["status"] == "ok"]
    names = list(records[0]["factors"]) if records else []
    cols = 4
    rows = max(1, math.ceil(len(names) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False)
    y = np.array([r["mpjpe"]["mpjpe_cm"] for r in ok], float)
    corr = factor_correlations(records)
    for ax, f in zip(axes.ravel(), names):
        x = np.array([r["factors"][f] for r in ok], float)
        ax.scatter(x, y, s=18)
        for xi, yi, r in zip(x, y, ok):
            ax.annotate(str(r["draw"]), (xi, yi), fontsize=6, xytext=(2, 2), textcoords="offset points")
        ax.axhline(RANDOM_TARGETS["median_mpjpe_cm"], ls="--", c="g", lw=0.8)
        ax.axhline(RANDOM_TARGETS["max_mpjpe_cm"], ls=":", c="r", lw=0.8)
        ax.set_title(f"{f} (r = {corr.get(f, float('nan')):.2f})", fontsize=9)
        ax.set_ylabel("MPJPE cm", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(f"MPJPE (12 limb joints) against each randomised factor, {len(ok)} draws (labels: draw number)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def randomise_report(records: list[dict], summary: dict, corr: dict, hands: dict | None = None) -> str:
    rows = [[j, _f(v["median_cm"]), _f(v["worst_cm"]), str(v["worst_draw"])] for j, v in summary["per_joint"].items()]
    md = ["## Per joint over the draws (of each draw's median error)",
          table(["joint", "median over draws cm", "worst draw cm", "worst draw"], rows)]
    short = {"stature_m": "H m", "legs": "legs", "trunk": "trunk", "shoulders": "shoulders", "hem_m": "hem m",
             "sleeve_short_m": "sleeve m", "trouser_short_m": "trouser m", "shirt_radius": "shirt r",
             "trouser_radius": "trouser r", "min_colour_delta_e": "min dE", "poster_delta_e": "poster dE",
             "floor_tone": "floor tone", "n_cameras": "cams", "camera_height_m": "cam h m",
             "camera_distance_m": "cam d m", "height_known": "H given"}
    rows = []
    for r in records:
        f = r["factors"]
        facs = [f"{f[k]:.0f}" if k in ("n_cameras", "height_known", "min_colour_delta_e", "poster_delta_e") else f"{f[k]:.2f}" for k in short]
        if r["status"] != "ok":
            rows.append([str(r["draw"]), Path(r["clip"]).stem, *facs, r["status"], "", ""])
            continue
        rows.append([str(r["draw"]), Path(r["clip"]).stem, *facs, _f(r["mpjpe"]["mpjpe_cm"]), _f(100 * r["swaps"]["rate"]),
                     ",".join(never_found(r)) or "-"])
    md += ["## Per draw", table(["draw", "clip", *short.values(), "MPJPE cm", "swaps %", "never found"], rows)]
    if any(r.get("subject_errors") for r in records):
        md += ["## The subject measured against the draw's truth (measured - true, cm; bench/subject_errors.py)",
               subject_error_table(records)]
    if hands:
        md += ["## Hands at the face, together, one before the other (frames classified from the truth, "
               "pooled over the draws)", hand_pose_table(hands)]
    rows = [[t["target"], _f(t["value"]), f"<= {t['limit']:g} {t['unit']}" if t["target"] != "at least 24 draws" else ">= 24",
             "met" if t["pass"] else "NOT met", t.get("note", "")] for t in summary["targets"]]
    md += ["## Targets (issue 14)", table(["target", "value", "limit", "result", "note"], rows)]
    if corr:
        rows = [[k, _f(v)] for k, v in sorted(corr.items(), key=lambda kv: -abs(kv[1]) if math.isfinite(kv[1]) else 0)]
        md += ["## Correlation of MPJPE with each factor (Pearson r over the draws)", table(["factor", "r"], rows)]
    return "\n\n".join(md)


def main_randomise(args, raw: list[str]) -> int:
    shared = find_shared_data()
    clips = list(DEFAULT_CLIPS) if args.clips == list(DEFAULT_CLIPS) else args.clips
    tmp = None
    if args.work is None:
        tmp = Path(tempfile.mkdtemp(prefix="blobmocap-randomise-"))
    work = args.work or tmp
    work.mkdir(parents=True, exist_ok=True)
    records, parts = [], []
    try:
        for k in range(args.randomise):
            spec = clips[k % len(clips)]
            t0 = time.perf_counter()
            rec, part = run_draw(k, spec, resolve_clip(spec, shared), args, work)
            records.append(rec)
            if part is not None:
                parts.append(part)
            m = _f(rec["mpjpe"]["mpjpe_cm"]) if rec["status"] == "ok" else rec["status"] + ": " + str(rec["error"])
            print(f"draw {k} ({Path(spec).stem}, seed {rec['draw_seed']}): MPJPE {m} cm "
                  f"[{time.perf_counter() - t0:.0f} s]", flush=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    summary = randomise_summary(records)
    corr = factor_correlations(records)
    summary["hand_poses"] = hand_pose_figures(parts) if parts else {}
    report = randomise_report(records, summary, corr, summary["hand_poses"])
    print("\n" + report)
    out = args.randomise_out
    out.mkdir(parents=True, exist_ok=True)
    meta = {"benchmark": "accuracy --randomise", "command": "python bench/accuracy.py " + shlex.join(raw),
            "date": datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"), "commit": git_commit(),
            "seconds": args.seconds, "seed": args.seed}
    (out / "randomise.json").write_text(json.dumps(_jsonable({**meta, "summary": summary, "correlations": corr,
                                                               "draws": records}), indent=1, allow_nan=False), encoding="utf-8")
    (out / "randomise.md").write_text(f"# Randomised accuracy benchmark (issue 14)\n\nCommand: `{meta['command']}`  \n"
                                      f"Date: {meta['date']}  \nCommit: {meta['commit']}\n\n" + report
                                      + "\n\n![MPJPE against each factor](randomise.png)\n", encoding="utf-8")
    if records:
        plot_factors(out / "randomise.png", records)
    print(f"\nwrote {out}/randomise.md, randomise.json, randomise.png")
    return 0 if summary["measured"] else 1


# -- main ----------------------------------------------------------------------------
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="bench/accuracy.py",
        description="Render sessions from real mocap clips, process them and report the 3-D accuracy against "
        "the issue 3 targets.",
    )
    ap.add_argument("--clips", nargs="+", default=list(DEFAULT_CLIPS), metavar="CLIP",
                    help="motion clips (.bvh or .amc): paths, or paths relative to shared/data "
                    "($BLOBMOCAP_SHARED or ../shared/data) (default: " + ", ".join(DEFAULT_CLIPS) + ")")
    ap.add_argument("--held-out", action="store_true",
                    help="the 8 held-out clips instead (" + ", ".join(HELD_OUT_CLIPS) + "); overrides --clips")
    ap.add_argument("--seconds", type=float, default=8.0, help="seconds rendered per clip, from its start; a shorter clip is rendered whole (default: 8)")
    ap.add_argument("--quick", action="store_true", help=f"smoke run: {QUICK_SECONDS:g} s per clip (overrides --seconds)")
    ap.add_argument("--cameras", type=int, default=4, help="cameras per session (default: 4)")
    ap.add_argument("--seed", type=int, default=0, help="seed of camera placement and sensor noise (default: 0)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder for accuracy.md/.json/.png (default: bench/results/accuracy)")
    ap.add_argument("--work", type=Path, default=None,
                    help="folder for the rendered sessions, kept afterwards; its <clip>_<s>s_c<cams>_seed<seed>/ sub-folders "
                    "belong to the benchmark (default: a temporary folder, deleted at the end)")
    ap.add_argument("--reuse", action="store_true", help="reuse a finished render in --work made with the same settings (process always reruns)")
    ap.add_argument("--randomise", type=int, default=0, metavar="N",
                    help="issue 14: N randomised subjects and sessions (stature, proportions, garment cut, colours, "
                    f"3-8 cameras, room), round-robin over the clips, {RANDOM_SECONDS:g} s each unless --seconds is "
                    "given; writes randomise.md/.json/.png to --randomise-out (default: 0, off)")
    ap.add_argument("--hand-poses", action="store_true",
                    help="with --randomise: edit each draw's arms into a hand pose in turn (guard, phone, crossing, clasp: "
                    "src/blobmocap/studio/hand_poses.py)")
    ap.add_argument("--randomise-out", type=Path, default=RANDOMISE_OUT,
                    help="folder for randomise.md/.json/.png (default: bench/results)")
    args = ap.parse_args(argv)
    if args.randomise and "--seconds" not in (argv if argv is not None else sys.argv[1:]) and not args.quick:
        args.seconds = RANDOM_SECONDS
    if args.randomise < 0:
        ap.error("--randomise must be >= 0")
    if args.held_out:
        args.clips = list(HELD_OUT_CLIPS)
    if args.quick:
        args.seconds = QUICK_SECONDS
    if not args.seconds > 0 or args.cameras < 2:
        ap.error("--seconds must be positive and --cameras at least 2")
    if args.reuse and args.work is None:
        ap.error("--reuse needs --work (renders in a temporary folder are not kept)")
    return args


def main(argv: list[str] | None = None) -> int:
    raw = sys.argv[1:] if argv is None else argv
    args = parse_args(raw)
    if args.randomise:
        return main_randomise(args, raw)
    shared = find_shared_data()
    meta = {
        "benchmark": "accuracy",
        "command": "python bench/accuracy.py" + (" " + shlex.join(raw) if raw else ""),
        "date": datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
        "commit": git_commit(),
        "seconds": args.seconds,
        "cameras": args.cameras,
        "seed": args.seed,
        "swap_margin_cm": 100 * SWAP_MARGIN_M,
        "shared_data": str(shared) if shared else None,
    }
    tmp = None
    if args.work is None:
        tmp = Path(tempfile.mkdtemp(prefix="blobmocap-accuracy-"))
    work = args.work or tmp
    work.mkdir(parents=True, exist_ok=True)
    records, parts = [], []
    try:
        for spec in args.clips:
            print(f"... {({**DEFAULT_CLIPS, **HELD_OUT_CLIPS}).get(spec, spec)}: rendering and processing {args.seconds:g} s", flush=True)
            rec, arrays = run_clip(spec, resolve_clip(spec, shared), args, work)
            records.append(rec)
            if arrays is None:
                print(f"\n## {rec['label']} — `{rec['clip']}`: {rec['status'].upper()}: {rec['error']}\n", flush=True)
                continue
            parts.append(arrays)
            print("\n" + section(clip_title(rec), rec), flush=True)
            for n in rec["notes"]:
                print(f"note: {n}")
            print()
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    pooled = pool(parts)
    if pooled:
        print(section(f"Pooled over {len(parts)} clip(s), {pooled['frames']} frames", pooled))
    print("\n## Overview\n\n" + overview_table(records, pooled))
    write_reports(args.out, records, pooled, meta)
    print(f"\nwrote {args.out}/accuracy.md, accuracy.json, accuracy.png")
    return 0 if parts else 1


if __name__ == "__main__":
    sys.exit(main())
