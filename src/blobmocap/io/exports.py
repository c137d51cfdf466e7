"""Exports of fitted motion: TRC (OpenSim / Pose2Sim) and C3D (ezc3d).

Both carry the joints of ``conventions.JOINTS`` in metres.

TRC: OpenSim's convention is Y up, so world (x, y, z) z-up is written as
(x, z, -y) — a proper rotation, the same one Pose2Sim's TRC files use (their
SOURCE.md converts back with P_cal = P_trc[..., [2, 0, 1]] for a differently oriented
lab; ours is documented here). The TRC is written incrementally, one flushed row per
frame, with a header whose frame count is rewritten on close; a killed run keeps every
finished frame (the header then under-states NumFrames, which OpenSim tolerates poorly,
so ``blobmocap`` rewrites it on the next open).

C3D: written at the end of a run from all frames (the format's header holds the frame
count up front), in the world frame, z up, metres, NaN = missing (C3D's residual -1).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

#: world z-up → TRC y-up
_TRC_FROM_WORLD = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


class TrcWriter:
    def __init__(self, path: Path, markers: Sequence[str], fps: float) -> None:
        self.path = Path(path)
        self.markers = list(markers)
        self.fps = fps
        self.n = 0
        self._f = open(self.path, "w", encoding="utf-8", newline="\n")
        self._write_header()

    def _header(self, n_frames: int) -> str:
        m = len(self.markers)
        lines = [
            f"PathFileType\t4\t(X/Y/Z)\t{self.path.name}",
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
            # fixed-width frame counts so that the header can be rewritten in place
            f"{self.fps:g}\t{self.fps:g}\t{n_frames:>9d}\t{m}\tm\t{self.fps:g}\t1\t{n_frames:>9d}",
            "Frame#\tTime\t" + "\t\t\t".join(self.markers) + "\t\t",
            "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(m)),
            "",
        ]
        return "\n".join(lines) + "\n"

    def _write_header(self) -> None:
        self._f.write(self._header(0))
        self._f.flush()

    def write(self, xyz_world: np.ndarray) -> None:
        """Append one frame of (M, 3) world points, m (NaN = missing → empty cells)."""
        p = np.asarray(xyz_world, dtype=np.float64) @ _TRC_FROM_WORLD.T
        cells = ["" if not np.isfinite(v) else f"{v:.6f}" for v in p.ravel()]
        self._f.write(f"{self.n + 1}\t{self.n / self.fps:.6f}\t" + "\t".join(cells) + "\n")
        self._f.flush()
        self.n += 1

    def close(self) -> None:
        if self._f.closed:
            return
        self._f.seek(0)
        self._f.write(self._header(self.n))
        self._f.close()


def read_trc(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a TRC written by TrcWriter back into world z-up: (markers, (F, M, 3) m)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    markers = [m for m in lines[3].split("\t")[2:] if m]
    rows = []
    for line in lines[6:]:
        if not line.strip():
            continue
        vals = line.split("\t")[2:]
        rows.append([float(v) if v else np.nan for v in vals])
    data = np.array(rows).reshape(len(rows), len(markers), 3)
    return markers, data @ _TRC_FROM_WORLD  # inverse of the rotation = its transpose


def write_c3d(path: Path, markers: Sequence[str], xyz_world: np.ndarray, fps: float) -> None:
    """Write (F, M, 3) world points (m) as a C3D file with ezc3d."""
    import ezc3d  # noqa: PLC0415

    xyz = np.asarray(xyz_world, dtype=np.float64)
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(fps)]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(markers)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
    pts = np.ones((4, xyz.shape[1], xyz.shape[0]))
    pts[:3] = np.transpose(xyz, (2, 1, 0))
    c["data"]["points"] = pts
    c.write(str(path))
