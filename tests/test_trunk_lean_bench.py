"""bench/trunk_lean.py's lean: a trunk tilted forward reads positive whatever the heading,
and a session folder without its files is one clear line and exit 2."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

from blobmocap.conventions import JOINT_INDEX, JOINTS

_spec = importlib.util.spec_from_file_location("trunk_lean", Path(__file__).resolve().parents[1] / "bench" / "trunk_lean.py")
tl = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tl)


def _trunk(lean_deg: float, heading_deg: float) -> np.ndarray:
    """(1, J, 3): pelvis at 1 m, the neck 0.5 m up the trunk leaning forward by lean_deg,
    the subject facing heading_deg (its left hip on its left)."""
    xyz = np.zeros((1, len(JOINTS), 3))
    h, a = math.radians(heading_deg), math.radians(lean_deg)
    front = np.array([math.cos(h), math.sin(h), 0.0])
    left = np.array([-math.sin(h), math.cos(h), 0.0])
    pelvis = np.array([0.0, 0.0, 1.0])
    xyz[0, JOINT_INDEX["pelvis"]] = pelvis
    xyz[0, JOINT_INDEX["neck"]] = pelvis + 0.5 * (math.sin(a) * front + math.cos(a) * np.array([0.0, 0.0, 1.0]))
    xyz[0, JOINT_INDEX["left_hip"]] = pelvis + 0.1 * left
    xyz[0, JOINT_INDEX["right_hip"]] = pelvis - 0.1 * left
    return xyz


def test_forward_lean_is_positive_forward_at_any_heading():
    for heading in (0.0, 90.0, -135.0):
        assert abs(tl.forward_lean_deg(_trunk(12.0, heading))[0] - 12.0) < 1e-9
        assert abs(tl.forward_lean_deg(_trunk(-5.0, heading))[0] + 5.0) < 1e-9


def test_missing_files_exit_2(tmp_path, capsys):
    assert tl.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "truth/joints3d.csv" in err and "\n" == err[-1] and err.count("\n") == 1


def test_a_csv_without_the_joints_exits_2(tmp_path, capsys):
    for name in ("truth", "output"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "joints3d.csv").write_text("frame,time_s\n0,0.0\n")
    assert tl.main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "cannot read the joints" in err and err.count("\n") == 1
