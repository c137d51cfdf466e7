"""Benchmark: the session measurements of issue 14 against the truth, on processed
synthetic sessions (``bench/accuracy.py --randomise N --work DIR``, or any folder with
``truth/`` and ``output/``).

- the shanks (``output/shank_axis.csv``, stages/shank_axis.py): the angle between each
  measured shank and the true ankle → knee direction, median and 90th percentile, and the
  same for the shanks of the output's own joints (what the IK had);
- where the hand blob sits (``summary.json`` ``subject.measured.hand_blob_m``,
  stages/hand_reach.py): against the fused hand blob's median distance beyond the true
  wrist along the true hand, and what the prior (half the hand) would say.

    .venv/bin/python bench/limb_measures.py /tmp/rand24/draw00*/ [--json FILE]

Reads only the CSV and JSON files (seconds). Exit code 0, 2 on an unreadable session.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np


def _table(path: Path) -> tuple[list[str], np.ndarray]:
    with path.open(newline="", encoding="utf-8") as fh:
        r = csv.reader(fh)
        head = next(r)
        return head, np.array([[float(x) for x in row] for row in r])


def _joint(head: list[str], rows: np.ndarray, name: str) -> np.ndarray:
    i = head.index(f"{name}_x")
    return rows[:, i:i + 3]


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def measure(root: Path) -> dict:
    ht, truth = _table(root / "truth" / "joints3d.csv")
    ho, out = _table(root / "output" / "joints3d.csv")
    hb, blobs = _table(root / "output" / "blobs3d.csv")
    n = min(len(truth), len(out), len(blobs))
    measured, ik = [], []
    with (root / "output" / "shank_axis.csv").open(newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            f, side = int(r["frame"]), r["leg"].split("_")[0]
            if f >= n:
                continue
            true_u = _joint(ht, truth, f"{side}_knee")[f] - _joint(ht, truth, f"{side}_ankle")[f]
            measured.append(_angle_deg(np.array([float(r[k]) for k in ("ux", "uy", "uz")]), true_u))
            ik.append(_angle_deg(_joint(ho, out, f"{side}_knee")[f] - _joint(ho, out, f"{side}_ankle")[f], true_u))
    beyond = []
    for side in ("left", "right"):
        w, tip = _joint(ht, truth, f"{side}_wrist")[:n], _joint(ht, truth, f"{side}_hand_tip")[:n]
        along = (tip - w) / np.linalg.norm(tip - w, axis=1, keepdims=True)
        beyond.append(np.sum((_joint(hb, blobs, f"{side}_hand")[:n] - w) * along, axis=1))
    subject = json.loads((root / "output" / "summary.json").read_text(encoding="utf-8"))["subject"]
    true_blob = float(np.nanmedian(np.concatenate(beyond)))
    got = subject.get("measured", {}).get("hand_blob_m", {}).get("value")
    return {
        "session": root.name,
        "shank_deg": {"median": float(np.median(measured)), "p90": float(np.percentile(measured, 90))} if measured else None,
        "ik_shank_deg": {"median": float(np.median(ik)), "p90": float(np.percentile(ik, 90))} if ik else None,
        "hand_blob_m": {"true": true_blob, "measured": got, "prior": 0.5 * subject["dims_m"]["hand"]},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path, help="processed synthetic session folders")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args(argv)
    rows = []
    for root in args.sessions:
        try:
            rows.append(measure(root))
        except (OSError, ValueError, KeyError, StopIteration) as exc:
            print(f"bench/limb_measures.py: {root}: cannot read it ({exc})", file=sys.stderr)
            return 2
    print(f"{'session':36s} {'shank deg med/p90':>18s} {'IK shank med/p90':>17s} {'hand blob cm true / measured / prior':>38s}")
    shank, ik_shank, blob_err, prior_err = [], [], [], []
    for r in rows:
        s, k, h = r["shank_deg"], r["ik_shank_deg"], r["hand_blob_m"]
        got = h["measured"]
        print(f"{r['session'][:36]:36s} {s['median']:8.1f} {s['p90']:8.1f} {k['median']:8.1f} {k['p90']:8.1f} "
              f"{100 * h['true']:12.1f} {'-' if got is None else f'{100 * got:.1f}':>11s} {100 * h['prior']:11.1f}")
        shank.append(s["median"])
        ik_shank.append(k["median"])
        if got is not None:
            blob_err.append(abs(got - h["true"]))
        prior_err.append(abs(h["prior"] - h["true"]))
    print(f"median over sessions: shank {np.median(shank):.1f} deg (IK's {np.median(ik_shank):.1f}); hand blob "
          f"|measured - true| {100 * np.median(blob_err):.1f} cm (prior's {100 * np.median(prior_err):.1f})"
          if blob_err else "")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
