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


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_tied_subsets_go_to_the_one_near_the_expected_position(rig4, method, kernel) -> None:
    """Cams 1 and 3 see the left hand at a point 30 cm off (one hand before the other on
    their lines of sight: one merged region, its centroid between the two), with more
    pixels than cams 0 and 2 see; the pairs {0, 2} and {1, 3} each agree, the four do not.
    Given where the hand is expected (``near``, 2 cm off the truth), the pair whose rays
    pass nearest it wins; without (or with tie_near_m None) the larger regions do."""
    ghost = XYZ_ASYM.copy()
    ghost[LH] += [0.30, 0.0, 0.0]
    counts = np.full((4, 6), 400)
    counts[[1, 3], LH] = 900
    views = views_of(rig4, XYZ_ASYM, counts=counts)
    for c in (1, 3):
        uv = views[c].uv.copy()
        uv[LH] = rig4[c].project(ghost[LH : LH + 1])[0]
        views[c] = replace(views[c], uv=uv)
    near = np.full((6, 3), np.nan)
    near[LH] = XYZ_ASYM[LH] + [0.0, 0.02, 0.0]
    cases = {"near": (0.05, near), "no near": (0.05, None), "off": (None, near)}
    got = {}
    for name, (tie, where) in cases.items():
        stage = Fuse3D().open(rig4, Fuse3DConfig(method=method, kernel=kernel, tie_near_m=tie))
        out = stage.process(views, near=where)
        got[name] = (out.xyz[LH], stage.last_mask[LH])
        np.testing.assert_allclose(out.xyz[np.arange(6) != LH], XYZ_ASYM[np.arange(6) != LH], atol=1e-6)
    np.testing.assert_allclose(got["near"][0], XYZ_ASYM[LH], atol=1e-6)
    assert got["near"][1] == 0b0101
    for name in ("no near", "off"):
        np.testing.assert_allclose(got[name][0], ghost[LH], atol=1e-6)
        assert got[name][1] == 0b1010
    with pytest.raises(ValueError, match="near"):
        Fuse3D().open(rig4).process(views, near=np.zeros((5, 3)))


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
    [dict(method="svd"), dict(selection="best"), dict(min_views=1), dict(epipolar_m=-0.1), dict(max_reproj_px=0.0), dict(n_min=np.nan),
     dict(tie_near_m=0.0)],
)
def test_bad_config_raises(kwargs) -> None:
    with pytest.raises(ValueError, match="Fuse3DConfig"):
        Fuse3DConfig(**kwargs)


# -- the numba kernel (stages/_fuse_kernels.py) against the numpy path ---------------------
#
# Fuse3DConfig(kernel="numba") (the default) and kernel="numpy" must make the same
# decisions: the same views, masks, references and held flags, and xyz equal within
# 1e-9 m (the last bits of BLAS sums may differ), frame after frame (the held positions
# and the jump gate carry state). The inputs are random rigs (2 to 6 cameras
# at random places), random points with pixel noise, outliers
# (a view's centroid anywhere in the image, or two blobs swapped), NaN centroids, R = 0,
# missing views and reliabilities with ties.


def random_rig(rng, n_cams: int):
    from blobmocap.calib.rig import Rig
    from blobmocap.geometry.camera import Camera, look_at
    from blobmocap.types import ImageSize

    cams = []
    for i in range(n_cams):
        angle = rng.uniform(0, 2 * np.pi)
        centre = np.array([rng.uniform(2.5, 5.0) * np.cos(angle), rng.uniform(2.5, 5.0) * np.sin(angle),
                           rng.uniform(0.5, 3.0)])
        target = rng.uniform([-0.5, -0.5, 0.5], [0.5, 0.5, 1.5])
        R, t = look_at(centre, target)
        f = rng.uniform(450, 800)
        K = np.array([[f, 0.0, rng.uniform(300, 340)], [0.0, f * rng.uniform(0.99, 1.01), rng.uniform(220, 260)],
                      [0.0, 0.0, 1.0]])
        dist = np.array([rng.uniform(-0.15, 0.05), rng.uniform(-0.02, 0.05), rng.uniform(-1e-3, 1e-3),
                         rng.uniform(-1e-3, 1e-3), rng.uniform(-0.01, 0.01)])
        cams.append(Camera(f"cam_{i}", ImageSize(480, 640), K, dist, R, t))
    return Rig(tuple(cams))


def random_frames(rng, rig, n_frames: int, n_points: int):
    """Per frame the C Blobs2D (some None) of points moving at random, with noise,
    outliers, swaps, NaNs, counts under N_min and tied counts."""
    C = len(rig)
    xyz = rng.uniform([-1, -1, 0], [1, 1, 2], size=(n_points, 3))
    frames = []
    for frame in range(n_frames):
        xyz = xyz + rng.normal(scale=0.05, size=xyz.shape)
        if rng.random() < 0.2:  # a fast jump of one point (the gate)
            xyz[rng.integers(n_points)] += rng.normal(scale=0.5, size=3)
        counts = rng.choice([0, 5, 100, 400, 400, 900], size=(C, n_points))  # ties, and R = 0
        if rng.random() < 0.5:
            counts = rng.integers(0, 2000, size=(C, n_points))
        views = views_of(rig, xyz, frame=frame, counts=counts, noise_px=rng.uniform(0, 2), rng=rng)
        for c in range(C):
            uv = views[c].uv.copy()
            outliers = rng.random(n_points) < 0.15
            uv[outliers] = rng.uniform([0, 0], [640, 480], size=(outliers.sum(), 2))
            if n_points >= 2 and rng.random() < 0.2:
                a, b = rng.choice(n_points, 2, replace=False)
                uv[[a, b]] = uv[[b, a]]
            uv[rng.random(n_points) < 0.1] = np.nan
            views[c] = replace(views[c], uv=uv)
        for c in range(C):
            if rng.random() < 0.08:
                views[c] = None
        if all(v is None for v in views):
            views[0] = views_of(rig, xyz, frame=frame)[0]
        frames.append(views)
    return frames


def assert_same_fusion(fast, ref, a: Blobs3D, b: Blobs3D) -> None:
    np.testing.assert_allclose(a.xyz, b.xyz, rtol=0, atol=1e-9)  # NaN where NaN
    np.testing.assert_array_equal(a.views, b.views)
    np.testing.assert_array_equal(a.held, b.held)
    assert a.views.dtype == b.views.dtype and a.held.dtype == b.held.dtype
    assert (a.frame, a.t_us) == (b.frame, b.t_us)
    for name in ("last_used", "last_mask", "last_reference", "last_fallback", "last_jump"):
        got, want = getattr(fast, name), getattr(ref, name)
        assert got.dtype == want.dtype, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert fast.jumps == ref.jumps


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize(
    "cfg",
    [dict(), dict(epipolar_m=None), dict(max_speed_mps=None), dict(min_views=3), dict(n_min=100.0),
     dict(epipolar_m=0.2, max_speed_mps=2.0), dict(method="lsq"), dict(method="lsq", epipolar_m=None),
     dict(tie_near_m=None)],
    ids=["default", "no_epipolar", "no_gate", "min3", "n_min", "wide", "lsq", "lsq_no_epipolar", "tie_by_R"],
)
def test_kernel_agrees_with_numpy(seed, cfg) -> None:
    rng = np.random.default_rng(seed)
    rig = random_rig(rng, int(rng.integers(2, 7)))
    fast = Fuse3D().open(rig, Fuse3DConfig(kernel="numba", **cfg))
    ref = Fuse3D().open(rig, Fuse3DConfig(kernel="numpy", **cfg))
    assert fast._kernel is not None and ref._kernel is None
    fused = 0
    near = None
    for views in random_frames(rng, rig, 25, int(rng.integers(1, 11))):
        a, b = fast.process(views, near=near), ref.process(views, near=near)
        assert_same_fusion(fast, ref, a, b)
        fused += int((b.views > 0).sum())
        # the next frame's ties go to this frame's points, moved a little, some unknown
        near = b.xyz + rng.normal(scale=0.05, size=b.xyz.shape)
        near[rng.random(len(near)) < 0.3] = np.nan
    assert fused > 0 or len(rig) < cfg.get("min_views", 2)  # the frames are not all held


def test_kernel_agrees_on_parallel_rays(rig4) -> None:
    """A second camera at cam_0's pose sees every point along cam_0's ray: a parallel pair
    (no epipolar agreement; the pairwise results take their special case). With only that
    pair left, every blob holds."""
    from blobmocap.calib.rig import Rig
    from blobmocap.geometry.camera import Camera

    c0 = rig4[0]
    rig = Rig((*rig4, Camera("twin", c0.size, c0.K, c0.dist, c0.R, c0.t)))
    fast, ref = Fuse3D().open(rig), Fuse3D().open(rig, Fuse3DConfig(kernel="numpy"))
    for frame in range(3):
        views = views_of(rig, XYZ + 0.01 * frame, frame=frame)
        if frame == 2:
            views = [views[0], None, None, None, views[4]]  # only the parallel pair
        a, b = fast.process(views), ref.process(views)
        assert_same_fusion(fast, ref, a, b)
        if frame < 2:  # the twin never joins cam_0: a consistent set has one of them
            assert not (ref.last_used[:, 0] & ref.last_used[:, 4]).any() and (b.views == 4).all()
    assert b.held.all()


def test_kernel_least_squares_is_rays_least_squares_point() -> None:
    """_fuse_kernels._least_squares (method "lsq" in the kernel) against its reference,
    geometry.rays.least_squares_point, on the rays of a bitmask: within 1e-9 m (the kernel
    builds and solves the normal equations in its own order), NaN alike for rays that fix
    no point."""
    from blobmocap.stages import _fuse_kernels

    rng = np.random.default_rng(21)
    for _ in range(300):
        C = int(rng.integers(2, 9))
        X = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0])
        centers = rng.normal(size=(C, 3)) * 3.0
        u = X - centers + rng.normal(scale=0.02, size=(C, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pick = int(rng.integers(1, 1 << C))
        sel = (pick >> np.arange(C)) & 1 == 1
        want = least_squares_point(centers, u, sel.astype(np.float64))
        got = np.array(_fuse_kernels._least_squares(pick, u, centers))
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        assert np.isnan(got).all() == (sel.sum() < 2)


def test_open_takes_the_rigs_arrays(rig4) -> None:
    """Fuse3D.open takes a Rig (its camera-first arrays, shared) or a sequence of Camera
    (made into a Rig, the same fusion)."""
    for kernel in ("numba", "numpy"):
        with_rig = Fuse3D().open(rig4, Fuse3DConfig(kernel=kernel))
        assert with_rig._rig is rig4 and with_rig._centers is rig4.arrays().centres and with_rig._R is rig4.arrays().R
        with_list = Fuse3D().open(list(rig4), Fuse3DConfig(kernel=kernel))
        assert with_list._rig.names == rig4.names
        for views in random_frames(np.random.default_rng(8), rig4, 5, 6):
            assert_same_fusion(with_rig, with_list, with_rig.process(views), with_list.process(views))
    with pytest.raises(ValueError, match="at least one camera"):
        Fuse3D().open([])
    with pytest.raises(ValueError, match="camera 1 expected a Camera"):
        Fuse3D().open([rig4[0], "cam_1"])


def test_kernel_constants_match_the_geometry_module() -> None:
    from blobmocap.geometry import rays
    from blobmocap.stages import _fuse_kernels

    assert _fuse_kernels.PARALLEL_SIN2 == rays._PARALLEL_SIN2


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_process_stacked_equals_process(rig4, kernel) -> None:
    """The camera-first entry point gives what process gives on the same views."""
    rng = np.random.default_rng(7)
    a = Fuse3D().open(rig4, Fuse3DConfig(kernel=kernel))
    b = Fuse3D().open(rig4, Fuse3DConfig(kernel=kernel))
    for views in random_frames(rng, rig4, 10, 6):
        views = [v if v is not None else Blobs2D(views[0].frame if views[0] else 0, 0, "", np.full((6, 2), np.nan),
                                                 np.zeros(6, np.int64), np.zeros(6)) for v in views]
        views = [replace(v, camera=cam.name, frame=views[0].frame, t_us=views[0].t_us) for v, cam in zip(views, rig4)]
        out = a.process(views)
        got = b.process_stacked(views[0].frame, views[0].t_us, np.stack([v.uv for v in views]),
                                np.stack([v.reliability for v in views]))
        assert_same_fusion(b, a, got, out)
    with pytest.raises(ValueError, match="process_stacked"):
        b.process_stacked(0, 0, np.zeros((4, 5, 2)), np.zeros((4, 5)))


def test_other_settings_use_the_numpy_path(rig4) -> None:
    for cfg in (dict(selection="fallback"), dict(selection="seed"), dict(max_reproj_px=3.0)):
        assert Fuse3D().open(rig4, Fuse3DConfig(**cfg))._kernel is None
    with pytest.raises(ValueError, match="Fuse3DConfig.kernel"):
        Fuse3DConfig(kernel="cuda")


# -- the consensus for many cameras: the clique search against the enumeration -----------
#
# _fuse_kernels.consensus_pick (the kernel, for every C) and fuse3d._consensus_pick (the
# numpy path above SUBSET_TABLE_MAX_CAMERAS cameras) search the maximal cliques of the
# agreement graph instead of scoring all 2^C subsets. exhaustive_pick below is the
# enumeration they replace (the old kernel's loop: every subset of >= 2 views in bitmask
# order, consistent when every ordered pair agrees, first of equals wins), with the same
# arithmetic for the score, so picks and scores must be equal bit for bit.


def exhaustive_pick(adj, r, tb_sum, off, tie_scale):
    """(pick, score) by enumerating every subset: adj C ints (the agreement bits), r C
    floats, tb_sum the (S,) table of ΣR/C or None (summed in camera order, over C), off C
    floats or None (no ``near``)."""
    C = len(adj)
    masks = np.arange(1 << C)
    members = (masks[:, None] >> np.arange(C)) & 1 == 1
    closed = np.array([a | (1 << i) for i, a in enumerate(adj)], dtype=np.int64)
    consistent = np.all(~members | ((closed[None, :] & masks[:, None]) == masks[:, None]), axis=1)
    pick, pick_score, s = 0, -np.inf, -1
    for m in range(1 << C):
        size = int(members[m].sum())
        if size < 2:
            continue
        s += 1
        if not consistent[m]:
            continue  # scores -1
        if tb_sum is not None:
            frac = float(tb_sum[s])
        else:
            total = 0.0
            for a in range(C):
                if m >> a & 1:
                    total += r[a]
            frac = total / C
        if off is None:
            score = size + frac
        else:
            total = 0.0
            for a in range(C):
                if m >> a & 1:
                    total += off[a]
            score = size + (0.5 * frac + 0.5 / (1.0 + (total / size) / tie_scale))
        if score > pick_score:
            pick, pick_score = m, score
    return (pick, pick_score) if pick_score > 0 else (0, pick_score)


def random_agreement(rng, C: int):
    """A random agreement graph (C ints, symmetric, among candidates only) and R (C floats,
    0 for some views; often tied: dyadic values, or eq. 3 of repeated counts), in one of
    three shapes: a large clique plus outliers (a real frame), dense or sparse random.
    Some R exceed 1, where a smaller clique of larger R can win."""
    kind = rng.integers(5)
    if kind == 0:
        r = rng.choice([0.25, 0.5, 0.75], size=C)  # exact sums: ties in exact arithmetic
    elif kind == 1:
        r = reliability(rng.choice([0, 30, 100, 400, 900], size=C), N_MIN)
    elif kind == 2:  # weights beyond eq. 3's [0, 1) (process_stacked takes any): the size
        r = rng.choice([0.3, 0.6, 1.5 * C], size=C)  # no longer dominates, no branch is cut
    else:
        r = rng.uniform(0.01, 0.99, size=C)
    r[rng.random(C) < 0.15] = 0.0  # no candidate
    shape = rng.integers(3)
    if shape == 0:
        inlier = rng.random(C) < 0.75
        edge = (inlier[:, None] & inlier[None, :]) | (rng.random((C, C)) < 0.15)
        edge &= rng.random((C, C)) > 0.03  # a few inlier pairs fail
    else:
        edge = rng.random((C, C)) < (0.8 if shape == 1 else 0.35)
    edge = np.triu(edge, 1)
    edge = edge | edge.T
    cand = r > 0
    edge &= cand[:, None] & cand[None, :]
    adj = [int(sum(1 << e for e in np.flatnonzero(edge[a]))) for a in range(C)]
    return adj, r.tolist()


@pytest.mark.parametrize("C", range(3, 13))
def test_clique_search_picks_what_the_enumeration_picks(C) -> None:
    """Random agreement graphs and reliabilities: the kernel's consensus_pick (with the
    numpy subset table for C <= 10, as Fuse3D gives it, and without) and the numpy path's
    _consensus_pick give the enumeration's pick and score exactly, with and without
    ``near`` (the offsets often tied too); exact ties of the best score occur and go to the
    smallest bitmask; with R > 1 (where the size does not dominate and no branch is cut)
    a smaller clique can win, and does so alike."""
    from blobmocap.stages import _fuse_kernels
    from blobmocap.stages.fuse3d import SUBSET_TABLE_MAX_CAMERAS, _consensus_pick

    rng = np.random.default_rng(100 + C)
    tie_scale = 0.05
    members = (np.arange(1 << C)[:, None] >> np.arange(C)) & 1 == 1
    subsets = members[members.sum(axis=1) >= 2]
    ties = picked = 0
    n = 150 if C <= 6 else 60 if C <= 10 else 25
    for _ in range(n):
        adj, r = random_agreement(rng, C)
        r_bc = np.where(np.array(r) > 0, r, -1.0)  # as Fuse3D hands R to the kernel
        offs = rng.choice([0.01, 0.02, 0.04], size=C) if rng.random() < 0.5 else rng.uniform(0, 0.3, size=C)
        for off in (None, offs.tolist()):
            want = exhaustive_pick(adj, r, None, off, tie_scale)
            has_near = off is not None
            off_arr = np.zeros(C) if off is None else np.array(off)
            got = _fuse_kernels.consensus_pick(np.array(adj, np.int64), r_bc, np.zeros(0), off_arr, has_near,
                                               tie_scale)
            assert (int(got[0]), float(got[1])) == want, (adj, r, off)
            assert _consensus_pick(adj, r_bc.tolist(), off, tie_scale) == want
            if C <= SUBSET_TABLE_MAX_CAMERAS:  # the table Fuse3D builds, numpy's product
                table = r_bc @ (subsets.T / C)
                want_t = exhaustive_pick(adj, r, table, off, tie_scale)
                got_t = _fuse_kernels.consensus_pick(np.array(adj, np.int64), r_bc, table, off_arr, has_near,
                                                     tie_scale)
                assert (int(got_t[0]), float(got_t[1])) == want_t
            picked += want[0] != 0
            # ties: another consistent subset with the best score (the enumeration's
            # first of equals decides)
            if want[0]:
                best_size = bin(want[0]).count("1")
                for m in range(1 << C):
                    if m != want[0] and bin(m).count("1") == best_size and all(
                            (adj[a] | 1 << a) & m == m for a in range(C) if m >> a & 1):
                        frac = sum(r[a] for a in range(C) if m >> a & 1) / C
                        if off is None and abs(best_size + frac - want[1]) < 1e-12:
                            ties += 1
                            break
    assert picked > n // 2
    assert ties > 0
    # R beyond 1: views 1.. C-1 agree pairwise, view 0 (R = C²) with view 1 only; the pair
    # {0, 1} outscores the larger clique
    full = (1 << C) - 2
    adj = [0b10] + [full & ~(1 << a) | (1 if a == 1 else 0) for a in range(1, C)]
    r = [float(C * C)] + [0.5] * (C - 1)
    want = exhaustive_pick(adj, r, None, None, tie_scale)
    assert want[0] == 0b11
    assert _consensus_pick(adj, r, None, tie_scale) == want
    got = _fuse_kernels.consensus_pick(np.array(adj, np.int64), np.array(r), np.zeros(0), np.zeros(C), False, tie_scale)
    assert (int(got[0]), float(got[1])) == want


def test_clique_search_with_64_views() -> None:
    """Bit 63 (the sign bit of int64) works: 64 views, every pair agreeing except with
    the outliers; the pick is the inliers in both implementations, as int64 and as a
    Python int."""
    from blobmocap.stages import _fuse_kernels
    from blobmocap.stages.fuse3d import _consensus_pick

    rng = np.random.default_rng(64)
    C = 64
    inlier = np.ones(C, dtype=bool)
    inlier[[3, 40]] = False
    edge = inlier[:, None] & inlier[None, :] & ~np.eye(C, dtype=bool)
    edge[3, 40] = edge[40, 3] = True  # the outliers agree with each other only
    adj = [int(sum(1 << e for e in np.flatnonzero(edge[a]))) for a in range(C)]
    r = rng.uniform(0.1, 0.9, size=C)
    want = sum(1 << c for c in range(C) if inlier[c])
    pick, score = _consensus_pick(adj, r.tolist(), None, 0.05)
    assert pick == want and score == 62 + sum(r[c] for c in range(C) if inlier[c]) / C
    adj64 = np.array([a - (1 << 64) if a >= 1 << 63 else a for a in adj], dtype=np.int64)
    got, got_score = _fuse_kernels.consensus_pick(adj64, r, np.zeros(0), np.zeros(C), False, 0.05)
    assert int(got) == want - (1 << 64) and got_score == score  # the same bits in an int64


def make_rig(n_cams: int, radius: float = 3.5):
    """``n_cams`` cameras like conftest's make_rig4 (640x480, f ≈ 600 px, mild and slightly
    different distortion, looking at (0, 0, 1) m), evenly on a circle, at 2.2 m and 1.2 m
    height in turn."""
    from blobmocap.calib.rig import Rig
    from blobmocap.geometry.camera import Camera, look_at
    from blobmocap.types import ImageSize

    size = ImageSize(height=480, width=640)
    cams = []
    for i in range(n_cams):
        angle = np.deg2rad(45.0 + 360.0 * i / n_cams)
        centre = np.array([radius * np.cos(angle), radius * np.sin(angle), 2.2 if i % 2 == 0 else 1.2])
        R, t = look_at(centre, np.array([0.0, 0.0, 1.0]))
        f = 600.0 + 4.0 * (i % 4)
        K = np.array([[f, 0.0, 319.5 + i % 4], [0.0, f * 1.001, 239.5 - i % 4], [0.0, 0.0, 1.0]])
        dist = np.array([-0.08 + 0.01 * (i % 4), 0.02, 4e-4, -3e-4, -0.002 * (i % 4)])
        cams.append(Camera(f"cam_{i}", size, K, dist, R, t))
    return Rig(tuple(cams))


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_sixteen_cameras_fuse_with_outlier_views(method, kernel) -> None:
    """16 cameras (the studios' rigs; the consensus searched as cliques, no 2^16 table):
    exact centroids give the points, with the hands swapped in two cameras (one of them
    the most reliable), and the torso's centroid elsewhere in a third; those views are
    left out."""
    from blobmocap.stages.fuse3d import MAX_CAMERAS

    rig = make_rig(16)
    counts = np.full((16, 6), 400)
    counts[5] = 900  # camera 5 is the most reliable view of every blob
    views = swap_hands(swap_hands(views_of(rig, XYZ_ASYM, counts=counts), 5), 11)
    uv = views[8].uv.copy()
    uv[0] += [40.0, -25.0]
    views[8] = replace(views[8], uv=uv)
    stage = Fuse3D().open(rig, Fuse3DConfig(method=method, kernel=kernel))
    assert stage._subsets is None and (stage._kernel is not None) == (kernel == "numba")
    out = stage.process(views)
    np.testing.assert_allclose(out.xyz, XYZ_ASYM, atol=1e-6)
    np.testing.assert_array_equal(out.views, [15, 16, 14, 14, 16, 16])
    assert not stage.last_used[[LH, RH]][:, [5, 11]].any() and not stage.last_used[0, 8]
    all16 = (1 << 16) - 1
    np.testing.assert_array_equal(stage.last_mask, [all16 & ~(1 << 8), all16, all16 & ~(1 << 5 | 1 << 11),
                                                    all16 & ~(1 << 5 | 1 << 11), all16, all16])
    np.testing.assert_array_equal(stage.last_fallback, [False, False, True, True, False, False])
    # 64 cameras at most (one bit each of last_mask)
    Fuse3D().open(make_rig(MAX_CAMERAS, radius=6.0), Fuse3DConfig(kernel=kernel))
    with pytest.raises(ValueError, match="at most 64 cameras"):
        Fuse3D().open(make_rig(MAX_CAMERAS + 1, radius=6.0))


@pytest.mark.parametrize("n_cams", [8, 10, 11, 16])
@pytest.mark.parametrize("seed", range(3))
def test_kernel_agrees_with_numpy_on_large_rigs(n_cams, seed) -> None:
    """As test_kernel_agrees_with_numpy on 8 and 10 (the kernel's clique search against the
    numpy path's enumeration), 11 and 16 cameras (both search cliques), with ``near``."""
    rng = np.random.default_rng(1000 * n_cams + seed)
    rig = random_rig(rng, n_cams)
    fast = Fuse3D().open(rig, Fuse3DConfig(kernel="numba"))
    ref = Fuse3D().open(rig, Fuse3DConfig(kernel="numpy"))
    assert (ref._subsets is None) == (n_cams > 10)
    near = None
    fused = 0
    for views in random_frames(rng, rig, 12, int(rng.integers(4, 11))):
        a, b = fast.process(views, near=near), ref.process(views, near=near)
        assert_same_fusion(fast, ref, a, b)
        fused += int((b.views > 0).sum())
        near = b.xyz + rng.normal(scale=0.05, size=b.xyz.shape)
        near[rng.random(len(near)) < 0.3] = np.nan
    assert fused > 0


def test_sixteen_camera_fuse_time(capsys) -> None:
    """Timing sanity: 16 cameras, 10 points per frame with noise and outliers, the numba
    path; the per-frame time (undistortion included) is printed (pytest -s). The bound
    is loose (shared machines); measured about 0.1 ms."""
    import time

    rng = np.random.default_rng(16)
    rig = make_rig(16)
    stage = Fuse3D().open(rig)
    xyz = rng.uniform([-0.5, -0.5, 0.2], [0.5, 0.5, 1.8], size=(10, 3))
    frames = []
    for frame in range(50):
        views = views_of(rig, xyz + 0.002 * frame, frame=frame, noise_px=0.5, rng=rng)
        for c in rng.choice(16, 3, replace=False):  # outliers in 3 views
            uv = views[c].uv.copy()
            uv[rng.integers(10)] = rng.uniform([0, 0], [640, 480])
            views[c] = replace(views[c], uv=uv)
        frames.append(views)
    stage.process(frames[0])
    t0 = time.perf_counter()
    for views in frames:
        out = stage.process(views)
    per_frame = (time.perf_counter() - t0) / len(frames)
    assert (out.views >= 12).all()
    with capsys.disabled():
        print(f"\nFuse3D 16 cameras, 10 points: {per_frame * 1e3:.3f} ms per frame (numba)")
    assert per_frame < 0.02
