"""The characteristic angle from real motion capture (METHOD.md §6.1, the seed's Fig. 4).

For real clips retargeted onto our joints at 1.70 m (``body.retarget.load_motion``), for
each arm and leg and every frame: goal = wrist (ankle) relative to the shoulder (hip) in
the body frame of the real pelvis, hips, shoulders and neck
(``ik.body_frame_from_joints``), the link lengths of that frame, and the swivel (the
characteristic angle) that puts the model's elbow (knee) closest to the real one. The
seed found it by a 1-D search; it is found here in closed form (``ik.swivel_angle``, the
same chart as ``model.swivel_of``) and checked against a 1-D grid search.

Then:

1. elbow/knee error with the optimal angle: 0 up to rounding, since with the frame's
   own link lengths the optimal angle reproduces the triangle exactly (the seed's 4 cm
   came from marker noise); with the seed's set-up (fixed link lengths, 1 cm marker
   noise) for comparison;
2. with the best *constant* angle (the seed's model), fit on the training clips;
3. with a smooth function of the goal direction (``ik.SwivelModel`` kind "pole": a
   ridge-regularised polynomial pole vector in the unit direction, mirrored left/right),
   degree (<= 3) and ridge chosen by leave-one-clip-out on the training clips;
4. end to end: the whole IK (``stages.pose.solve_sequence``) on blobs made from the real
   joints, MPJPE of the 12 limb joints, for each swivel model, without and with exact
   wrist/ankle hints.

Training clips: Bandai dataset-1 (6) + CMU 131_01; held out: Bandai dataset-2 (7), CMU
01_01, CMU 131_02. Data are read from ../shared and never copied. If the smooth model
beats the constant on the held-out clips, its coefficients (derived numbers only) are
written to ``src/blobmocap/body/swivel_model.json``, the IK's default.

    .venv/bin/python bench/characteristic_angle.py [--fps 30] [--no-save-model] [--no-ik]

Writes bench/results/characteristic_angle.json and characteristic_angle_*.png.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from blobmocap.body import ik
from blobmocap.body.blobs import blob_centres
from blobmocap.body.model import BodyDims, rotation_matrix, swivel_of
from blobmocap.body.retarget import load_motion
from blobmocap.conventions import JOINT_INDEX, LIMB_JOINTS, LIMBS
from blobmocap.stages.pose import PoseConfig, solve_sequence

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
RESULTS = ROOT / "bench" / "results"
HEIGHT_M = 1.70
BANDAI = DATA / "bandai_namco_motion"
CMU = DATA / "cmu_mocap" / "bvh"
TRAIN = [*sorted((BANDAI / "dataset-1").glob("*.bvh")), CMU / "131_01.bvh"]
TEST = [*sorted((BANDAI / "dataset-2").glob("*.bvh")), CMU / "01_01.bvh", CMU / "131_02.bvh"]
#: Pole-model degrees tried (capped at 3: the stage evaluates the model a dozen times per
#: frame; degree 4 was no better in leave-one-clip-out).
DEGREES = (0, 1, 2, 3)
RIDGES = (1e-3, 1e-2, 1e-1, 1.0)
KINDS = ("arm", "leg")
#: Limb slots (conventions.LIMBS order) of each kind.
SLOTS = {"arm": (0, 1), "leg": (2, 3)}


def clip_name(path: Path) -> str:
    return path.stem.replace("dataset-", "d").replace("_normal_001", "").replace("_active_001", "")


# ---------------------------------------------------------------------------- data
def limb_geometry(joints: np.ndarray) -> dict[str, np.ndarray]:
    """Body-frame limb geometry of real joints (F, J, 3).

    Returns R (F, 3, 3) world_from_body; root, mid, end (F, 4, 3) m body frame relative
    to the limb root (root = 0); d (F, 4, 3) unit root → end; l1, l2 (F, 4) m.
    """
    R = ik.body_frame_from_joints(joints)
    idx = np.array([[JOINT_INDEX[n] for n in limb[1:]] for limb in LIMBS])  # (4, 3)
    pts = joints[:, idx]  # (F, 4, 3 joints, 3)
    rel = pts - pts[:, :, :1]
    rel_b = np.einsum("fji,flkj->flki", R, rel)  # R^T x
    mid, end = rel_b[:, :, 1], rel_b[:, :, 2]
    return {
        "R": R,
        "mid": mid,
        "end": end,
        "d": end / np.linalg.norm(end, axis=-1, keepdims=True),
        "l1": np.linalg.norm(mid, axis=-1),
        "l2": np.linalg.norm(end - mid, axis=-1),
        "world": pts,
    }


def load_clip(path: Path, fps: float) -> dict:
    motion = load_motion(path, height_m=HEIGHT_M)
    if motion.fps > fps * 1.01:
        motion = motion.resample(fps)
    g = limb_geometry(motion.joints)
    g["joints"] = motion.joints
    g["name"] = clip_name(path)
    g["fps"] = motion.fps
    g["optimal"] = ik.swivel_angle(g["d"], g["mid"])  # (F, 4)
    return g


def elbow_error(g: dict, swivel: np.ndarray) -> np.ndarray:
    """|model mid - real mid| (F, 4) m with the frame's own link lengths and this swivel."""
    root = np.zeros_like(g["end"])
    mid, _ = ik.middle_joint(root, g["end"], g["l1"], g["l2"], swivel)
    return np.linalg.norm(mid - g["mid"], axis=-1)


# ---------------------------------------------------------------------- the models
def fit_constant(clips: list[dict]) -> np.ndarray:
    """Per kind, the angle minimising the mean elbow/knee error over all frames (4,)."""
    grid = np.radians(np.arange(-180.0, 180.0, 0.5))
    out = np.zeros(4)
    for kind, slots in SLOTS.items():
        cost = np.zeros(grid.size)
        for g in clips:
            for s in slots:
                # Error of a swivel x: chord on the elbow's circle, r |e(x) - e(opt)|.
                r = offset_radius(g)[:, s]
                cost += (r[None] * 2.0 * np.abs(np.sin(0.5 * (grid[:, None] - g["optimal"][None, :, s])))).sum(1)
        best = grid[np.argmin(cost)]
        for s in slots:
            out[s] = best
    return out


def offset_radius(g: dict) -> np.ndarray:
    """(F, 4) m, the radius of the elbow's circle: distance of mid from the root → end line."""
    mid, d = g["mid"], g["d"]
    return np.linalg.norm(mid - (mid * d).sum(-1, keepdims=True) * d, axis=-1)


def _design(g: dict, kind: str, exponents: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Features (N, K), targets (N, 3) unit elbow offsets, weights (N,) of a kind, mirrored."""
    feats, targets, weights = [], [], []
    for s in SLOTS[kind]:
        mirror = np.array([1.0, 1.0 if s % 2 == 0 else -1.0, 1.0])
        d, mid = g["d"][:, s] * mirror, g["mid"][:, s] * mirror
        off = mid - (mid * d).sum(-1, keepdims=True) * d
        r = np.linalg.norm(off, axis=-1)
        good = r > 1e-6
        feats.append(np.prod(d[good, None, :] ** exponents, axis=-1))
        targets.append(off[good] / r[good, None])
        weights.append(r[good])
    return np.concatenate(feats), np.concatenate(targets), np.concatenate(weights)


def fit_pole(clips: list[dict], degree: int, ridge: float, constant: np.ndarray) -> ik.SwivelModel:
    """Ridge least squares of the pole vector onto the real elbow/knee offset directions.

    Each frame counts with the weight r² (r = the elbow circle's radius: a straight limb
    says nothing about the swivel), normalised so that ``ridge`` is per unit weight.
    """
    exps = ik.monomial_exponents(degree)
    coef = {}
    for kind in KINDS:
        X, Y, w = zip(*(_design(g, kind, exps) for g in clips), strict=True)
        X, Y, w = np.concatenate(X), np.concatenate(Y), np.concatenate(w) ** 2
        w = w / w.mean()
        A = X.T @ (w[:, None] * X) + ridge * X.shape[0] * np.eye(X.shape[1])
        coef[kind] = np.linalg.solve(A, X.T @ (w[:, None] * Y))
    return ik.SwivelModel(
        "pole", constant, exponents=exps, coef_arm=coef["arm"], coef_leg=coef["leg"],
        description=f"pole vector, degree {degree}, ridge {ridge:g}",
    )


def model_error(g: dict, model: ik.SwivelModel) -> np.ndarray:
    return elbow_error(g, model.angle(g["d"]))


def stats_cm(err: np.ndarray) -> dict[str, float]:
    err = 100.0 * err
    return {"median": float(np.median(err)), "mean": float(err.mean()), "p95": float(np.percentile(err, 95))}


def select_pole(train: list[dict], constant: np.ndarray) -> tuple[int, float, dict]:
    """Degree and ridge by leave-one-clip-out mean elbow+knee error on the training clips."""
    table = {}
    for degree in DEGREES:
        for ridge in RIDGES:
            errs = {k: [] for k in KINDS}
            for i, held in enumerate(train):
                model = fit_pole(train[:i] + train[i + 1 :], degree, ridge, constant)
                e = model_error(held, model)
                for kind, slots in SLOTS.items():
                    errs[kind].append(e[:, slots].ravel())
            table[(degree, ridge)] = {k: float(np.concatenate(v).mean()) for k, v in errs.items()}
    best = {k: min(table, key=lambda key, k=k: table[key][k]) for k in KINDS}
    return best, {f"{d}/{r:g}": v for (d, r), v in table.items()}


def combine(arm: ik.SwivelModel, leg: ik.SwivelModel, constant: np.ndarray) -> ik.SwivelModel:
    """One model with arm coefficients of one fit and leg coefficients of another."""
    ka, kl = arm.exponents.shape[0], leg.exponents.shape[0]
    exps = arm.exponents if ka >= kl else leg.exponents
    # Pad the smaller basis with zero rows (both are prefixes of the same monomial order).
    def pad(c: np.ndarray) -> np.ndarray:
        return np.vstack([c, np.zeros((exps.shape[0] - c.shape[0], 3))])

    return ik.SwivelModel(
        "pole", constant, exponents=exps, coef_arm=pad(arm.coef_arm), coef_leg=pad(leg.coef_leg),
        description=f"arms: {arm.description}; legs: {leg.description}",
    )


# ----------------------------------------------------------------------- end to end
def ik_mpjpe(g: dict, model: ik.SwivelModel, hints: bool, dims: BodyDims, hint_swivel: float = 0.0) -> dict:
    """MPJPE (cm) of the 12 limb joints of the full IK on blobs from the real joints.

    hints : give the real wrists/ankles as exact hints.  hint_swivel : the stage's
    ``hint_swivel_weight`` (1 = the swivel the hints measure).
    """
    joints = g["joints"]
    xyz = blob_centres(joints)
    h = None
    if hints:
        h = joints[:, [JOINT_INDEX[n] for n in ("left_wrist", "right_wrist", "left_ankle", "right_ankle")]]
    t0 = time.perf_counter()
    dofs, fitted = solve_sequence(xyz, h, dims, PoseConfig(swivel=model, hint_swivel_weight=hint_swivel))
    per_frame_ms = 1e3 * (time.perf_counter() - t0) / len(joints)
    idx = [JOINT_INDEX[n] for n in LIMB_JOINTS]
    err = np.linalg.norm(fitted[:, idx] - joints[:, idx], axis=-1)
    mids = [JOINT_INDEX[n] for n in ("left_elbow", "right_elbow", "left_knee", "right_knee")]
    R = rotation_matrix(dofs[:, 3:6])
    heading_err = np.degrees(np.abs(ik.wrap(np.arctan2(R[:, 1, 0], R[:, 0, 0]) - np.arctan2(g["R"][:, 1, 0], g["R"][:, 0, 0]))))
    return {
        "mpjpe_cm": float(100 * err.mean()),
        "elbow_knee_cm": float(100 * np.linalg.norm(fitted[:, mids] - joints[:, mids], axis=-1).mean()),
        "heading_err_deg_median": float(np.median(heading_err)),
        "ms_per_frame": per_frame_ms,
    }


# -------------------------------------------------------------------------- figures
def plot_all(train: list[dict], test: list[dict], models: dict[str, ik.SwivelModel], results: dict) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    clips = train + test
    # Fig. 4 analogue: optimal angle over goal direction (lat/lon), each limb kind.
    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    for row, (limb_slot, title) in enumerate(((1, "right arm"), (3, "right leg"))):
        lat = np.concatenate([np.degrees(np.arcsin(np.clip(g["d"][:, limb_slot, 2], -1, 1))) for g in clips])
        lon = np.concatenate([np.degrees(np.arctan2(g["d"][:, limb_slot, 1], g["d"][:, limb_slot, 0])) for g in clips])
        opt = np.concatenate([np.degrees(g["optimal"][:, limb_slot]) for g in clips])
        r = np.concatenate([offset_radius(g)[:, limb_slot] for g in clips])
        keep = r > 0.02  # nearly straight limbs have no meaningful swivel
        sc = axes[row, 0].scatter(lon[keep], lat[keep], c=opt[keep], cmap="twilight", vmin=-180, vmax=180, s=4)
        axes[row, 0].set(xlabel="longitude of goal direction (deg)", ylabel="latitude (deg)",
                         title=f"{title}: optimal characteristic angle (deg), all clips")
        fig.colorbar(sc, ax=axes[row, 0])
        pole = models["pole"]
        grid_lat, grid_lon = np.meshgrid(np.radians(np.linspace(-89, 89, 90)), np.radians(np.linspace(-180, 180, 181)))
        d = np.stack([np.cos(grid_lat) * np.cos(grid_lon), np.cos(grid_lat) * np.sin(grid_lon), np.sin(grid_lat)], -1)
        d4 = np.repeat(d[..., None, :], 4, axis=-2)
        ang = np.degrees(pole.angle(d4)[..., limb_slot])
        im = axes[row, 1].pcolormesh(np.degrees(grid_lon), np.degrees(grid_lat), ang, cmap="twilight", vmin=-180, vmax=180, shading="auto")
        axes[row, 1].scatter(lon[keep], lat[keep], c="k", s=0.3, alpha=0.3)
        axes[row, 1].set(xlabel="longitude (deg)", ylabel="latitude (deg)",
                         title=f"{title}: smooth model ({pole.description.split(';')[row].strip()})")
        fig.colorbar(im, ax=axes[row, 1])
    path = RESULTS / "characteristic_angle_latlon.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path.name)

    # Angle over time for two held-out clips.
    fig, axes = plt.subplots(2, 2, figsize=(13, 7), constrained_layout=True)
    picks = [g for g in test if "wave-both" in g["name"] or "01_01" in g["name"]][:2]
    for col, g in enumerate(picks):
        t = np.arange(len(g["d"])) / g["fps"]
        for row, slot in enumerate((1, 3)):
            ax = axes[row, col]
            ax.plot(t, np.degrees(np.unwrap(g["optimal"][:, slot])), label="optimal (real elbow/knee)", lw=1.2)
            ax.plot(t, np.degrees(np.unwrap(models["pole"].angle(g["d"])[:, slot])), label="smooth model", lw=1)
            ax.axhline(np.degrees(models["constant"].constant[slot]), color="k", ls="--", lw=1, label="best constant")
            ax.set(title=f"{g['name']}: {ik.LIMB_NAMES[slot]}", xlabel="t (s)", ylabel="swivel (deg)")
            ax.legend(fontsize=7)
    path = RESULTS / "characteristic_angle_time.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path.name)

    # Held-out error per clip: constant vs smooth.
    fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), constrained_layout=True)
    names = [g["name"] for g in test]
    for ax, kind in zip(axes, KINDS, strict=True):
        x = np.arange(len(names))
        for k, (label, key) in enumerate((("constant", "constant"), ("smooth", "pole"), ("zero", "zero"))):
            vals = [results["per_clip"][n][key][kind]["mean"] for n in names]
            ax.bar(x + (k - 1) * 0.27, vals, 0.27, label=label)
        ax.set_xticks(x, names, rotation=45, ha="right", fontsize=7)
        ax.set(ylabel="mean error (cm)", title=f"held-out {'elbow' if kind == 'arm' else 'knee'} error")
        ax.legend()
    path = RESULTS / "characteristic_angle_error.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path.name)
    return written


# ------------------------------------------------------------------------------ main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=30.0, help="resample faster clips to this rate (default: 30)")
    ap.add_argument("--no-save-model", action="store_true", help="do not write src/blobmocap/body/swivel_model.json")
    ap.add_argument("--no-ik", action="store_true", help="skip the end-to-end IK section")
    args = ap.parse_args()
    missing = [p for p in TRAIN + TEST if not p.is_file()]
    if missing:
        print(f"error: shared data missing: {missing[0]}", file=sys.stderr)
        return 2
    RESULTS.mkdir(parents=True, exist_ok=True)
    train = [load_clip(p, args.fps) for p in TRAIN]
    test = [load_clip(p, args.fps) for p in TEST]
    results: dict = {
        "height_m": HEIGHT_M,
        "fps": args.fps,
        "train": [g["name"] for g in train],
        "test": [g["name"] for g in test],
        "frames": {"train": int(sum(len(g["d"]) for g in train)), "test": int(sum(len(g["d"]) for g in test))},
    }

    # 1. The optimal angle and its (zero) error; cross-checks.
    worst_opt, worst_ref, worst_grid = 0.0, 0.0, 0.0
    grid = np.radians(np.arange(-180.0, 180.0, 0.25))
    for g in train + test:
        worst_opt = max(worst_opt, float(elbow_error(g, g["optimal"]).max()))
        for s, limb in enumerate(ik.LIMB_NAMES):
            w = g["world"][:, s]
            ref = swivel_of(w[:, 0], w[:, 1], w[:, 2], g["R"], limb)
            worst_ref = max(worst_ref, float(np.abs(ik.wrap(ref - g["optimal"][:, s])).max()))
        # The seed's 1-D search, on a 0.25° grid, for the first 60 frames.
        n = min(60, len(g["d"]))
        sub = {k: g[k][:n] for k in ("end", "mid", "l1", "l2")}
        errs = np.stack([elbow_error(sub, np.full((n, 4), a)) for a in grid])  # (A, n, 4)
        found = grid[np.argmin(errs, axis=0)]
        straight = offset_radius(g)[:n] < 1e-3  # any angle is optimal for a straight limb
        diff = np.where(straight, 0.0, np.abs(ik.wrap(found - g["optimal"][:n])))
        worst_grid = max(worst_grid, float(np.degrees(diff.max())))
    rng = np.random.default_rng(0)
    noisy = []
    for g in test:
        # Seed-like: fixed lengths (clip medians), 1 cm marker noise on the 3 points, error
        # against the (noisy) elbow marker.
        noise = rng.normal(0.0, 0.01, (3,) + g["mid"].shape)
        mid_n, end_n = g["mid"] + noise[1] - noise[0], g["end"] + noise[2] - noise[0]
        d_n = end_n / np.linalg.norm(end_n, axis=-1, keepdims=True)
        sub = {"end": end_n, "mid": mid_n, "l1": np.median(g["l1"], 0) + 0 * g["l1"], "l2": np.median(g["l2"], 0) + 0 * g["l2"]}
        noisy.append(elbow_error(sub, ik.swivel_angle(d_n, mid_n))[:, :2].ravel())
    results["optimal"] = {
        "max_error_m": worst_opt,
        "max_diff_vs_model_swivel_of_rad": worst_ref,
        "max_diff_vs_grid_search_deg": worst_grid,
        "seed_setup_fixed_lengths_1cm_noise_elbow_cm": stats_cm(np.concatenate(noisy)),
    }

    # 2./3. Constant and smooth models, fit on training clips.
    constant = fit_constant(train)
    best, cv_table = select_pole(train, constant)
    best_arm, best_leg = best["arm"], best["leg"]
    pole_arm = fit_pole(train, *best_arm, constant)
    pole_leg = fit_pole(train, *best_leg, constant)
    pole = combine(pole_arm, pole_leg, constant)
    pole = ik.SwivelModel(
        "pole", constant, exponents=pole.exponents, coef_arm=pole.coef_arm, coef_leg=pole.coef_leg,
        description=(
            f"{pole.description}; fit by bench/characteristic_angle.py on {', '.join(results['train'])} "
            f"(retargeted to {HEIGHT_M} m, {args.fps:g} fps); constants = best constant angles"
        ),
    )
    models = {"constant": ik.SwivelModel("constant", constant), "pole": pole, "zero": ik.SwivelModel()}
    results["constant_deg"] = {n: float(np.degrees(a)) for n, a in zip(ik.LIMB_NAMES, constant, strict=True)}
    results["pole_choice"] = {"arm": {"degree": best_arm[0], "ridge": best_arm[1]},
                              "leg": {"degree": best_leg[0], "ridge": best_leg[1]}}
    results["pole_cv_mean_error_m"] = cv_table

    per_clip, pooled = {}, {split: {m: {k: [] for k in KINDS} for m in models} for split in ("train", "test")}
    for split, clips in (("train", train), ("test", test)):
        for g in clips:
            per_clip[g["name"]] = {"split": split, "frames": len(g["d"])}
            for mname, model in models.items():
                e = model_error(g, model)
                per_clip[g["name"]][mname] = {}
                for kind, slots in SLOTS.items():
                    per_clip[g["name"]][mname][kind] = stats_cm(e[:, slots])
                    pooled[split][mname][kind].append(e[:, slots].ravel())
    results["per_clip"] = per_clip
    results["pooled"] = {
        split: {m: {k: stats_cm(np.concatenate(v)) for k, v in kinds.items()} for m, kinds in ms.items()}
        for split, ms in pooled.items()
    }
    test_pool = results["pooled"]["test"]
    beats = all(test_pool["pole"][k]["mean"] < test_pool["constant"][k]["mean"] for k in KINDS)
    results["smooth_beats_constant_on_test"] = beats

    # Print the table.
    print(f"train: {', '.join(results['train'])}  ({results['frames']['train']} frames)")
    print(f"test:  {', '.join(results['test'])}  ({results['frames']['test']} frames)")
    print(f"optimal angle: max elbow/knee error {worst_opt:.2e} m (exact lengths: the optimum is exact); "
          f"vs model.swivel_of {worst_ref:.1e} rad; vs 1-D grid search {worst_grid:.3f} deg")
    s = results["optimal"]["seed_setup_fixed_lengths_1cm_noise_elbow_cm"]
    print(f"seed set-up (fixed lengths, 1 cm marker noise), optimal angle: elbow mean {s['mean']:.1f} cm")
    print("best constant (deg): " + ", ".join(f"{k} {v:.1f}" for k, v in results["constant_deg"].items()))
    print(f"smooth model: arms degree {best_arm[0]} ridge {best_arm[1]:g}; legs degree {best_leg[0]} ridge {best_leg[1]:g}")
    header = f"{'clip':<28}{'split':<6}" + "".join(f"{m + ' ' + k:>22}" for m in ("constant", "pole", "zero") for k in KINDS)
    print("\nelbow (arm) / knee (leg) error, cm: median / mean / p95")
    print(header)
    for name, row in per_clip.items():
        cells = "".join(
            f"{row[m][k]['median']:6.1f}/{row[m][k]['mean']:5.1f}/{row[m][k]['p95']:5.1f}".rjust(22)
            for m in ("constant", "pole", "zero") for k in KINDS
        )
        print(f"{name:<28}{row['split']:<6}{cells}")
    for split in ("train", "test"):
        cells = "".join(
            f"{results['pooled'][split][m][k]['median']:6.1f}/{results['pooled'][split][m][k]['mean']:5.1f}/"
            f"{results['pooled'][split][m][k]['p95']:5.1f}".rjust(22)
            for m in ("constant", "pole", "zero") for k in KINDS
        )
        print(f"{'ALL ' + split:<34}{cells}")
    print(f"\nsmooth beats constant on the held-out clips (mean, arms and legs): {beats}")

    if beats and not args.no_save_model:
        pole.save(ik.SWIVEL_MODEL_PATH)
        print(f"wrote {ik.SWIVEL_MODEL_PATH.relative_to(ROOT)}")
        results["saved_model"] = str(ik.SWIVEL_MODEL_PATH.relative_to(ROOT))

    # 4. End to end.
    if not args.no_ik:
        e2e = {}
        print("\nend-to-end IK on blobs from the real joints (dims from each clip's joints), held-out clips:")
        heads = [m + ("+hints" if h else "") for h in (False, True) for m in models] + ["measured+hints"]
        print(f"{'clip':<28}" + "".join(f"{k:>16}" for k in heads))
        for g in test:
            dims = BodyDims.from_joints(g["joints"])
            row = {}
            for h in (False, True):
                for mname, model in models.items():
                    row[f"{mname}{'+hints' if h else ''}"] = ik_mpjpe(g, model, h, dims)
            row["measured+hints"] = ik_mpjpe(g, models["pole"], True, dims, hint_swivel=1.0)
            e2e[g["name"]] = row
            print(f"{g['name']:<28}" + "".join(f"{v['mpjpe_cm']:16.1f}" for v in row.values()))
        keys = list(next(iter(e2e.values())))
        mean = {k: float(np.mean([e2e[n][k]["mpjpe_cm"] for n in e2e])) for k in keys}
        heading = {k: float(np.mean([e2e[n][k]["heading_err_deg_median"] for n in e2e])) for k in keys}
        ms = float(np.mean([v["ms_per_frame"] for r in e2e.values() for v in r.values()]))
        print(f"{'MEAN MPJPE (cm)':<28}" + "".join(f"{mean[k]:16.1f}" for k in keys))
        print(f"{'heading err (deg, median)':<28}" + "".join(f"{heading[k]:16.1f}" for k in keys))
        print("(measured+hints: exact wrist/ankle hints and hint_swivel_weight = 1, the swivel the hints measure)")
        print(f"IK time: {ms:.2f} ms per frame (solve_sequence, this machine)")
        results["end_to_end"] = {"per_clip": e2e, "mean_mpjpe_cm": mean, "mean_heading_err_deg": heading,
                                 "ms_per_frame": ms}

    results["figures"] = plot_all(train, test, models, results)
    out = RESULTS / "characteristic_angle.json"
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"\nwrote {out.relative_to(ROOT)} and {', '.join(results['figures'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
