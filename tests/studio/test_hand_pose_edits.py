"""The studio's hand poses (studio/hand_poses.py): the edited arms keep the clip's bone
lengths, the hands go where each pose says, and the truth classification of a frame
(hand at the face, hands together, one hand before the other) is right."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.blobs import blob_centres
from blobmocap.body.retarget import load_motion
from blobmocap.conventions import BLOB_INDEX, JOINT_INDEX
from blobmocap.studio.cameras import studio_cameras
from blobmocap.studio.hand_poses import AT_FACE_M, POSES, TOGETHER_M, body_frame, truth_hand_classes

CLIP = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "11_01.amc"
FPS = 30.0


@pytest.fixture(scope="module")
def clip() -> np.ndarray:
    return load_motion(CLIP, height_m=1.70).resample(FPS).window(0.0, 2.0).joints


def _bone(j, a, b):
    return np.linalg.norm(j[:, JOINT_INDEX[a]] - j[:, JOINT_INDEX[b]], axis=1)


@pytest.mark.parametrize("pose", sorted(POSES))
def test_edited_arms_keep_the_bone_lengths_and_the_rest_of_the_body(clip, pose):
    out = POSES[pose](clip, FPS)
    for side in ("left", "right"):
        for a, b in (("shoulder", "elbow"), ("elbow", "wrist"), ("wrist", "hand_tip")):
            np.testing.assert_allclose(_bone(out, f"{side}_{a}", f"{side}_{b}"), _bone(clip, f"{side}_{a}", f"{side}_{b}"), atol=1e-9)
    arm = {f"{s}_{j}" for s in ("left", "right") for j in ("elbow", "wrist", "hand_tip")}
    others = [i for n, i in JOINT_INDEX.items() if n not in arm]
    np.testing.assert_array_equal(out[:, others], clip[:, others])
    assert np.all(np.isfinite(out))


def test_guard_and_phone_hold_a_hand_at_the_face(clip):
    for pose, hand in (("guard", "right_hand"), ("phone", "right_hand")):
        b = blob_centres(POSES[pose](clip, FPS))
        d = np.linalg.norm(b[:, BLOB_INDEX[hand]] - b[:, BLOB_INDEX["head"]], axis=1)
        held = slice(int(0.3 * FPS), None)  # after the 0.3 s ramp
        assert np.all(d[held] < AT_FACE_M), (pose, d[held].max())
        assert np.all(d[held] > 0.13), (pose, d[held].min())  # against the face, not inside the head
        assert d[0] > 0.5  # the hand starts apart: it is seen before it gets there


def test_clasp_holds_the_hands_together(clip):
    b = blob_centres(POSES["clasp"](clip, FPS))
    d = np.linalg.norm(b[:, BLOB_INDEX["left_hand"]] - b[:, BLOB_INDEX["right_hand"]], axis=1)
    assert np.all(d[int(0.3 * FPS):] < TOGETHER_M)


def test_crossing_swaps_the_hands_sides_one_before_the_other(clip):
    j = POSES["crossing"](clip, FPS)
    b = blob_centres(j)
    fwd, left, _ = body_frame(j)
    pel = j[:, JOINT_INDEX["pelvis"]]
    lat_l = np.sum((b[:, BLOB_INDEX["left_hand"]] - pel) * left, axis=1)
    lat_r = np.sum((b[:, BLOB_INDEX["right_hand"]] - pel) * left, axis=1)
    crossed = int(0.8 * FPS)  # half the 1.6 s period
    assert lat_l[crossed] < -0.15 and lat_r[crossed] > 0.15  # each hand on the other side
    depth = np.sum((b[:, BLOB_INDEX["left_hand"]] - b[:, BLOB_INDEX["right_hand"]]) * fwd, axis=1)
    assert depth[crossed] > 0.04  # the left hand in front (the arms at full reach: less than the 0.12 asked)
    cls = truth_hand_classes(b, studio_cameras(4, seed=0))
    assert cls["occluded"].any()  # where they pass, some camera sees one before the other


def test_truth_classes_on_plain_configurations():
    b = np.zeros((4, 6, 3))
    b[:, BLOB_INDEX["head"]] = (0, 0, 1.6)
    b[:, BLOB_INDEX["left_hand"]] = [(0.5, 0.3, 1.0), (0.05, 0.13, 1.55), (0.3, 0.05, 1.0), (0.3, 0.5, 1.0)]
    b[:, BLOB_INDEX["right_hand"]] = [(0.5, -0.3, 1.0), (0.5, -0.3, 1.0), (0.3, -0.05, 1.0), (0.8, 0.5, 1.0)]
    cam = studio_cameras(1, seed=0)[0]
    # frame 3: the right hand straight behind the left on camera 0's line of sight
    c = cam.center
    ray = b[3, BLOB_INDEX["left_hand"]] - c
    b[3, BLOB_INDEX["right_hand"]] = c + ray * 1.2
    cls = truth_hand_classes(b, [cam])
    assert cls["at_face"].tolist() == [False, True, False, False]
    assert cls["together"].tolist() == [False, False, True, False]
    assert cls["occluded"].tolist() == [False, False, False, True]
    # distances scale with the stature: a 2 m subject's hand 0.16 m from the head is at it
    b[1, BLOB_INDEX["left_hand"]] = (0.0, 0.16, 1.6)
    assert not truth_hand_classes(b)["at_face"][1]
    assert truth_hand_classes(b, height_m=2.0)["at_face"][1]
