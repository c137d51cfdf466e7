"""Benchmark: what in a session measures the head blob → pelvis distance (issue 14).

The pose stage hangs the pelvis (head_center + neck_height) below the fused head blob,
both from the prior's ratios of the stature; on the randomised draws that is 5.1 cm off
(median) and 6-7 cm too long on every Bandai draw, whose head joint sits 19-21 cm above
its neck where the prior puts 27-29 cm. For each processed synthetic session (made by
``bench/accuracy.py --randomise N --work DIR``) this prints the truth (the fused head blob
against the true pelvis / neck along the true trunk, as ``bench/subject_errors.py``) and
what each candidate measure predicts (cm, predicted minus true):

- ``prior``: head_center + neck_height of ``BodyDims.from_height(H, "mocap")``;
- ``reach``: the shoulders' height the wrists' reach fits (``PoseStage.calibrate``) taken
  as the shoulder joint's depth below the head blob, plus the prior's pelvis → shoulder;
- ``legs``: ``PoseConfig.fit_legs`` (the hip's height and the leg from the ankles' reach);
- ``stance``: the head blob's 90th-percentile height minus the prior's standing pelvis
  height (ankle_height + shank + thigh);
- ``collar``: head blob → collar, the first shirt pixels below the head blob along the
  body axis in each view (every 3rd frame), the ray's nearest point to the axis line;
  the median over views and frames. The studio's collar is the top of the shirt's trunk
  capsule, its radius above the neck joint; ``collar+B`` adds the half depth the shoulder
  slices assume for that capsule (``PoseConfig.chest_depth`` / 2 x H) to give head →
  neck, then the prior's neck_height.

    .venv/bin/python bench/head_neck.py /tmp/rand_work/*/

Reads the videos (about 10 s a 3-s session on the development machine). Exit code 0,
2 on unreadable sessions.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import ik_replay  # noqa: E402

from blobmocap.body.model import BodyDims  # noqa: E402
from blobmocap.conventions import BLOB_INDEX, COLOR_CLASSES, JOINT_INDEX  # noqa: E402
from blobmocap.stages.pose import PoseConfig, PoseStage  # noqa: E402

_SKIN, _SHIRT = COLOR_CLASSES.index("skin"), COLOR_CLASSES.index("shirt")
CANDIDATES = ("prior", "reach", "legs", "stance", "collar+B")


def collar_depth(image, cam, lut, head: np.ndarray, axis: np.ndarray, reach_m: float = 0.6) -> float:
    """m along ``axis`` (unit, up) from ``head`` down to the first run of 3 shirt pixels
    on the image line from the head's projection down the projected axis, in one view;
    NaN when the line does not start on skin or meets another class before the shirt."""
    uv = cam.project(np.array([head, head - reach_m * axis]))
    if not np.all(np.isfinite(uv)):
        return float("nan")
    n = int(np.ceil(np.linalg.norm(uv[1] - uv[0])))
    if n < 5:
        return float("nan")
    line = uv[0] + np.linspace(0.0, 1.0, n + 1)[:, None] * (uv[1] - uv[0])
    ij = np.round(line).astype(int)
    h, w = image.shape[:2]
    if np.any((ij[:, 0] < 0) | (ij[:, 0] >= w) | (ij[:, 1] < 0) | (ij[:, 1] >= h)):
        return float("nan")
    cls = lut.identify(image[ij[:, 1], ij[:, 0]][None])[0]
    if cls[0] != _SKIN:
        return float("nan")
    runs = np.flatnonzero((cls[:-2] == _SHIRT) & (cls[1:-1] == _SHIRT) & (cls[2:] == _SHIRT))
    if runs.size == 0:
        return float("nan")
    k = int(runs[0])
    if np.any((cls[:k] != _SKIN) & (cls[:k] != -1)):
        return float("nan")  # background, trousers or socks between: not the collar
    o, d = (x[0] for x in cam.rays(line[k][None].astype(np.float64)))
    a, w0 = -axis, head - o
    b = float(a @ d)
    if 1.0 - b * b < 1e-6:
        return float("nan")
    return float((b * (w0 @ d) - (w0 @ a)) / (1.0 - b * b))


def session_figures(root: Path) -> dict:
    from blobmocap.io.inputs import load_inputs  # noqa: PLC0415
    from blobmocap.io.video import iter_frames  # noqa: PLC0415
    from blobmocap.runtime.offline import RunSummary  # noqa: PLC0415

    ns = argparse.Namespace(truth_blobs=False, no_hints=False, seed=0, noise_cm=0.0)
    s = ik_replay.load_session(root, ns)
    t = s.truth
    neck, pel = t[:, JOINT_INDEX["neck"]], t[:, JOINT_INDEX["pelvis"]]
    ax = neck - pel
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    hb, tb = s.blobs[:, BLOB_INDEX["head"]], s.blobs[:, BLOB_INDEX["torso"]]
    true_hp = float(np.nanmedian(np.einsum("ij,ij->i", hb - pel, ax)))
    true_hn = float(np.nanmedian(np.einsum("ij,ij->i", hb - neck, ax)))
    prior = BodyDims.from_height(s.height_m, ratios="mocap")
    p0 = prior.head_center + prior.neck_height
    pred = {"prior": p0}
    for name, over in (("reach", {}), ("legs", {"fit_legs": True})):
        stage = PoseStage().open(prior, dataclasses.replace(PoseConfig.for_images(), **over))
        d = stage.calibrate(s.blobs, s.hints, s.slices, trunk_axes=s.trunk_axes).dims
        pred[name] = p0 - d.shoulder_height + prior.shoulder_height if name == "reach" else d.head_center + d.neck_height
    pred["stance"] = float(np.nanpercentile(hb[:, 2], 90)) - (prior.ankle_height + prior.shank + prior.thigh)
    inp = load_inputs(root, RunSummary(), warn_height=False)
    iters = [iter_frames(p) for p in inp.videos]
    depths = []
    for f in range(len(s.blobs)):
        images = [next(it, None) for it in iters]
        v = hb[f] - tb[f]
        if f % 3 or not np.all(np.isfinite(v)):
            continue
        axis = v / np.linalg.norm(v)
        depths += [collar_depth(im, cam, inp.lut, hb[f], axis) for cam, im in zip(inp.rig, images, strict=True)
                   if im is not None]
    collar = float(np.nanmedian(depths)) if np.isfinite(depths).any() else float("nan")
    half_depth = 0.5 * PoseConfig().chest_depth * s.height_m
    pred["collar+B"] = collar + half_depth + prior.neck_height
    return {"H": s.height_m, "true_head_to_pelvis": true_hp, "true_head_to_neck": true_hn, "collar": collar,
            "collar_views": int(np.isfinite(depths).sum()), "half_depth": half_depth, "predicted": pred}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench/head_neck.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("sessions", nargs="+", type=Path, help="processed synthetic session folders")
    ap.add_argument("--json", type=Path, default=None, help="write every figure as JSON here")
    args = ap.parse_args(argv)
    try:
        rows = {p.name: session_figures(p) for p in args.sessions}
    except (OSError, ValueError, KeyError) as exc:
        print(f"head_neck: {exc}", file=sys.stderr)
        return 2
    print("| session | H | head→pelvis | head→neck | collar | " + " | ".join(CANDIDATES) + " |")
    print("|---" * (5 + len(CANDIDATES)) + "|")
    for name, r in rows.items():
        cells = [f"{100 * (r['predicted'][c] - r['true_head_to_pelvis']):+.1f}" for c in CANDIDATES]
        print(f"| {name[:32]} | {r['H']:.2f} | {100 * r['true_head_to_pelvis']:.1f} | {100 * r['true_head_to_neck']:.1f}"
              f" | {100 * r['collar']:.1f} | " + " | ".join(cells) + " |")
    for c in CANDIDATES:
        e = np.array([r["predicted"][c] - r["true_head_to_pelvis"] for r in rows.values()])
        print(f"{c:9s} median |error| {100 * np.median(np.abs(e)):.1f} cm, worst {100 * np.max(np.abs(e)):.1f},"
              f" mean {100 * np.mean(e):+.1f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
