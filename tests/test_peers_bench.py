"""blobmocap.benchmarks.peers (bench/peers.py is a shim for it): the peer comparisons' inputs,
the aniposelib conversion of our rig, and both IK solvers reaching the goals (a few frames
each; no timing is asserted)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from blobmocap.benchmarks import peers
from blobmocap.body.model import BodyDims, forward_kinematics, standing_dofs

try:
    import aniposelib  # noqa: F401

    HAVE_ANIPOSELIB = True
except ImportError:
    HAVE_ANIPOSELIB = False

CLEAN = {"noise_px": 0.0, "missing_fraction": 0.0, "outlier_fraction": 0.0}


def test_fusion_inputs_mark_unseen_views_and_outliers(rig4):
    inp = peers.fusion_inputs(rig4, 12, seed=1, missing_fraction=0.2, outlier_fraction=0.1)
    truth, uv, weight, outlier = inp["truth"], inp["uv"], inp["weight"], inp["outlier"]
    assert truth.shape == (12, 10, 3) and uv.shape == (12, 4, 10, 2) and weight.shape == (12, 4, 10)
    seen = np.isfinite(uv).all(axis=-1)
    np.testing.assert_array_equal(weight > 0, seen)
    assert not (outlier & ~seen).any() and outlier.any()
    assert 0.6 < seen.mean() < 0.9  # 20 % dropped (and any outside the image)
    # without noise, a view that is no outlier is the exact projection (1e-9 px)
    clean = peers.fusion_inputs(rig4, 12, seed=1, noise_px=0.0, missing_fraction=0.2, outlier_fraction=0.1)
    proj = np.stack([rig4.project(t) for t in clean["truth"]])
    ok = np.isfinite(clean["uv"]).all(axis=-1) & ~clean["outlier"]
    np.testing.assert_allclose(clean["uv"][ok], proj[ok], atol=1e-9)
    moved = np.linalg.norm(clean["uv"] - proj, axis=-1)[clean["outlier"]]
    assert moved.min() >= 20.0 - 1e-9 and moved.max() <= 60.0 + 1e-9


def test_fusion_keys_and_our_error_at_zero_noise(rig4):
    r = peers.fusion_vs_aniposelib(rig4, n_frames=6, seed=0, warmup_frames=2, **CLEAN)
    for key in ("frames", "cameras", "points_per_frame", "ours_ms", "ours_error_mm", "aniposelib", "target"):
        assert key in r
    assert r["frames"] == 6 and r["cameras"] == 4 and r["points_per_frame"] == 10
    assert r["ours_error_mm"]["max"] < 5.0  # 1e-10 mm here
    assert r["ours_points_returned"] == 60
    json.dumps(r, allow_nan=False)  # the figures go into the pipeline benchmark's JSON


def test_fusion_without_aniposelib_says_so(rig4, monkeypatch):
    monkeypatch.setattr(peers, "_aniposelib_version", lambda: None)
    r = peers.fusion_vs_aniposelib(rig4, n_frames=3, seed=0, warmup_frames=1, **CLEAN)
    assert r["aniposelib"] == "not installed"
    assert r["ours_ms"]["median"] > 0 and r["ours_error_mm"]["max"] < 5.0
    assert "speed_ratio" not in r
    assert "not installed" in peers.format_table(r, peers.ik_vs_numerical(2, plain_frames=0))


@pytest.mark.skipif(not HAVE_ANIPOSELIB, reason="aniposelib is not installed (the bench extra)")
def test_aniposelib_group_projects_as_our_rig(rig4):
    group = peers.aniposelib_group(rig4)
    xyz = np.random.default_rng(3).uniform([-1, -1, 0], [1, 1, 2], (50, 3))
    np.testing.assert_allclose(group.project(xyz), rig4.project(xyz), atol=1e-6)


@pytest.mark.skipif(not HAVE_ANIPOSELIB, reason="aniposelib is not installed (the bench extra)")
def test_aniposelib_error_at_zero_noise_is_small(rig4):
    r = peers.fusion_vs_aniposelib(rig4, n_frames=6, seed=0, warmup_frames=2, **CLEAN)
    assert r["aniposelib"] not in ("not installed", None)
    assert r["points_compared"] == 60
    assert r["aniposelib_error_mm"]["max"] < 5.0  # checks the CameraGroup built from our rig
    assert r["speed_ratio"] > 0
    assert set(r["ours_error_mm"]) == {"median", "p95", "max"}


def test_numerical_jacobian_matches_central_differences():
    dims = BodyDims.from_height(1.7, ratios="mocap")
    ik = peers.NumericalIK(dims)
    x = standing_dofs(dims) + np.random.default_rng(0).normal(0.0, 0.2, 23)
    goals = np.zeros((6, 3))
    J = ik._jacobian(x, goals)
    h = 1e-5
    central = np.stack(
        [(ik._residual(x + h * e, goals) - ik._residual(x - h * e, goals)) / (2 * h) for e in np.eye(23)], axis=1
    )
    np.testing.assert_allclose(J, central, atol=1e-5)


@pytest.mark.parametrize("goals", ["reachable", "mocap"])
def test_ik_both_solvers_reach_the_goals(goals):
    r = peers.ik_vs_numerical(n_frames=8, seed=0, goals=goals, plain_frames=2)
    assert r["frames"] == 8 and r["dofs"] == 23 and r["residuals"] == 18
    assert r["analytic_ms"]["median"] > 0 and r["numerical_ms"]["median"] > 0 and r["speed_ratio"] > 0
    assert r["analytic_residual_mm"]["median"] < 1.0
    assert r["numerical_residual_mm"]["median"] < 1.0
    assert r["plain"]["numerical_residual_mm"]["median"] < 1.0
    if goals == "reachable":
        assert r["numerical_residual_mm"]["max"] < 1.0
    json.dumps(r, allow_nan=False)


def test_ik_goals_reachable_are_the_model_posed_on_the_real_blobs():
    g = peers.ik_goals(6, seed=0, goals="reachable")
    m = peers.ik_goals(6, seed=0, goals="mocap")
    assert g["goals"].shape == m["goals"].shape == (7, 6, 3) and g["start"] == m["start"]
    # most goals stay where the real blobs are; the torso blob always does
    d = np.linalg.norm(g["goals"] - m["goals"], axis=-1)
    assert np.median(d) < 1e-6 and d[:, 0].max() < 1e-9
    assert m["moved_mm"]["max"] == 0.0
    # the model can stand on them: the numerical IK reaches every one
    ik = peers.NumericalIK(g["dims"])
    ik.x = peers.PoseStage().open(g["dims"], peers.PoseConfig()).solve(g["goals"][0])[0]
    for goals in g["goals"][1:]:
        dofs = ik.solve(goals)
        assert np.abs(peers.blob_centres(forward_kinematics(dofs, g["dims"])) - goals).max() < 1e-6


def test_main_prints_the_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "peers.json"
    assert peers.main(["--frames", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "IK analytic vs least_squares" in text and ">= 100x" in text and "3-D fusion" in text
    doc = json.loads(out.read_text())
    assert set(doc) == {"fusion_vs_aniposelib", "ik_vs_numerical"}
    assert doc["ik_vs_numerical"]["frames"] == 3
