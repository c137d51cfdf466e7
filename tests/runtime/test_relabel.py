"""The offline perception pass's relabel (io/outputs.py ``PerceptionWriter``): a side check
of the association finds, frames later, that a pair's labels were swapped for a while;
offline those frames are exchanged too, and the three perception files written again."""

from __future__ import annotations

import numpy as np

from blobmocap.conventions import BLOB_INDEX, BLOBS
from blobmocap.io.csvio import read_csv
from blobmocap.io.outputs import PerceptionWriter
from blobmocap.types import Blobs2D, Blobs3D, Perceived

LF, RF = BLOB_INDEX["left_foot"], BLOB_INDEX["right_foot"]


def _frame(f: int) -> Perceived:
    """A frame whose every value says which blob (row) and frame it is."""
    B = len(BLOBS)
    xyz = np.array([[f, b, 0.5] for b in range(B)], dtype=float)
    b3 = Blobs3D(f, f * 1000, xyz, np.arange(B, dtype=np.int64), np.zeros(B, bool))
    cuffs = Blobs3D(f, f * 1000, np.array([[f, 10 + c, 0.1] for c in range(4)], dtype=float),
                    np.arange(4, dtype=np.int64), np.zeros(4, bool))
    uv = np.array([[100 + b, f] for b in range(B)], dtype=float)
    view = Blobs2D(f, f * 1000, "cam0", uv, np.arange(B, dtype=np.int64) * 10, np.full(B, 0.5), ())
    return Perceived(f, f * 1000, (), (view,), b3, cuffs, (), 1 << np.arange(B, dtype=np.int64))


def test_relabel_exchanges_the_pair_on_those_frames_and_rewrites_the_files(tmp_path) -> None:
    rec = PerceptionWriter(tmp_path, fps=30.0)
    for f in range(6):
        rec.add(_frame(f))
    rec.relabel("feet", 2, 5)  # frames 2, 3, 4
    assert rec.relabelled == [("feet", 2, 4)]
    before = read_csv(tmp_path / "blobs3d.csv")[1]  # written as the frames came
    rec.rewrite()
    cols, after = read_csv(tmp_path / "blobs3d.csv")
    np.testing.assert_array_equal(before[:, 0], after[:, 0])
    lf_x, rf_x = cols.index("left_foot_y"), cols.index("right_foot_y")
    lf_views, rf_views = cols.index("left_foot_views"), cols.index("right_foot_views")
    for f in range(6):
        swapped = 2 <= f <= 4
        assert after[f, lf_x] == (RF if swapped else LF) and after[f, rf_x] == (LF if swapped else RF)
        assert after[f, lf_views] == (RF if swapped else LF)
        assert before[f, lf_x] == LF  # the live file had the labels as decided then
        assert rec.b3[f].xyz[LF, 1] == (RF if swapped else LF)  # what the pose pass gets
    # the other pairs and the cuffs' other rows are untouched; the ankle cuffs exchanged
    np.testing.assert_array_equal(after[:, cols.index("left_hand_y")], BLOB_INDEX["left_hand"])
    ccols, cuffs = read_csv(tmp_path / "cuffs3d.csv")
    assert list(cuffs[:, ccols.index("left_ankle_y")]) == [12, 12, 13, 13, 13, 12]
    assert list(cuffs[:, ccols.index("left_wrist_y")]) == [10] * 6
    bcols, b2d = read_csv(tmp_path / "blobs2d.csv")
    assert list(b2d[:, bcols.index("left_foot_u")]) == [104, 104, 105, 105, 105, 104]
    assert list(b2d[:, bcols.index("left_foot_count")]) == [40, 40, 50, 50, 50, 40]
    assert not list(tmp_path.glob(".*.tmp"))


def test_relabel_before_the_first_frame_starts_at_frame_0(tmp_path) -> None:
    rec = PerceptionWriter(tmp_path, fps=30.0)
    for f in range(3):
        rec.add(_frame(f))
    rec.relabel("hands", -4, 2)
    rec.close()
    assert rec.relabelled == [("hands", 0, 1)]
    assert [b.xyz[BLOB_INDEX["left_hand"], 1] for b in rec.b3] == [3, 3, 2]
