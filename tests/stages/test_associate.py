"""Tests of the multi-view hand / foot association (blobmocap.stages.associate).

Data: the seeded 4-camera rig of conftest (640x480, distorted lenses) and a subject
made of known 3-D points facing +x (so the subject's left is +y): hands, feet and the
feet's cuff points (the trouser hem, behind and above each foot centre). Each view gets
candidate regions by projecting the points, in a shuffled order and with shuffled (or
no) 2-D labels, plus an out-of-reach distractor. Tolerances: 2-D entries are the
candidates themselves (1e-9 px); fused 3-D points 1 mm (projections are exact, the only
error is floating point).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.stages.associate import Associate, AssociateConfig
from blobmocap.stages.fuse3d import Fuse3D
from blobmocap.stages.track2d import Candidates, Tracked2D
from blobmocap.types import Blobs2D

LH, RH, LF, RF = (BLOB_INDEX[n] for n in ("left_hand", "right_hand", "left_foot", "right_foot"))
TORSO = np.array([0.0, 0.0, 1.05])
HEAD = np.array([0.0, 0.0, 1.62])
POINTS = {  # subject faces +x: left = +y
    LH: np.array([0.10, 0.42, 1.02]),
    RH: np.array([0.05, -0.40, 0.98]),
    LF: np.array([0.04, 0.13, 0.05]),
    RF: np.array([-0.02, -0.12, 0.05]),
}
CUFFS = {  # wrists (hands) and trouser hems (feet): behind (-x) and above each foot
    LH: np.array([0.05, 0.36, 1.08]),
    RH: np.array([0.00, -0.34, 1.04]),
    LF: np.array([-0.05, 0.13, 0.13]),
    RF: np.array([-0.11, -0.12, 0.13]),
}
DISTRACTOR = np.array([1.6, 1.4, 0.6])  # skin-coloured thing out of the hands' reach


def seen_views(rig, seen_by: dict, cuff_offset, kind: str) -> list:
    """One view per camera whose only hand (``kind="hands"``) or foot (``"feet"``)
    candidates are the points ``seen_by[v]`` (m world; 60 px each), unlabelled, with cuff
    points ``cuff_offset`` (m) away; no blobs."""
    views = []
    for v, cam in enumerate(rig):
        blobs = Blobs2D(3, 100_000, cam.name, np.full((len(BLOBS), 2), np.nan), np.zeros(len(BLOBS), np.int64),
                        np.zeros(len(BLOBS)))
        pts = np.array(seen_by[v])
        n = len(pts)
        cand = Candidates(cam.project(pts), np.full(n, 60, np.int64), cam.project(pts + cuff_offset),
                          np.full(n, 12, np.int64), np.full(n, -1, np.int64))
        hands, feet = (cand, Candidates.empty()) if kind == "hands" else (Candidates.empty(), cand)
        views.append(Tracked2D(blobs, np.full((4, 2), np.nan), np.zeros(4, np.int64), None, hands, feet))
    return views


def make_views(rig, rng, *, label_mode="shuffled", drop_view=None, empty_view=None, points=None, cuffs=None):
    """Tracked2D per camera with hand and foot candidates projected from POINTS and
    CUFFS (or ``points`` / ``cuffs``, dicts of the same form)."""
    points = POINTS if points is None else points
    cuffs_of = CUFFS if cuffs is None else cuffs
    views = []
    for v, cam in enumerate(rig):
        if v == drop_view:
            views.append(None)
            continue
        uv = np.full((len(BLOBS), 2), np.nan)
        count = np.zeros(len(BLOBS), np.int64)
        uv[BLOB_INDEX["torso"]] = cam.project(TORSO)[0]
        uv[BLOB_INDEX["head"]] = cam.project(HEAD)[0]
        count[[BLOB_INDEX["torso"], BLOB_INDEX["head"]]] = 400
        blobs = Blobs2D(3, 100_000, cam.name, uv, count, np.where(count > 0, 0.9, 0.0))
        cand = {}
        for kind, (a, b) in (("hands", (LH, RH)), ("feet", (LF, RF))):
            ids = [a, b] + ([-99] if kind == "hands" else [])
            if v == empty_view:
                cand[kind] = Candidates.empty()
                continue
            order = rng.permutation(len(ids))
            pts = [points[i] if i >= 0 else DISTRACTOR for i in ids]
            cuffs = [cuffs_of[i] if i >= 0 else DISTRACTOR + 0.05 for i in ids]
            if label_mode == "shuffled":
                labels = rng.permutation([a, b, -1][: len(ids)])
            else:
                labels = np.full(len(ids), -1)
            cand[kind] = Candidates(
                cam.project(np.array(pts)[order]),
                np.array([60, 55, 30][: len(ids)], np.int64)[order],
                cam.project(np.array(cuffs)[order]),
                np.full(len(ids), 12, np.int64),
                np.asarray(labels, np.int64),
            )
        views.append(Tracked2D(blobs, np.full((4, 2), np.nan), np.zeros(4, np.int64), None, cand["hands"], cand["feet"]))
    return views


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_left_right_consistent_in_all_views_and_3d(rig4, seed):
    rng = np.random.default_rng(seed)
    views = make_views(rig4, rng)
    out = Associate().open(list(rig4)).process(views, TORSO, None)
    for v, cam in enumerate(rig4):
        for b, X in POINTS.items():
            np.testing.assert_allclose(out.blobs[v].uv[b], cam.project(X)[0], atol=1e-9, err_msg=f"{cam.name} {BLOBS[b]}")
            assert out.blobs[v].count[b] > 0 and out.blobs[v].reliability[b] > 0
        # torso and head pass through untouched
        np.testing.assert_array_equal(out.blobs[v].uv[BLOB_INDEX["head"]], views[v].blobs.uv[BLOB_INDEX["head"]])
        # cuff points follow their regions (track2d.CUFFS order: left_wrist, right_wrist, left_ankle, right_ankle)
        for k, b in enumerate((LH, RH, LF, RF)):
            np.testing.assert_allclose(out.cuffs_uv[v, k], cam.project(CUFFS[b])[0], atol=1e-9)
    np.testing.assert_allclose(out.facing, [1.0, 0.0, 0.0], atol=1e-6)
    assert "init:hands" in out.flags and "init:feet" in out.flags
    b3 = Fuse3D().open(list(rig4)).process(out.blobs)
    for b, X in POINTS.items():
        np.testing.assert_allclose(b3.xyz[b], X, atol=1e-3, err_msg=BLOBS[b])
        assert b3.views[b] == 4


def test_without_2d_labels_and_with_a_missing_and_an_empty_view(rig4):
    rng = np.random.default_rng(7)
    views = make_views(rig4, rng, label_mode="none", drop_view=1, empty_view=2)
    out = Associate().open(list(rig4)).process(views, TORSO, None)
    assert out.blobs[1] is None
    assert np.isnan(out.blobs[2].uv[[LH, RH, LF, RF]]).all()
    b3 = Fuse3D().open(list(rig4)).process(out.blobs)
    for b, X in POINTS.items():
        np.testing.assert_allclose(b3.xyz[b], X, atol=1e-3, err_msg=BLOBS[b])
        assert b3.views[b] == 2


def test_tracking_follows_the_prediction(rig4):
    """With a prediction the pairing nearest to it wins; here the prediction says the
    subject's left hand is at RH's place (a subject seen from behind would give this) and
    the association follows it, in every view."""
    rng = np.random.default_rng(3)
    views = make_views(rig4, rng)
    pred = np.full((len(BLOBS), 3), np.nan)
    pred[LH], pred[RH] = POINTS[RH] + 0.02, POINTS[LH] - 0.02
    pred[LF], pred[RF] = POINTS[LF], POINTS[RF]
    out = Associate().open(list(rig4)).process(views, TORSO, pred)
    for v, cam in enumerate(rig4):
        np.testing.assert_allclose(out.blobs[v].uv[LH], cam.project(POINTS[RH])[0], atol=1e-9)
        np.testing.assert_allclose(out.blobs[v].uv[RH], cam.project(POINTS[LH])[0], atol=1e-9)
        np.testing.assert_allclose(out.blobs[v].uv[LF], cam.project(POINTS[LF])[0], atol=1e-9)
    assert not any(f.startswith("init:") for f in out.flags)


def test_no_candidates_gives_nan_hands_and_feet(rig4):
    rng = np.random.default_rng(0)
    views = make_views(rig4, rng)
    views = [Tracked2D(t.blobs, t.cuffs_uv, t.cuffs_count, t.rect, Candidates.empty(), Candidates.empty()) for t in views]
    out = Associate().open(list(rig4)).process(views, TORSO, None)
    for bl in out.blobs:
        assert np.isnan(bl.uv[[LH, RH, LF, RF]]).all()
        assert (bl.count[[LH, RH, LF, RF]] == 0).all()
    assert np.isnan(out.cuffs_uv).all()



@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_feet_sharing_regions_give_two_points(rig4, kernel):
    """Feet 14 cm apart, passing each other: view 0 sees only the left foot (the right
    one hides behind it), view 1 only the right, view 3 one region between them, and
    only view 2 sees both apart. Supported with exclusive candidates, the first point
    takes every view and the second is left with one (a lost foot, held in place); the
    association must give both feet, each with its own region in view 2."""
    from blobmocap.stages.associate import AssociateConfig

    feet = {LF: np.array([0.05, 0.07, 0.05]), RF: np.array([-0.03, -0.045, 0.05])}
    mid = (feet[LF] + feet[RF]) / 2
    seen_by = {0: [feet[LF]], 1: [feet[RF]], 2: [feet[LF], feet[RF]], 3: [mid]}
    views = seen_views(rig4, seen_by, [-0.09, 0.0, 0.08], "feet")
    out = Associate().open(list(rig4), config=AssociateConfig(kernel=kernel)).process(views, TORSO, None)
    got = {tuple(np.round(out.blobs[2].uv[b], 6)) for b in (LF, RF)}
    want = {tuple(np.round(rig4[2].project(feet[b])[0], 6)) for b in (LF, RF)}
    assert got == want  # both feet, each with its own region of view 2
    for b in (LF, RF):
        assert sum(np.isfinite(out.blobs[v].uv[b]).all() for v in range(4)) >= 2, BLOBS[b]


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_labels_guessed_without_a_facing_are_decided_at_the_first_facing(rig4, kernel):
    """Frame 1 has no facing (no trouser-hem cuffs: the feet point nowhere), so left/right
    is a guess ("init-unsure"); frame 2 has a facing: the pairs are labelled from it even
    though the prediction (the tracked guess) says otherwise, and the hands, whose guess
    went wrong, are relabelled on the frame before (Associated.relabel; the feet's guess was
    right: none). After that the prediction rules again."""
    rng = np.random.default_rng(5)
    first = make_views(rig4, rng)
    first = [Tracked2D(t.blobs, t.cuffs_uv, t.cuffs_count, t.rect, t.hands,
                       Candidates(t.feet.uv, t.feet.count, np.full_like(t.feet.cuff_uv, np.nan), t.feet.cuff_count,
                                  t.feet.label))
             for t in first]
    stage = Associate().open(list(rig4), config=AssociateConfig(kernel=kernel))
    out = stage.process(first, TORSO, None)
    assert "init-unsure:hands" in out.flags and np.isnan(out.facing).all()
    guessed = np.full((len(BLOBS), 3), np.nan)
    guessed[LH], guessed[RH] = POINTS[RH], POINTS[LH]  # the guess went wrong
    guessed[LF], guessed[RF] = POINTS[LF], POINTS[RF]
    out = stage.process(make_views(rig4, rng), TORSO, guessed)
    assert "init:hands" in out.flags
    assert out.relabel == (("hands", 1),)
    for v, cam in enumerate(rig4):
        np.testing.assert_allclose(out.blobs[v].uv[LH], cam.project(POINTS[LH])[0], atol=1e-9)
        np.testing.assert_allclose(out.blobs[v].uv[RH], cam.project(POINTS[RH])[0], atol=1e-9)
    out = stage.process(make_views(rig4, rng), TORSO, guessed)  # decided: the prediction rules
    assert not any(f.startswith("init") for f in out.flags) and out.relabel == ()
    np.testing.assert_allclose(out.blobs[0].uv[LH], rig4[0].project(POINTS[RH])[0], atol=1e-9)


# -- the numba path (stages/_associate_kernels.py) against the numpy reference -----------
#
# AssociateConfig(kernel="numba") (the default) and kernel="numpy" must make the same
# decisions: the same supporting candidates in every view (so the same 2-D entries,
# counts and reliabilities, bit for bit), the same cuff points, the same flags; the 3-D
# points and the facing may differ in the last bits of the geometry (1e-9 m).


def _assert_same(fast, ref) -> None:
    assert fast.flags == ref.flags
    assert fast.relabel == ref.relabel
    np.testing.assert_array_equal(fast.uv, ref.uv)
    np.testing.assert_array_equal(fast.count, ref.count)
    np.testing.assert_array_equal(fast.reliability, ref.reliability)
    np.testing.assert_array_equal(fast.cuffs_uv, ref.cuffs_uv)
    np.testing.assert_array_equal(fast.cuffs_count, ref.cuffs_count)
    np.testing.assert_allclose(fast.points, ref.points, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.facing, ref.facing, rtol=0, atol=1e-9)
    for f, r in zip(fast.blobs, ref.blobs):
        assert (f is None) == (r is None)
        if f is not None:
            np.testing.assert_array_equal(f.uv, r.uv)
            np.testing.assert_array_equal(f.reliability, r.reliability)
            assert (f.frame, f.t_us, f.camera, f.flags) == (r.frame, r.t_us, r.camera, r.flags)


def _pair(rig):
    from blobmocap.stages.associate import AssociateConfig

    fast = Associate().open(list(rig), config=AssociateConfig(kernel="numba"))
    ref = Associate().open(list(rig), config=AssociateConfig(kernel="numpy"))
    assert fast._ak is not None and ref._ak is None
    return fast, ref


def test_kernels_match_opencv_projection_and_undistortion(rig4):
    """The closed formulas of _associate_kernels against their references: the
    undistortion against cv2.undistortPoints (with Associate's criterion), the projection
    against Camera.project (geometry/camera.py, cv2.projectPoints of R X + t). The same
    numbers bit for bit for pixels and for camera-frame points (a camera at the identity
    pose, where Camera.project's transform is exact), and NaN behind the camera; from
    world points within 1e-9 px (1e-12 relative: points beside the camera project far
    out), as Camera.project transforms them with numpy's BLAS product, which may round the
    last bit differently."""
    import cv2

    from blobmocap.geometry.camera import Camera
    from blobmocap.stages import _associate_kernels as ak
    from blobmocap.stages.associate import _UNDISTORT_CRITERIA

    rng = np.random.default_rng(11)
    for cam in rig4:
        uv = rng.uniform([-20.0, -20.0], [660.0, 500.0], (2000, 2))
        uv[::97] = np.nan
        ok = np.isfinite(uv).all(axis=1)
        want = cv2.undistortPoints(uv[ok][:, None], cam.K, cam.dist, None, None, None, _UNDISTORT_CRITERIA)[:, 0]
        got = ak.undistort_points(uv, cam.K, cam.dist, _UNDISTORT_CRITERIA[1], _UNDISTORT_CRITERIA[2])
        np.testing.assert_array_equal(got[ok], want)
        assert np.isnan(got[~ok]).all()
        at_origin = Camera(cam.name, cam.size, cam.K, cam.dist, np.eye(3), np.zeros(3))
        Xc = rng.uniform([-2.0, -2.0, 0.2], [2.0, 2.0, 6.0], (2000, 3))
        np.testing.assert_array_equal(ak.project_points(Xc, np.eye(3), np.zeros(3), cam.K, cam.dist),
                                      at_origin.project(Xc))
        X = rng.uniform([-3.0, -3.0, -0.5], [3.0, 3.0, 2.5], (2000, 3))
        X[:50] = cam.center - rng.uniform(0.1, 1.0, (50, 1)) * cam.R[2] + rng.normal(size=(50, 3)) * 0.05  # behind it
        want = cam.project(X)
        got = ak.project_points(X, cam.R, cam.t, cam.K, cam.dist)
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-9)


def test_kernel_least_squares_is_rays_least_squares_point():
    """_associate_kernels._lsq_rows (the refinement of the compiled path) against its
    reference, geometry.rays.least_squares_point: bit for bit, as it is the compiled copy
    of that function's small-input path (the same operations in the same order; numba
    does not contract a * b + c without fastmath); selected rows in any order, and NaN for
    rays that fix no point."""
    from blobmocap.geometry.rays import least_squares_point
    from blobmocap.stages import _associate_kernels as ak

    rng = np.random.default_rng(12)
    for _ in range(300):
        N = int(rng.integers(1, 9))
        X = rng.uniform([-1.0, -1.0, 0.0], [1.0, 1.0, 2.0])
        O = rng.normal(size=(N, 3)) * 3.0
        D = (X - O) * rng.uniform(0.5, 2.0, (N, 1)) + rng.normal(scale=0.02, size=(N, 3))
        sel = rng.permutation(N)[: int(rng.integers(1, N + 1))]
        want = least_squares_point(O[sel], D[sel])
        got = ak._lsq_rows(O, D, np.concatenate([sel, [-1, -1]]).astype(np.int64), len(sel))
        np.testing.assert_array_equal(got, want)
    O = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    D = np.array([[1.0, 1.0, 0.0], [3.0, 3.0, 0.0]])  # parallel
    assert np.isnan(ak._lsq_rows(O, D, np.arange(2), 2)).all() and np.isnan(least_squares_point(O, D)).all()


def test_open_takes_the_rigs_arrays(rig4):
    """Associate.open takes a Rig (its camera-first arrays, shared) or a sequence of
    Camera (made into a Rig); the two give the same frame."""
    from blobmocap.calib.rig import Rig

    for kernel in ("numba", "numpy"):
        cfg = AssociateConfig(kernel=kernel)
        with_rig = Associate().open(rig4, config=cfg)
        assert with_rig.rig is rig4 and with_rig._Ks is rig4.arrays().K and with_rig._centers is rig4.arrays().centres
        with_list = Associate().open(list(rig4), config=cfg)
        assert isinstance(with_list.rig, Rig) and with_list.rig.names == rig4.names
        views = make_views(rig4, np.random.default_rng(5))
        _assert_same(with_rig.process(views, TORSO, None), with_list.process(views, TORSO, None))
    with pytest.raises(ValueError, match="at least one camera"):
        Associate().open([])


def _jittered(rng, scale=0.03):
    """POINTS / CUFFS moved by a few cm (a different scene per seed)."""
    moved = {b: X + rng.normal(size=3) * scale for b, X in POINTS.items()}
    cuffs = {b: CUFFS[b] + (moved[b] - POINTS[b]) for b in CUFFS}
    return moved, cuffs


@pytest.mark.parametrize("seed", range(12))
def test_kernel_agrees_with_numpy(rig4, seed):
    """Random scenes (jittered points, shuffled or no labels, a missing or an empty view,
    no torso, no facing), then a short track with predictions: right, swapped, half unknown,
    equidistant feet (the sideways test) and far away (the track gate)."""
    rng = np.random.default_rng(100 + seed)
    moved, cuffs = _jittered(rng)
    if seed % 4 == 3:  # hems on the feet: no facing, so no left / right at initialisation
        cuffs[LF], cuffs[RF] = moved[LF], moved[RF]
    fast, ref = _pair(rig4)
    opts = [{}, {"label_mode": "none"}, {"drop_view": seed % 4}, {"empty_view": seed % 4},
            {"drop_view": seed % 4, "empty_view": (seed + 1) % 4}][seed % 5]
    torso = TORSO if seed % 3 else np.full(3, np.nan)
    preds = [None]
    swapped = np.full((len(BLOBS), 3), np.nan)
    swapped[LH], swapped[RH], swapped[LF], swapped[RF] = moved[RH], moved[LH], moved[RF], moved[LF]
    preds.append(swapped)
    right = swapped.copy()
    right[[LH, RH, LF, RF]] = swapped[[RH, LH, RF, LF]]
    preds.append(right)
    half = right.copy()
    half[[LH, RF]] = np.nan
    preds.append(half)
    middle = right.copy()
    middle[[LF, RF]] = (moved[LF] + moved[RF]) / 2
    preds.append(middle)
    far = right + 1.0
    preds.append(far)
    for f, pred in enumerate(preds):
        views = make_views(rig4, np.random.default_rng(seed * 31 + f), points=moved, cuffs=cuffs, **opts)
        _assert_same(fast.process(views, torso, pred), ref.process(views, torso, pred))


def test_kernel_agrees_with_numpy_through_a_flip(rig4):
    """Feet tracked the wrong way round against the facing: after flip_s (in frames) the
    standing check swaps them ("flip:feet"), in both paths on the same frame."""
    fast, ref = _pair(rig4)
    pred = np.full((len(BLOBS), 3), np.nan)
    pred[LF], pred[RF] = POINTS[RF], POINTS[LF]  # the feet swapped
    pred[LH], pred[RH] = POINTS[LH], POINTS[RH]
    flips = 0
    for f in range(40):
        views = make_views(rig4, np.random.default_rng(f))
        a = fast.process(views, TORSO, None if f == 0 else pred)
        b = ref.process(views, TORSO, None if f == 0 else pred)
        _assert_same(a, b)
        flips += "flip:feet" in a.flags
    assert flips >= 2


def _tracked_both(rig, points, cuffs, pred, frames: int, **config):
    """Both paths through ``frames`` frames of the scene ``points``/``cuffs``: the first
    without a prediction, the rest with ``pred``; yields the numba path's Associated
    after checking the numpy path's is the same."""
    fast = Associate().open(list(rig), config=AssociateConfig(kernel="numba", **config))
    ref = Associate().open(list(rig), config=AssociateConfig(kernel="numpy", **config))
    assert fast._ak is not None and ref._ak is None
    for f in range(frames):
        views = make_views(rig, np.random.default_rng(f), points=points, cuffs=cuffs)
        a = fast.process(views, TORSO, None if f == 0 else pred)
        _assert_same(a, ref.process(views, TORSO, None if f == 0 else pred))
        yield a


def test_narrow_stance_swapped_flips_after_drift_s(rig4):
    """Feet 6 cm apart sideways (a narrow gait), tracked the wrong way round: under
    flip_lateral_m, so only the slight-contradiction score (drift_*) can flip them. Both
    paths flip on the same frame, the drift_s x 30-th frame with a prediction (30 fps, the
    default); with the labels right, or with that score off, nothing flips."""
    points = dict(POINTS)
    points[LF], points[RF] = np.array([0.06, 0.03, 0.05]), np.array([-0.04, -0.03, 0.05])
    cuffs = dict(CUFFS)
    cuffs[LF], cuffs[RF] = np.array([-0.03, 0.03, 0.13]), np.array([-0.13, -0.03, 0.13])

    def flip_frames(pred_feet, **config) -> list[int]:
        pred = np.full((len(BLOBS), 3), np.nan)
        pred[LH], pred[RH] = points[LH], points[RH]
        pred[LF], pred[RF] = pred_feet
        out = []
        for f, a in enumerate(_tracked_both(rig4, points, cuffs, pred, 70, **config)):
            if "flip:feet" in a.flags:
                out.append(f)
                # wrong since the first frame with the prediction: frames 1 .. f - 1
                assert a.relabel == (("feet", f - 1),) if not out[:-1] else a.relabel[0][0] == "feet"
            else:
                assert a.relabel == ()
        return out

    swapped = (points[RF], points[LF])
    assert flip_frames(swapped)[0] == round(AssociateConfig().drift_s * 30)
    assert flip_frames(swapped, drift_s=1000.0) == []
    assert flip_frames((points[LF], points[RF])) == []


def test_hands_on_the_wrong_side_flip_after_hand_flip_s(rig4):
    """Hands tracked the wrong way round, one behind the trunk: the hand labelled left is
    beyond the torso on the right and not in front of it, which the arm cannot do. Both
    paths swap them ("flip:hands") on the same frame, the hand_flip_s x 30-th with a
    prediction (30 fps). Crossed arms, hands across in front of the chest, are left alone."""

    def flips(left_hand, right_hand, pred_hands) -> list[int]:
        points = dict(POINTS)
        points[LH], points[RH] = left_hand, right_hand
        cuffs = dict(CUFFS)
        cuffs[LH], cuffs[RH] = left_hand + [0.0, -0.05, 0.06], right_hand + [0.0, 0.05, 0.06]
        pred = np.full((len(BLOBS), 3), np.nan)
        pred[LF], pred[RF] = points[LF], points[RF]
        pred[LH], pred[RH] = pred_hands
        out = []
        for f, a in enumerate(_tracked_both(rig4, points, cuffs, pred, 40)):
            out += [f] if "flip:hands" in a.flags else []
            # relabel offline: the first flip goes back to frame 0, the labelling from
            # the facing just before the run; a later one to the start of its run
            n = f if len(out) == 1 else round(AssociateConfig().hand_flip_s * 30) - 1
            assert a.relabel == ((("hands", n),) if "flip:hands" in a.flags else ())
        return out

    behind, beside = np.array([-0.20, 0.20, 0.95]), np.array([0.0, -0.25, 1.0])  # left, right
    assert flips(behind, beside, (beside, behind))[0] == round(AssociateConfig().hand_flip_s * 30)
    assert flips(behind, beside, (behind, beside)) == []
    crossed_left, crossed_right = np.array([0.30, -0.18, 1.15]), np.array([0.28, 0.18, 1.25])
    assert flips(crossed_left, crossed_right, (crossed_left, crossed_right)) == []


def test_hands_side_score_counts_wrong_frames_and_is_worn_down_by_right_ones(rig4):
    """_hands_check's score (subject facing +x, left = +y, torso at the origin): a runner's
    hands tracked the wrong way round are on the wrong side behind the body on most frames,
    not every one (a hand swinging forward says nothing), and still flip; frames where a
    hand is behind the body on its own side take the score down again."""
    stage = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"))
    torso, facing = np.zeros(3), np.array([1.0, 0.0, 0.0])
    behind_right, front_left = np.array([-0.05, -0.20, 1.0]), np.array([0.30, 0.05, 1.1])
    behind_left = np.array([-0.05, 0.20, 1.0])
    n = stage.hand_flip_frames
    assert n == round(AssociateConfig().hand_flip_s * 30)  # 30 fps, the default
    flags: list[str] = []
    # labelled (X0 = left): the "left" hand behind on the right, every other frame
    for f in range(2 * n - 2):
        wrong = f % 2 == 0
        X0, X1 = (behind_right, front_left) if wrong else (front_left, front_left + [0.0, -0.3, 0.0])
        assert stage._hands_check(X0, X1, torso, facing, flags, False) is False
    assert not flags
    assert stage._hands_check(behind_right, front_left, torso, facing, flags, False) is True  # the n-th
    assert flags == ["flip:hands"]
    # after the flip (the score at 0): wrong frames interleaved with right ones never reach it
    for f in range(4 * n):
        X0 = behind_right if f % 2 == 0 else behind_left
        assert stage._hands_check(X0, front_left, torso, facing, flags, False) is False
    assert flags == ["flip:hands"]


def test_kernel_agrees_with_numpy_on_shared_feet(rig4):
    """The shared pair (Associate._shared_pair / _associate_kernels.shared_pair): feet
    passing each other, seen apart in one view only (see the test above), at several
    separations and positions."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        lf = np.array([0.05, 0.07, 0.05]) + rng.normal(size=3) * [0.05, 0.03, 0.01]
        rf = lf + np.array([-0.08, -0.115, 0.0]) * rng.uniform(0.6, 1.6)
        mid = (lf + rf) / 2
        seen_by = {0: [lf], 1: [rf], 2: [lf, rf], 3: [mid]}
        views = seen_views(rig4, seen_by, [-0.09, 0.0, 0.08], "feet")
        fast, ref = _pair(rig4)
        _assert_same(fast.process(views, TORSO, None), ref.process(views, TORSO, None))


def test_kernel_agrees_with_numpy_on_hands_lost_in_some_views(rig4):
    """The hands' pair search (exclusive: candidates of their own): each hand is seen
    alone in some views (the other lost in the head's region there), both in one view,
    and a point between them in another, at several separations and positions."""
    rng = np.random.default_rng(11)
    paired = 0
    for _ in range(20):
        lh = np.array([0.05, 0.20, 1.65]) + rng.normal(size=3) * [0.05, 0.03, 0.03]
        rh = lh + np.array([0.0, -0.40, 0.0]) * rng.uniform(0.5, 1.2)
        seen_by = {0: [lh], 1: [rh], 2: [lh], 3: [lh, rh]}
        views = seen_views(rig4, seen_by, [-0.03, 0.0, -0.06], "hands")
        fast, ref = _pair(rig4)
        a = fast.process(views, TORSO, None)
        _assert_same(a, ref.process(views, TORSO, None))
        paired += int(np.isfinite(a.points[[0, 1]]).all())
    assert paired > 0  # both hands were found in some scenes


def test_pair_search_lets_feet_share_a_candidate_but_not_hands(rig4):
    """Associate._shared_pair: hypotheses 0 and 1 are each seen in two views and share
    view 1's candidate. Feet may (one behind the other, or merged): the pair explains
    three candidates where the single point explained two. Hands may not."""
    stage = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"))
    X = np.array([[0.0, 0.3, 1.0], [0.0, -0.3, 1.0], [0.5, 0.0, 1.0]])
    inf = np.inf
    D = np.array([  # (V, H, K) px: hypothesis h to candidate k in view v
        [[1.0, inf], [inf, inf], [inf, inf]],
        [[1.0, inf], [2.0, inf], [inf, inf]],  # view 1: candidate 0 supports both 0 and 1
        [[inf, inf], [1.0, inf], [inf, 3.0]],
    ])
    first = (X[2], {0: 0, 2: 1})
    pair = stage._shared_pair(X, D.copy(), [0, 1, 2], first)
    assert pair is not None and sorted(h for _, h in pair) == [0, 1]
    assert stage._shared_pair(X, D.copy(), [0, 1, 2], first, exclusive=True) is None


def test_a_lost_hand_next_to_the_other_is_reported_merged_with_it():
    """merge_lost_hand: a hand with no rays held within 20 cm of the seen one is put at
    the seen hand (hands clasped: one skin region); farther, or a foot, it stays held."""
    from blobmocap.stages.associate import merge_lost_hand
    from blobmocap.types import Blobs3D

    xyz = np.zeros((len(BLOBS), 3))
    xyz[LH], xyz[RH] = [0.10, 0.05, 1.00], [0.10, -0.08, 1.02]  # 13 cm apart
    xyz[LF], xyz[RF] = [0.0, 0.10, 0.05], [0.0, -0.02, 0.05]
    views = np.array([4, 4, 3, 0, 3, 0])  # right hand and right foot lost
    b3 = Blobs3D(7, 0, xyz, views, views == 0)
    out, flags = merge_lost_hand(b3)
    assert flags == ("merged3d:right_hand",)
    np.testing.assert_array_equal(out.xyz[RH], xyz[LH])
    np.testing.assert_array_equal(out.xyz[RF], xyz[RF])  # the foot keeps its hold
    np.testing.assert_array_equal(out.views, views)  # no ray made it
    assert out.held[RH] and np.array_equal(b3.xyz, xyz)  # the input is not modified
    far = xyz.copy()
    far[RH] = [0.10, -0.30, 1.02]
    same, flags = merge_lost_hand(Blobs3D(7, 0, far, views, views == 0))
    assert flags == () and same.xyz is far
    seen = Blobs3D(7, 0, xyz, np.array([4, 4, 3, 2, 3, 0]), np.zeros(6, bool))
    assert merge_lost_hand(seen)[1] == ()


def test_a_hand_found_at_the_head_counts_only_where_it_was_tracked():
    """clear_of_head: skin next to the head (the neck, a part of the face) taken for a
    hidden hand is dropped (rays, cuffs and point) unless the hand was fused there in
    the previous frame (a hand brought to the face); other hands are untouched."""
    from blobmocap.stages.associate import Associated, clear_of_head
    from blobmocap.types import Blobs3D

    C, B = 3, len(BLOBS)
    uv = np.full((C, B, 2), 100.0)
    count = np.full((C, B), 50, np.int64)
    rel = np.full((C, B), 0.9)
    cuv, ccnt = np.full((C, 4, 2), 90.0), np.full((C, 4), 8, np.int64)
    points = np.array([[0.02, 0.05, 1.48], [0.30, -0.40, 1.00], [0.0, 0.1, 0.05], [0.0, -0.1, 0.05]])
    blobs = [Blobs2D(5, 0, f"cam{v}", uv[v], count[v], rel[v], ()) for v in range(C)]
    assoc = Associated(blobs, cuv, ccnt, np.array([1.0, 0.0, 0.0]), (), uv, count, rel, points)
    head = np.array([0.0, 0.0, 1.58])  # the left hand's point 11 cm below the head blob
    prev_xyz = np.zeros((B, 3))
    prev_xyz[LH] = [0.10, 0.30, 1.00]  # last seen at the hip
    lost = Blobs3D(4, 0, prev_xyz, np.array([4, 4, 0, 4, 4, 4]), np.array([0, 0, 1, 0, 0, 0], bool))
    out, flags = clear_of_head(assoc, head, lost)
    assert flags == ("at_head:left_hand",)
    assert np.all(np.isnan(out.uv[:, LH])) and np.all(out.count[:, LH] == 0) and np.all(out.reliability[:, LH] == 0)
    assert np.all(np.isnan(out.cuffs_uv[:, 0])) and np.all(out.cuffs_count[:, 0] == 0) and np.all(np.isnan(out.points[0]))
    assert all(np.all(np.isnan(b.uv[LH])) and b.count[LH] == 0 for b in out.blobs)
    np.testing.assert_array_equal(out.uv[:, RH], uv[:, RH])  # the other hand stays
    np.testing.assert_array_equal(out.cuffs_uv[:, 1], cuv[:, 1])
    assert np.all(assoc.uv[:, LH] == 100.0)  # the input is not modified
    # tracked there: fused 3 cm away in the previous frame
    near = prev_xyz.copy()
    near[LH] = points[0] + [0.0, 0.03, 0.0]
    kept, flags = clear_of_head(assoc, head, Blobs3D(4, 0, near, np.full(B, 4), np.zeros(B, bool)))
    assert flags == () and kept is assoc
    # 26 cm from the head (beyond HEAD_CLEAR_M, 0.20 m), or no head: kept
    assert clear_of_head(assoc, head + [0.0, 0.0, 0.15], lost) == (assoc, ())
    assert clear_of_head(assoc, np.full(3, np.nan), lost) == (assoc, ())
    # the threshold scales with the subject's height
    assert clear_of_head(assoc, head, lost, height_m=0.9)[1] == ()  # 0.106 m: the point 0.114 m off is kept


def _feet_frame(f, left, right, views_l, views_r):
    from blobmocap.types import Blobs3D

    xyz = np.zeros((len(BLOBS), 3))
    xyz[LF], xyz[RF] = left, right
    views = np.array([4, 4, 4, 4, views_l, views_r])
    return Blobs3D(f, f * 33_333, xyz, views, views == 0)


def test_a_foot_lost_in_a_merge_is_reported_where_the_merge_says():
    """SplitMergedFeet: the left foot stands at y = -0.90; the right one, standing 8 cm
    behind, is lost (one region with the left) and held; when the merged point moves on
    (the hidden right foot swings forward), the left is put back at its standing place
    and the right at the merged point's mirror image; a merge that does not move, or a
    hold far from the seen foot, is left alone."""
    from blobmocap.stages.associate import SplitMergedFeet

    split = SplitMergedFeet()
    L0, R0 = np.array([0.05, -0.90, 0.08]), np.array([0.0, -0.82, 0.08])
    for f in range(3):  # both seen, standing
        out, flags = split.process(_feet_frame(f, L0, R0, 4, 3))
        assert flags == ()
    # the right foot is lost; the merged point starts next to the left foot: the hold stays
    m = np.array([0.04, -0.89, 0.08])
    b3 = _feet_frame(3, m, R0, 4, 0)
    out, flags = split.process(b3)
    assert flags == () and out is b3
    # the merged point moves 4 cm on: the right foot is where the merge puts it
    m = np.array([0.03, -0.93, 0.09])
    b3 = _feet_frame(4, m, R0, 4, 0)
    out, flags = split.process(b3)
    assert flags == ("mergedfeet:right_foot",)
    np.testing.assert_allclose(out.xyz[RF], 2 * m - L0)
    np.testing.assert_allclose(out.xyz[LF], L0)
    np.testing.assert_array_equal(out.views, b3.views)  # no ray made it: still held
    assert np.array_equal(b3.xyz[RF], R0)  # the input is not modified
    # a hold far (30 cm) from the seen foot: not a merge
    split = SplitMergedFeet()
    far = np.array([0.0, -0.60, 0.08])
    for f in range(3):
        split.process(_feet_frame(f, L0, far, 4, 3))
    split.process(_feet_frame(3, L0, far, 4, 0))
    assert split.process(_feet_frame(4, np.array([0.03, -0.95, 0.09]), far, 4, 0))[1] == ()


def test_split_merged_feet_needs_the_seen_foot_standing():
    """A seen foot that was moving fast when the other was lost (a swing, the other
    hidden behind the stance leg) is not a merge: both stay as fused."""
    from blobmocap.stages.associate import SplitMergedFeet

    split = SplitMergedFeet()
    R0 = np.array([0.0, -0.82, 0.08])
    for f in range(3):  # the left foot swings 5 cm a frame (1.5 m/s)
        split.process(_feet_frame(f, np.array([0.05, -0.80 - 0.05 * f, 0.12]), R0, 4, 3))
    for f in range(3, 6):
        b3 = _feet_frame(f, np.array([0.05, -0.80 - 0.05 * f, 0.12]), R0, 4, 0)
        out, flags = split.process(b3)
        assert flags == () and out is b3


def test_wide_feet_seen_with_a_facing_60_degrees_off_do_not_flip(rig4):
    """The standing check's clear test holds with the facing turned 30 degrees either way
    too (flip_facing_tol_rad): feet wide apart, 40 cm fore and aft and 30 cm sideways, look
    20 cm crossed from a facing 60 degrees off, but not from one 30 degrees off. Both paths;
    with no tolerance they flip after flip_s (in frames)."""
    from blobmocap.stages import _associate_kernels as ak

    L, R = np.array([0.20, 0.15, 0.05]), np.array([-0.20, -0.15, 0.05])  # facing +x: left = +y
    phi = np.radians(60.0)
    facing = np.array([np.cos(phi), np.sin(phi), 0.0])

    def flips(tol: float) -> tuple[list[int], list[int]]:
        cfg = AssociateConfig(kernel="numpy", flip_facing_tol_rad=tol)
        stage = Associate().open(list(rig4), config=cfg)
        state = np.zeros(2, np.int64)
        pts = np.array([L, R])
        ref, fast = [], []
        for f in range(20):
            flags: list[str] = []
            if stage._standing_check([L, R], facing, "feet", flags, False):
                ref.append(f)
            swap, flag = ak.decide(pts, 2, pts, True, facing, state, 0.35, 0.06, 0.06, 0.15, cfg.flip_lateral_m,
                                   stage.flip_frames, cfg.drift_lateral_m, stage.drift_frames, np.cos(tol), np.sin(tol))
            if flag == ak.FLAG_FLIP:
                fast.append(f)
        return ref, fast

    assert flips(AssociateConfig().flip_facing_tol_rad) == ([], [])
    n = round(AssociateConfig().flip_s * 30)
    assert flips(0.0) == ([n - 1], [n - 1])


def test_a_single_untracked_point_is_labelled_by_its_side_of_the_torso(rig4):
    """One foot (or hand) found and no prediction near it: with a facing, the side of the
    torso it is on labels it (flag init-side); tracked, or without a facing, the decision
    stands."""
    stage = Associate().open(list(rig4))
    torso, facing = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])  # the subject's left is +y
    right, left = np.array([0.05, -0.12, 0.05]), np.array([0.05, 0.12, 0.05])
    flags: list[str] = []
    assert stage._single_side(right, None, facing, torso, flags, "feet", False) is True
    assert flags == ["init-side:feet"]
    assert stage._single_side(left, None, facing, torso, [], "feet", True) is False
    far = np.full((2, 3), np.nan)
    far[0] = right + [0.0, 0.0, 0.5]  # a prediction beyond the track gate: not tracked
    assert stage._single_side(right, far, facing, torso, [], "feet", False) is True
    near = np.full((2, 3), np.nan)
    near[0] = right + 0.02  # tracked: the prediction's decision stands
    flags = []
    assert stage._single_side(right, near, facing, torso, flags, "feet", False) is False and flags == []
    assert stage._single_side(right, None, np.full(3, np.nan), torso, [], "feet", False) is False


def test_a_facing_off_on_single_frames_does_not_hold_off_the_feet_flip(rig4):
    """Feet 40 cm apart sideways and tracked the wrong way round (the randomised draw 3 of
    bench/accuracy.py --randomise: CMU 131_02, whose feet cue turned its facing 50-80
    degrees off on single frames). A frame whose facing is that far off bears neither
    labelling out: it leaves the clear count where it is instead of starting it again, so
    the feet still flip after flip_s worth of contradicting frames, and the frames
    relabelled go back to the first of them; a frame that bears the labels out clearly
    takes one off. Both paths (the kernel's decide and the numpy _standing_check)."""
    from blobmocap.stages import _associate_kernels as ak

    L, R = np.array([0.0, 0.20, 0.05]), np.array([0.0, -0.20, 0.05])  # facing +x: left = +y
    good, off = np.array([1.0, 0.0, 0.0]), np.array([np.cos(1.4), np.sin(1.4), 0.0])  # 80 degrees off
    n = round(AssociateConfig().flip_s * 30)

    def run(facings) -> tuple[list[tuple[int, int]], list[int]]:
        """Feet labelled swapped (R as the left one) on every frame: the numpy path's flips
        with their relabels, and the kernel's flip frames."""
        cfg = AssociateConfig(kernel="numpy")
        stage = Associate().open(list(rig4), config=cfg)
        state = np.zeros(2, np.int64)
        pts = np.array([R, L])
        ref, fast = [], []
        for f, facing in enumerate(facings):
            stage._frame, stage._relabel = f, []
            if stage._standing_check([R, L], facing, "feet", [], False):
                ref.append((f, stage._relabel[0][1]))
            swap, flag = ak.decide(pts, 2, pts, True, facing, state, 0.35, 0.06, 0.06, 0.15, cfg.flip_lateral_m,
                                   stage.flip_frames, cfg.drift_lateral_m, stage.drift_frames,
                                   np.cos(cfg.flip_facing_tol_rad), np.sin(cfg.flip_facing_tol_rad))
            if flag == ak.FLAG_FLIP:
                fast.append(f)
        return ref, fast

    # an outlier facing every 4th frame: n contradicting frames are reached later, and the
    # relabel covers every frame since the first
    facings = [off if f % 4 == 3 else good for f in range(40)]
    contradicting = [f for f, fc in enumerate(facings) if fc is good]
    fired = contradicting[n - 1]
    ref, fast = run(facings)
    assert fast[0] == fired and ref[0] == (fired, fired)
    # the labels borne out clearly on every other frame (the feet truly swap back and
    # forth): no flip
    def flips_alternating():
        cfg = AssociateConfig(kernel="numpy")
        stage = Associate().open(list(rig4), config=cfg)
        out = []
        for f in range(40):
            stage._frame, stage._relabel = f, []
            pair = [R, L] if f % 2 else [L, R]
            if stage._standing_check(pair, good, "feet", [], False):
                out.append(f)
        return out
    assert flips_alternating() == []


def _hands_and_feet_views(rig, hands_by: dict, feet_by: dict) -> list:
    """seen_views' hand candidates ``hands_by`` and foot candidates ``feet_by`` in one
    Tracked2D per camera (the feet's cuffs behind and above them: the subject faces +x)."""
    hands = seen_views(rig, hands_by, [-0.03, 0.0, -0.06], "hands")
    feet = seen_views(rig, feet_by, [-0.09, 0.0, 0.08], "feet")
    return [Tracked2D(h.blobs, h.cuffs_uv, h.cuffs_count, None, h.hands, f.feet) for h, f in zip(hands, feet)]


def test_a_hand_seen_as_two_regions_is_not_taken_for_the_lost_other_hand(rig4):
    """Associate._echo. The right hand is raised and tracked, the left one lost (no
    prediction) and hanging by the hip, seen in one view only. Views 1 and 2 see the right
    hand as two regions (hand, and 10 cm from it the wrist's skin apart): their second
    rays meet, and the search finds two "hands" at the right hand, of which the facing
    calls the one more to the subject's left (+y) the left hand (CMU 131_02 in the
    randomised draw 11: the real left hand, seen again on the next frame, was then given
    the right hand's label by tracking). That second point is the tracked hand's: the
    right hand alone is found, in both paths; with both hands tracked, two points this
    close are two hands together and stay; farther than a hand's length they are the two
    hands."""
    rh = np.array([0.10, -0.30, 1.55])
    wrist = rh + np.array([-0.02, 0.04, -0.09])  # 10 cm off: one hand's skin
    lh = np.array([0.05, 0.25, 0.95])
    feet_by = {v: [POINTS[LF], POINTS[RF]] for v in range(4)}  # a facing (+x) to label from
    hands_by = {0: [rh], 1: [rh, wrist], 2: [wrist, rh], 3: [rh, lh]}
    views = _hands_and_feet_views(rig4, hands_by, feet_by)
    pred = np.full((len(BLOBS), 3), np.nan)
    pred[RH] = rh + [0.01, 0.0, -0.01]  # the right hand tracked, the left one lost

    def run(pred, **config):
        fast = Associate().open(list(rig4), config=AssociateConfig(kernel="numba", **config))
        ref = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy", **config))
        a = fast.process(views, TORSO, pred)
        _assert_same(a, ref.process(views, TORSO, pred))
        return a

    # without the rule (a hand's length of 0): the wrist's point is taken for the lost
    # left hand (the tracked right hand keeps the point at its prediction)
    a = run(pred, hand_echo_m=0.0)
    np.testing.assert_allclose(a.points[0], wrist, atol=1e-3)
    np.testing.assert_allclose(a.points[1], rh, atol=1e-3)
    # with it: the right hand alone, with its own candidates; the left hand not found
    a = run(pred)
    assert "echo:hands" in a.flags
    assert np.isnan(a.points[0]).all()
    np.testing.assert_allclose(a.points[1], rh, atol=1e-3)
    assert np.isnan(a.uv[:, LH]).all()
    for v in range(4):
        np.testing.assert_allclose(a.uv[v, RH], rig4[v].project(rh[None])[0], atol=1e-9)
    # both hands tracked (hands together): two hands, labelled by the predictions
    both = pred.copy()
    both[LH] = wrist
    a = run(both)
    assert "echo:hands" not in a.flags
    np.testing.assert_allclose(a.points[0], wrist, atol=1e-3)
    np.testing.assert_allclose(a.points[1], rh, atol=1e-3)
    # the left hand found a hand's length from the right one, the left still lost: two hands
    far = rh + np.array([0.0, 0.20, 0.0])
    views = _hands_and_feet_views(rig4, {0: [rh], 1: [rh, far], 2: [far, rh], 3: [rh, lh]}, feet_by)
    a = run(pred)
    assert "echo:hands" not in a.flags
    np.testing.assert_allclose(a.points[0], far, atol=1e-3)
    np.testing.assert_allclose(a.points[1], rh, atol=1e-3)


@pytest.mark.parametrize("tracked", [LH, RH])
def test_crossed_hands_with_one_lost_are_labelled_by_the_tracked_one(rig4, tracked):
    """Associate._decide. Crossed hands (the right one over on the subject's left, +y, in
    front of the chest) with one of them lost in the merge where they passed (no
    prediction) and both found again: the point at the tracked hand's prediction is that
    hand, the other the lost one, in both paths. The facing (+x, from the feet) says the
    opposite of crossed hands: with no prediction at all they are labelled from it
    (``init:hands``), swapped."""
    lh = np.array([0.30, -0.12, 1.15])  # the left hand crossed over to the subject's right
    rh = np.array([0.18, 0.10, 1.15])
    feet_by = {v: [POINTS[LF], POINTS[RF]] for v in range(4)}
    views = _hands_and_feet_views(rig4, {v: [lh, rh] for v in range(4)}, feet_by)
    truth = {LH: lh, RH: rh}

    def run(pred):
        fast = Associate().open(list(rig4), config=AssociateConfig(kernel="numba"))
        ref = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"))
        a = fast.process(views, TORSO, pred)
        _assert_same(a, ref.process(views, TORSO, pred))
        return a

    pred = np.full((len(BLOBS), 3), np.nan)
    pred[tracked] = truth[tracked] + [0.02, -0.03, 0.01]  # where the tracked one went on
    a = run(pred)
    assert "one-tracked:hands" in a.flags and "init:hands" not in a.flags
    np.testing.assert_allclose(a.points[0], lh, atol=1e-3)
    np.testing.assert_allclose(a.points[1], rh, atol=1e-3)
    for v in range(4):
        np.testing.assert_allclose(a.uv[v, LH], rig4[v].project(lh[None])[0], atol=1e-9)
        np.testing.assert_allclose(a.uv[v, RH], rig4[v].project(rh[None])[0], atol=1e-9)
    # the tracked hand's prediction farther than the track gate from both points: it
    # tracks neither, and the pair is labelled from the facing
    pred[tracked] = truth[tracked] + [0.0, 0.0, 0.5]
    a = run(pred)
    assert "init:hands" in a.flags
    np.testing.assert_allclose(a.points[0], rh, atol=1e-3)
    np.testing.assert_allclose(a.points[1], lh, atol=1e-3)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_the_facing_is_steady_over_a_frame_or_two_that_measure_it_wrong(rig4, kernel):
    """Associate._steady_facing. The feet's hems behind them say the subject faces +x;
    on two frames a merged region puts one hem beside its foot, and those frames alone
    measure a facing 90 degrees off (+y). The facing given is the mean over
    ``facing_span_s`` (0.2 s: 6 frames at 30 fps): it stays within 30 degrees of +x, and
    once the span holds only the bad frames it follows them (a real turn)."""
    feet = [POINTS[LF], POINTS[RF]]
    hands_by = {v: [POINTS[LH], POINTS[RH]] for v in range(4)}
    ahead = _hands_and_feet_views(rig4, hands_by, {v: feet for v in range(4)})
    hands = seen_views(rig4, hands_by, [-0.03, 0.0, -0.06], "hands")
    beside = seen_views(rig4, {v: feet for v in range(4)}, [0.0, -0.09, 0.08], "feet")  # faces +y
    turned = [Tracked2D(h.blobs, h.cuffs_uv, h.cuffs_count, None, h.hands, f.feet) for h, f in zip(hands, beside)]
    a = Associate().open(list(rig4), config=AssociateConfig(kernel=kernel), fps=30.0)
    assert a.facing_frames == 6
    for _ in range(6):
        out = a.process(ahead, TORSO, None)
    np.testing.assert_allclose(out.facing, [1.0, 0.0, 0.0], atol=1e-6)
    for _ in range(2):
        out = a.process(turned, TORSO, None)
        assert out.facing[0] > math.cos(math.radians(30))
    for _ in range(4):
        out = a.process(turned, TORSO, None)
    np.testing.assert_allclose(out.facing, [0.0, 1.0, 0.0], atol=1e-6)


def test_a_track_that_puts_a_hand_beside_the_trunk_on_the_other_side_yields_to_the_facing(rig4):
    """Associate._one_tracked's limit: hands beside the trunk (not in front of it), one
    tracked, whose prediction would make the hand 0.30 m on the subject's right the left
    one. A hand cannot cross beside the trunk: the track went over to the other hand, and
    the facing labels the pair (``init:hands``), in both paths."""
    left, right = np.array([0.0, 0.30, 1.0]), np.array([0.0, -0.30, 1.0])  # facing +x: left = +y
    feet_by = {v: [POINTS[LF], POINTS[RF]] for v in range(4)}
    views = _hands_and_feet_views(rig4, {v: [left, right] for v in range(4)}, feet_by)
    pred = np.full((len(BLOBS), 3), np.nan)
    pred[LH] = right + [0.02, 0.03, 0.0]  # the "left" track on the right hand
    fast = Associate().open(list(rig4), config=AssociateConfig(kernel="numba"))
    ref = Associate().open(list(rig4), config=AssociateConfig(kernel="numpy"))
    a = fast.process(views, TORSO, pred)
    _assert_same(a, ref.process(views, TORSO, pred))
    assert "init:hands" in a.flags and "one-tracked:hands" not in a.flags
    np.testing.assert_allclose(a.points[0], left, atol=1e-3)
    np.testing.assert_allclose(a.points[1], right, atol=1e-3)
