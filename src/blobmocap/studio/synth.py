"""``blobmocap synth``: render a session folder from real motion capture.

The subject (scaled to ``height_m``) moves as a real mocap clip does, seen by N
studio cameras; the session folder is the project's on-disk format (README,
"Session folders"), plus ``truth/`` with the ground truth the renders were made from.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from blobmocap.body.blobs import blob_centres
from blobmocap.conventions import BLOBS, COLOR_CLASSES, JOINTS, xyz_columns
from blobmocap.io.csvio import CsvWriter
from blobmocap.io.video import VideoWriter
from blobmocap.studio.cameras import drawn_cameras, studio_cameras
from blobmocap.studio.draw import SessionDraw, apply_proportions
from blobmocap.studio.render import StudioRenderer
from blobmocap.studio.subject import DEFAULT_COLORS_RGB, pose_capsules

#: Pelvis excursions beyond this radius (m) are "treadmilled" so the subject stays in view.
VOLUME_RADIUS_M = 1.2


@dataclass(frozen=True)
class SynthConfig:
    n_cameras: int = 4
    seed: int = 0
    fps: float = 30.0
    images: bool = False
    height_m: float = 1.70
    colors_rgb: dict[str, tuple[int, int, int]] = field(default_factory=lambda: dict(DEFAULT_COLORS_RGB))
    patch_frames: int = 4


def place_in_volume(joints: np.ndarray) -> tuple[np.ndarray, str]:
    """Centre a clip on the origin; remove a straight-line drift that would leave the
    capture volume (a "treadmill"). joints (F, J, 3) m → same shape, and a note."""
    pelvis = joints[:, JOINTS.index("pelvis"), :2]
    out = joints.copy()
    note = "centred"
    if np.max(np.linalg.norm(pelvis - pelvis.mean(axis=0), axis=1)) > VOLUME_RADIUS_M:
        t = np.arange(len(pelvis), dtype=np.float64)
        coef = np.polyfit(t, pelvis, 1)  # (2, 2): slope, intercept per axis
        drift = np.outer(t, coef[0])
        out[:, :, :2] -= drift[:, None, :]
        note = "centred, linear drift removed (treadmill)"
    out[:, :, :2] -= out[:, JOINTS.index("pelvis"), :2].mean(axis=0)
    return out, note


def _write_patches(out: Path, frame: int, cam: str, image: np.ndarray, cls: np.ndarray) -> None:
    """Cut one patch per colour class out of a rendered view (alpha 0 = not that class).

    The mask is eroded by one pixel: a person cutting patches stays inside the region.
    """
    kernel = np.ones((3, 3), np.uint8)
    for ci, name in enumerate(COLOR_CLASSES):
        mask = cv2.erode((cls == ci).astype(np.uint8), kernel)
        if mask.sum() < 20:
            continue
        ys, xs = np.nonzero(mask)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        rgba = np.dstack([image[y0:y1, x0:x1], mask[y0:y1, x0:x1] * 255])
        d = out / "colors" / name
        d.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(d / f"{cam}_{frame:06d}.png"), rgba)


def synth_session(joints: np.ndarray, out: Path, cfg: SynthConfig, *, source: str = "", progress: bool = True,
                  draw: SessionDraw | None = None) -> dict:
    """Render ``joints`` ((F, J, 3) m, world, at ``cfg.fps``) into session folder ``out``.

    draw : a randomised subject and session (:mod:`blobmocap.studio.draw`); ``joints``
        must then be scaled to ``draw.subject.stature_m``. They are retargeted onto the
        drawn proportions (the truth is that body), dressed in the drawn cut and colours
        (overriding ``cfg.colors_rgb`` and ``cfg.height_m``), seen by the drawn rig
        (overriding ``cfg.n_cameras``) in the drawn room; session.toml gets the height
        only where ``draw.height_known``. None: today's studio, unchanged.

    Returns a summary dict (frames, cameras, seconds).
    """
    from blobmocap.calib.rig import Rig, save_rig  # noqa: PLC0415 - keep import light
    from blobmocap.io.session import write_session_info  # noqa: PLC0415

    out = Path(out)
    joints = np.asarray(joints, dtype=np.float64)
    cut = room_style = None
    height_m, height_written, colors = cfg.height_m, cfg.height_m, cfg.colors_rgb
    extra = {}
    if draw is not None:
        joints = apply_proportions(joints, draw.subject)
        cut, room_style = draw.subject.cut, draw.room
        height_m = draw.subject.stature_m
        height_written = height_m if draw.height_known else None
        colors = dict(draw.subject.colors_rgb)
        extra = {"draw_seed": draw.seed}
    joints, placement = place_in_volume(joints)
    cams = drawn_cameras(draw.rig, seed=cfg.seed) if draw is not None else studio_cameras(cfg.n_cameras, seed=cfg.seed)
    for sub in ("videos", "background", "colors", "truth"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    save_rig(Rig(tuple(cams)), out / "calibration.toml")
    write_session_info(
        out,
        fps=cfg.fps,
        height_m=height_written,
        colors_rgb=colors,
        extra={"source": source, "placement": placement, "seed": cfg.seed, "synthetic": True, **extra},
    )
    renderers = [StudioRenderer(c, colors, seed=cfg.seed, room_style=room_style) for c in cams]
    for r in renderers:
        cv2.imwrite(str(out / "background" / f"{r.cam.name}.png"), r.background())
    writers = [
        VideoWriter(out / "videos" / (c.name if cfg.images else f"{c.name}.mp4"), cfg.fps) for c in cams
    ]
    n = len(joints)
    patch_at = set(np.linspace(0.1 * n, 0.9 * n, cfg.patch_frames).astype(int).tolist()) if n else set()
    blobs = blob_centres(joints)
    from tqdm import tqdm  # noqa: PLC0415

    with (
        CsvWriter(out / "truth" / "blobs3d.csv", ["frame", "time_s", *xyz_columns(BLOBS)]) as wb,
        CsvWriter(out / "truth" / "joints3d.csv", ["frame", "time_s", *xyz_columns(JOINTS)]) as wj,
        CsvWriter(out / "truth" / "visibility.csv", ["frame", "camera", *BLOBS]) as wv,
    ):
        shadow_idx = [JOINTS.index(j) for j in ("left_ankle", "left_toe", "right_ankle", "right_toe", "left_knee", "right_knee", "pelvis")]
        for f in tqdm(range(n), desc="synth", unit="frame", disable=not progress, file=sys.stderr):
            caps = pose_capsules(joints[f], height_m, cut)
            for r, w in zip(renderers, writers):
                view = r.render(caps, shadow_points=joints[f, shadow_idx])
                w.write(view.image)
                counts = np.bincount(view.blob[view.blob >= 0].astype(np.int64), minlength=len(BLOBS))
                wv.write([f, r.cam.name, *counts.tolist()])
                if f in patch_at:
                    _write_patches(out, f, r.cam.name, view.image, view.cls)
            t = f / cfg.fps
            wb.write([f, t, *blobs[f].ravel()])
            wj.write([f, t, *joints[f].ravel()])
    for w in writers:
        w.close()
    return {"frames": n, "cameras": [c.name for c in cams], "seconds": n / cfg.fps, "placement": placement}
