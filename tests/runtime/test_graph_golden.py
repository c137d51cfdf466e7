"""`process` on the stage graph gives the outputs of the runner before the graph
(ARCHITECTURE.md rule 8: golden files small and hashed).

The golden files are output/joints3d.csv and blobs3d.csv of ``blobmocap process`` on the
session ``blobmocap synth --bvh src/blobmocap/data/cmu_131_01_walk_30fps.bvh --seconds 1.5
--seed 7`` (4 cameras, mp4): blobs3d.csv of the commit before the stage graph (5fbf29e,
the hand-wired FramePipeline); joints3d.csv re-made when the pose stage began measuring
the shanks, where the hand blob sits and the ankle cuffs' offset (the method changed on
purpose: the walk's MPJPE 5.30 -> 5.11 cm against its truth; the blobs unchanged), and
again when the offline runner began carrying the hands across the frames no view saw
them (stages/limb_gaps.py: 5.11 -> 5.03 cm; the blobs unchanged). On
this machine the graph's files are byte-identical to them; the test allows the CSVs' last digit (1e-5 m) on a few values so that a library's
rounding on another machine does not fail it, and nothing more: a change of logic moves
many joints by centimetres.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

from blobmocap.cli import main
from blobmocap.io.csvio import read_csv

HERE = Path(__file__).resolve().parent
DEMO = HERE.parents[1] / "src" / "blobmocap" / "data" / "cmu_131_01_walk_30fps.bvh"
GOLDEN = {
    "joints3d.csv": ("walk_seed7_joints3d.csv", "62726a1f01f67f83"),
    "blobs3d.csv": ("walk_seed7_blobs3d.csv", "56df419e95059fef"),
}


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:16]


@pytest.mark.slow
def test_process_on_the_graph_gives_the_outputs_of_the_runner_before_it(tmp_path):
    out = tmp_path / "walk"
    assert main(["synth", "--bvh", str(DEMO), "--out", str(out), "--seconds", "1.5", "--seed", "7", "--quiet"]) == 0
    assert main(["process", str(out), "--quiet"]) == 0
    for name, (golden, sha) in GOLDEN.items():
        path = HERE / "golden" / golden
        assert _sha(path) == sha, f"{golden} was changed"
        gcols, gold = read_csv(path)
        cols, got = read_csv(out / "output" / name)
        assert cols == gcols and got.shape == gold.shape
        diff = np.abs(got - gold)
        both_nan = np.isnan(got) & np.isnan(gold)
        diff[both_nan] = 0.0
        assert not np.isnan(diff).any(), f"{name}: NaN where the golden file has a number (or back)"
        assert (diff <= 1e-5 + 1e-12).mean() > 0.995, f"{name}: {np.count_nonzero(diff > 1e-5)} values differ"
        assert diff.max() < 1e-3, f"{name}: max difference {diff.max():.2e}"
