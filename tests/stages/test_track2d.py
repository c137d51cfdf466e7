"""Tests of the 2DPM blob tracker (blobmocap.stages.track2d, METHOD.md §3) and of the
windowed background subtraction it relies on (blobmocap.background).

Data: a synthetic 640x480 frame made here — a textured grey room with Gaussian sensor
noise (2.5 DN, as the studio renderer) and a flat "subject" drawn with cv2 in the
studio's clothing colours, shaded by a ramp across the image: shirt torso and sleeves,
trouser legs, a skin head and hands (discs), sock feet (discs), facing the camera. The
colour model is learnt from patches cut out of such a frame (another noise seed), the
background model from three empty frames. Tolerance: blob centroids within 1 px at the
tracker's internal resolution (320x240), i.e. 2 px of the full frame, against the
centroid of the drawn shape; the torso, whose centroid the seed takes from every second
pixel, within 1.5 px.

The numba kernels (Track2DConfig(kernel="numba"), the default) are checked against the
numpy path (kernel="numpy") for exact equality of every output, on a session rendered
by ``blobmocap synth --images`` (0.5 s of the shipped walk, 2 cameras) and on the
synthetic frames above (merges and k-means splits, lost frames, a non-integer scale,
the pre-test off); their pieces against OpenCV (labels, opening, foreground).
"""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from blobmocap.background import bounding_rect, foreground_mask, learn_background
from blobmocap.colour import build_lut, learn_colour_model
from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.stages.track2d import SHIRT, SKIN, Track2D, Track2DConfig
from blobmocap.types import ImageSize

H, W = 480, 640
SIZE = ImageSize(H, W)
NOISE_DN = 2.5
RGB = {"skin": (214, 160, 130), "shirt": (40, 80, 185), "trousers": (45, 125, 70), "socks": (235, 205, 40)}
HEAD_R, HAND_R, FOOT_R = 22, 11, 13


def default_body(dx: int = 0) -> dict:
    """Full-resolution px centres of the round blobs (subject facing the camera, so the
    subject's left hand is on the image's right), shifted by dx."""
    return {
        "head": (320 + dx, 112),
        "left_hand": (402 + dx, 232),
        "right_hand": (238 + dx, 232),
        "left_foot": (346 + dx, 418),
        "right_foot": (294 + dx, 418),
    }


def room(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    img = np.dstack([120 + 30 * xx / W, 125 + 20 * yy / H, 130 - 20 * xx / W])
    tex = cv2.GaussianBlur(rng.normal(0, 12, (H, W)).astype(np.float32), (0, 0), 3)
    return img + tex[..., None]


ROOM = room()


def bgr(name: str) -> tuple[int, int, int]:
    r, g, b = RGB[name]
    return (b, g, r)


def render(body: dict | None, seed: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(H, W, 3) uint8 BGR frame and the drawn (H, W) bool mask of each part."""
    rng = np.random.default_rng(seed)
    img = ROOM.copy()
    masks: dict[str, np.ndarray] = {}
    if body is not None:
        paint = np.zeros((H, W, 3), np.uint8)
        label = np.zeros((H, W), np.uint8)  # 0 room, then the draw order below (last wins)
        cx = body["head"][0]

        def hand(m, name):  # a disc, or an upright ellipse with half-axes body[name + "_axes"]
            if name + "_axes" in body:
                return cv2.ellipse(m, body[name], body[name + "_axes"], 0, 0, 360, 1, -1)
            return cv2.circle(m, body[name], HAND_R, 1, -1)

        parts = [
            ("trousers", lambda m: (cv2.rectangle(m, (cx - 36, 290), (cx - 8, 412), 1, -1),
                                    cv2.rectangle(m, (cx + 8, 290), (cx + 36, 412), 1, -1))),
            ("shirt", lambda m: (cv2.rectangle(m, (cx - 40, 140), (cx + 40, 295), 1, -1),
                                 cv2.line(m, (cx - 36, 150), body.get("right_sleeve_end", (body["right_hand"][0] + 6, body["right_hand"][1] - 8)), 1, 12),
                                 cv2.line(m, (cx + 36, 150), (body["left_hand"][0] - 6, body["left_hand"][1] - 8), 1, 12))),
            ("head", lambda m: cv2.circle(m, body["head"], HEAD_R, 1, -1)),
            ("left_hand", lambda m: hand(m, "left_hand")),
            ("right_hand", lambda m: hand(m, "right_hand")),
            ("left_foot", lambda m: cv2.circle(m, body["left_foot"], FOOT_R, 1, -1)),
            ("right_foot", lambda m: cv2.circle(m, body["right_foot"], FOOT_R, 1, -1)),
        ]
        for i, (name, draw) in enumerate(parts, start=1):
            m = np.zeros((H, W), np.uint8)
            draw(m)
            label[m > 0] = i
        for i, (name, _) in enumerate(parts, start=1):
            masks[name] = label == i
            colour = {"head": "skin", "left_hand": "skin", "right_hand": "skin", "left_foot": "socks", "right_foot": "socks"}.get(name, name)
            paint[masks[name]] = bgr(colour)
        # the shirt without its sleeves: the trunk the tracker's opening keeps
        trunk = np.zeros((H, W), np.uint8)
        cv2.rectangle(trunk, (cx - 40, 140), (cx + 40, 295), 1, -1)
        masks["trunk"] = masks["shirt"] & (trunk > 0)
        shade = np.linspace(0.75, 1.0, W, dtype=np.float32)[None, :, None]
        body_px = label > 0
        img[body_px] = (paint.astype(np.float32) * shade)[body_px]
    img = img + rng.normal(0, NOISE_DN, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), masks


def centroid(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.array([xs.mean(), ys.mean()])


def to_internal(uv_full: np.ndarray) -> np.ndarray:
    return (np.asarray(uv_full) + 0.5) * 0.5 - 0.5


@pytest.fixture(scope="module")
def lut():
    img, masks = render(default_body(), seed=11)
    patches = {}
    for cls, parts in (("skin", ("head", "left_hand", "right_hand")), ("shirt", ("shirt",)),
                       ("trousers", ("trousers",)), ("socks", ("left_foot", "right_foot"))):
        patches[cls] = []
        for p in parts:
            # the part's pixels away from its edge (no mixed colours), alpha 255 there
            inner = cv2.erode(masks[p].astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
            x, y, w, h = cv2.boundingRect(inner.astype(np.uint8))
            alpha = np.where(inner[y : y + h, x : x + w], 255, 0).astype(np.uint8)
            patches[cls].append(np.dstack([img[y : y + h, x : x + w], alpha]))
    return build_lut(learn_colour_model(patches))


@pytest.fixture(scope="module")
def background():
    shots = [cv2.resize(render(None, seed=s)[0], (320, 240), interpolation=cv2.INTER_AREA) for s in (1, 2, 3)]
    return learn_background(shots)


def tracker(lut, background, **cfg) -> Track2D:
    return Track2D().open("cam0", SIZE, lut, background, Track2DConfig(**cfg))


def check_blobs(blobs, masks, tol=1.0, torso_tol=1.5):
    for name in ("head", "left_hand", "right_hand", "left_foot", "right_foot"):
        b = BLOB_INDEX[name]
        got, want = to_internal(blobs.uv[b]), to_internal(centroid(masks[name]))
        assert np.linalg.norm(got - want) <= tol, f"{name}: {got} vs {want}"
        assert blobs.count[b] >= 6 and blobs.reliability[b] > 0
    torso = to_internal(blobs.uv[BLOB_INDEX["torso"]])
    assert np.linalg.norm(torso - to_internal(centroid(masks["trunk"]))) <= torso_tol


def test_finds_head_hands_feet_and_torso(lut, background):
    tr = tracker(lut, background)
    img, masks = render(default_body(), seed=21)
    out = tr.process(0, 0, img)
    check_blobs(out.blobs, masks)  # first frame: labelled by the seed's heuristics
    assert out.blobs.camera == "cam0" and out.blobs.frame == 0
    x0, y0, x1, y1 = out.rect
    body = np.logical_or.reduce(list(masks.values()))
    bx, by, bw, bh = cv2.boundingRect(body.astype(np.uint8))
    assert abs(x0 - bx) <= 2 and abs(y0 - by) <= 2 and abs(x1 - (bx + bw)) <= 2 and abs(y1 - (by + bh)) <= 2
    # hand / foot candidates for the association: the hands and the feet, head excluded
    assert len(out.hands.uv) == 2 and len(out.feet.uv) == 2
    assert set(out.hands.label.tolist()) == {BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]}
    # the cuff points lie on the sleeves / trouser hems next to the hands / feet
    for k, name in enumerate(("left_hand", "right_hand", "left_foot", "right_foot")):
        assert out.cuffs_count[k] >= 2
        d = np.linalg.norm(out.cuffs_uv[k] - centroid(masks[name]))
        assert d < 2 * (HAND_R if "hand" in name else FOOT_R) + 12, name
    # the next frames track (the window around the last rectangle is used)
    for f in range(1, 4):
        img, masks = render(default_body(dx=3 * f), seed=21 + f)
        out = tr.process(f, f * 33_333, img)
        check_blobs(out.blobs, masks)
    assert tr.windowed == 3


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_torso_opening_drops_the_sleeves(lut, background, kernel):
    """The default torso centroid is the trunk's (the opening removes the sleeves);
    trunk_open_px=0 gives the seed's centroid of every shirt pixel."""
    body = default_body()
    body.update(left_hand=(420, 70), right_hand=(220, 70))  # arms raised
    img, masks = render(body, seed=23)
    trunk = to_internal(centroid(masks["trunk"]))
    shirt = to_internal(centroid(masks["shirt"]))
    assert np.linalg.norm(trunk - shirt) > 4.0  # the raised sleeves pull the plain centroid up
    opened = tracker(lut, background, kernel=kernel).process(0, 0, img).blobs
    plain = tracker(lut, background, kernel=kernel, trunk_open_px=0).process(0, 0, img).blobs
    t = BLOB_INDEX["torso"]
    assert np.linalg.norm(to_internal(opened.uv[t]) - trunk) <= 1.5
    assert np.linalg.norm(to_internal(plain.uv[t]) - shirt) <= 1.5
    with pytest.raises(ValueError, match="trunk_open_px"):
        tracker(lut, background, trunk_open_px=4)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_cuff_surrounding_its_hand_is_dropped(lut, background, kernel):
    """A hand in front of the shirt: its cuff ring is shirt all round, the ring's centroid
    falls on the hand itself, not at the sleeve; the cuff is dropped (NaN) while the
    other hand's, at its sleeve's end, is kept. cuff_min_offset=0 keeps both."""
    from blobmocap.stages.track2d import CUFFS

    body = default_body()
    body["right_hand"] = (body["head"][0] - 15, 230)  # over the trunk
    img, _ = render(body, seed=29)
    li, ri = CUFFS.index("left_wrist"), CUFFS.index("right_wrist")
    out = tracker(lut, background, kernel=kernel).process(0, 0, img)
    rh = out.blobs.uv[BLOB_INDEX["right_hand"]]
    assert np.linalg.norm(rh - body["right_hand"]) < 3.0  # the hand itself is found
    assert np.isnan(out.cuffs_uv[ri]).all() and out.cuffs_count[ri] == 0
    assert np.isfinite(out.cuffs_uv[li]).all()
    kept = tracker(lut, background, kernel=kernel, cuff_min_side=0.0).process(0, 0, img)
    assert np.linalg.norm(kept.cuffs_uv[ri] - rh) < 6.0  # on the hand: what the gate drops


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_cuff_of_a_hand_against_the_trunk_stays_on_the_forearm(lut, background, kernel):
    """A long hand hanging against the trunk's side, its sleeve coming down onto its top:
    the whole ring also holds the trunk's shirt along the hand, which pulls the cuff down
    the hand. Of the elongated hand, only the ring beyond its centroid on the sleeve's side
    counts (cuff_axis_ratio): the cuff stays in the hand's top half, nearer the wrist."""
    from blobmocap.stages.track2d import CUFFS

    body = default_body()
    cx = body["head"][0]
    top = 228
    # touches the trunk (x >= cx - 40); the sleeve ends on the hand's top
    body.update(right_hand=(cx - 50, top + 20), right_hand_axes=(9, 20), right_sleeve_end=(cx - 50, top + 2))
    img, masks = render(body, seed=31)
    ri = CUFFS.index("right_wrist")
    hand = np.array(body["right_hand"], float)
    out = tracker(lut, background, kernel=kernel).process(0, 0, img)
    assert np.linalg.norm(out.blobs.uv[BLOB_INDEX["right_hand"]] - centroid(masks["right_hand"])) < 2.0
    cuff = out.cuffs_uv[ri]
    whole = tracker(lut, background, kernel=kernel, cuff_axis_ratio=0.0).process(0, 0, img).cuffs_uv[ri]
    assert np.isfinite(cuff).all() and np.isfinite(whole).all()
    # above the hand's centre, close to its axis (the vertical through its centre)
    wrist = np.array([hand[0], top])  # the hand's top: where the sleeve ends
    assert cuff[1] < hand[1] - 12, cuff  # in the hand's top half
    # the whole ring: pulled down the hand by the trunk's shirt along it
    assert whole[1] > cuff[1] + 6, (whole, cuff)
    assert np.linalg.norm(whole - wrist) > np.linalg.norm(cuff - wrist) + 3, (whole, cuff)
    with pytest.raises(ValueError, match="cuff_axis_ratio"):
        tracker(lut, background, cuff_axis_ratio=0.5)


def test_no_frame_and_no_person(lut, background):
    tr = tracker(lut, background)
    out = tr.process(5, 123, None)
    assert out.blobs.flags == ("no_frame",)
    assert np.isnan(out.blobs.uv).all() and (out.blobs.count == 0).all() and (out.blobs.reliability == 0).all()
    assert np.isnan(out.cuffs_uv).all() and out.rect is None
    assert out.blobs.frame == 5 and out.blobs.t_us == 123
    empty, _ = render(None, seed=31)
    out = tr.process(6, 456, empty)
    assert out.blobs.flags == ("no_person",)
    assert np.isnan(out.blobs.uv).all() and out.rect is None
    # and a person appearing afterwards is found (whole-frame search again)
    img, masks = render(default_body(), seed=32)
    check_blobs(tr.process(7, 789, img).blobs, masks)


def test_hand_merging_with_the_head_keeps_the_head(lut, background):
    tr = tracker(lut, background)
    body = default_body()
    img, masks = render(body, seed=41)
    tr.process(0, 0, img)
    head = np.array(body["head"], float)
    start = np.array(body["right_hand"], float)
    goal = head + (-14.0, 16.0)  # overlapping the head disc
    merged_seen = False
    for f in range(1, 15):
        hand = start + (goal - start) * min(f / 10, 1.0)
        body = dict(body, right_hand=tuple(int(round(v)) for v in hand))
        img, masks = render(body, seed=41 + f)
        out = tr.process(f, f * 33_333, img)
        h = to_internal(out.blobs.uv[BLOB_INDEX["head"]])
        assert np.all(np.isfinite(h)), f"frame {f}: head lost"
        # the head stays on the head: within 3 internal px of the visible head's
        # centroid (k-means draws the border inside the merged region), far from the hand
        visible = to_internal(centroid(masks["head"]))
        assert np.linalg.norm(h - visible) <= 3.0, f"frame {f}: head at {h}, visible head at {visible}"
        assert np.linalg.norm(h - visible) < np.linalg.norm(h - to_internal(hand)), f"frame {f}"
        touching = cv2.dilate(masks["head"].astype(np.uint8), np.ones((3, 3), np.uint8)) & masks["right_hand"]
        merged_seen |= bool(touching.any())
    assert merged_seen


def test_window_gives_the_whole_frame_result(lut, background):
    """The search window is a speed-up only: a moving subject gives the same blobs with
    and without it."""
    fast, full = tracker(lut, background), tracker(lut, background, window_wps=None)
    for f in range(8):
        body = default_body(dx=int(20 * np.sin(f / 2)))
        img, _ = render(body, seed=51 + f)
        a, b = fast.process(f, 0, img), full.process(f, 0, img)
        np.testing.assert_allclose(a.blobs.uv, b.blobs.uv, atol=1e-9, equal_nan=True)
        np.testing.assert_array_equal(a.blobs.count, b.blobs.count)
        np.testing.assert_allclose(a.cuffs_uv, b.cuffs_uv, atol=1e-9, equal_nan=True)
        assert a.rect == b.rect
        np.testing.assert_allclose(a.hands.uv, b.hands.uv, atol=1e-9)
    assert fast.windowed >= 6 and full.windowed == 0


def test_foreground_mask_window_and_pre_test(background):
    """background.foreground_mask: a window gives the whole frame's mask there (away from
    the window's inner edges, where the opening sees the edge), and the integer pre-test
    decides exactly as the float test on every pixel."""
    img, _ = render(default_body(), seed=61)
    small = cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA)
    whole = foreground_mask(background, small)
    assert 2000 < whole.sum() < 12000
    x0, y0, x1, y1 = 60, 20, 260, 240
    part = foreground_mask(background, small[y0:y1, x0:x1], window=(x0, y0, x1, y1))
    np.testing.assert_array_equal(part[3:-3, 3:], whole[y0 + 3 : y1 - 3, x0 + 3 : x1])
    assert bounding_rect(part, gap_px=28.0) is not None
    no_shadow = foreground_mask(background, small, shadow_ratio=None)
    assert (no_shadow >= whole).all()
    assert background._pre_ok  # the float test on every pixel, for comparison:
    object.__setattr__(background, "_pre_ok", False)
    try:
        np.testing.assert_array_equal(foreground_mask(background, small), whole)
        np.testing.assert_array_equal(foreground_mask(background, small, shadow_ratio=None), no_shadow)
        part_float = foreground_mask(background, small[y0:y1, x0:x1], window=(x0, y0, x1, y1))
        np.testing.assert_array_equal(part_float, part)
    finally:
        object.__setattr__(background, "_pre_ok", True)
    with pytest.raises(ValueError, match="window"):
        foreground_mask(background, small, window=(0, 0, 400, 10))


# -- the numba kernels (stages/_kernels.py) against the numpy path ------------------------
#
# Track2DConfig(kernel="numba") (the default) and kernel="numpy" must give the same
# results, bit for bit: every field of Tracked2D is compared exactly (NaN == NaN).


def assert_same_tracked(a, b, where: str) -> None:
    for name in ("uv", "count", "reliability"):
        np.testing.assert_array_equal(getattr(a.blobs, name), getattr(b.blobs, name), err_msg=f"{where}: blobs.{name}")
    assert a.blobs.flags == b.blobs.flags, f"{where}: {a.blobs.flags} vs {b.blobs.flags}"
    np.testing.assert_array_equal(a.cuffs_uv, b.cuffs_uv, err_msg=f"{where}: cuffs_uv")
    np.testing.assert_array_equal(a.cuffs_count, b.cuffs_count, err_msg=f"{where}: cuffs_count")
    assert a.rect == b.rect, f"{where}: rect {a.rect} vs {b.rect}"
    for kind in ("hands", "feet"):
        ca, cb = getattr(a, kind), getattr(b, kind)
        assert (ca is None) == (cb is None), f"{where}: {kind}"
        if ca is None:
            continue
        for name in ("uv", "count", "cuff_uv", "cuff_count", "label"):
            x, y = getattr(ca, name), getattr(cb, name)
            assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {kind}.{name} {x.shape} {y.shape}"
            np.testing.assert_array_equal(x, y, err_msg=f"{where}: {kind}.{name}")


def run_both(lut, background, frames, size=SIZE, priors=None, **cfg):
    """Track ``frames`` with both kernels; returns the numba tracker (for its counters)."""
    fast = Track2D().open("cam0", size, lut, background, Track2DConfig(kernel="numba", **cfg))
    ref = Track2D().open("cam0", size, lut, background, Track2DConfig(kernel="numpy", **cfg))
    for f, img in enumerate(frames):
        prior = None if priors is None else priors[f]
        assert_same_tracked(fast.process(f, f, img, prior), ref.process(f, f, img, prior), f"frame {f}")
    return fast


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A short studio session rendered by ``blobmocap synth --images`` (0.5 s of the
    shipped walk, 2 cameras): (rig, lut, backgrounds, frames[camera][frame])."""
    from pathlib import Path

    from blobmocap.cli import main
    from blobmocap.io.video import iter_frames
    from blobmocap.runtime.offline import RunSummary, load_pipeline_inputs

    clip = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
    out = tmp_path_factory.mktemp("synth") / "session"
    assert main(["synth", "--bvh", str(clip), "--out", str(out), "--cameras", "2", "--seconds", "0.5",
                 "--images", "--quiet"]) == 0
    _, rig, _, sources, n, lut, backgrounds = load_pipeline_inputs(out, RunSummary())
    return rig, lut, backgrounds, [list(iter_frames(p))[:n] for p in sources]


def test_kernels_agree_on_rendered_frames(rendered):
    rig, lut, backgrounds, frames = rendered
    for cam, imgs in zip(rig, frames):
        fast = run_both(lut, backgrounds[cam.name], imgs, size=cam.size)
        assert fast.windowed >= len(imgs) - 2  # the window path is the one exercised
        # the whole-frame path, and predictions handed in (prior_uv) with gaps
        rng = np.random.default_rng(7)
        priors = []
        for f in range(len(imgs)):
            p = np.full((len(BLOBS), 2), np.nan)
            p[1:] = (200.0, 150.0) + rng.normal(0, 60, (len(BLOBS) - 1, 2))
            p[rng.random(len(BLOBS)) < 0.3] = np.nan
            priors.append(p)
        run_both(lut, backgrounds[cam.name], imgs, size=cam.size, window_wps=None)
        run_both(lut, backgrounds[cam.name], imgs, size=cam.size, priors=priors)


def test_kernels_agree_on_merges_splits_and_lost_frames(lut, background):
    """The rarer paths: a hand crossing the head (k-means splits, merged flags), a frame
    without a person, a missing frame, a person appearing again; and a model whose
    integer pre-test is off (every pixel gets the float tests)."""
    body = default_body()
    head = np.array(body["head"], float)
    start = np.array(body["right_hand"], float)
    frames = []
    for f in range(16):
        hand = start + (head + (-14.0, 16.0) - start) * min(f / 10, 1.0)
        frames.append(render(dict(body, right_hand=tuple(int(round(v)) for v in hand)), seed=41 + f)[0])
    frames[12] = render(None, seed=90)[0]
    frames[13] = None
    run_both(lut, background, frames)
    object.__setattr__(background, "_pre_ok", False)
    try:
        run_both(lut, background, frames[:4])
    finally:
        object.__setattr__(background, "_pre_ok", True)


def test_kernels_agree_at_a_non_integer_scale(lut):
    """800x600 frames tracked at 320x240: the frame is resized whole (cv2), the kernels
    then work on the internal image (factor 1)."""
    big = ImageSize(600, 800)
    to_big = lambda img: cv2.resize(img, (800, 600), interpolation=cv2.INTER_LINEAR)  # noqa: E731
    shots = [cv2.resize(to_big(render(None, seed=s)[0]), (320, 240), interpolation=cv2.INTER_AREA) for s in (1, 2, 3)]
    bg = learn_background(shots)
    frames = [to_big(render(default_body(dx=4 * f), seed=70 + f)[0]) for f in range(4)]
    run_both(lut, bg, frames, size=big)


def test_kernel_connected_components_match_opencv():
    """class_components: cv2.connectedComponentsWithStatsWithAlgorithm(8, CCL_GRANA) on the
    class's bounding box — the same labels (OpenCV's numbering), stats and centroids."""
    from blobmocap.stages import _kernels

    rng = np.random.default_rng(3)
    for trial in range(300):
        h, w = rng.integers(1, 40, 2)
        m = rng.random((h, w)) < rng.random() * 0.7
        if trial % 2:
            m = cv2.dilate(m.astype(np.uint8), np.ones((2, 2), np.uint8)).astype(bool) & (rng.random((h, w)) < 0.9)
        cls = np.where(m, 2, rng.integers(-1, 2, (h, w))).astype(np.int8)
        ox, oy, bw, bh, n, labels, stats, cents = _kernels.class_components(cls, 0, 0, w, h, 2)
        x, y, ww, hh = cv2.boundingRect(m.astype(np.uint8))
        assert (ox, oy, bw, bh) == (x, y, ww, hh)
        if ww == 0:
            continue
        n2, lab2, st2, c2 = cv2.connectedComponentsWithStatsWithAlgorithm(
            m[y : y + hh, x : x + ww].astype(np.uint8), 8, cv2.CV_32S, cv2.CCL_GRANA)
        assert n == n2
        np.testing.assert_array_equal(labels, lab2)
        np.testing.assert_array_equal(stats[1:], st2[1:])
        np.testing.assert_array_equal(cents[1:], c2[1:])


@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_kernel_opening_matches_opencv(n):
    """The opening of run masks: cv2.morphologyEx(MORPH_OPEN, ones((n, n))) with OpenCV's
    default borders, odd and even elements."""
    from blobmocap.stages import _kernels

    rng = np.random.default_rng(n)
    for _ in range(200):
        h, w = rng.integers(1, 40, 2)
        m = rng.random((h, w)) < rng.random()
        starts, ends, rows = [], [], [0]
        for y in range(h):
            d = np.diff(np.concatenate([[0], m[y].astype(np.int8), [0]]))
            starts += np.flatnonzero(d == 1).tolist()
            ends += np.flatnonzero(d == -1).tolist()
            rows.append(len(starts))
        runs = _kernels._open_runs(np.array(starts, np.int64), np.array(ends, np.int64), np.array(rows, np.int64), w, n)
        want = cv2.morphologyEx(m.astype(np.uint8), cv2.MORPH_OPEN, np.ones((n, n), np.uint8)) > 0
        np.testing.assert_array_equal(_kernels.runs_to_mask(runs, h, w), want)


@pytest.mark.parametrize("k", [3, 7])
def test_kernel_torso_opening_matches_opencv(k):
    """The torso centroid with the trunk opening (low_res_mean_open) against Track2D's
    numpy reference: every 2nd pixel, cv2.morphologyEx(MORPH_OPEN, ellipse k x k), the
    unopened mask when the opening leaves nothing, the centroid of what is left."""
    from blobmocap.stages import _kernels
    from blobmocap.stages.track2d import _torso_numpy

    el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
    r = len(el) // 2
    lo = np.array([np.flatnonzero(row)[0] - r for row in el], np.int64)
    hi = np.array([np.flatnonzero(row)[-1] - r for row in el], np.int64)
    grid = np.dstack(np.mgrid[0:64, 0:64][::-1]).astype(np.float32)
    tr = SimpleNamespace(_trunk_kernel=el, _grid=grid)
    rng = np.random.default_rng(k)
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(1, 60, 2))
        cls = np.full((h + 3, w + 4), -1, np.int8)
        for _ in range(int(rng.integers(0, 5))):  # rectangles: trunks and sleeves
            cy, cx, ry, rx = (int(v) for v in rng.integers([0, 0, 1, 1], [h + 3, w + 4, 20, 20]))
            cls[max(cy - ry, 0) : cy + ry, max(cx - rx, 0) : cx + rx] = SHIRT
        cls[rng.random(cls.shape) < 0.1] = SKIN
        want = _torso_numpy(cls[1 : 1 + h, 2 : 2 + w], tr)
        got = _kernels.low_res_mean_open(cls, 2, 1, 2 + w, 1 + h, np.int8(SHIRT), lo, hi)
        assert got[0] == want[0]
        np.testing.assert_allclose(got[1:], want[1:], atol=1e-9)


def test_kernel_foreground_matches_foreground_mask(rendered):
    """find_body's foreground (resize, pre-test, float tests, opening) and rectangle
    against cv2.resize + background.foreground_mask + bounding_rect, whole frame and
    windows."""
    from blobmocap.stages import _kernels

    rig, lut, backgrounds, frames = rendered
    tr = Track2D().open(rig[0].name, rig[0].size, lut, backgrounds[rig[0].name])
    bg = backgrounds[rig[0].name]
    for img in frames[0][::4]:
        small = cv2.resize(img, (320, 240), interpolation=cv2.INTER_AREA)
        for win in ((0, 0, 320, 240), (60, 20, 260, 240), (101, 7, 233, 199)):
            x0, y0, x1, y1 = win
            want = foreground_mask(bg, small[y0:y1, x0:x1], window=None if win == (0, 0, 320, 240) else win)
            cls, rect, runs = _kernels.find_body(img.reshape(480, -1), 2, x0, y0, x1, y1, *tr._bg_args, tr._floor_k, tr._no_near,
                                                 tr._reach2, tr._unshaded)
            np.testing.assert_array_equal(_kernels.runs_to_mask(runs, y1 - y0, x1 - x0), want)
            r = bounding_rect(want, gap_px=tr._gap)
            assert (rect if rect[2] else None) == (None if r is None else tuple(r))


def test_kernels_compile_without_a_writable_cache(tmp_path):
    """Where neither the package folder nor numba's user cache can be written (a
    read-only install), the kernels are compiled per process: no error, no warning."""
    import os
    import shutil
    import subprocess
    import sys

    from blobmocap.stages import _kernels

    shutil.copy(_kernels.__file__, tmp_path / "kernels_copy.py")
    (tmp_path / "__pycache__").write_text("")  # a file: numba cannot make its cache folder
    home = tmp_path / "home"
    home.mkdir()
    (home / ".cache").write_text("")  # nor the user-wide one
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache" / "x"), PYTHONWARNINGS="always")
    code = ("import numpy as np, kernels_copy as k\n"
            "cls = np.array([[1, 0, 1], [1, 1, 0]], np.int8)\n"
            "print(k.low_res_mean(cls, 0, 0, 3, 2, 1))\n")
    res = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "(2, 0.5, 0.0)"
    assert "Warning" not in res.stderr and "Error" not in res.stderr, res.stderr


def test_associate_kernels_agree_with_numpy(rendered):
    """Associate's numba path (stages/_associate_kernels; the default) against AssociateConfig(kernel="numpy"),
    frame by frame through the offline pipeline: the same decisions, the 3-D points and
    the facing within 1e-9 (the last bits of the geometry may differ)."""
    from blobmocap.body.model import BodyDims
    from blobmocap.runtime.graph import StageGraph
    from blobmocap.stages.associate import Associate, AssociateConfig

    rig, lut, backgrounds, frames = rendered
    pipe = StageGraph().open(rig, lut, backgrounds, BodyDims.from_height(1.70), 1.70)
    stage = pipe.head.associate.associate
    assert stage._ak is not None  # the numba path
    ref = Associate().open(list(rig), 1.70, AssociateConfig(kernel="numpy"))
    fast = stage.process
    seen = []

    def both(views, torso, pred):
        a, b = fast(views, torso, pred), ref.process(views, torso, pred)
        for va, vb in zip(a.blobs, b.blobs):
            assert (va is None) == (vb is None)
            if va is not None:
                np.testing.assert_array_equal(va.uv, vb.uv)
                np.testing.assert_array_equal(va.count, vb.count)
        np.testing.assert_array_equal(a.cuffs_uv, b.cuffs_uv)
        np.testing.assert_allclose(a.facing, b.facing, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-9)
        assert a.flags == b.flags
        seen.append(int(np.isfinite(a.blobs[0].uv).all(axis=1).sum()) if a.blobs[0] is not None else 0)
        return a

    stage.process = both
    for f, imgs in enumerate(zip(*frames)):
        pipe.process(f, f * 33_333, list(imgs))
    assert len(seen) == len(frames[0]) and max(seen) >= 4  # hands and feet were associated


# ----------------------------------------------------------------- a hand before a shadow-like floor

#: the left hand's patch of background (full-resolution px, x0, y0, x1, y1): a colour that,
#: dimmed by 0.9, is the hand's colour as drawn there
_LOOKALIKE_BOX = (372, 202, 432, 262)


def _lookalike(img: np.ndarray, seed: int, masks: dict | None = None) -> np.ndarray:
    """``img`` with the room's pixels in _LOOKALIKE_BOX painted the hand's colour / 0.9
    (a floor whose tiles dim to skin), with the sensor's noise."""
    rng = np.random.default_rng(seed + 1000)
    x0, y0, x1, y1 = _LOOKALIKE_BOX
    shade = 0.75 + 0.25 * np.arange(x0, x1, dtype=np.float32) / W  # render()'s ramp
    tile = np.array(bgr("skin"), np.float32)[None, None, :] * shade[None, :, None] / 0.9
    tile = tile + rng.normal(0, NOISE_DN, (y1 - y0, x1 - x0, 3))
    out = img.copy()
    room_px = np.ones((y1 - y0, x1 - x0), bool)
    for m in (masks or {}).values():
        room_px &= ~m[y0:y1, x0:x1]
    part = out[y0:y1, x0:x1]
    part[room_px] = np.clip(np.rint(tile), 0, 255).astype(np.uint8)[room_px]
    return out


@pytest.fixture(scope="module")
def lookalike_background():
    shots = [cv2.resize(_lookalike(render(None, seed=s)[0], s), (320, 240), interpolation=cv2.INTER_AREA)
             for s in (1, 2, 3)]
    return learn_background(shots)


def _floor_map(m_per_px: float) -> np.ndarray:
    """A floor seen straight from above: internal pixel (x, y) at (x, y) * m_per_px."""
    yy, xx = np.mgrid[0:240, 0:320].astype(np.float32)
    return np.dstack([xx, yy]) * np.float32(m_per_px)


@pytest.mark.parametrize("kernel", ["numba", "numpy"])
def test_a_hand_before_a_floor_that_dims_to_skin(lut, lookalike_background, kernel):
    """A hand before a background whose colour, dimmed, is skin is a 'shadow' to the
    background test. Where no shadow of the subject can fall (its floor point farther
    than shadow_reach_m from the feet) it is the body: found from the second frame on
    (the first has no feet predicted yet). Without floor points, or with the feet within
    reach, it stays lost; the other blobs are found."""
    frames = []
    for f in range(3):
        img, masks = render(default_body(), seed=60 + f)
        frames.append((_lookalike(img, 60 + f, masks), masks))
    lh = BLOB_INDEX["left_hand"]

    def run(**kw):
        floor = kw.pop("floor", None)
        tr = Track2D().open("cam0", SIZE, lut, lookalike_background, Track2DConfig(kernel=kernel, **kw),
                            floor_xy=floor)
        return [tr.process(f, f, img).blobs for f, (img, _) in enumerate(frames)]

    # the hand ~95 internal px from the feet: 1.9 m at 2 cm a pixel, under 0.5 m at 5 mm
    lost = run()
    assert all(b.count[lh] == 0 for b in lost)
    far = run(floor=_floor_map(0.02))
    assert far[0].count[lh] == 0  # no feet predicted on the first frame: a shadow anywhere
    for b, (_, masks) in zip(far[1:], frames[1:]):
        got, want = to_internal(b.uv[lh]), to_internal(centroid(masks["left_hand"]))
        assert np.linalg.norm(got - want) <= 1.0 and b.count[lh] >= 6
    assert all(b.count[lh] == 0 for b in run(floor=_floor_map(0.005)))  # within 0.5 m of the feet
    assert all(b.count[lh] == 0 for b in run(floor=_floor_map(0.02), shadow_reach_m=None))
    for b, (_, masks) in zip(far[1:], frames[1:]):  # (the first frame's lone hand is labelled by heuristics)
        for name in ("head", "right_hand", "left_foot", "right_foot"):
            got, want = to_internal(b.uv[BLOB_INDEX[name]]), to_internal(centroid(masks[name]))
            assert np.linalg.norm(got - want) <= 1.0, name


def test_kernels_agree_before_a_floor_that_dims_to_skin(lut, lookalike_background):
    """find_body's floor-point rule against the numpy path's (Track2D._not_shadow), with
    the feet predicted by the tracker and handed in, some out of the image or lost."""
    frames = []
    for f in range(6):
        body = default_body(dx=4 * f)
        img, masks = render(body, seed=70 + f)
        frames.append(_lookalike(img, 70 + f, masks))
    floor = _floor_map(0.02)
    floor[:40] = np.nan  # pixels whose rays never meet the floor
    rng = np.random.default_rng(3)
    priors = []
    for f in range(len(frames)):
        p = np.full((len(BLOBS), 2), np.nan)
        p[BLOB_INDEX["left_foot"]] = (346 + 4 * f, 418) + rng.normal(0, 3, 2)
        if f % 3 == 1:
            p[BLOB_INDEX["right_foot"]] = (900.0, 418.0)  # outside the image
        priors.append(p if f % 2 else None)
    kept = 0
    for reach in (1.0, 1.5):
        fast = Track2D().open("cam0", SIZE, lut, lookalike_background, Track2DConfig(kernel="numba", shadow_reach_m=reach),
                              floor_xy=floor)
        ref = Track2D().open("cam0", SIZE, lut, lookalike_background, Track2DConfig(kernel="numpy", shadow_reach_m=reach),
                             floor_xy=floor)
        for f, img in enumerate(frames):
            got = fast.process(f, f, img, priors[f])
            assert_same_tracked(got, ref.process(f, f, img, priors[f]), f"frame {f}")
            kept += int(got.blobs.count[BLOB_INDEX["left_hand"]] > 0)
    assert kept >= 4  # the rule was exercised: the hand before the lookalike found


def test_floor_map_is_checked(lut, background):
    with pytest.raises(ValueError, match="floor_xy"):
        Track2D().open("cam0", SIZE, lut, background, floor_xy=np.zeros((10, 10, 2), np.float32))
    with pytest.raises(ValueError, match="shadow_reach_m"):
        Track2D().open("cam0", SIZE, lut, background, Track2DConfig(shadow_reach_m=-1.0))
