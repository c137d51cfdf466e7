"""The stature measured from the head blob (body/stature.py) and its use by
`blobmocap process` when session.toml has no height (issue 14, deliverable 2)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from blobmocap.body.model import MOCAP_RATIOS
from blobmocap.body.stature import HEAD_CENTRE_RATIO, POSTURE, STATURE_RANGE_M, estimate_stature

DEMO = Path(__file__).resolve().parents[2] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
RATIO = HEAD_CENTRE_RATIO * POSTURE


def test_the_head_centre_ratio_is_the_priors_straight_stance() -> None:
    r = MOCAP_RATIOS
    assert HEAD_CENTRE_RATIO == pytest.approx(r["ankle_height"] + r["shank"] + r["thigh"] + r["neck_height"]
                                              + r["head_center"])
    assert 0.9 < RATIO < HEAD_CENTRE_RATIO < 1.0


def test_a_standing_subject_with_noise() -> None:
    rng = np.random.default_rng(0)
    z = 1.86 * RATIO + rng.normal(0.0, 0.01, 300)
    est = estimate_stature(z)
    assert est is not None and abs(est.stature_m - 1.86) < 0.03
    assert est.frames == 300 and not est.clamped
    assert 0.0 < est.spread_m < 0.03


def test_crouching_half_the_time_does_not_lower_it() -> None:
    rng = np.random.default_rng(1)
    stand = 1.75 * RATIO + rng.normal(0.0, 0.005, 200)
    crouch = rng.uniform(0.8, 1.3, 200)
    est = estimate_stature(rng.permutation(np.concatenate([stand, crouch])))
    assert est is not None and abs(est.stature_m - 1.75) < 0.03
    # the 80th-95th percentiles are all standing frames: the stance is steady
    assert est.spread_m < 0.03


def test_too_few_frames_or_unseen_heads_give_none() -> None:
    assert estimate_stature(np.full(5, 1.6)) is None
    assert estimate_stature(np.full(100, np.nan)) is None
    z = np.full(100, np.nan)
    z[:20] = 1.7 * RATIO
    est = estimate_stature(z)  # NaN frames (head not seen) are left out
    assert est is not None and est.frames == 20 and est.stature_m == pytest.approx(1.7)


def test_implausible_heights_are_clamped() -> None:
    lo, hi = STATURE_RANGE_M
    short, tall = estimate_stature(np.full(50, 1.0)), estimate_stature(np.full(50, 2.4))
    assert short.stature_m == lo and short.clamped
    assert tall.stature_m == hi and tall.clamped


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "BLOBMOCAP_STRICT"}
    p = subprocess.run([sys.executable, "-m", "blobmocap.cli", *args], capture_output=True, text=True, env=env,
                       timeout=600)
    assert p.returncode == 0, p.stderr
    return p


def test_process_measures_the_stature_when_session_toml_has_none(tmp_path: Path) -> None:
    root = tmp_path / "s"
    _cli("synth", "--bvh", str(DEMO), "--out", str(root), "--seconds", "2", "--height", "1.90", "--quiet")
    toml = root / "session.toml"
    doc = tomllib.loads(toml.read_text())
    assert doc["subject"]["height_m"] == pytest.approx(1.90)
    del doc["subject"]
    toml.write_text(tomli_w.dumps(doc))
    p = _cli("process", str(root), "--quiet")
    summary = json.loads((root / "output" / "summary.json").read_text())
    subject = summary["subject"]
    assert subject["stature_from"] == "head blob"
    assert abs(subject["stature_m"] - 1.90) < 0.05
    said = [w for w in summary["warnings"] if "no subject height" in w]
    assert len(said) == 1 and "measured" in said[0] and "from the head blob" in said[0]
    assert "assuming" not in said[0]
    assert "measured" in p.stderr
    assert subject["frames"] > 0 and "dims_m" in subject  # the fitted subject is still there
