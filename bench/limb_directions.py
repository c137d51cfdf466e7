"""Research benchmark: can the sleeve and the trouser leg above a cuff give the forearm's
and the shank's direction? (issue 3 item 7: "the sleeve and trouser pixels in every view
constrain elbows, knees"; the next step after the side checks.)

The IK places an elbow (knee) from the shoulder (hip), the wrist (ankle) goal and a swivel
model: the elbow's swivel about the shoulder-wrist line is the part no blob sees. The
forearm's direction would fix it: the elbow is the wrist minus the forearm's length along
it. This script measures, on processed sessions (``bench/accuracy.py --work DIR`` makes
them), how well the images give that direction, before any of it goes into the pipeline:

1. per frame (every ``--every``-th), limb and view: the fused cuff point (``cuffs3d.csv``)
   and the hand/foot blob (``blobs3d.csv``) projected into the view; the shirt (arms) or
   trouser (legs) pixels of the frame (the session's colour table) in the annulus from
   ``--inner`` to ``--outer`` metres around the cuff, at the cuff's depth, on the far side
   from the hand (arms) or from a point 10 cm below the hem (legs: the foot points
   forward, off the shank's line), of the class's connected region that reaches the cuff.
   A view is left out where that region also reaches the other limb's cuff, or crosses
   the outer circle much wider than a limb (the trunk's shirt, the other trouser leg).
   The limb's direction in the image runs from the centroid of those pixels in the
   annulus' inner half to that of its outer half: both lie on the limb's axis, where the
   cuff point itself is 1-4 cm off it;
2. each view with at least ``--min-px`` pixels in each half gives a plane through its
   camera centre containing the limb's 3-D direction; two or more planes at least ~16°
   apart give the direction (the smallest singular vector of their normals), turned to
   point up the limb;
3. against the truth (elbow - wrist, knee - ankle): the angle, and the elbow/knee the IK
   would place with the swivel that direction measures (on the circle of the output's
   own shoulder/hip, wrist/ankle and link lengths, nearest the wrist/ankle plus the
   forearm/shank along it: ``on_circle``), against the output's own elbow/knee.

The figures bound what a swivel taken from this measurement could buy. Its choices (the
connected region, the two halves, the width test) were made looking at two of the four
benchmark clips (the wave and 11_01); the README quotes the four.

Usage: ``python bench/limb_directions.py DIR/*/ [--every 3] [--out bench/results]``
(sessions processed by ``blobmocap process``: they need calibration, videos, colors.toml,
truth/ and output/). Prints per session and pooled, writes ``limb_directions.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import cv2
import numpy as np

from blobmocap.conventions import COLOR_CLASSES, JOINTS
from blobmocap.errors import InputError
from blobmocap.io.csvio import read_csv

LIMBS = (  # name, cuff column, blob, joint above the cuff, the cuff's joint, colour class
    ("left_forearm", "left_wrist", "left_hand", "left_elbow", "left_wrist", "shirt"),
    ("right_forearm", "right_wrist", "right_hand", "right_elbow", "right_wrist", "shirt"),
    ("left_shank", "left_ankle", "left_foot", "left_knee", "left_ankle", "trousers"),
    ("right_shank", "right_ankle", "right_foot", "right_knee", "right_ankle", "trousers"),
)


#: the joint at the top of each limb (the IK's root of the elbow/knee circle)
ROOT = {"left_elbow": "left_shoulder", "right_elbow": "right_shoulder", "left_knee": "left_hip",
        "right_knee": "right_hip"}


def on_circle(root: np.ndarray, mid: np.ndarray, end: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The middle joint the IK would place with the swivel the direction ``u`` (end →
    mid) measures: on the circle of the output's own links (root → mid, mid → end) about
    the root → end line, at the circle's point nearest to ``end + |mid - end| u``. Only
    the swivel changes: the output's root, end and link lengths are kept."""
    axis = end - root
    L = np.linalg.norm(axis)
    a = axis / L
    l1, l2 = np.linalg.norm(mid - root), np.linalg.norm(end - mid)
    x = (l1**2 - l2**2 + L**2) / (2 * L)  # the circle's centre along the axis
    r = math.sqrt(max(l1**2 - x**2, 0.0))
    target = end + l2 * u
    off = (target - root) - ((target - root) @ a) * a  # the target's offset from the axis
    n = np.linalg.norm(off)
    if n < 1e-9:
        return mid
    return root + x * a + r * off / n


def _points(path: Path, names) -> np.ndarray:
    cols, data = read_csv(path)
    return np.stack([data[:, [cols.index(f"{n}_{k}") for k in "xyz"]] for n in names], axis=1)


def _column(path: Path, name: str) -> np.ndarray:
    cols, data = read_csv(path)
    return data[:, cols.index(name)]


def image_direction(classes: np.ndarray, cls: int, cuff_uv, tip_uv, inner_px: float, outer_px: float, min_px: int,
                    other_uv=None, max_ring: float = 1.5):
    """The limb's direction in one view: unit (2,) from the centroid of the class's pixels
    in the inner half of the annulus [inner_px, outer_px] around the cuff to that of its
    outer half, on the side away from ``tip_uv``; None with fewer than ``min_px`` pixels, when the region that reaches
    the cuff also reaches ``other_uv`` (the other limb's cuff: the two overlap here), or
    when it crosses the outer circle over more than ``max_ring`` limb widths (2 x the
    inner radius, the ring 1.5 px deep: about 3 px per px of width)."""
    h, w = classes.shape
    cu, cv = float(cuff_uv[0]), float(cuff_uv[1])
    r = int(math.ceil(outer_px))
    x0, x1, y0, y1 = max(int(cu) - r, 0), min(int(cu) + r + 1, w), max(int(cv) - r, 0), min(int(cv) + r + 1, h)
    if x1 <= x0 or y1 <= y0:
        return None
    # only the class's region that reaches the cuff: not the other leg's trousers or the
    # trunk's shirt next to it (their own connected regions in the crop)
    mask = (classes[y0:y1, x0:x1] == cls).astype(np.uint8)
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    yy, xx = np.mgrid[y0:y1, x0:x1]
    near = (xx - cu) ** 2 + (yy - cv) ** 2 <= (inner_px + 2.0) ** 2
    own = np.setdiff1d(np.unique(labels[near & (mask > 0)]), [0])
    if other_uv is not None and np.all(np.isfinite(other_uv)):
        ox, oy = int(round(other_uv[0])) - x0, int(round(other_uv[1])) - y0
        if 0 <= ox < x1 - x0 and 0 <= oy < y1 - y0 and labels[oy, ox] in own:
            return None
    region = np.isin(labels, own) & (mask > 0)
    # a limb crosses the annulus' outer circle once, about two radii wide (the inner
    # radius, ~ the limb's radius x 1); a region much wider there is the trunk or the
    # other limb joined to it: left out
    ring = region & ((xx - cu) ** 2 + (yy - cv) ** 2 >= (outer_px - 1.5) ** 2) & (
        (xx - cu) ** 2 + (yy - cv) ** 2 <= outer_px**2)
    if ring.sum() > max_ring * 2.0 * inner_px * 3.0:
        return None
    ys, xs = np.nonzero(region)
    dx, dy = xs + x0 - cu, ys + y0 - cv
    d2 = dx * dx + dy * dy
    away = (dx * (tip_uv[0] - cu) + dy * (tip_uv[1] - cv)) < 0
    # two rings' centroids, both on the limb's axis: their difference does not carry the
    # cuff point's own offset from the axis (1-4 cm sideways on the benchmark renders)
    mid2 = (0.5 * (inner_px + outer_px)) ** 2
    near_ring = (d2 >= inner_px**2) & (d2 < mid2) & away
    far_ring = (d2 >= mid2) & (d2 <= outer_px**2) & away
    if near_ring.sum() < min_px or far_ring.sum() < min_px:
        return None
    e = np.array([dx[far_ring].mean() - dx[near_ring].mean(), dy[far_ring].mean() - dy[near_ring].mean()])
    n = np.linalg.norm(e)
    return e / n if n > 1e-9 else None


def direction_from_views(planes: list[np.ndarray]) -> np.ndarray | None:
    """The 3-D direction in every plane (unit normals, (3,) each), least squares; None
    for fewer than two or planes too nearly parallel to tell (singular values)."""
    if len(planes) < 2:
        return None
    _, s, vt = np.linalg.svd(np.array(planes))
    if s[1] < 0.2:  # every plane within ~16° of the first: the line in them is not fixed
        return None
    return vt[-1]


def measure(session: Path, args) -> dict:
    from blobmocap.io.video import iter_frames  # noqa: PLC0415
    from blobmocap.runtime.offline import RunSummary, load_pipeline_inputs  # noqa: PLC0415

    paths, rig, info, sources, n_frames, lut, _ = load_pipeline_inputs(session, RunSummary())
    out, truth = session / "output", session / "truth"
    cuffs = _points(out / "cuffs3d.csv", [c for _, c, *_ in LIMBS])
    cuff_views = np.stack([_column(out / "cuffs3d.csv", f"{c}_views") for _, c, *_ in LIMBS], axis=1)
    blobs = _points(out / "blobs3d.csv", [b for _, _, b, *_ in LIMBS])
    tj, oj = _points(truth / "joints3d.csv", JOINTS), _points(out / "joints3d.csv", JOINTS)
    ji = {n: i for i, n in enumerate(JOINTS)}
    iters = [iter_frames(p) for p in sources]
    per = {name: {"angle_deg": [], "joint_cm_measured": [], "joint_cm_output": []} for name, *_ in LIMBS}
    tried = {name: 0 for name, *_ in LIMBS}
    for f in range(min(n_frames, len(tj))):
        images = [next(it, None) for it in iters]
        if f % args.every:
            continue
        classes = [None if im is None else lut.identify(im) for im in images]
        for li, (name, _, _, upper, lower, cls_name) in enumerate(LIMBS):
            cuff, tip = cuffs[f, li], blobs[f, li]
            if not (cuff_views[f, li] >= 2 and np.all(np.isfinite(cuff)) and np.all(np.isfinite(tip))):
                continue
            tried[name] += 1
            cls = COLOR_CLASSES.index(cls_name)
            planes = []
            for cam, c in zip(rig, classes):
                if c is None:
                    continue
                # the side to look on: away from the hand (on the forearm's line), for a leg
                # away from a point below the hem (the foot points forward, off the shank)
                away_from = tip if cls_name == "shirt" else cuff - np.array([0.0, 0.0, 0.10])
                other = cuffs[f, li ^ 1]
                uv = cam.project(np.array([cuff, away_from, other]))
                depth = float(cam.to_cam(cuff[None])[0, 2])
                if not (np.all(np.isfinite(uv[:2])) and depth > 0.1):
                    continue
                fpx = float(cam.K[0, 0])
                e = image_direction(c, cls, uv[0], uv[1], args.inner * fpx / depth, args.outer * fpx / depth, args.min_px,
                                    other_uv=uv[2])
                if e is None:
                    continue
                o, d = cam.rays(np.array([uv[0], uv[0] + 10.0 * e]))
                normal = np.cross(d[0], d[1])
                nn = np.linalg.norm(normal)
                if nn > 1e-9:
                    planes.append(normal / nn)
            u = direction_from_views(planes)
            if u is None:
                continue
            if u @ (cuff - tip) < 0:
                u = -u  # up the limb: away from the hand / foot
            true = tj[f, ji[upper]] - tj[f, ji[lower]]
            true /= np.linalg.norm(true)
            per[name]["angle_deg"].append(math.degrees(math.acos(min(max(float(u @ true), -1.0), 1.0))))
            placed = on_circle(oj[f, ji[ROOT[upper]]], oj[f, ji[upper]], oj[f, ji[lower]], u)
            per[name]["joint_cm_measured"].append(100 * float(np.linalg.norm(placed - tj[f, ji[upper]])))
            per[name]["joint_cm_output"].append(100 * float(np.linalg.norm(oj[f, ji[upper]] - tj[f, ji[upper]])))
    return {"session": session.name, "tried": tried, "per": per}


def _summary(per: dict, tried: int) -> dict:
    a = np.asarray(per["angle_deg"])
    if a.size == 0:
        return {"measured_frac": 0.0}
    m, o = np.asarray(per["joint_cm_measured"]), np.asarray(per["joint_cm_output"])
    return {
        "measured_frac": a.size / max(tried, 1),
        "angle_median_deg": float(np.median(a)),
        "angle_p90_deg": float(np.percentile(a, 90)),
        "under_15deg_frac": float((a < 15).mean()),
        "joint_median_cm_measured": float(np.median(m)),
        "joint_median_cm_output": float(np.median(o)),
        "better_frac": float((m < o).mean()),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sessions", nargs="+", type=Path)
    p.add_argument("--every", type=int, default=3, help="every n-th frame (default 3)")
    p.add_argument("--inner", type=float, default=0.04, help="annulus inner radius, m (default 0.04)")
    p.add_argument("--outer", type=float, default=0.14, help="annulus outer radius, m (default 0.14)")
    p.add_argument("--min-px", type=int, default=15, help="fewest pixels for a view's direction (default 15)")
    p.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = p.parse_args(argv)
    results = []
    try:
        for s in args.sessions:
            r = measure(s, args)
            results.append(r)
            line = "  ".join(
                f"{n}: {_summary(v, r['tried'][n]).get('angle_median_deg', float('nan')):5.1f}°"
                for n, v in r["per"].items()
            )
            print(f"{s.name[:34]:34s} median angle  {line}")
    except InputError as e:
        print(f"limb_directions: {e}", file=sys.stderr)
        return 2
    pooled = {}
    for name, *_ in LIMBS:
        merged = {k: sum((r["per"][name][k] for r in results), []) for k in ("angle_deg", "joint_cm_measured",
                                                                                "joint_cm_output")}
        pooled[name] = _summary(merged, sum(r["tried"][name] for r in results))
    print("pooled (measured: the share of frames with a cuff that got a direction from >= 2 views):")
    for name, s in pooled.items():
        if "angle_median_deg" not in s:
            print(f"  {name:14s} no direction measured")
            continue
        print(
            f"  {name:14s} measured {100 * s['measured_frac']:5.1f} %  angle median {s['angle_median_deg']:5.1f}° "
            f"p90 {s['angle_p90_deg']:5.1f}°  under 15° {100 * s['under_15deg_frac']:5.1f} %  "
            f"joint median {s['joint_median_cm_measured']:5.2f} cm placed from it vs {s['joint_median_cm_output']:5.2f} "
            f"output (better on {100 * s['better_frac']:4.1f} % of frames)"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    doc = {"settings": {k: v for k, v in vars(args).items() if k not in ("sessions", "out")},
           "sessions": [r["session"] for r in results], "pooled": pooled}
    (args.out / "limb_directions.json").write_text(json.dumps(doc, indent=2))
    print(f"wrote {args.out / 'limb_directions.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
