"""The session's output files (``SESSION/output/``), written one flushed row per frame so
that a killed run keeps every frame it finished; used by the offline and the live runner.

* :class:`PerceptionWriter`: blobs2d.csv, blobs3d.csv, cuffs3d.csv. Offline, a side check
  of the association can find, frames later, that a pair's labels had been swapped for a
  while (``Perceived.relabel``): :meth:`PerceptionWriter.relabel` exchanges the pair on
  those frames, and :meth:`PerceptionWriter.rewrite` writes the files again at the end of
  the pass (each to a temporary file first, then in its place).
* :class:`PoseWriter`: joints3d.csv, pose.csv, motion.trc, motion.bvh (its skeleton is the
  subject the IK fitted: opened with those dimensions), and motion.c3d at close (C3D's
  header holds the frame count up front).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from blobmocap.conventions import BLOBS, DOFS, JOINTS, xyz_columns
from blobmocap.types import Blobs2D, Blobs3D, Perceived


def _exchanged(a: np.ndarray, i: int, j: int) -> np.ndarray:
    """A copy of ``a`` with rows (or entries) i and j exchanged."""
    out = a.copy()
    out[[i, j]] = a[[j, i]]
    return out


class PerceptionWriter:
    """What the perception pass keeps of every frame, and its three CSV files.

    keep : keep every frame in memory (offline: the pose pass and the relabel need them);
        live runs keep nothing.
    """

    def __init__(self, out: Path, fps: float, *, keep: bool = True) -> None:
        from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
        from blobmocap.stages.track2d import CUFFS  # noqa: PLC0415

        self.out, self.fps, self.keep = out, fps, keep
        self._columns = {
            "blobs2d.csv": ["frame", "camera", *[f"{b}_{k}" for b in BLOBS for k in ("u", "v", "count", "R")]],
            "blobs3d.csv": ["frame", "time_s", *xyz_columns(BLOBS), *[f"{b}_views" for b in BLOBS],
                            *[f"{b}_viewmask" for b in BLOBS]],
            "cuffs3d.csv": ["frame", "time_s", *xyz_columns(CUFFS), *[f"{c}_views" for c in CUFFS]],
        }
        self._writers = {name: CsvWriter(out / name, cols) for name, cols in self._columns.items()}
        self.b3: list[Blobs3D] = []
        self.cuffs: list[Blobs3D] = []
        self.masks: list[np.ndarray] = []
        self.blobs2d: list[list] = []
        self.frames: list[int] = []
        self.relabelled: list[tuple[str, int, int]] = []  # (pair, first frame, last frame)

    def add(self, per: Perceived) -> None:
        row = (per.frame, per.blobs3d, per.cuffs3d, per.view_mask, [b for b in per.blobs2d if b is not None])
        if self.keep:
            self.frames.append(row[0])
            self.b3.append(row[1])
            self.cuffs.append(row[2])
            self.masks.append(row[3])
            self.blobs2d.append(row[4])
        self._write(row, self._writers)

    def _write(self, row, writers) -> None:
        frame, b3, cuffs, mask, blobs2d = row
        t = frame / self.fps
        for bl in blobs2d:
            writers["blobs2d.csv"].write([frame, bl.camera, *np.column_stack([bl.uv, bl.count, bl.reliability]).ravel()])
        writers["blobs3d.csv"].write([frame, t, *b3.xyz.ravel(), *b3.views.tolist(), *mask.tolist()])
        writers["cuffs3d.csv"].write([frame, t, *cuffs.xyz.ravel(), *cuffs.views.tolist()])

    def relabel(self, pair: str, first: int, stop: int) -> None:
        """Exchange ``pair``'s left and right on the kept frames first .. stop - 1 (indices
        of the kept frames: offline they are the frame numbers)."""
        from blobmocap.stages.associate import PAIR_ROWS  # noqa: PLC0415

        (i, j), (ci, cj) = PAIR_ROWS[pair]
        for f in range(max(first, 0), stop):
            b, c = self.b3[f], self.cuffs[f]
            self.b3[f] = Blobs3D(b.frame, b.t_us, _exchanged(b.xyz, i, j), _exchanged(b.views, i, j),
                                 _exchanged(b.held, i, j))
            self.cuffs[f] = Blobs3D(c.frame, c.t_us, _exchanged(c.xyz, ci, cj), _exchanged(c.views, ci, cj),
                                    _exchanged(c.held, ci, cj))
            self.masks[f] = _exchanged(self.masks[f], i, j)
            self.blobs2d[f] = [
                Blobs2D(v.frame, v.t_us, v.camera, _exchanged(v.uv, i, j), _exchanged(v.count, i, j),
                        _exchanged(v.reliability, i, j), v.flags)
                for v in self.blobs2d[f]
            ]
        if stop > first:
            self.relabelled.append((pair, max(first, 0), stop - 1))

    def close(self) -> None:
        for w in self._writers.values():
            w.close()

    def rewrite(self) -> None:
        """Write the three files again from the kept (relabelled) frames, each to a
        temporary file first and then in its place (a kill leaves the old file whole)."""
        from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415

        self.close()
        tmp = {name: CsvWriter(self.out / f".{name}.tmp", cols) for name, cols in self._columns.items()}
        try:
            for k in range(len(self.b3)):
                self._write((self.frames[k], self.b3[k], self.cuffs[k], self.masks[k], self.blobs2d[k]), tmp)
        finally:
            for w in tmp.values():
                w.close()
        for name in self._columns:
            os.replace(self.out / f".{name}.tmp", self.out / name)


class PoseWriter:
    """joints3d.csv, pose.csv, motion.trc and motion.bvh, one flushed frame at a time;
    motion.c3d at :meth:`close`. ``dims``: the skeleton of the BVH (the subject the IK
    fits with), or :meth:`open_bvh` later; ``bvh_at_close``: the live runner's BVH, whose
    skeleton (the subject the pose stage measures over the first frames) is known only at
    the end: its frames are kept and the file written by ``close(dims=...)``."""

    def __init__(self, out: Path, fps: float, dims=None, *, bvh_at_close: bool = False) -> None:
        from blobmocap.io.csvio import CsvWriter  # noqa: PLC0415
        from blobmocap.io.exports import TrcWriter  # noqa: PLC0415

        self.out, self.fps = out, fps
        self.joints = CsvWriter(out / "joints3d.csv", ["frame", "time_s", *xyz_columns(JOINTS)])
        self.dofs = CsvWriter(out / "pose.csv", ["frame", "time_s", *DOFS], precision=6)
        self.trc = TrcWriter(out / "motion.trc", JOINTS, fps)
        self.bvh = None
        self.bvh_at_close = bvh_at_close
        self._all: list[np.ndarray] = []
        self._dofs: list[np.ndarray] = []
        if dims is not None:
            self.open_bvh(dims)

    def open_bvh(self, dims) -> None:
        from blobmocap.body.bvh_write import BvhWriter  # noqa: PLC0415

        self.bvh = BvhWriter(self.out / "motion.bvh", dims, self.fps)

    def write(self, frame: int, pose) -> None:
        """One frame's Pose (types.Pose)."""
        t = frame / self.fps
        self.joints.write([frame, t, *pose.joints.ravel()])
        self.dofs.write([frame, t, *pose.dofs])
        if self.bvh_at_close:
            self._dofs.append(pose.dofs)
        elif self.bvh is not None:
            self.bvh.write_frame(pose.dofs)
        self.trc.write(pose.joints)
        self._all.append(pose.joints)

    def close(self, dims=None) -> None:
        from blobmocap.io.exports import write_c3d  # noqa: PLC0415

        for w in (self.joints, self.dofs, self.trc):
            w.close()
        if self.bvh_at_close and self._dofs and dims is not None:
            self.open_bvh(dims)
            for d in self._dofs:
                self.bvh.write_frame(d)
            self._dofs = []
        if self.bvh is not None:
            self.bvh.close()
        if self._all:
            write_c3d(self.out / "motion.c3d", JOINTS, np.array(self._all), self.fps)
            self._all = []
