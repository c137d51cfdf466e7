"""Research benchmark: the trunk's forward lean, true against estimated (issue 3: what
limits the accuracy). Not a pipeline stage.

The pose stage's body axis is the head → torso direction tilted back by the head's
lean ``β0``, and β0 is measured over the session assuming the trunk is upright on
average (``PoseConfig.trunk_lean_rad``, stages/pose.py ``estimate_subject``). A session
whose trunk leans the whole time (a run) therefore gets an upright trunk, and its
shoulders and pelvis are off by the lean times the trunk's length.

For each processed session this prints the median forward lean (degrees) of the
pelvis → neck direction, from the world vertical, in the plane of the body's forward
direction (the hips' line crossed with up), for ``truth/joints3d.csv`` and
``output/joints3d.csv``, the median of the per-frame difference, and the shoulders'
median error (cm); ``--json`` writes the same.

    .venv/bin/python bench/trunk_lean.py DIR/*/
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from blobmocap.conventions import JOINT_INDEX, xyz_columns
from blobmocap.errors import InputError
from blobmocap.io.csvio import read_csv


def joints(path: Path) -> np.ndarray:
    """(F, J, 3) m from a joints3d.csv (conventions.JOINTS order)."""
    header, data = read_csv(path)
    col = {c: i for i, c in enumerate(header)}
    names = sorted(JOINT_INDEX, key=JOINT_INDEX.get)
    return np.stack([data[:, [col[c] for c in xyz_columns([n])]] for n in names], axis=1)


def forward_lean_deg(xyz: np.ndarray) -> np.ndarray:
    """(F,) degrees: the pelvis → neck direction's lean from the vertical towards the
    body's front (positive: leaning forward); the front is (left hip - right hip) x up."""
    j = JOINT_INDEX
    axis = xyz[:, j["neck"]] - xyz[:, j["pelvis"]]
    hips = xyz[:, j["left_hip"]] - xyz[:, j["right_hip"]]
    front = np.stack([hips[:, 1], -hips[:, 0], np.zeros(len(hips))], axis=1)  # hips x up
    with np.errstate(invalid="ignore", divide="ignore"):
        front /= np.linalg.norm(front, axis=1, keepdims=True)
    return np.degrees(np.arctan2((axis * front).sum(axis=1), axis[:, 2]))


def session_figures(root: Path) -> dict:
    truth = joints(root / "truth" / "joints3d.csv")
    est = joints(root / "output" / "joints3d.csv")
    n = min(len(truth), len(est))
    truth, est = truth[:n], est[:n]
    lt, le = forward_lean_deg(truth), forward_lean_deg(est)
    j = JOINT_INDEX
    shoulders = np.linalg.norm(est[:, [j["left_shoulder"], j["right_shoulder"]]]
                               - truth[:, [j["left_shoulder"], j["right_shoulder"]]], axis=2)
    return {
        "true_lean_deg": float(np.nanmedian(lt)),
        "estimated_lean_deg": float(np.nanmedian(le)),
        "abs_difference_deg": float(np.nanmedian(np.abs(lt - le))),
        "shoulders_median_cm": float(np.nanmedian(shoulders) * 100),
        "frames": int(n),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path, help="processed sessions (truth/ and output/joints3d.csv)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    out = {}
    print(f"{'session':44s} {'true':>6s} {'ours':>6s} {'|diff|':>6s} {'shoulders cm':>12s}")
    for root in args.sessions:
        for name in ("truth/joints3d.csv", "output/joints3d.csv"):
            if not (root / name).is_file():
                print(f"trunk_lean: {root / name}: not found (a processed synthetic session is needed)", file=sys.stderr)
                return 2
        try:
            fig = session_figures(root)
        except (InputError, KeyError, ValueError) as exc:  # a CSV without the joints' columns
            print(f"trunk_lean: {root}: cannot read the joints ({exc})", file=sys.stderr)
            return 2
        out[root.name] = fig
        print(f"{root.name[:44]:44s} {fig['true_lean_deg']:6.1f} {fig['estimated_lean_deg']:6.1f} "
              f"{fig['abs_difference_deg']:6.1f} {fig['shoulders_median_cm']:12.2f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
