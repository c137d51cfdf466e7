"""`blobmocap subject` (issue 14, deliverable 2): a T-pose at the session's start measured,
subject.toml written, and `process` using it.

The session: a standing body with proportions off the prior (legs x1.07, trunk x0.94,
shoulders x1.12, upper arm x1.04, forearm x0.96 of the 1.84 m mocap prior), drawn from the
body model so that its truth is exact, holding a T-pose for 1.5 s with a 1 cm sway, then
lowering the arms (studio/calibration_pose.py); 4 cameras, no height in session.toml.

Bounds, and why (each is what the measurement cannot see plus a 1.5-2 cm margin for the
blobs: centroids of rendered regions, cuffs a ring round a hem):
* stature within 3 cm: the head blob is the head centre, read at the prior's
  straight-stance ratio; this body's head centre sits at another fraction of its stature
  (longer legs, shorter trunk: 1.9 cm);
* the arm (upper arm + forearm) within the prior's shoulder-breadth error + 1.5 cm: the span
  measures breadth + arm, the breadth is the prior's in subject.toml; through `process`,
  within the slices' breadth error + 1.5 cm (the arm is the span less the measured breadth);
* head to ankle within 2 cm: measured directly;
* the leg (thigh + shank) within the prior's head-centre + neck error + 2 cm: the hips are
  hung the prior's head centre + neck below the head blob (no blob shows the hips).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs
from blobmocap.body.subject import find_calibration_pose
from blobmocap.cli import main
from blobmocap.conventions import BLOBS, JOINT_INDEX, xyz_columns
from blobmocap.io.csvio import read_csv
from blobmocap.io.session import read_session_info, write_session_info
from blobmocap.stages.associate import body_reach
from blobmocap.studio.calibration_pose import with_calibration_pose
from blobmocap.studio.synth import SynthConfig, synth_session

FPS = 30.0
PRIOR = BodyDims.from_height(1.84, ratios="mocap")
TRUE = dataclasses.replace(PRIOR, thigh=PRIOR.thigh * 1.07, shank=PRIOR.shank * 1.07,
                           neck_height=PRIOR.neck_height * 0.94, shoulder_height=PRIOR.shoulder_height * 0.94,
                           shoulder_half_width=PRIOR.shoulder_half_width * 1.12, upper_arm=PRIOR.upper_arm * 1.04,
                           forearm=PRIOR.forearm * 0.96)


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> tuple[Path, float]:
    out = tmp_path_factory.mktemp("subject") / "t"
    j = forward_kinematics(np.repeat(standing_dofs(TRUE)[None], 24, axis=0), TRUE)
    stature = float(j[0, JOINT_INDEX["head_top"], 2])
    j = with_calibration_pose(j, FPS, hold_s=1.5, drop_rad=0.0)
    j[..., 0] += 0.01 * np.sin(2 * np.pi * 0.4 * np.arange(len(j)) / FPS)[:, None]  # a standing sway
    synth_session(j, out, SynthConfig(n_cameras=4, seed=0, height_m=stature), progress=False)
    info = read_session_info(out)
    write_session_info(out, fps=info.fps, height_m=None, colors_rgb=info.colors_rgb)
    return out, stature


def _toml(s: Path) -> dict:
    return tomllib.loads((s / "subject.toml").read_text(encoding="utf-8"))


def _prior(h: float) -> BodyDims:
    return BodyDims.from_height(h, ratios="mocap")


def test_subject_measures_the_t_pose(session, capsys) -> None:
    s, stature = session
    assert main(["subject", str(s)]) == 0
    out = capsys.readouterr().out
    assert "T-pose 0.00-" in out and "stature_m" in out and "wrote" in out
    doc = _toml(s)
    assert doc["pose"]["kind"] == "T" and doc["pose"]["stop_s"] >= 1.3
    for entry in (v for k, v in doc.items() if k != "pose"):
        assert entry["spread"] >= 0 and entry["from"]
    h = doc["stature_m"]["value"]
    assert abs(h - stature) < 0.03
    p = _prior(h)
    arm = doc["upper_arm_m"]["value"] + doc["forearm_m"]["value"]
    assert abs(arm - (TRUE.upper_arm + TRUE.forearm)) < abs(p.shoulder_half_width - TRUE.shoulder_half_width) + 0.015
    head_ankle = TRUE.head_center + TRUE.neck_height + TRUE.thigh + TRUE.shank  # straight stance
    assert abs(doc["head_to_ankle_m"]["value"] - head_ankle) < 0.02
    leg = doc["thigh_m"]["value"] + doc["shank_m"]["value"]
    trunk_err = abs(p.head_center + p.neck_height - TRUE.head_center - TRUE.neck_height)
    assert abs(leg - (TRUE.thigh + TRUE.shank)) < trunk_err + 0.02


def test_process_uses_subject_toml(session, capsys) -> None:
    s, _ = session
    if not (s / "subject.toml").exists():
        assert main(["subject", str(s)]) == 0
    doc = _toml(s)
    assert main(["process", str(s), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "(subject.toml)" in out and "* from subject.toml" in out
    subject = json.loads((s / "output" / "summary.json").read_text(encoding="utf-8"))["subject"]
    assert subject["stature_from"] == "subject.toml"
    assert subject["stature_m"] == pytest.approx(doc["stature_m"]["value"], abs=1e-4)
    d = subject["dims_m"]
    assert d["thigh"] == pytest.approx(doc["thigh_m"]["value"], abs=1e-4)
    assert d["shank"] == pytest.approx(doc["shank_m"]["value"], abs=1e-4)
    # the arm: the T-pose's span less the breadth the slices measured
    assert subject["shoulders_from"] == "slices"
    assert d["upper_arm"] + d["forearm"] == pytest.approx(doc["half_span_m"]["value"] - d["shoulder_half_width"], abs=2e-4)
    arm_err = abs(d["upper_arm"] + d["forearm"] - TRUE.upper_arm - TRUE.forearm)
    assert arm_err < abs(d["shoulder_half_width"] - TRUE.shoulder_half_width) + 0.015
    assert subject["measured"]["thigh"]["from"].startswith("subject.toml")


@pytest.mark.parametrize("text, needle", [
    ("[stature_m]\nvalue = 'tall'\n", "stature_m.value must be a number"),
    ("[stature_m]\nvalue = 3.5\n", "between 1.0 and 2.5 m"),
    ("[wingspan_m]\nvalue = 1.8\n", "unknown quantity 'wingspan_m'"),
    ("[thigh_m\n", "not valid TOML"),
    ("[thigh_m]\nvalue = 0.45\nspread = -1\n", "thigh_m.spread must be"),
])
def test_a_bad_subject_toml_is_one_line(session, tmp_path: Path, text: str, needle: str) -> None:
    s, _ = session
    bad = tmp_path / "s"
    bad.mkdir()
    for name in ("calibration.toml", "session.toml", "colors.toml"):
        if (s / name).exists():
            (bad / name).write_bytes((s / name).read_bytes())
    for sub in ("videos", "background", "colors"):
        (bad / sub).symlink_to(s / sub, target_is_directory=True)
    (bad / "subject.toml").write_text(text, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k != "BLOBMOCAP_STRICT"}
    p = subprocess.run([sys.executable, "-m", "blobmocap.cli", "process", str(bad), "--quiet", "--max-frames", "3"],
                       capture_output=True, text=True, env=env, timeout=300)
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and "warning" not in ln]
    assert p.returncode == 2 and len(lines) == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert "subject.toml" in lines[0] and needle in lines[0], lines[0]


def test_no_pose_once_the_arms_are_down(session) -> None:
    s, _ = session
    cols, a = read_csv(s / "truth" / "blobs3d.csv")
    xyz = a[:, [cols.index(c) for c in xyz_columns(BLOBS)]].reshape(len(a), len(BLOBS), 3)
    pose = find_calibration_pose(xyz, FPS)
    assert pose is not None and pose.kind == "T" and pose.start == 0 and pose.stop >= 44
    assert find_calibration_pose(xyz[54:], FPS) is None  # arms hanging: no pose
    assert find_calibration_pose(xyz[:20], FPS) is None  # held under 1 s


def test_reach_gates_follow_the_body() -> None:
    h = 1.84
    reach = body_reach(_prior(h))
    assert reach["hands"] == pytest.approx(1.05 * h / 1.70) and reach["feet"] == pytest.approx(1.25 * h / 1.70)
    longer = body_reach(dataclasses.replace(_prior(h), upper_arm=_prior(h).upper_arm + 0.05, thigh=_prior(h).thigh + 0.05))
    assert longer["hands"] > reach["hands"] + 0.04 and longer["feet"] > reach["feet"] + 0.04
