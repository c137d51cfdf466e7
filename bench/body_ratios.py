"""Body proportions of real mocap skeletons: the ``"mocap"`` ratios of ``BodyDims.from_height``.

Every clip of ``shared/data`` (CMU BVH + ASF/AMC, Bandai dataset-1 and -2) is retargeted
onto our joints at a stature of 1.70 m (``body.retarget.load_motion``, the same as
``blobmocap synth`` does) and measured with ``BodyDims.from_joints`` (per-frame joint
distances, medians over frames). Clips are grouped by *skeleton*: all Bandai clips share
one skeleton ("proportion alignment", SOURCE.md), and the CMU clips come from three
subjects (01, 11, 131). A skeleton's value is the median over its clips; the ratio is the
mean over the skeletons (each skeleton counts once, however many clips it has) divided
by 1.70 m. Four skeletons is a small sample: the spread between them is printed, and the
leave-one-skeleton-out means (the ratios a skeleton would get if it had not been among
the four) are what ``bench/ik_replay.py --loso`` uses to measure the prior on subjects it
was not derived from.

``ankle_height`` (median over frames of the lower ankle's height) depends on the motion
(a sprint lifts it), so for it the skeleton's value is the median over its clips.

    .venv/bin/python bench/body_ratios.py            # table + the ratios to paste
    .venv/bin/python bench/body_ratios.py --json out.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from blobmocap.body.model import BodyDims
from blobmocap.body.retarget import load_motion

ROOT = Path(__file__).resolve().parents[1]
STATURE_M = 1.70
FIELDS = tuple(f.name for f in dataclasses.fields(BodyDims))


def skeleton_of(name: str) -> str:
    """The skeleton a clip (file or session name) was captured on: bandai, cmu01, cmu11, cmu131."""
    stem = Path(name).name
    if stem.startswith("dataset-"):
        return "bandai"
    subject = stem.split("_")[0]
    return f"cmu{subject}" if subject.isdigit() else "other"


def shared_data() -> Path:
    """``$BLOBMOCAP_SHARED`` (the shared folder or its data/), else ``<repo>/../shared/data``."""
    env = os.environ.get("BLOBMOCAP_SHARED")
    for p in ([Path(env) / "data", Path(env)] if env else []) + [ROOT.parent / "shared" / "data"]:
        if p.is_dir():
            return p
    raise FileNotFoundError("shared/data not found (set BLOBMOCAP_SHARED)")


def clips(data: Path | None = None) -> list[Path]:
    """Every real clip of shared/data: Bandai BVH, CMU BVH and ASF/AMC."""
    data = shared_data() if data is None else data
    found = sorted((data / "bandai_namco_motion").glob("dataset-*/*.bvh"))
    found += sorted((data / "cmu_mocap" / "bvh").glob("*.bvh"))
    found += sorted((data / "cmu_mocap" / "asf_amc").glob("*.amc"))
    return found


@lru_cache(maxsize=1)
def per_skeleton() -> dict[str, dict[str, float]]:
    """{skeleton: {field: m at 1.70 m stature}} (median over the skeleton's clips)."""
    by: dict[str, list[dict[str, float]]] = {}
    for path in clips():
        dims = BodyDims.from_joints(load_motion(path, height_m=STATURE_M).joints)
        by.setdefault(skeleton_of(path.name), []).append(dataclasses.asdict(dims))
    return {k: {f: float(np.median([d[f] for d in v])) for f in FIELDS} for k, v in sorted(by.items())}


def ratios(exclude: str | None = None) -> dict[str, float]:
    """Mean over skeletons (optionally leaving ``exclude`` out) of field / stature."""
    skel = {k: v for k, v in per_skeleton().items() if k != exclude}
    return {f: float(np.mean([v[f] for v in skel.values()])) / STATURE_M for f in FIELDS}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/body_ratios.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    sk = per_skeleton()
    drillis = dataclasses.asdict(BodyDims.from_height(1.0, ratios="drillis"))
    print(f"{'field':20s} " + " ".join(f"{k:>8s}" for k in sk) + f" {'mean/H':>8s} {'sd/H':>7s} {'drillis':>8s}")
    mean = ratios()
    for f in FIELDS:
        vals = np.array([v[f] for v in sk.values()]) / STATURE_M
        print(f"{f:20s} " + " ".join(f"{v * STATURE_M:8.3f}" for v in vals) + f" {mean[f]:8.4f} {vals.std():7.4f} {drillis[f]:8.4f}")
    print("\nleave-one-skeleton-out error of the mean ratio, m at 1.70 m (held-out skeleton's value - mean of the others):")
    for k in sk:
        r = ratios(exclude=k)
        print(f"  {k:8s} " + ", ".join(f"{f}={(sk[k][f] - r[f] * STATURE_M) * 100:+.1f}cm" for f in FIELDS))
    print("\nratios (paste into model.py MOCAP_RATIOS):")
    for f in FIELDS:
        print(f'    "{f}": {mean[f]:.4f},')
    if args.json:
        doc = {"per_skeleton_m": sk, "ratios": mean, "loso": {k: ratios(exclude=k) for k in sk}}
        args.json.write_text(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
