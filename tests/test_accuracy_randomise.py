"""The randomised benchmark's draw (issue 14): ranges, seeding, colours, the default
render unchanged, and the truth skeleton carrying the drawn proportions."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.retarget import load_motion
from blobmocap.conventions import JOINT_INDEX as J
from blobmocap.studio import draw as D
from blobmocap.studio.cameras import drawn_cameras, studio_cameras
from blobmocap.studio.render import StudioRenderer
from blobmocap.studio.room import RoomStyle, render_room
from blobmocap.studio.subject import DEFAULT_COLORS_RGB, pose_capsules

DEMO = Path(__file__).resolve().parents[1] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
SEEDS = range(40)


@pytest.fixture(scope="module")
def draws() -> list[D.SessionDraw]:
    return [D.draw_session(s) for s in SEEDS]


@pytest.fixture(scope="module")
def clip() -> np.ndarray:
    return load_motion(DEMO, height_m=1.70).resample(30.0).window(0.0, 1.0).joints


def test_ranges(draws) -> None:
    for d in draws:
        s, c = d.subject, d.subject.cut
        assert D.STATURE_M[0] <= s.stature_m <= D.STATURE_M[1]
        assert D.LEGS[0] <= s.legs <= D.LEGS[1] and D.TRUNK[0] <= s.trunk <= D.TRUNK[1]
        assert D.SHOULDERS[0] <= s.shoulders <= D.SHOULDERS[1]
        assert D.HEM_M[0] <= c.hem_m <= D.HEM_M[1]
        assert 0 <= c.sleeve_short_m <= 0.06 and 0 <= c.trouser_short_m <= 0.05
        assert 0.7 <= c.shirt_radius <= 1.3 and 0.7 <= c.trouser_radius <= 1.3
        assert 3 <= d.rig.n <= 8
        assert all(1.0 <= h <= 3.0 for h in d.rig.height_m) and all(2.5 <= r <= 5.0 for r in d.rig.distance_m)
        # the room holds the rig
        for a, r, h in zip(d.rig.azimuth, d.rig.distance_m, d.rig.height_m):
            assert abs(r * np.cos(a)) < d.room.half_m and abs(r * np.sin(a)) < d.room.half_m and h < d.room.height_m
        assert 8.0 <= d.poster_delta_e <= 25.0
    assert {d.height_known for d in draws} == {True, False}
    assert len({d.rig.n for d in draws}) >= 4


def test_determinism_by_seed() -> None:
    assert D.draw_session(5) == D.draw_session(5)
    assert D.draw_session(5) != D.draw_session(6)


def test_colours_well_separated(draws) -> None:
    for d in draws:
        cols = list(d.subject.colors_rgb.values())
        assert set(d.subject.colors_rgb) == {"skin", "shirt", "trousers", "socks"}
        assert D.min_delta_e(cols) >= D.MIN_DELTA_E
    # the ΔE is OpenCV's Lab: black to white is 100
    assert D.delta_e((0, 0, 0), (255, 255, 255)) == pytest.approx(100, abs=0.5)


def test_cameras_look_at_the_volume(draws) -> None:
    for d in draws[:10]:
        for cam in drawn_cameras(d.rig, seed=d.seed):
            uv = cam.project(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.1], [0.0, 0.0, 1.9]]))
            h, w = cam.size
            assert np.all((uv[:, 0] > 0) & (uv[:, 0] < w) & (uv[:, 1] > 0) & (uv[:, 1] < h)), (d.seed, cam.name, uv)


def test_default_render_unchanged(clip) -> None:
    """Without a draw, the studio's paths are today's; the defaults of the new knobs
    (RoomStyle(), a neutral GarmentCut) give the same arrays as before."""
    cams = studio_cameras(2, seed=7)
    caps = pose_capsules(clip[0], 1.70)
    neutral = pose_capsules(clip[0], 1.70, D.GarmentCut())
    for f in ("a", "b", "radius", "cls", "blob"):
        np.testing.assert_array_equal(getattr(caps, f), getattr(neutral, f))
    for cam in cams:
        np.testing.assert_array_equal(render_room(cam, seed=7).image, render_room(cam, seed=7, style=RoomStyle()).image)
        r0 = StudioRenderer(cam, DEFAULT_COLORS_RGB, seed=7)
        r1 = StudioRenderer(cam, DEFAULT_COLORS_RGB, seed=7, room_style=RoomStyle())
        for f in range(2):
            np.testing.assert_array_equal(r0.render(pose_capsules(clip[f])).image, r1.render(pose_capsules(clip[f])).image)


def _lengths(j: np.ndarray) -> dict[str, float]:
    n = lambda a, b: float(np.median(np.linalg.norm(j[:, J[a]] - j[:, J[b]], axis=1)))  # noqa: E731
    return {"leg": n("left_hip", "left_knee") + n("left_knee", "left_ankle"), "trunk": n("pelvis", "neck"),
            "shoulder": n("neck", "left_shoulder"), "arm": n("left_shoulder", "left_elbow")}


def test_truth_skeleton_has_drawn_proportions(clip) -> None:
    sub = dataclasses.replace(D.draw_session(3).subject, stature_m=1.70, legs=1.08, trunk=0.92, shoulders=1.15)
    out = D.apply_proportions(clip, sub)
    a, b = _lengths(clip), _lengths(out)
    # ratios to the unscaled arm (the uniform rescale cancels): 1e-9 relative
    assert b["leg"] / b["arm"] == pytest.approx(1.08 * a["leg"] / a["arm"], rel=1e-6)
    assert b["trunk"] / b["arm"] == pytest.approx(0.92 * a["trunk"] / a["arm"], rel=1e-6)
    assert b["shoulder"] / b["arm"] == pytest.approx(1.15 * a["shoulder"] / a["arm"], rel=1e-6)
    # the body is rescaled so that the stature (leg + trunk change added) is 1.70 m again
    s = b["arm"] / a["arm"]
    assert s == pytest.approx(1.70 / (1.70 + 0.08 * a["leg"] - 0.08 * a["trunk"]), rel=1e-3)
    toes = [J["left_toe"], J["right_toe"]]
    assert np.percentile(out[:, toes, 2].min(axis=1), 2) == pytest.approx(np.percentile(clip[:, toes, 2].min(axis=1), 2), abs=0.01)


def test_garment_cut_changes_the_clothes(clip) -> None:
    cut = D.GarmentCut(hem_m=0.15, sleeve_short_m=0.05, trouser_short_m=0.04, shirt_radius=1.3, trouser_radius=0.7)
    base, cutc = pose_capsules(clip[0]), pose_capsules(clip[0], 1.70, cut)
    assert len(cutc.radius) == len(base.radius) + 5  # two bare forearms, two sock tops, a waistband
    from blobmocap.conventions import COLOR_CLASSES  # noqa: PLC0415

    shirt = COLOR_CLASSES.index("shirt")
    assert cutc.radius[cutc.cls == shirt].max() == pytest.approx(1.3 * base.radius[base.cls == shirt].max())
