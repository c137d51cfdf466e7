"""Hands at the face, crossing and clasped (issue 14, deliverable 3), end to end: the
studio renders CMU 11_01's first 1.5 s with its arms edited into each pose
(studio/hand_poses.py; 4 cameras), ``blobmocap process`` runs, and the hands' identity
and the wrists are checked on the frames of that situation, classified from the truth.

Bounds, and why:
* swaps <= 1 % of the frames (issue 14's target for every randomised draw);
* a hand at the face: the wrist within 10 cm (median) and 20 cm (p95) of the truth. A hand
  against the face is one skin region with it in every view; what can be said is that it
  is against the face on the side it was seen arriving: the hand blob then lies within
  the face-touch radius (0.142 m) of the truth's, and a hand length (0.11 m, wrist to tip)
  rounds that to 10 cm for the median; twice it for the p95;
* a hand lost at the face is reported as such: frames with the hand's views 0 are flagged
  ``at_face`` (summary.json counts them) and put against the face (0.142 m from the fused
  head), within a hand length of the truth, not held where it was last seen apart.

What fails today is marked xfail (strict: a fix turns it into an error to remove the
mark), with its cause; docs/accuracy-notes.md, "Hands at the face, crossing, clasped".
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.retarget import load_motion
from blobmocap.calib.rig import load_rig
from blobmocap.cli import main
from blobmocap.conventions import BLOB_INDEX, BLOBS, JOINTS, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.metrics import joint_errors, swap_flags
from blobmocap.stages.blob_rules import FACE_TOUCH_M
from blobmocap.studio.hand_poses import POSES, truth_hand_classes
from blobmocap.studio.synth import SynthConfig, synth_session

CLIP = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "11_01.amc"
SECONDS, FPS = 1.5, 30.0
HAND_M = 0.11  # the studio hand's length, wrist to tip (1.70 m subject)


def _points(path: Path, names) -> tuple[np.ndarray, list[str], np.ndarray]:
    cols, a = read_csv(path)
    return a[:, [cols.index(c) for c in xyz_columns(names)]].reshape(len(a), len(names), 3), cols, a


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> dict:
    cache: dict = {}

    def get(pose: str) -> dict:
        if pose not in cache:
            out = tmp_path_factory.mktemp("hands") / pose
            motion = load_motion(CLIP, height_m=1.70).resample(FPS).window(0.0, SECONDS)
            synth_session(POSES[pose](motion.joints, FPS), out, SynthConfig(n_cameras=4, seed=0), progress=False)
            assert main(["process", str(out), "--quiet"]) == 0
            tj, _, _ = _points(out / "truth" / "joints3d.csv", JOINTS)
            tb, _, _ = _points(out / "truth" / "blobs3d.csv", BLOBS)
            ej, _, _ = _points(out / "output" / "joints3d.csv", JOINTS)
            eb, cols, a = _points(out / "output" / "blobs3d.csv", BLOBS)
            views = a[:, [cols.index(f"{b}_views") for b in BLOBS]]
            cls = truth_hand_classes(tb, load_rig(out / "calibration.toml").cameras)
            summary = json.loads((out / "output" / "summary.json").read_text(encoding="utf-8"))
            cache[pose] = {"tj": tj, "tb": tb, "ej": ej, "eb": eb, "views": views, "cls": cls, "summary": summary}
        return cache[pose]

    return get


def _swap_pct(s: dict, mask: np.ndarray) -> float:
    swapped, evaluated = swap_flags(s["ej"][mask], s["tj"][mask])["hands"]
    return 100.0 * swapped.sum() / max(int(evaluated.sum()), 1)


def _wrist_cm(s: dict, mask: np.ndarray, side: str) -> np.ndarray:
    e = joint_errors(s["ej"][mask], s["tj"][mask])[:, JOINTS.index(f"{side}_wrist")] * 100
    return e[np.isfinite(e)]


PHONE_GHOST = ("neck ghost: the neck's skin is a hand candidate in two views whose rays meet 0.19 m from the "
               "head (clear_of_head drops such points within 0.20 m unless the hand was tracked there); taken for the hand lost at the face from 0.5 s on")


@pytest.mark.slow
@pytest.mark.parametrize("pose", ["guard", "phone"])
def test_a_hand_at_the_face_keeps_its_identity(sessions, pose):
    s = sessions(pose)
    at_face = s["cls"]["at_face"]
    assert at_face.sum() >= 30
    assert _swap_pct(s, np.ones(len(at_face), bool)) <= 1.0


@pytest.mark.slow
@pytest.mark.parametrize("pose", ["guard", pytest.param("phone", marks=pytest.mark.xfail(strict=True, reason=PHONE_GHOST))])
def test_a_hand_at_the_face_stays_on_the_face(sessions, pose):
    s = sessions(pose)
    e = _wrist_cm(s, s["cls"]["at_face"], "right")
    assert np.median(e) <= 10.0, np.median(e)


@pytest.mark.slow
def test_a_hand_at_the_face_stays_on_the_face_p95(sessions):
    s = sessions("guard")
    e = _wrist_cm(s, s["cls"]["at_face"], "right")
    assert np.percentile(e, 95) <= 20.0, np.percentile(e, 95)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="in this render the phone hand is last seen 0.2 m or more from the head on its "
                   "way there (the views lose it as it reaches the face), so HandAtFace (0.20 m) does not take it")
def test_a_hand_lost_at_the_face_is_flagged_and_put_against_it(sessions):
    s = sessions("phone")
    lost = s["cls"]["at_face"] & (s["views"][:, BLOB_INDEX["right_hand"]] == 0)
    assert lost.sum() >= 5
    assert s["summary"]["counts"].get("at_face", 0) >= lost.sum()
    rh, head = s["eb"][lost, BLOB_INDEX["right_hand"]], s["eb"][lost, BLOB_INDEX["head"]]
    np.testing.assert_allclose(np.linalg.norm(rh - head, axis=1), FACE_TOUCH_M, atol=1e-4)
    err = np.linalg.norm(rh - s["tb"][lost, BLOB_INDEX["right_hand"]], axis=1)
    assert err.max() <= HAND_M, err


@pytest.mark.slow
def test_crossing_hands_keep_their_identity(sessions):
    s = sessions("crossing")
    assert s["cls"]["occluded"].any() or s["cls"]["together"].any()
    assert _swap_pct(s, np.ones(len(s["tj"]), bool)) <= 1.0


@pytest.mark.slow
def test_clasped_hands_keep_their_identity(sessions):
    s = sessions("clasp")
    assert _swap_pct(s, np.ones(len(s["tj"]), bool)) <= 1.0


@pytest.mark.slow
def test_clasped_hands_are_reported_together(sessions):
    s = sessions("clasp")
    together = s["cls"]["together"]
    assert together.sum() >= 30
    for side in ("left", "right"):
        e = _wrist_cm(s, together, side)
        # the hand lost in the clasp is reported at the other: off by the hands' distance (0.08 m)
        assert np.median(e) <= 100 * 0.08, (side, np.median(e))
