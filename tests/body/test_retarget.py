"""Tests of retargeting real mocap onto our joints (METHOD.md §5.1 body model data).

Real clips from ../shared/data (skip without it): CMU 01_01 (MotionBuilder names,
also as ASF/AMC), CMU 131_0x (3ds Max names), CMU 11_01 (ASF/AMC kick) and Bandai-Namco.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.asfamc_read import read_amc_with_asf, read_asf_amc
from blobmocap.body.bvh_read import BvhClip, read_bvh
from blobmocap.body.retarget import (
    Motion,
    facing_agreement,
    generic_skeleton_map,
    load_motion,
    match_skeleton,
    retarget,
)
from blobmocap.conventions import JOINT_INDEX, JOINTS
from blobmocap.errors import InputError

HEIGHT = 1.70

CLIPS = {
    "cmu_0101": "cmu_mocap/bvh/01_01.bvh",
    "cmu_13101": "cmu_mocap/bvh/131_01.bvh",
    "cmu_13102": "cmu_mocap/bvh/131_02.bvh",
    "cmu_0101_amc": "cmu_mocap/asf_amc/01_01.amc",
    "cmu_1101_amc": "cmu_mocap/asf_amc/11_01.amc",
    "bandai_walk": "bandai_namco_motion/dataset-1/dataset-1_walk_normal_001.bvh",
    "bandai_walk2": "bandai_namco_motion/dataset-2/dataset-2_walk_normal_001.bvh",
    "bandai_walk_left": "bandai_namco_motion/dataset-1/dataset-1_walk-left_normal_001.bvh",
    "bandai_turn_left": "bandai_namco_motion/dataset-2/dataset-2_walk-turn-left_normal_001.bvh",
    "bandai_run": "bandai_namco_motion/dataset-2/dataset-2_run_normal_001.bvh",
    "bandai_bow": "bandai_namco_motion/dataset-1/dataset-1_bow_normal_001.bvh",
}
FAMILIES = {
    "cmu_0101": "cmu_motionbuilder",
    "cmu_13101": "cmu_3dsmax",
    "cmu_0101_amc": "cmu_asf",
    "cmu_1101_amc": "cmu_asf",
    "bandai_walk": "bandai_namco",
}

#: Bone length ranges (m) at a stature of 1.70 m. The upper-arm and forearm lower
#: bounds are below the anthropometric ones (0.25, 0.20) because the CMU skeletons have
#: short arm bones: at 1.70 m the 131 upper arm is 0.239 m and the CMU forearms are
#: 0.184-0.188 m (0.107-0.112 of stature; Drillis-Contini give 0.146).
BONE_RANGES = {
    "upper_arm": ("shoulder", "elbow", 0.23, 0.36),
    "forearm": ("elbow", "wrist", 0.18, 0.30),
    "thigh": ("hip", "knee", 0.35, 0.50),
    "shank": ("knee", "ankle", 0.35, 0.50),
}


def _clip(shared_data: Path, key: str) -> BvhClip:
    path = shared_data / CLIPS[key]
    return read_amc_with_asf(path) if path.suffix == ".amc" else read_bvh(path)


@pytest.fixture(scope="module")
def motions(shared_data: Path) -> dict[str, Motion]:
    """Every clip of CLIPS retargeted to 1.70 m (computed once for the module)."""
    return {key: load_motion(shared_data / rel, height_m=HEIGHT) for key, rel in CLIPS.items()}


def _z(m: Motion, name: str) -> np.ndarray:
    return m.joints[:, JOINT_INDEX[name], 2]


def _bone(m: Motion, a: str, b: str) -> np.ndarray:
    return np.linalg.norm(m.joint(a) - m.joint(b), axis=-1)


# ------------------------------------------------------------------ families


@pytest.mark.parametrize(("key", "family"), FAMILIES.items())
def test_family_detected(shared_data: Path, key: str, family: str) -> None:
    assert match_skeleton(_clip(shared_data, key)).family == family


@pytest.mark.parametrize("key", ["cmu_0101", "cmu_13101", "bandai_walk", "cmu_0101_amc"])
def test_generic_matcher_agrees_with_family_tables(shared_data: Path, key: str) -> None:
    clip = _clip(shared_data, key)
    known, generic = match_skeleton(clip), generic_skeleton_map(clip)
    for role in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe", "neck", "head"):
        assert getattr(generic, role) == getattr(known, role), role


def test_generic_names_retarget_like_bandai(shared_data: Path) -> None:
    """Bandai renamed into another convention (``l_thigh``, ``l_calf``, ...): found by the
    generic matcher, units guessed (cm), and the same joints as the Bandai table gives."""
    clip = _clip(shared_data, "bandai_walk")
    rename = {
        "joint_Root": "root", "Hips": "pelvis", "Spine": "spine", "Chest": "chest",
        "Neck": "neck", "Head": "head",
    }
    for s, side in (("L", "l"), ("R", "r")):
        rename |= {
            f"Shoulder_{s}": f"{side}_clavicle", f"UpperArm_{s}": f"{side}_upperarm",
            f"LowerArm_{s}": f"{side}_forearm", f"Hand_{s}": f"{side}_hand",
            f"UpperLeg_{s}": f"{side}_thigh", f"LowerLeg_{s}": f"{side}_calf",
            f"Foot_{s}": f"{side}_foot", f"Toes_{s}": f"{side}_toe",
        }
    renamed = dataclasses.replace(clip, joint_names=tuple(rename[n] for n in clip.joint_names))
    assert match_skeleton(renamed).family == "generic"
    ours, theirs = retarget(renamed, height_m=HEIGHT), retarget(clip, height_m=HEIGHT)
    assert any("from the body's size" in n for n in ours.notes)
    np.testing.assert_allclose(ours.joints, theirs.joints, atol=1e-9)


def test_missing_joints_are_named(tmp_path: Path) -> None:
    path = tmp_path / "stick.bvh"
    path.write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xposition Yposition Zposition\n"
        " JOINT Head\n {\n  OFFSET 0 1 0\n  CHANNELS 1 Xrotation\n  End Site\n  {\n"
        "   OFFSET 0 0.2 0\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.01\n0 1 0 0\n"
    )
    with pytest.raises(InputError) as info:
        load_motion(path)
    message = str(info.value)
    assert str(path) in message and "left_wrist" in message and "right_ankle" in message
    assert "head," not in message.split("joints")[1].split("in the")[0]  # head was found


# ------------------------------------------------------------------ geometry


@pytest.mark.parametrize("key", list(CLIPS))
def test_bone_lengths_plausible_and_rigid(motions: dict[str, Motion], key: str) -> None:
    m = motions[key]
    for bone, (a, b, low, high) in BONE_RANGES.items():
        for side in ("left", "right"):
            length = _bone(m, f"{side}_{a}", f"{side}_{b}")
            assert low <= length.mean() <= high, (bone, side, length.mean())
            assert length.std() < 0.01, (bone, side, length.std())
    # Shoulder width and hand length: sanity, not anthropometry.
    assert 0.18 < _bone(m, "left_shoulder", "right_shoulder").mean() < 0.45
    np.testing.assert_allclose(_bone(m, "left_wrist", "left_hand_tip"), 0.108 * 1.70, rtol=0.1)


@pytest.mark.parametrize("key", list(CLIPS))
def test_feet_on_the_floor(motions: dict[str, Motion], key: str) -> None:
    m = motions[key]
    toes = m.joints[:, [JOINT_INDEX["left_toe"], JOINT_INDEX["right_toe"]], 2]
    assert 0.0 <= toes.min() <= 0.06
    ankles = m.joints[:, [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 2]
    assert 0.04 < np.percentile(ankles.min(axis=1), 2) < 0.14
    assert np.all(np.isfinite(m.joints))


@pytest.mark.parametrize(
    ("key", "frame"),
    [("bandai_bow", 0), ("bandai_walk2", 0), ("cmu_0101", 0), ("cmu_13102", 0), ("cmu_0101_amc", 0)],
)
def test_standing_head(motions: dict[str, Motion], key: str, frame: int) -> None:
    """In a standing frame the head top is at the stature (relaxed standing: up to 4 %
    below the upright stature) and the head centre at ~0.93 of it."""
    m = motions[key]
    top, centre = _z(m, "head_top")[frame], _z(m, "head")[frame]
    assert 0.96 * HEIGHT <= top <= 1.01 * HEIGHT
    assert 0.90 <= centre / HEIGHT <= 0.95
    assert _z(m, "neck")[frame] < centre < top
    assert 0.75 <= _z(m, "left_shoulder")[frame] / HEIGHT <= 0.85


def test_stature_is_activity_independent(shared_data: Path) -> None:
    """All Bandai clips share one skeleton: the same stature whatever the activity."""
    statures = []
    for path in sorted((shared_data / "bandai_namco_motion").glob("dataset-*/*.bvh")):
        note = [n for n in load_motion(path).notes if n.startswith("stature")][0]
        statures.append(float(re.findall(r"([\d.]+) m", note)[0]))
    assert max(statures) - min(statures) < 0.005


def test_pelvis_is_the_hip_midpoint_not_the_root(shared_data: Path, motions: dict[str, Motion]) -> None:
    m = motions["cmu_0101"]
    np.testing.assert_allclose(m.joint("pelvis"), 0.5 * (m.joint("left_hip") + m.joint("right_hip")))


# ------------------------------------------------------------------ axes, sides


def _moving(m: Motion, speed: float = 0.5) -> tuple[np.ndarray, np.ndarray, slice]:
    """Horizontal heading (F', 3) and mask of frames where the pelvis moves faster than
    ``speed`` m/s (central differences over 0.5 s), and the frames they belong to."""
    n = max(1, round(0.25 * m.fps))
    pelvis = m.joint("pelvis")
    v = (pelvis[2 * n :] - pelvis[: -2 * n]) / (2 * n / m.fps)
    v[:, 2] = 0.0
    s = np.linalg.norm(v, axis=-1)
    return v / np.maximum(s, 1e-9)[:, None], s > speed, slice(n, m.n_frames - n)


@pytest.mark.parametrize(
    ("key", "fraction"),
    # 131_01 is "Michael Jackson styled" walking with side and back steps.
    [("bandai_walk", 0.95), ("bandai_walk2", 0.95), ("bandai_run", 0.95), ("cmu_0101", 0.95),
     ("cmu_1101_amc", 0.95), ("cmu_13101", 0.8)],
)
def test_left_is_on_the_subjects_left_when_walking(motions: dict[str, Motion], key: str, fraction: float) -> None:
    """Walking forward, the subject's left is up × forward (world z up, right-handed):
    the left hip and shoulder must lie on that side."""
    m = motions[key]
    heading, moving, frames = _moving(m)
    left = np.cross([0.0, 0.0, 1.0], heading)
    j = m.joints[frames]
    for part in ("hip", "shoulder"):
        lateral = j[:, JOINT_INDEX[f"left_{part}"]] - j[:, JOINT_INDEX[f"right_{part}"]]
        assert np.mean(np.sum(lateral * left, axis=-1)[moving] > 0) >= fraction, part


def test_side_step_left_moves_to_the_left(motions: dict[str, Motion]) -> None:
    """dataset-1 walk-left side-steps to the subject's left: along left_hip - right_hip."""
    m = motions["bandai_walk_left"]
    heading, moving, frames = _moving(m)
    lateral = m.joint("left_hip")[frames] - m.joint("right_hip")[frames]
    assert np.mean(np.sum(lateral * heading, axis=-1)[moving] > 0) > 0.75


def test_turn_left_curves_counterclockwise(motions: dict[str, Motion]) -> None:
    """A left turn seen from above (z up) is counter-clockwise: this fails if the
    Y-up -> z-up conversion were a mirror instead of a rotation."""
    m = motions["bandai_turn_left"]
    heading, moving, _ = _moving(m)
    first, last = heading[moving][0], heading[moving][-1]
    assert np.cross(first, last)[2] > 0.5


def test_y_up_goes_to_z_up(motions: dict[str, Motion]) -> None:
    """Bandai walks 8 m along file +Z; (x, y, z) -> (x, -z, y) makes that world -y."""
    walk = motions["bandai_walk"].joint("pelvis")
    travel = walk[-1] - walk[0]
    assert travel[1] < -7.0 and abs(travel[0]) < 0.5 and abs(travel[2]) < 0.05
    assert np.all(_z(motions["bandai_walk"], "head_top") > _z(motions["bandai_walk"], "pelvis"))


@pytest.mark.parametrize("key", list(CLIPS))
def test_labels_agree_with_the_feet(motions: dict[str, Motion], key: str) -> None:
    m = motions[key]
    assert np.mean(facing_agreement(m.joints)) > 0.5
    assert not any("swapped" in n for n in m.notes)


def test_mirrored_labels_are_swapped(shared_data: Path) -> None:
    """Swapping the _L/_R names of a Bandai clip gives the same motion back, with a warning."""
    clip = _clip(shared_data, "bandai_walk")
    swap = {"_L": "_R", "_R": "_L"}
    names = tuple(re.sub(r"_(L|R)$", lambda mo: swap[mo.group(0)], n) for n in clip.joint_names)
    mirrored = dataclasses.replace(clip, joint_names=names)
    with pytest.warns(UserWarning, match="swapped left and right"):
        fixed = retarget(mirrored)
    np.testing.assert_allclose(fixed.joints, retarget(clip).joints, atol=1e-9)


# ------------------------------------------------------------------ units, frames, CMU


def test_units_override(shared_data: Path) -> None:
    clip = _clip(shared_data, "bandai_walk")
    default = retarget(clip)
    np.testing.assert_allclose(retarget(clip, units="cm").joints, default.joints)
    np.testing.assert_allclose(retarget(clip, units=0.01).joints, default.joints)
    np.testing.assert_allclose(retarget(clip, units="mm").joints, default.joints / 10, atol=1e-12)
    with pytest.raises(ValueError, match="units"):
        retarget(clip, units="furlong")
    with pytest.raises(ValueError, match="height_m"):
        retarget(clip, height_m=170)


def test_height_scaling_keeps_the_floor(shared_data: Path) -> None:
    clip = _clip(shared_data, "bandai_walk")
    raw, scaled = retarget(clip), retarget(clip, height_m=HEIGHT)
    ratio = _bone(scaled, "left_hip", "left_knee").mean() / _bone(raw, "left_hip", "left_knee").mean()
    note = [n for n in raw.notes if n.startswith("stature")][0]
    stature = float(re.findall(r"([\d.]+) m", note)[0])
    assert ratio == pytest.approx(HEIGHT / stature, rel=1e-3)
    assert _z(scaled, "left_toe").min() == pytest.approx(_z(raw, "left_toe").min() * ratio, abs=1e-9)


def test_cmu_tpose_frame_dropped(shared_data: Path, motions: dict[str, Motion]) -> None:
    assert read_bvh(shared_data / CLIPS["cmu_0101"]).n_frames == 2752
    assert motions["cmu_0101"].n_frames == 2751
    assert motions["cmu_0101"].fps == pytest.approx(120.0, rel=1e-4)
    assert motions["cmu_13101"].n_frames == 994  # no T-pose there


def test_cmu_bvh_matches_its_asf_amc(motions: dict[str, Motion]) -> None:
    """01_01.bvh (thorax restored, T-pose dropped) and 01_01.amc give the same joints."""
    bvh, amc = motions["cmu_0101"], motions["cmu_0101_amc"]
    assert bvh.n_frames == amc.n_frames
    assert np.linalg.norm(bvh.joints - amc.joints, axis=-1).max() < 0.01
    assert any("restored the CMU thorax" in n for n in bvh.notes)


def test_kick_clip_kicks(motions: dict[str, Motion]) -> None:
    """11_01 soccer kick: 5 s at 120 Hz, and one ankle swings high above the floor."""
    m = motions["cmu_1101_amc"]
    assert m.n_frames == 597 and m.fps == 120.0
    ankles = m.joints[:, [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]], 2]
    assert ankles.max() > 0.4


# ------------------------------------------------------------------ Motion


def test_motion_resample_and_window(motions: dict[str, Motion]) -> None:
    m = motions["cmu_0101"]
    down = m.resample(30.0)
    assert down.fps == 30.0 and down.n_frames == (m.n_frames - 1) // 4 + 1
    np.testing.assert_allclose(down.joints, m.joints[::4], atol=1e-12)
    up = m.window(1.0, 0.5).resample(240.0)
    np.testing.assert_allclose(up.joints[1], 0.5 * (m.joints[120] + m.joints[121]), atol=1e-12)
    w = m.window(1.0, 2.0)
    assert w.n_frames == 240
    np.testing.assert_array_equal(w.joints[0], m.joints[120])
    with pytest.raises(ValueError, match="outside"):
        m.window(100.0, 1.0)


def test_motion_checks_its_shape() -> None:
    with pytest.raises(ValueError, match="joints"):
        Motion(np.zeros((3, 5, 3)), 30.0, "x")
    with pytest.raises(ValueError, match="fps"):
        Motion(np.zeros((3, len(JOINTS), 3)), 0.0, "x")


def test_load_motion_dispatch(tmp_path: Path, shared_data: Path) -> None:
    with pytest.raises(InputError, match="unsupported motion file type"):
        load_motion(tmp_path / "clip.c3d")
    amc = tmp_path / "99_01.amc"
    amc.write_text("1\nroot 0 0 0 0 0 0\n")
    with pytest.raises(InputError, match="no .asf skeleton"):
        load_motion(amc)
    asf = shared_data / "cmu_mocap/asf_amc/01.asf"
    with pytest.raises(InputError, match="no values for"):
        read_asf_amc(asf, amc)
