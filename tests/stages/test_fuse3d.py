"""Tests of the 3DPM stage (blobmocap.stages.fuse3d, METHOD.md §4).

Ground truth: six blob positions projected into the seeded 4-camera rig of conftest
(``rig4``: 3.5 m circle, 2.2 m high, f ≈ 600 px, 640x480, mild distortion) with
``Camera.project`` (cv2.projectPoints); the stage's integration is also checked against
``rays.closest_point_on_ray`` / ``least_squares_point`` on rays from ``Camera.rays``.
Tolerances: exact centroids 1e-6 m; σ = 0.5 px centroid noise: RMS 6 mm, 95th percentile
1 cm, max 2 cm (eq. 4 puts the point on one noisy ray, so its tail is the longer one).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from blobmocap.conventions import BLOB_INDEX, US_PER_S
from blobmocap.geometry.rays import closest_point_on_ray, least_squares_point, reliability
from blobmocap.stages.fuse3d import Fuse3D, Fuse3DConfig
from blobmocap.types import Blobs2D, Blobs3D

#: Blob positions (m, world), conventions.BLOBS order: torso, head, hands, feet.
XYZ = np.array(
    [
        [0.00, 0.00, 1.10],
        [0.05, 0.00, 1.65],
        [0.10, 0.45, 1.00],
        [0.10, -0.45, 1.00],
        [0.05, 0.12, 0.05],
        [0.05, -0.12, 0.05],
    ]
)
#: The same with the hands at different heights and depths (no epipolar coincidence).
XYZ_ASYM = XYZ + np.array([[0, 0, 0], [0, 0, 0], [0.2, -0.1, 0.5], [-0.2, 0.05, -0.2], [0, 0, 0], [0, 0, 0]])
N_MIN = 20
LH, RH = BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]


def views_of(rig, xyz, *, frame=0, counts=None, noise_px=0.0, rng=None) -> list[Blobs2D]:
    """Blobs2D of every camera for points ``xyz (B, 3)``; ``counts (C, B)`` px (default 400)."""
    C, B = len(rig), len(xyz)
    counts = np.full((C, B), 400) if counts is None else np.asarray(counts)
    out = []
    for c, cam in enumerate(rig):
        uv = cam.project(xyz)
        if noise_px:
            uv = uv + rng.normal(scale=noise_px, size=uv.shape)
        out.append(
            Blobs2D(
                frame=frame,
                t_us=int(round(frame * US_PER_S / 30)),
                camera=cam.name,
                uv=uv,
                count=counts[c].astype(np.int64),
                reliability=reliability(counts[c], N_MIN),
            )
        )
    return out


@pytest.fixture(params=["eq4", "lsq"])
def method(request) -> str:
    return request.param


def test_exact_centroids_recover_positions(rig4, method) -> None:
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method))
    out = stage.process(views_of(rig4, XYZ))
    assert isinstance(out, Blobs3D)
    assert out.xyz.shape == (6, 3) and out.views.dtype == np.int64
    np.testing.assert_allclose(out.xyz, XYZ, atol=1e-6)
    np.testing.assert_array_equal(out.views, 4)
    assert not out.held.any()
    assert stage.last_used.shape == (6, 4) and stage.last_used.all()
    stage.close()


def test_pixel_noise_stays_under_a_centimetre(rig4, method) -> None:
    rng = np.random.default_rng(0)
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method))
    errors = []
    for frame in range(100):
        xyz = XYZ + rng.normal(scale=0.01, size=XYZ.shape)  # slow motion, below the jump gate
        out = stage.process(views_of(rig4, xyz, frame=frame, noise_px=0.5, rng=rng))
        assert (out.views == 4).all() and not stage.last_jump.any()
        errors.append(np.linalg.norm(out.xyz - xyz, axis=1))
    errors = np.array(errors)
    # measured: RMS 4.8 mm (eq4, along its reference ray) and 3.3 mm (lsq); max 13 / 8 mm
    assert np.sqrt(np.mean(errors**2)) < 0.006
    assert np.percentile(errors, 95) < 0.01
    assert np.max(errors) < 0.02


def swap_hands(views: list[Blobs2D], c: int) -> list[Blobs2D]:
    """The views with left and right hand swapped in camera ``c`` (a 2DPM mislabel)."""
    uv = views[c].uv.copy()
    uv[[LH, RH]] = uv[[RH, LH]]
    return [replace(v, uv=uv) if i == c else v for i, v in enumerate(views)]


def reliable_camera_0() -> np.ndarray:
    counts = np.full((4, 6), 400)
    counts[0] = 900  # camera 0 is the most reliable view of every blob
    return counts


@pytest.mark.parametrize("selection", ["consensus", "fallback"])
def test_mislabelled_reference_view_is_rejected(rig4, method, selection) -> None:
    """Hands swapped in the most reliable camera: its hand rays meet no other ray, and the
    best-connected ray takes over as reference."""
    views = swap_hands(views_of(rig4, XYZ_ASYM, counts=reliable_camera_0()), 0)
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method, selection=selection))
    out = stage.process(views)
    np.testing.assert_allclose(out.xyz, XYZ_ASYM, atol=1e-6)
    np.testing.assert_array_equal(out.views, [4, 4, 3, 3, 4, 4])
    assert not stage.last_used[[LH, RH], 0].any()
    np.testing.assert_array_equal(stage.last_fallback, [False, False, True, True, False, False])
    assert np.all(stage.last_reference[[LH, RH]] != 0)


def test_consensus_resolves_a_false_epipolar_partner(rig4, method) -> None:
    """Hands level and side by side (their line parallel to the cam_0-cam_3 baseline) lie in
    one epipolar plane of that pair, so the swapped ray of cam_0 meets cam_3's ray at a wrong
    point. Only the pairwise consensus of cams 1-3 rejects it."""
    views = swap_hands(views_of(rig4, XYZ, counts=reliable_camera_0()), 0)
    out = Fuse3D().open(rig4, Fuse3DConfig(method=method, selection="fallback")).process(views)
    assert np.all(np.linalg.norm(out.xyz[[LH, RH]] - XYZ[[LH, RH]], axis=1) > 0.3)  # the wrong point
    np.testing.assert_array_equal(out.views[[LH, RH]], 2)
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method))
    out = stage.process(views)
    np.testing.assert_allclose(out.xyz, XYZ, atol=1e-6)
    np.testing.assert_array_equal(out.views, [4, 4, 3, 3, 4, 4])
    assert not stage.last_used[[LH, RH], 0].any()


def test_stage_eq4_is_closest_point_on_ray_of_the_used_rays(rig4) -> None:
    """The stage's eq. 4 (from the pairwise results) equals rays.closest_point_on_ray on the
    rays it used, built independently with Camera.rays."""
    rng = np.random.default_rng(2)
    views = views_of(rig4, XYZ, noise_px=1.0, rng=rng)
    views[1] = replace(views[1], reliability=views[1].reliability * 1.2)  # cam_1 is the reference
    views = swap_hands(views, 3)
    stage = Fuse3D().open(rig4)
    out = stage.process(views)
    rays = [cam.rays(v.uv) for cam, v in zip(rig4, views)]
    O = np.stack([r[0] for r in rays], axis=1)  # (B, C, 3)
    D = np.stack([r[1] for r in rays], axis=1)
    for b in range(6):
        ref = stage.last_reference[b]
        assert ref == 1
        expected = closest_point_on_ray(O[b, ref], D[b, ref], O[b], D[b], stage.last_used[b])
        np.testing.assert_allclose(out.xyz[b], expected, atol=1e-9)
        lsq = least_squares_point(O[b], D[b], stage.last_used[b])
        assert np.linalg.norm(lsq - expected) < 0.02  # the two integrations differ, but little
    np.testing.assert_array_equal(out.views, [4, 4, 3, 3, 4, 4])


def test_lsq_stage_is_least_squares_point_of_the_used_rays(rig4) -> None:
    rng = np.random.default_rng(3)
    views = views_of(rig4, XYZ, noise_px=1.0, rng=rng)
    stage = Fuse3D().open(rig4, Fuse3DConfig(method="lsq"))
    out = stage.process(views)
    rays = [cam.rays(v.uv) for cam, v in zip(rig4, views)]
    O = np.stack([r[0] for r in rays], axis=1)
    D = np.stack([r[1] for r in rays], axis=1)
    np.testing.assert_allclose(out.xyz, least_squares_point(O, D, stage.last_used), atol=1e-9)


def test_mislabelled_other_view_is_rejected_with_noise(rig4, method) -> None:
    rng = np.random.default_rng(1)
    views = views_of(rig4, XYZ, noise_px=0.5, rng=rng)
    views = swap_hands(views, 2)
    views[2] = replace(views[2], reliability=views[2].reliability * 0.5)
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method))
    out = stage.process(views)
    assert np.max(np.linalg.norm(out.xyz - XYZ, axis=1)) < 0.01
    assert not stage.last_used[[LH, RH], 2].any()
    assert not stage.last_fallback.any()


def test_seed_selection_holds_on_a_mislabelled_reference(rig4) -> None:
    """§4.1 literally: the most reliable ray has no partner, so the blob holds."""
    views = swap_hands(views_of(rig4, XYZ_ASYM, counts=reliable_camera_0()), 0)
    out = Fuse3D().open(rig4, Fuse3DConfig(selection="seed")).process(views)
    np.testing.assert_array_equal(out.held, [False, False, True, True, False, False])
    assert np.all(np.isnan(out.xyz[[LH, RH]]))


def test_one_view_holds_the_previous_position(rig4) -> None:
    stage = Fuse3D().open(rig4)
    first = stage.process(views_of(rig4, XYZ, frame=0))
    moved = XYZ + 0.05
    views = views_of(rig4, moved, frame=1)
    views = [views[0], None, replace(views[2], uv=np.full((6, 2), np.nan)), replace(views[3], reliability=np.zeros(6))]
    out = stage.process(views)
    assert out.frame == 1 and out.t_us == views[0].t_us
    assert out.held.all() and (out.views == 0).all()
    np.testing.assert_array_equal(out.xyz, first.xyz)
    assert not stage.last_used.any() and (stage.last_reference == -1).all()


def test_never_seen_is_nan_and_partial_views_per_blob(rig4) -> None:
    stage = Fuse3D().open(rig4)
    views = views_of(rig4, XYZ)
    # head seen nowhere; left foot seen by one camera only
    for c in range(4):
        uv = views[c].uv.copy()
        uv[1] = np.nan
        if c > 0:
            uv[4] = np.nan
        views[c] = replace(views[c], uv=uv)
    out = stage.process(views)
    assert np.all(np.isnan(out.xyz[[1, 4]]))
    np.testing.assert_array_equal(out.held, [False, True, False, False, True, False])
    np.testing.assert_array_equal(out.views, [4, 0, 4, 4, 0, 4])
    np.testing.assert_allclose(out.xyz[[0, 2, 3, 5]], XYZ[[0, 2, 3, 5]], atol=1e-6)


def test_missing_camera_contributes_no_rays(rig4, method) -> None:
    views = views_of(rig4, XYZ)
    views[1] = None
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method))
    out = stage.process(views)
    np.testing.assert_allclose(out.xyz, XYZ, atol=1e-6)
    np.testing.assert_array_equal(out.views, 3)
    assert not stage.last_used[:, 1].any()


def test_any_number_of_points_and_a_plain_camera_list(rig4) -> None:
    """B is set by the first frame (e.g. 4 cuff points); open takes a list of cameras."""
    pts = XYZ[:4] + 0.1
    stage = Fuse3D().open(list(rig4))
    out = stage.process(views_of(rig4, pts))
    np.testing.assert_allclose(out.xyz, pts, atol=1e-6)
    assert stage.last_used.shape == (4, 4)


def test_two_cameras_suffice(rig4) -> None:
    views = views_of(rig4, XYZ)
    out = Fuse3D().open(rig4).process([views[0], None, views[2], None])
    np.testing.assert_allclose(out.xyz, XYZ, atol=1e-6)
    np.testing.assert_array_equal(out.views, 2)


def test_n_min_recomputes_reliability_from_count(rig4) -> None:
    counts = np.full((4, 6), 400)
    counts[:3, 0] = 50  # torso: only camera 3 has count >= n_min = 100
    views = views_of(rig4, XYZ, counts=counts)
    out = Fuse3D().open(rig4, Fuse3DConfig(n_min=100)).process(views)
    assert out.held[0] and not out.held[1:].any()
    out = Fuse3D().open(rig4).process(views)  # default: the delivered reliability (N_min = 20)
    assert not out.held.any()


def test_pixel_test_drops_an_off_view(rig4, method) -> None:
    views = views_of(rig4, XYZ)
    uv = views[3].uv.copy()
    uv[0] += [6.0, 0.0]  # a 6 px error: about 3.7 cm at 3.7 m, inside the 5 cm epipolar test
    views[3] = replace(views[3], uv=uv)
    out = Fuse3D().open(rig4, Fuse3DConfig(method=method)).process(views)
    assert out.views[0] == 4
    stage = Fuse3D().open(rig4, Fuse3DConfig(method=method, max_reproj_px=3.0))
    out = stage.process(views)
    assert out.views[0] == 3 and not stage.last_used[0, 3]
    np.testing.assert_allclose(out.xyz, XYZ, atol=1e-6)


def test_jump_gate_flags_but_keeps(rig4) -> None:
    stage = Fuse3D().open(rig4, Fuse3DConfig(max_speed_mps=8.0))
    stage.process(views_of(rig4, XYZ, frame=0))
    assert not stage.last_jump.any()
    xyz = XYZ.copy()
    xyz[LH] += [0.0, 0.0, 0.5]  # 0.5 m in 1/30 s = 15 m/s
    xyz[RH] += [0.0, 0.0, 0.1]  # 3 m/s
    out = stage.process(views_of(rig4, xyz, frame=1))
    np.testing.assert_array_equal(stage.last_jump, [False, False, True, False, False, False])
    np.testing.assert_allclose(out.xyz, xyz, atol=1e-6)
    assert stage.jumps == 1
    # the speed counts from the last fix: hold a frame, then the same step is slower
    stage.process([views_of(rig4, xyz, frame=2)[0], None, None, None])
    xyz[LH] += [0.0, 0.0, 0.4]  # 0.4 m in 2/30 s = 6 m/s
    stage.process(views_of(rig4, xyz, frame=3))
    assert not stage.last_jump.any()


def test_close_forgets_held_positions(rig4) -> None:
    stage = Fuse3D().open(rig4)
    stage.process(views_of(rig4, XYZ))
    stage.close()
    stage.open(rig4)
    out = stage.process([views_of(rig4, XYZ)[0], None, None, None])
    assert np.all(np.isnan(out.xyz))


def test_bad_inputs_raise(rig4) -> None:
    stage = Fuse3D().open(rig4)
    views = views_of(rig4, XYZ)
    with pytest.raises(ValueError, match="4 Blobs2D"):
        stage.process(views[:3])
    with pytest.raises(ValueError, match="every view is None"):
        stage.process([None] * 4)
    with pytest.raises(ValueError, match="expected camera 'cam_0'"):
        stage.process(views[::-1])
    with pytest.raises(ValueError, match="disagree on the frame"):
        stage.process([views[0], replace(views[1], frame=5), views[2], views[3]])
    with pytest.raises(ValueError, match=r"expected uv \(6, 2\)"):
        stage.process([views[0], replace(views[1], uv=np.zeros((5, 2))), views[2], views[3]])
    with pytest.raises(ValueError, match="not open"):
        Fuse3D().process(views)


@pytest.mark.parametrize(
    "kwargs",
    [dict(method="svd"), dict(selection="best"), dict(min_views=1), dict(epipolar_m=-0.1), dict(max_reproj_px=0.0), dict(n_min=np.nan)],
)
def test_bad_config_raises(kwargs) -> None:
    with pytest.raises(ValueError, match="Fuse3DConfig"):
        Fuse3DConfig(**kwargs)
