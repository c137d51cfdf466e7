"""stages/blob_rules.py's HandAtFace: a hand lost at the face is reported against it and
moves with the head (flag ``at_face:<hand>``); hands lost elsewhere, and clasped hands,
are left to the other rules."""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX
from blobmocap.stages.blob_rules import FACE_TOUCH_M, BlobRules, HandAtFace
from blobmocap.types import Blobs3D

H, LH, RH = BLOB_INDEX["head"], BLOB_INDEX["left_hand"], BLOB_INDEX["right_hand"]


def frame(f, head, lh, rh, views_lh=3, views_rh=3):
    xyz = np.zeros((6, 3))
    xyz[0] = (0, 0, 1.1)
    xyz[H], xyz[LH], xyz[RH] = head, lh, rh
    xyz[4:] = [(0.1, 0.1, 0.05), (0.1, -0.1, 0.05)]
    views = np.array([4, 4, views_lh, views_rh, 4, 4])
    return Blobs3D(f, f * 33333, xyz, views, views == 0)


def test_a_hand_lost_at_the_face_is_reported_against_it_and_moves_with_the_head():
    rule = HandAtFace(1.70)
    head = np.array([0.0, 0.0, 1.55])
    rh_seen = head + (0.0, -0.18, -0.05)  # 0.187 m from the head: arriving at the face
    far = np.array([0.3, 0.3, 1.0])
    out, flags = rule.process(frame(0, head, far, rh_seen))
    assert flags == () and np.array_equal(out.xyz, frame(0, head, far, rh_seen).xyz)
    for f, dx in enumerate((0.0, 0.05, 0.10), start=1):  # lost; the head moves on
        h = head + (dx, 0.0, 0.0)
        out, flags = rule.process(frame(f, h, far, rh_seen, views_rh=0))
        assert flags == ("at_face:right_hand",)
        off = out.xyz[RH] - h
        np.testing.assert_allclose(np.linalg.norm(off), FACE_TOUCH_M)  # against the face
        np.testing.assert_allclose(off / np.linalg.norm(off), (rh_seen - head) / np.linalg.norm(rh_seen - head))
        assert out.views[RH] == 0  # still reported as lost: no ray made it
    # seen again: reported where seen, no flag
    back = head + (0.1, -0.3, 0.0)
    out, flags = rule.process(frame(4, head, far, back))
    assert flags == () and np.array_equal(out.xyz[RH], back)


def test_a_hand_lost_away_from_the_head_is_left_where_fuse3d_held_it():
    rule = HandAtFace(1.70)
    head = np.array([0.0, 0.0, 1.55])
    rh = head + (0.0, -0.25, -0.1)  # 0.27 m: not at the face
    rule.process(frame(0, head, (0.3, 0.3, 1.0), rh))
    out, flags = rule.process(frame(1, head, (0.3, 0.3, 1.0), rh, views_rh=0))
    assert flags == () and np.array_equal(out.xyz[RH], rh)


def test_the_distances_scale_with_the_stature():
    head = np.array([0.0, 0.0, 1.80])
    rh = head + (0.0, -0.22, 0.0)  # beyond 0.20 m, within 0.20 x 2.0/1.7 = 0.235 m
    for height, fires in ((1.70, False), (2.00, True)):
        rule = HandAtFace(height)
        rule.process(frame(0, head, (0.3, 0.3, 1.0), rh))
        _, flags = rule.process(frame(1, head, (0.3, 0.3, 1.0), rh, views_rh=0))
        assert bool(flags) == fires


def test_clasped_hands_at_the_face_go_to_the_seen_hand():
    rules = BlobRules().open(1.70)
    head = np.array([0.0, 0.0, 1.55])
    lh, rh = head + (0.15, 0.04, -0.1), head + (0.15, -0.04, -0.1)  # praying hands at the chin
    rules.process(frame(0, head, lh, rh))
    out, flags = rules.process(frame(1, head, lh, rh, views_rh=0))
    assert flags == ("merged3d:right_hand",)
    np.testing.assert_array_equal(out.xyz[RH], lh)
