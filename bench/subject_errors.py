"""Benchmark: the subject `process` measured against the rendered subject (issue 14).

For each processed synthetic session (``bench/accuracy.py --work DIR`` or ``--randomise``),
the subject of ``output/summary.json`` (``subject.stature_m``, ``subject.dims_m``, the
links the IK fitted with) is compared with the truth: the stature of the draw
(``studio.draw.draw_session`` of session.toml's ``draw_seed``; session.toml's height for
an undrawn session) and ``BodyDims.from_joints`` of ``truth/joints3d.csv`` (each link the
median over frames of its true joint distance). Two offsets the dims do not name are
compared too: the head blob → pelvis distance along the trunk (the model's head_center +
neck_height; the pelvis hangs that far below the fused head blob) and the torso blob's
depth below the neck (the fused shirt centroid against the true neck, and the pose
stage's estimate, re-run here from output/ as ``bench/ik_replay.py`` does).

    .venv/bin/python bench/subject_errors.py /tmp/rand_work/*/            # a table, cm
    .venv/bin/python bench/subject_errors.py /tmp/rand_work/*/ --json E.json

Prints one row per session (true value / measured minus true, cm) and the median of the
absolute errors over sessions per quantity. Exit code 0, 2 on unreadable sessions.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path

import numpy as np

from blobmocap.body.model import BodyDims
from blobmocap.conventions import BLOB_INDEX, BLOBS, JOINT_INDEX, JOINTS, xyz_columns
from blobmocap.io.csvio import read_csv

#: The compared quantities: BodyDims fields, then the two offsets (see the docstring).
LENGTHS = ("thigh", "shank", "upper_arm", "forearm", "neck_height", "shoulder_half_width", "shoulder_height",
           "hip_half_width")
OFFSETS = ("head_to_pelvis", "torso_below_neck")


def _points(path: Path, names) -> np.ndarray:
    header, data = read_csv(path)
    col = {c: i for i, c in enumerate(header)}
    out = np.full((len(data), len(names), 3), np.nan)
    for k, n in enumerate(names):
        cols = xyz_columns([n])
        if all(c in col for c in cols):
            out[:, k] = data[:, [col[c] for c in cols]]
    return out


def true_stature(root: Path) -> float | None:
    """The rendered subject's stature: the draw's, else session.toml's height."""
    doc = tomllib.loads((root / "session.toml").read_text(encoding="utf-8"))
    seed = doc.get("source", {}).get("draw_seed")
    if seed is not None:
        from blobmocap.studio.draw import draw_session  # noqa: PLC0415

        return float(draw_session(int(seed)).subject.stature_m)
    return doc.get("subject", {}).get("height_m")


def session_errors(root: Path) -> dict:
    """{quantity: {"true": m, "measured": m, "error": m}} for one processed session."""
    subject = json.loads((root / "output" / "summary.json").read_text(encoding="utf-8"))["subject"]
    truth = _points(root / "truth" / "joints3d.csv", JOINTS)
    blobs = _points(root / "output" / "blobs3d.csv", BLOBS)
    n = min(len(truth), len(blobs))
    truth, blobs = truth[:n], blobs[:n]
    t = BodyDims.from_joints(truth)
    d = subject["dims_m"]
    out = {}
    h = true_stature(root)
    if h is not None:
        out["stature"] = {"true": h, "measured": subject["stature_m"], "error": subject["stature_m"] - h,
                          "from": subject.get("stature_from")}
    for k in LENGTHS:
        out[k] = {"true": getattr(t, k), "measured": d[k], "error": d[k] - getattr(t, k)}
    neck, pelvis = truth[:, JOINT_INDEX["neck"]], truth[:, JOINT_INDEX["pelvis"]]
    axis = neck - pelvis
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    head_to_pelvis = float(np.nanmedian(np.einsum("ij,ij->i", blobs[:, BLOB_INDEX["head"]] - pelvis, axis)))
    est = d["head_center"] + d["neck_height"]
    out["head_to_pelvis"] = {"true": head_to_pelvis, "measured": est, "error": est - head_to_pelvis}
    below = float(np.nanmedian(np.einsum("ij,ij->i", neck - blobs[:, BLOB_INDEX["torso"]], axis)))
    m = subject.get("measured", {}).get("torso_below_neck_m", {}).get("value")
    if m is not None:
        out["torso_below_neck"] = {"true": below, "measured": m, "error": m - below}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/subject_errors.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path, help="processed synthetic session folders")
    ap.add_argument("--json", type=Path, default=None, help="write every figure as JSON here")
    args = ap.parse_args(argv)
    try:
        rows = {p.name: session_errors(p) for p in args.sessions}
    except (OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        print(f"subject_errors: {exc}", file=sys.stderr)
        return 2
    names = ["stature", *LENGTHS, *OFFSETS]
    print("| session | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for s, e in rows.items():
        cells = [f"{100 * e[k]['true']:.1f} / {100 * e[k]['error']:+.1f}" if k in e else "-" for k in names]
        print(f"| {s[:32]} | " + " | ".join(cells) + " |")
    med = {k: float(np.median([abs(e[k]["error"]) for e in rows.values() if k in e])) for k in names
           if any(k in e for e in rows.values())}
    print("| median abs error cm | " + " | ".join(f"{100 * med[k]:.1f}" if k in med else "-" for k in names) + " |")
    if args.json:
        args.json.write_text(json.dumps({"sessions": rows, "median_abs_error_m": med}, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
