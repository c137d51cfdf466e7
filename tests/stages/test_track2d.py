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
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from blobmocap.background import bounding_rect, foreground_mask, learn_background
from blobmocap.colour import build_lut, learn_colour_model
from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.stages.track2d import Track2D, Track2DConfig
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
        parts = [
            ("trousers", lambda m: (cv2.rectangle(m, (cx - 36, 290), (cx - 8, 412), 1, -1),
                                    cv2.rectangle(m, (cx + 8, 290), (cx + 36, 412), 1, -1))),
            ("shirt", lambda m: (cv2.rectangle(m, (cx - 40, 140), (cx + 40, 295), 1, -1),
                                 cv2.line(m, (cx - 36, 150), (body["right_hand"][0] + 6, body["right_hand"][1] - 8), 1, 12),
                                 cv2.line(m, (cx + 36, 150), (body["left_hand"][0] - 6, body["left_hand"][1] - 8), 1, 12))),
            ("head", lambda m: cv2.circle(m, body["head"], HEAD_R, 1, -1)),
            ("left_hand", lambda m: cv2.circle(m, body["left_hand"], HAND_R, 1, -1)),
            ("right_hand", lambda m: cv2.circle(m, body["right_hand"], HAND_R, 1, -1)),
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
    assert np.linalg.norm(torso - to_internal(centroid(masks["shirt"]))) <= torso_tol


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
    fast, full = tracker(lut, background), tracker(lut, background, window_px=None)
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
